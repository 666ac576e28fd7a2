//! The labelling server's error type.

use std::path::PathBuf;

/// What can go wrong starting the labelling server.
#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    /// The command line or the folder does not allow starting.
    #[error("{0}")]
    Usage(String),
    /// A file could not be read or written.
    #[error("{}: {action}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done.
        action: &'static str,
        /// The cause.
        source: std::io::Error,
    },
    /// A config or dataset file broke its contract.
    #[error(transparent)]
    Core(#[from] itertag_core::CoreError),
    /// A filter model could not be loaded.
    #[error(transparent)]
    Filter(#[from] itertag_filtering::FilterError),
    /// A model bundle could not be loaded.
    #[error(transparent)]
    Bundle(#[from] itertag_pipeline::PipelineError),
    /// The server could not listen.
    #[error("cannot listen on {address}: {message}")]
    Listen {
        /// The address asked for.
        address: String,
        /// Why.
        message: String,
    },
}

/// Result alias for this crate.
pub type Result<T, E = LabelError> = std::result::Result<T, E>;
