//! `itertag-eval`: how well a model bundle does on a labelled dataset, by
//! the data contract's scoring, beside the paper's figures.
//!
//! - [`evaluate`]: the paper's Tables II-V on a dataset's test split, with
//!   the contract's right / excused / wrong markers and its Table III by
//!   the image rule;
//! - [`occlusion`]: Table III (true correspondence rate with each mark
//!   missing), with the geometrically indistinguishable cases named, for
//!   any identification procedure;
//! - [`paper`]: the paper's published figures, for side-by-side tables;
//! - [`plot`]: bar charts and histograms (PNG, drawn with OpenCV);
//! - [`annotate`]: annotated detection images (the paper's Figures 4-6);
//! - [`report`]: the typed `report.json`;
//! - [`markdown`]: `report.md` and the one-line summary;
//! - [`folder`]: the whole report folder (Markdown, JSON, plots, examples);
//! - [`views`]: Table III's views without a model: drawn from a config, or
//!   a dataset's test images with every mark found.

pub mod annotate;
pub mod error;
pub mod evaluate;
pub mod folder;
pub mod markdown;
pub mod occlusion;
pub mod paper;
pub mod plot;
pub mod report;
pub mod views;

pub use error::EvalError;
