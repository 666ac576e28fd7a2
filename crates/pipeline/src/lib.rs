//! `itertag-pipeline`: the stages stitched together, for runtime detection
//! (evaluation lives in `itertag-eval`, the command line in `itertag-cli`).
//!
//! - [`bundle`]: the model bundle (config + filter + identifier + settings);
//! - [`camera_file`]: the rules for a calibration file given to training,
//!   detection and evaluation;
//! - [`detect`]: [`Pipeline`], one entry point per frame
//!   ([`Pipeline::detect_with`], with [`DetectOptions`] and an [`Observer`]
//!   of the stages), results as [`result`]'s typed [`DetectionResult`];
//! - [`search`]: the hypothesis search (identifier, P3P search, the
//!   uniqueness test);
//! - [`track`]: [`Tracker`], a part followed through a video (the last
//!   poses pick where to look; each frame is verified on its own);
//! - [`verify`]: the verifier's steps and its explicit acceptance test;
//! - [`train`]: a bundle trained from a labelled dataset, as one call;
//! - [`frames`]: the frames a tracker is fed (a dataset, image files, a
//!   video);
//! - [`wire`]: the detection result as the data contract's JSON object;
//! - [`parallel`]: an order-keeping parallel map for batches of frames;
//! - [`tally`]: a batch's counts by status and its failure lines.
//!
//! Detecting with a trained bundle (from `itertag train`), timing the
//! stages with an observer:
//!
//! ```no_run
//! use itertag_pipeline::{DetectOptions, ModelBundle, Observer, Pipeline, Stage, Status};
//!
//! struct Times(Vec<(Stage, f64)>);
//! impl Observer for Times {
//!     fn stage_done(&mut self, stage: Stage, ms: f64) {
//!         self.0.push((stage, ms));
//!     }
//! }
//!
//! let pipeline = Pipeline::new(ModelBundle::load("models/knuckle")?);
//! let mut times = Times(Vec::new());
//! // One thread for this frame's MSER; at most 40 ms per frame.
//! let options = DetectOptions {
//!     threads: 1,
//!     budget: Some(std::time::Duration::from_millis(40)),
//! };
//! let result = pipeline.detect_file_with("frame.png".as_ref(), "frame.png", &options, &mut times);
//! if result.status == Status::Identified {
//!     for m in &result.markers {
//!         println!("mark {} at ({:.2}, {:.2})", m.id, m.x, m.y);
//!     }
//! }
//! # Ok::<(), itertag_pipeline::PipelineError>(())
//! ```

pub mod bundle;
pub mod camera_file;
pub mod detect;
pub mod error;
pub mod frames;
mod legacy;
pub mod parallel;
pub mod result;
pub mod search;
pub mod tally;
pub mod track;
pub mod train;
pub mod verify;
pub mod wire;

pub use bundle::ModelBundle;
pub use detect::{DetectOptions, Keep, NoObserver, Observer, Pipeline, Stage};
pub use error::{PipelineError, Result};
pub use result::{DetectionResult, Status};
pub use search::Outcome;
pub use track::{Prior, Tracker};
