//! The error type of `itertag-chain`.

/// What can go wrong describing or applying a camera chain.
#[derive(Debug, thiserror::Error)]
pub enum ChainError {
    /// A field of a [`Chain`](crate::Chain) or an
    /// [`Augmentation`](crate::Augmentation) is out of its range.
    #[error("chain `{key}` ({field}): expected {expected}, got {got}")]
    Field {
        /// The key of the text form (`gain`, `jpeg`, ...).
        key: &'static str,
        /// The struct field (`gain`, `jpeg_quality`, ...).
        field: &'static str,
        /// What it must be.
        expected: String,
        /// The value found.
        got: String,
    },
    /// The text form of a chain could not be read.
    #[error(
        "chain spec `{item}`: {problem}; known keys: {}",
        crate::spec::KNOWN_KEYS
    )]
    Spec {
        /// The item of the comma-separated list concerned (`gain=x`).
        item: String,
        /// What is wrong with it and what was expected.
        problem: String,
    },
    /// The image cannot go through the chain (empty, too large for the
    /// codec).
    #[error("image of {width}x{height} pixels: {problem}")]
    Image {
        /// Width, pixels.
        width: usize,
        /// Height, pixels.
        height: usize,
        /// Why.
        problem: String,
    },
    /// A video file cannot be written.
    #[error("{}: cannot write the video: {problem}", path.display())]
    Video {
        /// The video file.
        path: std::path::PathBuf,
        /// Why.
        problem: String,
    },
    /// OpenCV failed (JPEG coding, resampling, PNG encoding).
    #[error("OpenCV {action}: {source}")]
    OpenCv {
        /// What was being done (`JPEG encoding`, ...).
        action: &'static str,
        /// OpenCV's error.
        #[source]
        source: opencv::Error,
    },
}

/// Result alias for this crate.
pub type Result<T, E = ChainError> = std::result::Result<T, E>;
