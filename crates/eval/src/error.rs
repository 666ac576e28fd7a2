//! The error type of `itertag-eval`.

use std::path::PathBuf;

/// What can go wrong while writing an evaluation's report folder.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Writing a report file failed (the core error names the file).
    #[error(transparent)]
    Core(#[from] itertag_core::CoreError),
    /// A folder of the report could not be created.
    #[error("{}: cannot create: {source}", path.display())]
    CreateFolder {
        /// The folder.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A plot could not be drawn or written.
    #[error("cannot draw a plot: {0}")]
    Plot(String),
}
