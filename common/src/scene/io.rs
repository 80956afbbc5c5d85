//! Versioned JSON form of a [`House`]: parse, load, save (atomically).

use super::error::SceneError;
use super::validate::validate;
use super::{HOUSE_FORMAT_VERSION, House};
use serde::Deserialize;
use std::path::Path;

/// The only field read before the full parse, so a newer file is refused by version rather
/// than by whichever field changed.
#[derive(Deserialize)]
struct VersionProbe {
    version: u64,
}

fn json_error(file: &str, e: &serde_json::Error) -> SceneError {
    SceneError::Json {
        file: file.to_string(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    }
}

fn parse(s: &str, file: &str) -> Result<House, SceneError> {
    let probe: VersionProbe = serde_json::from_str(s).map_err(|e| json_error(file, &e))?;
    if probe.version != u64::from(HOUSE_FORMAT_VERSION) {
        return Err(SceneError::Version {
            file: file.to_string(),
            expected: HOUSE_FORMAT_VERSION,
            found: probe.version,
        });
    }
    let house: House = serde_json::from_str(s).map_err(|e| json_error(file, &e))?;
    validate(&house).map_err(|e| e.with_context(file))?;
    Ok(house)
}

impl House {
    /// Parse a house from JSON text, check its version and validate it.
    pub fn from_json_str(s: &str) -> Result<House, SceneError> {
        parse(s, "<string>")
    }

    /// The house as pretty JSON text.
    pub fn to_json_string(&self) -> String {
        // Serialising plain data (no maps with non-string keys) cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Read, check and validate a house JSON file.
    pub fn load(path: &Path) -> Result<House, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
            file: path.to_path_buf(),
            action: "read".into(),
            source,
        })?;
        parse(&text, &path.display().to_string())
    }

    /// Write the house as JSON: first to `path.tmp`, then renamed onto `path`, so readers never
    /// see a half-written file.
    pub fn save(&self, path: &Path) -> Result<(), SceneError> {
        let mut tmp = path.as_os_str().to_os_string();
        tmp.push(".tmp");
        let tmp = std::path::PathBuf::from(tmp);
        std::fs::write(&tmp, self.to_json_string()).map_err(|source| SceneError::Io {
            file: tmp.clone(),
            action: "write".into(),
            source,
        })?;
        std::fs::rename(&tmp, path).map_err(|source| SceneError::Io {
            file: tmp.clone(),
            action: format!("rename to {}", path.display()),
            source,
        })
    }
}
