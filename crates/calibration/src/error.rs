//! The error type of `itertag-calibration`.

use std::path::PathBuf;

/// What itertag's camera model is, and how to get a file that fits it.
pub const SUPPORTED_MODEL: &str = "itertag supports OpenCV's 5-coefficient model only \
(k1 k2 p1 p2 k3; ROS plumb_bob; further coefficients are accepted when zero): \
calibrate again without CALIB_RATIONAL_MODEL, CALIB_THIN_PRISM_MODEL, CALIB_TILTED_MODEL \
or the fisheye model";

/// Everything that can go wrong reading a calibration file. Every variant
/// names the file.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not in any layout this crate reads.
    #[error(
        "{}: not a camera calibration file ({reason}): expected OpenCV FileStorage YAML, XML or JSON as calibrateCamera's samples write it, or a ROS camera_info YAML",
        path.display()
    )]
    NotCalibration {
        /// The file.
        path: PathBuf,
        /// Why it is not one.
        reason: String,
    },
    /// OpenCV's FileStorage parser rejected the file (broken or truncated).
    #[error("{}: not valid {syntax} (cut short or broken?): {message}", path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// `YAML`, `XML` or `JSON`.
        syntax: &'static str,
        /// The parser's message, with the line in the file when it gives one.
        message: String,
    },
    /// A key is missing or holds the wrong thing.
    #[error("{}: key `{key}`: expected {expected}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The key, e.g. `camera_matrix` or `distortion_coefficients.data`.
        key: String,
        /// What is expected there, and what was found.
        expected: String,
    },
    /// The file describes a distortion model itertag's camera does not have.
    #[error("{}: key `{key}`: {model} is not supported: {SUPPORTED_MODEL}", path.display())]
    UnsupportedModel {
        /// The file.
        path: PathBuf,
        /// The key that shows the model.
        key: String,
        /// The model, and what in the file shows it.
        model: String,
    },
}

/// Result alias for this crate.
pub type Result<T, E = CalibrationError> = std::result::Result<T, E>;
