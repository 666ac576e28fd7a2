//! The evaluation report (`report.json`): every key of the data contract's
//! evaluation report, then the extras it allows, as typed fields. Written
//! through [`Report::to_json`], whose keys come out sorted (as every JSON
//! file of the project).

use std::collections::BTreeMap;

use serde::Serialize;
use serde_json::Value;

/// The mean and largest of some errors (`null`s when there were none).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct MeanMax {
    /// Mean.
    pub mean: Option<f64>,
    /// Largest.
    pub max: Option<f64>,
}

/// The median and 95th percentile of some counts (linear interpolation;
/// `null`s when there were none).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct MedianP95 {
    /// Median.
    pub median: Option<f64>,
    /// 95th percentile.
    pub p95: Option<f64>,
}

/// Pose accuracy and precision (Tables IV and V), per error name (`e_t`,
/// `e_x`, `e_y`, `e_z` in mm; `e_R`, `e_a`, `e_b`, `e_c` in degrees).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PoseFigures {
    /// Over images identified right with a known pose.
    pub accuracy: BTreeMap<String, MeanMax>,
    /// Over pose groups of at least two right identifications.
    pub precision: BTreeMap<String, MeanMax>,
}

/// The centre error of the right reported markers, pixels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct CentreError {
    /// Mean.
    pub mean: Option<f64>,
    /// Largest.
    pub max: Option<f64>,
    /// Markers it is over.
    pub markers: usize,
}

/// Per-image time, decoding included, ms.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TimingFigures {
    /// Median.
    pub median_total: Option<f64>,
    /// 95th percentile.
    pub p95_total: Option<f64>,
}

/// A test image that could not be read.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorDetail {
    /// Its file, as in `labels.json`.
    pub file: String,
    /// Why.
    pub error: String,
}

/// The reported markers of identified test images, judged.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ReportedMarkers {
    /// At their mark.
    pub right: usize,
    /// Of a difficult mark, or of a hidden mark where it truly is.
    pub excused: usize,
    /// Anywhere else.
    pub wrong: usize,
}

/// The paper's Table II figures for the use case.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PaperTable2 {
    /// Candidate generation, detection rate.
    pub candidate_detection_rate: f64,
    /// Candidate generation, false candidate rate.
    pub false_candidate_rate: f64,
    /// Filtering, true positive rate.
    pub filter_true_positive_rate: f64,
    /// Filtering, false positive rate.
    pub filter_false_positive_rate: f64,
    /// Identification, true identification rate.
    pub identification_rate: f64,
    /// Full pipeline, detection rate.
    pub full_pipeline_detection_rate: f64,
}

/// The paper's figures for the use case, for comparison.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PaperFigures {
    /// Where they come from.
    pub note: String,
    /// Table II (`None` for a use case the paper does not have).
    pub table2: Option<PaperTable2>,
    /// Table III, per missing mark's id.
    pub occlusion: BTreeMap<String, Option<f64>>,
}

/// Everything `report.json` holds. Rates are `None` (`null`) when their
/// denominator is zero.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    /// The constellation's name.
    pub use_case: String,
    /// What the dataset is called (as given to the evaluation).
    pub dataset: String,
    /// The seed a rendered dataset was drawn from.
    pub seed: Option<u64>,
    /// The operating point the test images were detected at: the
    /// threshold on the false-alarm bound (`--max-false-alarms`).
    pub max_false_alarms: f64,
    /// Images in the dataset.
    pub images: usize,
    /// Labelled images of its test split.
    pub test_images: usize,
    /// Table II: visible marks some candidate detected / visible marks.
    pub candidate_detection_rate: Option<f64>,
    /// Table II: candidates that are no mark / candidates.
    pub false_candidate_rate: Option<f64>,
    /// Table II: mark candidates the filter kept / mark candidates.
    pub filter_true_positive_rate: Option<f64>,
    /// Table II: other candidates the filter kept / other candidates.
    pub filter_false_positive_rate: Option<f64>,
    /// Table II: marks given the right id / marks (complete images).
    pub identification_rate: Option<f64>,
    /// Images identified right / test images.
    pub full_pipeline_detection_rate: Option<f64>,
    /// Images identified wrong / test images.
    pub wrong_identification_rate: Option<f64>,
    /// Images rejected or not found / test images.
    pub rejection_rate: Option<f64>,
    /// Table III by the image rule, per missing mark's id.
    pub occlusion: BTreeMap<String, Option<f64>>,
    /// Tables IV and V.
    pub pose: PoseFigures,
    /// Centre error of right reported markers.
    pub centre_error_px: CentreError,
    /// Per-image time.
    pub timing_ms: TimingFigures,
    /// Test images with at least 4 visible, non-difficult marks.
    pub identifiable_images: usize,
    /// Images identified right / identifiable images.
    pub full_pipeline_detection_rate_identifiable: Option<f64>,
    /// Images identified right.
    pub identified_right: usize,
    /// Images identified wrong.
    pub identified_wrong: usize,
    /// Identified images with neither a wrong marker nor 4 right ones.
    pub identified_with_too_few_marks: Vec<String>,
    /// Images rejected or not found.
    pub rejected_images: usize,
    /// Test images that could not be read.
    pub error_images: Vec<String>,
    /// Why each could not be read.
    pub error_details: Vec<ErrorDetail>,
    /// The candidate stage's centre error (nearest candidate to each
    /// visible label), pixels.
    pub candidate_centre_error_px: MeanMax,
    /// Reported markers right / visible marks some candidate detected.
    pub verified_mark_true_positive_rate: Option<f64>,
    /// Reported markers wrong / reported markers (excused ones included).
    pub verified_mark_false_positive_rate: Option<f64>,
    /// The reported markers, judged.
    pub reported_markers: ReportedMarkers,
    /// Candidates the filter kept per decoded test frame.
    pub kept_per_frame: MedianP95,
    /// Hypotheses verified per decoded test frame.
    pub hypotheses_per_frame: MedianP95,
    /// Test images the identification rate is over.
    pub identification_images: usize,
    /// Test images Table III is over.
    pub occlusion_views: usize,
    /// Table III's "all present" column (the frames' own results).
    pub occlusion_all_present: Option<f64>,
    /// Table III cases identified wrong, per missing mark's id.
    pub occlusion_wrong: BTreeMap<String, usize>,
    /// Table III cases with too few right markers, per missing mark's id.
    pub occlusion_too_few: BTreeMap<String, usize>,
    /// Table III failures another assignment explains as well, per id.
    pub occlusion_indistinguishable: BTreeMap<String, usize>,
    /// Table III with the bundle's identifier alone (no verification).
    pub occlusion_identifier_alone: BTreeMap<String, Option<f64>>,
    /// Pose groups precision is over.
    pub pose_groups: usize,
    /// The paper's figures.
    pub paper: PaperFigures,
}

impl Report {
    /// The report as JSON, keys sorted (what `report.json` holds).
    pub fn to_json(&self) -> Value {
        serde_json::to_value(self).unwrap_or(Value::Null)
    }
}
