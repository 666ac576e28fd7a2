//! `itertag-pipeline`: the stages stitched together, and their evaluation.
//!
//! - [`bundle`]: the model bundle (config + filter + identifier + settings);
//! - [`detect`]: [`Pipeline`], one call per image, hypotheses verified by
//!   [`verify`]'s explicit acceptance test; results as [`result`]'s
//!   contract objects;
//! - [`occlusion`]: the paper's Table III (true correspondence rate with
//!   each mark missing), with the geometrically indistinguishable cases
//!   named, for any identification procedure.
//! - [`paper`]: the paper's published figures, for side-by-side tables.
//!
//! Detecting with a trained bundle (from `itertag train`):
//!
//! ```no_run
//! use itertag_pipeline::{ModelBundle, Pipeline, Status};
//!
//! let pipeline = Pipeline::new(ModelBundle::load("models/knuckle")?);
//! let result = pipeline.detect_file("frame.png".as_ref(), "frame.png");
//! if result.status == Status::Identified {
//!     for m in &result.markers {
//!         println!("mark {} at ({:.2}, {:.2})", m.id, m.x, m.y);
//!     }
//! }
//! # Ok::<(), itertag_pipeline::PipelineError>(())
//! ```

pub mod annotate;
pub mod bundle;
pub mod detect;
pub mod error;
pub mod evaluate;
pub mod occlusion;
pub mod paper;
pub mod parallel;
pub mod plot;
pub mod result;
pub mod search;
pub mod verify;

pub use bundle::ModelBundle;
pub use detect::{DetectOptions, Keep, NoObserver, Observer, Pipeline, Stage};
pub use error::{PipelineError, Result};
pub use result::{DetectionResult, Status};
pub use search::Outcome;
