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
    /// The constellation's ids cannot be known: an exact symmetry of its
    /// layout that the working range admits (see `itertag lint`).
    #[error(
        "{}: constellation `{constellation}`: the ids cannot be known: a {:.0} degree rotation about ({:.2}, {:.2}, {:.2}) maps its marks onto each other (ids {} interchangeable) in {:.1}% of the working range's views; run `itertag lint` for advice",
        path.display(),
        symmetry.angle_deg,
        symmetry.axis[0],
        symmetry.axis[1],
        symmetry.axis[2],
        symmetry.describe_swaps(),
        100.0 * symmetry.admitted_fraction
    )]
    Symmetric {
        /// The constellation config.
        path: PathBuf,
        /// Its name.
        constellation: String,
        /// The symmetry found.
        symmetry: Box<itertag_pose::symmetry::Symmetry>,
    },
    /// A dataset has no labelled train image.
    #[error(
        "{}: no labelled image has \"split\": \"train\" ({train} train images, none labelled); label some with `itertag label` (a rendered dataset: render it again with `itertag synth --train N`)",
        path.display()
    )]
    NoTrainImages {
        /// The dataset's `labels.json`.
        path: PathBuf,
        /// Its train images (none labelled).
        train: usize,
    },
    /// Images of another constellation than the model's (see
    /// [`ModelBundle::check_constellation`](crate::ModelBundle::check_constellation)):
    /// the message names where the constellation came from, the model and
    /// the fields that differ.
    #[error("{0}")]
    OtherConstellation(String),
    /// A calibration file does not fit the model or the images (see
    /// [`camera_file`](crate::camera_file)); the message names the file
    /// and every value that differs.
    #[error("{0}")]
    Camera(String),
    /// A calibration file could not be read.
    #[error(transparent)]
    Calibration(#[from] itertag_calibration::CalibrationError),
    /// The augmentation's distributions are invalid (see
    /// [`itertag_chain::Augmentation::validate`]), or its copies are 0.
    #[error("augmentation: {0}")]
    Augment(String),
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
