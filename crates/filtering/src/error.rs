//! The error type of `itertag-filtering`.

use std::path::PathBuf;

/// What can go wrong training, loading or applying a filter model.
#[derive(Debug, thiserror::Error)]
pub enum FilterError {
    /// Reading or writing the model file failed.
    #[error(transparent)]
    Core(#[from] itertag_core::CoreError),
    /// The model file breaks its format or does not fit this use.
    #[error("{}: {message}", path.display())]
    Model {
        /// The model file.
        path: PathBuf,
        /// What is wrong and what was expected.
        message: String,
    },
    /// Training needs both markers and non-markers.
    #[error(
        "cannot train a filter from {positives} marker and {negatives} non-marker candidates: need at least {min} of each (label more images)"
    )]
    TooFewSamples {
        /// Candidates matching a labelled mark.
        positives: usize,
        /// Other candidates.
        negatives: usize,
        /// The minimum of each.
        min: usize,
    },
    /// smartcore failed.
    #[error("random forest: {0}")]
    Forest(String),
}

/// Result alias for this crate.
pub type Result<T, E = FilterError> = std::result::Result<T, E>;
