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
    /// The ambiguity lint found no view to check: no pose drawn from the
    /// working range sees every mark.
    #[error(
        "no usable view: none of the {drawn} poses drawn from the working range sees all {marks} marks ({at_least_four} of them see at least 4 marks, at most {most_seen} are seen at once); lint checks views that see every mark: check the marks' normals (they must face the camera), working_range.distance_mm and the camera's image size"
    )]
    NoUsableView {
        /// Marks in the layout.
        marks: usize,
        /// Poses drawn from the working range.
        drawn: usize,
        /// Of those, how many saw at least 4 marks (facing the camera, on the image).
        at_least_four: usize,
        /// The most marks any drawn pose saw.
        most_seen: usize,
    },
    /// The ambiguity lint would take too long even for one view: its
    /// search solves P3P for every ordered triple of marks.
    #[error(
        "too many marks to lint: {marks} marks give {triples} ordered mark triples to solve P3P for in every view (and again for missing marks); lint takes layouts of at most {limit} marks"
    )]
    TooManyMarksToLint {
        /// Marks in the layout.
        marks: usize,
        /// Ordered mark triples per search: `marks (marks-1) (marks-2)`.
        triples: u64,
        /// The most marks lint takes.
        limit: usize,
    },
    /// The ambiguity lint would take too long over the sampled views.
    #[error(
        "too large to lint in reasonable time: {marks} marks over {views} views need at least {searches} searches (one per view and widest triple of its sets of missing marks) of {triples} ordered mark triples each, {solves} P3P solves, above the limit of {limit}: sample at most {views_within_limit} views (`--views`)"
    )]
    TooLargeToLint {
        /// Marks in the layout.
        marks: usize,
        /// Views that saw every mark.
        views: usize,
        /// Searches: one per view and distinct widest triple of its sets of
        /// missing marks.
        searches: usize,
        /// Ordered mark triples per search: `marks (marks-1) (marks-2)`.
        triples: u64,
        /// P3P solves in all: `searches * triples`.
        solves: u64,
        /// The limit on `solves`.
        limit: u64,
        /// Views that would fit within the limit (at this layout's searches
        /// per view).
        views_within_limit: usize,
    },
}

impl From<opencv::Error> for PoseError {
    fn from(e: opencv::Error) -> Self {
        PoseError::Solver(e.message)
    }
}

/// Result alias for this crate.
pub type Result<T, E = PoseError> = std::result::Result<T, E>;
