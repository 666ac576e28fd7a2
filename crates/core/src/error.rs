//! The error type of `itertag-core`.

use std::path::PathBuf;

/// Everything that can go wrong loading, validating or saving core data.
///
/// Every variant names the file it concerns, so a user with many configs and
/// datasets knows which one to fix.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// The inputs as given cannot be used (a folder without images,
    /// copies that would overwrite each other or land among the inputs):
    /// the command line is wrong (exit code 2 there).
    #[error("{0}")]
    Usage(String),
    /// The file could not be read or written.
    #[error("{}: {action}: {source}", path.display())]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// What we were doing (`"cannot read"`, `"cannot write"`, ...).
        action: &'static str,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid JSON.
    #[error("{}: not valid JSON: {source}", path.display())]
    Json {
        /// The file concerned.
        path: PathBuf,
        /// The parser's error, with line and column.
        #[source]
        source: serde_json::Error,
    },
    /// The JSON is well formed but a field breaks the data contract.
    #[error("{}: field `{field}`: expected {expected}", path.display())]
    Invalid {
        /// The file concerned.
        path: PathBuf,
        /// Dotted path of the offending field, e.g. `camera.fx` or `markers[2].id`.
        field: String,
        /// What the contract expects there, and what was found.
        expected: String,
    },
    /// An output cannot be written where it is asked for: its folder is a
    /// file, a folder stands where a file goes (or the reverse), the disk
    /// refuses.
    #[error("{}: cannot write ({flag}): {reason}", path.display())]
    Unwritable {
        /// The output path concerned (as given).
        path: PathBuf,
        /// The flag that named it (`--out`, `--annotate`, ...).
        flag: String,
        /// Why, in a few words.
        reason: String,
    },
    /// An output path would destroy something: an input of the same run, a
    /// file of another kind, a folder the command did not make.
    #[error("{}: {flag}: {rule}", path.display())]
    Output {
        /// The output path concerned (as given).
        path: PathBuf,
        /// The flag that named it (`--out`, `--annotate`, ...).
        flag: String,
        /// The rule it breaks, and what to do instead.
        rule: String,
    },
}

impl CoreError {
    /// Shorthand for an [`CoreError::Invalid`] error.
    pub fn invalid(
        path: impl Into<PathBuf>,
        field: impl Into<String>,
        expected: impl Into<String>,
    ) -> Self {
        CoreError::Invalid {
            path: path.into(),
            field: field.into(),
            expected: expected.into(),
        }
    }
}

/// Result alias for this crate.
pub type Result<T, E = CoreError> = std::result::Result<T, E>;
