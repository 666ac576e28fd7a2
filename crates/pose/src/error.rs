//! The error type of `itertag-pose`.

/// Why no trustworthy pose could be given.
#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    /// Fewer than 4 correspondences (a pose needs 4).
    #[error("a pose needs at least 4 identified marks, got {0}")]
    TooFewPoints(usize),
    /// A correspondence refers to a marker index the constellation lacks, or
    /// the same marker twice.
    #[error("bad correspondence: {0}")]
    BadCorrespondence(String),
    /// An image point is NaN or infinite.
    #[error("image point {0} is not finite")]
    NonFinite(usize),
    /// The image points are too close together or collinear for a pose.
    #[error("image points are degenerate: {0}")]
    Degenerate(String),
    /// OpenCV failed or found no solution.
    #[error("OpenCV solvePnP: {0}")]
    Solver(String),
    /// The solver's answer is not a physical pose.
    #[error("implausible pose: {0}")]
    Implausible(String),
}

impl From<opencv::Error> for PoseError {
    fn from(e: opencv::Error) -> Self {
        PoseError::Solver(e.message)
    }
}

/// Result alias for this crate.
pub type Result<T, E = PoseError> = std::result::Result<T, E>;
