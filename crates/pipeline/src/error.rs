//! The error type of `itertag-pipeline`.

use std::path::PathBuf;

/// What can go wrong loading or saving a model bundle, or running a stage.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// A bundle file is missing, unreadable or unwritable.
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
    /// The bundle's index file breaks its format.
    #[error("{}: {message}", path.display())]
    BadBundle {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong, naming the field.
        message: String,
    },
    /// The constellation config or a dataset is invalid.
    #[error(transparent)]
    Core(#[from] itertag_core::CoreError),
    /// The candidate stage failed (e.g. an unreadable image).
    #[error(transparent)]
    Candidates(#[from] itertag_candidates::CandidateError),
    /// The filter model is invalid or does not fit.
    #[error(transparent)]
    Filter(#[from] itertag_filtering::FilterError),
    /// The identifier model is invalid or does not fit.
    #[error(transparent)]
    Identification(#[from] itertag_identification::IdentificationError),
}

/// Result alias for this crate.
pub type Result<T, E = PipelineError> = std::result::Result<T, E>;
