//! `itertag-pose`: the 6-DoF pose of the part from its identified marks.
//!
//! - [`solve`]: OpenCV `solvePnP` (IPPE for coplanar marks, SQPnP
//!   otherwise, Levenberg-Marquardt refinement) with the checks OpenCV
//!   skips, and P3P hypotheses for hypothesise-and-verify;
//! - [`native_p3p`]: P3P in Rust (Grunert), for the search that calls it
//!   thousands of times per frame;
//! - [`errors`]: accuracy and precision against ground truth, as the
//!   paper's Tables IV and V;
//! - [`ambiguity`]: whether another assignment of ids explains the same
//!   image points (used by `itertag lint` and the Table III report);
//! - [`verdict`]: `itertag lint`'s table and verdict, as text.

pub mod ambiguity;
pub mod error;
pub mod errors;
pub mod native_p3p;
pub mod solve;
pub mod symmetry;
pub mod verdict;

pub use error::{PoseError, Result};
pub use solve::{
    Correspondence, PoseEstimate, PoseOptions, Solver, estimate, p3p, refine, refine_minimal,
};
