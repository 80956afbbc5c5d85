//! How generated reports name files: relative to the working directory where a file lies
//! under it, so a committed table never carries the absolute path of one checkout.

use std::path::{Path, PathBuf};

/// `path` as a report names it: relative to the working directory when it lies under it
/// (given absolute or relative), else as given.
pub fn shown(path: &Path) -> String {
    let Ok(cwd) = std::env::current_dir() else {
        return path.display().to_string();
    };
    let abs: PathBuf = if path.is_absolute() {
        path.to_path_buf()
    } else {
        cwd.join(path)
    };
    match abs.strip_prefix(&cwd) {
        Ok(r) if !r.as_os_str().is_empty() => r.display().to_string(),
        _ => path.display().to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_under_the_working_directory_are_named_relative_to_it() {
        let cwd = std::env::current_dir().unwrap();
        assert_eq!(shown(&cwd.join("data/x.json")), "data/x.json");
        assert_eq!(shown(Path::new("data/x.json")), "data/x.json");
        assert_eq!(shown(Path::new("/elsewhere/x.json")), "/elsewhere/x.json");
    }
}
