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
    /// The config's camera has more pixels than the renderer draws
    /// ([`crate::MAX_RENDER_PIXELS`]).
    #[error(
        "{}: field `camera.width` x `camera.height`: expected an image of at most {max_pixels} pixels to render (4096 x 4096), found {width} x {height}",
        path.display()
    )]
    ImageTooLarge {
        /// The config file.
        path: PathBuf,
        /// The camera's width, pixels.
        width: u32,
        /// The camera's height, pixels.
        height: u32,
        /// The limit, pixels.
        max_pixels: u64,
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
    /// The change asked for every image (a camera chain) failed.
    #[error("{}: {message}", path.display())]
    Finish {
        /// The image concerned.
        path: PathBuf,
        /// Why.
        message: String,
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
