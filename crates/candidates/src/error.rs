//! The error type of `itertag-candidates`.

use std::path::PathBuf;

/// What can go wrong reading an image or detecting candidates.
#[derive(Debug, thiserror::Error)]
pub enum CandidateError {
    /// The file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        /// The image file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not an image OpenCV can decode (PNG, JPEG, TIFF, ...).
    #[error("{}: not a readable image ({reason}); expected an 8- or 16-bit greyscale, RGB or RGBA PNG, JPEG or TIFF", path.display())]
    NotAnImage {
        /// The file.
        path: PathBuf,
        /// Why (empty file, unknown format, unsupported depth).
        reason: String,
    },
    /// The file is not a video OpenCV's videoio can read, or a frame of it
    /// failed to decode.
    #[error("{}: not a readable video ({reason})", path.display())]
    NotAVideo {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The image is not the size of the config's camera.
    #[error("{}: image is {width}x{height}, but the camera (`camera.width` x `camera.height`) is {expected_width}x{expected_height}", path.display())]
    WrongSize {
        /// The file.
        path: PathBuf,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// The camera's width.
        expected_width: u32,
        /// The camera's height.
        expected_height: u32,
    },
    /// An output file could not be written.
    #[error(transparent)]
    Write(#[from] itertag_core::CoreError),
    /// An image side does not fit OpenCV's 32-bit sizes.
    #[error("image side of {0} pixels is too large (at most 2147483647)")]
    TooLarge(usize),
    /// OpenCV failed.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// Result alias for this crate.
pub type Result<T, E = CandidateError> = std::result::Result<T, E>;
