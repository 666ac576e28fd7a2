//! The error type of `itertag-identification`.

use std::path::PathBuf;

/// Everything that can go wrong identifying marks or handling an identifier.
#[derive(Debug, thiserror::Error)]
pub enum IdentificationError {
    /// The point set cannot be identified (too few, too many, not finite,
    /// or two points at the same place).
    #[error("cannot identify these points: {0}")]
    BadPoints(String),
    /// A model file could not be read or written.
    #[error("{}: {action}: {source}", path.display())]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// What we were doing.
        action: &'static str,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A model file is not a valid identifier model.
    #[error("{}: {message}", path.display())]
    BadModel {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong, naming the field.
        message: String,
    },
    /// A model was trained for another constellation than the one given.
    #[error(
        "{}: identifier was trained for constellation `{model_name}` (fingerprint {model_fingerprint}), not `{config_name}` (fingerprint {config_fingerprint}); train one with `itertag train-identifier`",
        path.display()
    )]
    WrongConstellation {
        /// The model file.
        path: PathBuf,
        /// Name stored in the model.
        model_name: String,
        /// Fingerprint stored in the model.
        model_fingerprint: String,
        /// Name of the config given.
        config_name: String,
        /// Fingerprint of the config given.
        config_fingerprint: String,
    },
    /// Training options are unusable.
    #[error("training options: {0}")]
    BadOptions(String),
}

/// Result alias for this crate.
pub type Result<T, E = IdentificationError> = std::result::Result<T, E>;
