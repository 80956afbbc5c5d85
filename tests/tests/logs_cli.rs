//! Logs piped to a file carry no terminal colour codes: the real `actor` binary's stderr
//! captured through a pipe (as `actor … > log 2>&1` does) holds plain text only.

use sscnav_tests::{bin_path, temp_dir};
use std::process::Command;

/// `actor view` logs an info line per picture it writes; with stderr a pipe (not a terminal)
/// none of those lines may hold an ANSI escape (`ESC [`), and the lines must be there.
#[test]
fn piped_logs_hold_no_ansi_escape_codes() {
    let dir = temp_dir("logs-no-ansi").unwrap();
    let out = Command::new(bin_path("actor").unwrap())
        .args([
            "view",
            "--house-seed",
            "20001",
            "--width",
            "32",
            "--height",
            "24",
        ])
        .args(["--out", dir.to_str().unwrap()])
        .env("RAYON_NUM_THREADS", "1")
        .env("RUST_LOG", "info")
        .env_remove("NO_COLOR")
        .output()
        .expect("spawn actor");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(
        log.contains("INFO") && log.contains("wrote"),
        "expected info lines on stderr, got: {log}"
    );
    for (name, bytes) in [("stderr", &out.stderr), ("stdout", &out.stdout)] {
        let at = bytes.windows(2).position(|w| w == b"\x1b[");
        assert!(
            at.is_none(),
            "{name} holds an ANSI escape at byte {at:?}: {:?}",
            String::from_utf8_lossy(bytes)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
