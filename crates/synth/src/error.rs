//! The error type of `itertag-synth`.

use std::path::PathBuf;

/// What can go wrong rendering a dataset.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// The config or an output file failed in the core crate.
    #[error(transparent)]
    Core(#[from] itertag_core::CoreError),
    /// The requested dataset makes no sense (counts, probabilities).
    #[error("invalid option `{option}`: {expected}")]
    Option {
        /// The option's name as the user typed it, e.g. `--train`.
        option: &'static str,
        /// What it must be.
        expected: String,
    },
    /// A file or folder could not be written.
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        /// The path concerned.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// OpenCV failed to encode an image.
    #[error("encoding {}: {source}", path.display())]
    Encode {
        /// The image concerned.
        path: PathBuf,
        /// OpenCV's error.
        #[source]
        source: opencv::Error,
    },
}

/// Result alias for this crate.
pub type Result<T, E = SynthError> = std::result::Result<T, E>;
