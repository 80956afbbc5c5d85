//! Errors of the house module: reading, writing and validating houses.

use std::path::PathBuf;

/// Everything that can go wrong loading, saving or validating a [`super::House`].
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// A file could not be read, written or renamed.
    #[error("{file}: cannot {action}: {source}")]
    Io {
        /// The file concerned.
        file: PathBuf,
        /// What was attempted ("read", "write", "rename to …").
        action: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not a house in JSON form (syntax error, missing or mistyped field).
    #[error("{file}: invalid house JSON at line {line}, column {column}: {message}")]
    Json {
        /// The file (or `<string>` for text in memory).
        file: String,
        /// 1-based line of the problem.
        line: usize,
        /// 1-based column of the problem.
        column: usize,
        /// What serde_json reported (names the field where it can).
        message: String,
    },
    /// The house was written by another version of the format.
    #[error("{file}: unsupported house format: expected version {expected}, found {found}")]
    Version {
        /// The file (or `<string>`).
        file: String,
        /// The version this crate reads.
        expected: u32,
        /// The version in the file.
        found: u64,
    },
    /// The house parsed but breaks a structural rule.
    #[error("{context}: invalid house: {problem}")]
    Invalid {
        /// The file, or the house's scene id when it is not from a file.
        context: String,
        /// What is wrong, naming the field or object.
        problem: String,
    },
}

impl SceneError {
    /// Re-label an [`SceneError::Invalid`] with another context (a file name).
    pub(crate) fn with_context(self, context: &str) -> SceneError {
        match self {
            SceneError::Invalid { problem, .. } => SceneError::Invalid {
                context: context.to_string(),
                problem,
            },
            other => other,
        }
    }
}
