//! `itertag-pipeline`: the stages stitched together, and their evaluation.
//!
//! - [`occlusion`]: the paper's Table III (true correspondence rate with
//!   each mark missing), with the geometrically indistinguishable cases
//!   named, for any identification procedure.
//! - [`paper`]: the paper's published figures, for side-by-side tables.

pub mod occlusion;
pub mod paper;
pub mod parallel;
