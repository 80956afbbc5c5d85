//! One writer per evaluation directory: an exclusive advisory lock (`flock`) on the directory
//! itself, held for the whole evaluation and released by the kernel when the process ends in
//! any way (SIGKILL included), so a killed evaluation never blocks its resume and no lock file
//! is left in the directory. A second writer is refused with the holder's pid (read from
//! `/proc/locks`).

use std::fs::File;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// Why a directory could not be locked.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another process holds the directory.
    #[error(
        "output directory {path} is in use by another evaluation ({}): one writer per directory; wait for it to end, stop it, or pass another --out",
        .holder.map_or_else(|| "pid unknown".to_string(), |p| format!("pid {p}"))
    )]
    Busy {
        /// The directory.
        path: String,
        /// The holder's pid, where the kernel lists it.
        holder: Option<u32>,
    },
    /// The directory cannot be opened or locked.
    #[error("output directory {path}: cannot lock it: {source}")]
    Io {
        /// The directory.
        path: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// The lock on one directory; released on drop (or by the kernel at the process's end).
#[derive(Debug)]
pub struct DirLock {
    dir: PathBuf,
    _handle: File,
}

impl DirLock {
    /// Lock `dir` (which must exist) for this process, or refuse at once if another open of
    /// it holds the lock (another process, or another [`DirLock`] of this one).
    pub fn acquire(dir: &Path) -> Result<DirLock, LockError> {
        let io = |source| LockError::Io {
            path: dir.display().to_string(),
            source,
        };
        let handle = File::open(dir).map_err(io)?;
        match handle.try_lock() {
            Ok(()) => Ok(DirLock {
                dir: dir.to_path_buf(),
                _handle: handle,
            }),
            Err(std::fs::TryLockError::WouldBlock) => Err(LockError::Busy {
                path: dir.display().to_string(),
                holder: handle.metadata().ok().and_then(|m| holder_pid(&m)),
            }),
            Err(std::fs::TryLockError::Error(e)) => Err(io(e)),
        }
    }

    /// The locked directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

/// The pid that holds a `flock` on the file of `meta`, from `/proc/locks` (Linux); `None`
/// where it is not listed.
fn holder_pid(meta: &std::fs::Metadata) -> Option<u32> {
    let text = std::fs::read_to_string("/proc/locks").ok()?;
    let (dev, ino) = (meta.dev(), meta.ino());
    // Linux's dev_t: major in bits 8..20 and 32.., minor in bits 0..8 and 20..
    let major = ((dev >> 8) & 0xfff) | ((dev >> 32) & !0xfff);
    let minor = (dev & 0xff) | ((dev >> 12) & !0xff);
    let mut inode_only = None;
    for line in text.lines() {
        // "1: FLOCK  ADVISORY  WRITE 1234 00:2a:5678 0 EOF"
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() < 6 || f[1] != "FLOCK" || f[3] != "WRITE" {
            continue;
        }
        let Ok(pid) = f[4].parse::<u32>() else {
            continue;
        };
        let mut id = f[5].split(':');
        let (Some(ma), Some(mi), Some(i)) = (id.next(), id.next(), id.next()) else {
            continue;
        };
        if i.parse::<u64>().ok() != Some(ino) {
            continue;
        }
        let same_dev = u64::from_str_radix(ma, 16).ok() == Some(major)
            && u64::from_str_radix(mi, 16).ok() == Some(minor);
        if same_dev {
            return Some(pid);
        }
        inode_only.get_or_insert(pid);
    }
    inode_only
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_is_refused_with_the_holders_pid_and_the_first_release_frees_it() {
        let dir = std::env::temp_dir().join(format!("sscnav-dirlock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let first = DirLock::acquire(&dir).unwrap();
        let e = DirLock::acquire(&dir).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains(&dir.display().to_string()) && text.contains("in use"),
            "{text}"
        );
        assert!(
            matches!(e, LockError::Busy { holder: Some(p), .. } if p == std::process::id()),
            "{e:?}"
        );
        drop(first);
        let again = DirLock::acquire(&dir).unwrap();
        assert_eq!(again.dir(), dir.as_path());
        drop(again);
        assert!(matches!(
            DirLock::acquire(&dir.join("missing")),
            Err(LockError::Io { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
