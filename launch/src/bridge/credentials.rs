//! The credentials of a run's Zenoh traffic: one `user:password` line, made at random for
//! the run by its first `launch train --listen` (kept in the run directory as
//! `bridge-credentials`, mode 0600, reused when the run resumes) and copied by the user to
//! every actor host. The same file is the head's Zenoh user / password dictionary.

use std::io::Read;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;

use anyhow::Context;

/// Bytes of randomness in a password (hex-encoded: twice as many characters).
const PASSWORD_BYTES: usize = 24;

fn random_hex(bytes: usize) -> anyhow::Result<String> {
    let mut buf = vec![0u8; bytes];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut buf))
        .context("reading /dev/urandom for the run's credentials")?;
    Ok(buf.iter().map(|b| format!("{b:02x}")).collect())
}

/// The credentials at `path`, made (at random, mode 0600, atomically) if the file does not
/// exist yet. Returns the user name.
pub fn make_if_missing(path: &Path, run: &str) -> anyhow::Result<String> {
    if path.exists() {
        return Ok(read(path)?.0);
    }
    let user: String = format!("{run}-{}", random_hex(4)?)
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '-'
            }
        })
        .collect();
    let line = format!("{user}:{}\n", random_hex(PASSWORD_BYTES)?);
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, line).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o600))
        .with_context(|| format!("making {} private", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(user)
}

/// `(user, password)` from a credentials file: exactly one non-empty line `user:password`,
/// neither part empty nor holding white space.
pub fn read(path: &Path) -> anyhow::Result<(String, String)> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the run's credentials file {}", path.display()))?;
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .collect();
    let [(n, line)] = lines.as_slice() else {
        anyhow::bail!(
            "{}: expected one line user:password, found {} non-empty lines",
            path.display(),
            lines.len()
        );
    };
    let line = line.trim();
    let Some((user, password)) = line.split_once(':') else {
        anyhow::bail!(
            "{}:{}: expected user:password, found no ':'",
            path.display(),
            n + 1
        );
    };
    if user.is_empty() || password.is_empty() {
        anyhow::bail!(
            "{}:{}: expected user:password with both parts non-empty",
            path.display(),
            n + 1
        );
    }
    if line.chars().any(char::is_whitespace) {
        anyhow::bail!(
            "{}:{}: white space inside user:password",
            path.display(),
            n + 1
        );
    }
    Ok((user.to_string(), password.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn made_credentials_are_private_random_and_kept_on_resume() {
        let dir = std::env::temp_dir().join(format!("sscnav-cred-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let a = dir.join("a");
        let b = dir.join("b");
        let ua = make_if_missing(&a, "my run").unwrap();
        assert!(ua.starts_with("my-run-"), "{ua}");
        let (user, pw) = read(&a).unwrap();
        assert_eq!(user, ua);
        assert_eq!(pw.len(), 2 * PASSWORD_BYTES);
        let mode = std::fs::metadata(&a).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        // Resuming keeps them; another run gets others.
        assert_eq!(make_if_missing(&a, "my run").unwrap(), ua);
        assert_eq!(read(&a).unwrap().1, pw);
        make_if_missing(&b, "my run").unwrap();
        assert_ne!(read(&b).unwrap().1, pw);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_malformed_file_is_refused_naming_file_and_line() {
        let dir = std::env::temp_dir().join(format!("sscnav-cred-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c");
        for (text, says) in [
            ("", "found 0 non-empty lines"),
            ("a:b\nc:d\n", "found 2 non-empty lines"),
            ("\nnocolon\n", ":2: expected user:password, found no ':'"),
            ("a:\n", "both parts non-empty"),
            ("a b:c\n", "white space"),
        ] {
            std::fs::write(&p, text).unwrap();
            let e = format!("{:#}", read(&p).unwrap_err());
            assert!(
                e.contains(says) && e.contains(&p.display().to_string()),
                "{text:?}: {e}"
            );
        }
        let e = format!("{:#}", read(&dir.join("missing")).unwrap_err());
        assert!(e.contains("missing"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
