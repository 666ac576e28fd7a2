//! `itertag-core`: the plain data types every itertag stage shares.
//!
//! - [`Constellation`]: one use case's config (`itertag-constellation/1`):
//!   the marks' geometry, the [`Camera`] and the [`WorkingRange`], loaded and
//!   validated once with errors naming the file and the field;
//! - [`Dataset`]: labelled images (`itertag-dataset/1`);
//! - poses as [`nalgebra::Isometry3`] named `object_to_camera`, with the
//!   conventions of [`pose`] and [`camera`];
//! - [`Rng`]: the seeded generator behind every random choice, so that all
//!   generated data are reproducible byte for byte;
//! - [`io::write_atomic`]: how every output file is written;
//! - [`outputs::Plan`]: the check every command makes before any work, so
//!   that no output replaces an input or a file of another kind.
//!
//! This crate does no image processing and does not link OpenCV.

pub mod camera;
pub mod candidate;
pub mod config;
pub mod dataset;
pub mod error;
pub mod expected;
pub mod geometry;
pub mod image;
pub mod inputs;
pub mod io;
mod json;
pub mod metrics;
pub mod outputs;
pub mod pose;
pub mod rng;
pub mod sampling;

pub use camera::{Camera, CameraFault};
pub use candidate::{Candidate, CandidateFeatures, Cut, FeatureSet, HalfMaxBlob, ScoredCandidate};
pub use config::{Appearance, Constellation, Marker, MarkerStyle, WorkingRange};
pub use dataset::{Dataset, ImageLabel, MarkerLabel, Split};
pub use error::{CoreError, Result};
pub use expected::ExpectedMark;
pub use image::{GrayImage, GrayView};
pub use rng::Rng;
