//! The detection result of one image, as the library returns it: typed
//! (the pose an `Isometry3`, the method an enum). Its JSON form, the data
//! contract's object, is [`crate::wire`]'s.

use nalgebra::Isometry3;
use serde::Serialize;

use crate::verify::Method;

/// What happened to an image.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Marks identified and a pose estimated (and verified).
    Identified,
    /// Marks found but no identification passed verification.
    Rejected,
    /// Too few marker candidates.
    NotFound,
    /// The input was bad (see `error`).
    Error,
}

impl Status {
    /// The contract's string.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Identified => "identified",
            Status::Rejected => "rejected",
            Status::NotFound => "not_found",
            Status::Error => "error",
        }
    }
}

/// One identified marker.
#[derive(Clone, Debug, PartialEq)]
pub struct IdentifiedMarker {
    /// Constellation id.
    pub id: u32,
    /// Image centre, pixels.
    pub x: f64,
    /// Image centre, pixels.
    pub y: f64,
    /// The filter's probability that the candidate is a mark, in `[0, 1]`.
    pub score: f64,
}

/// The reported pose.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseResult {
    /// Object to camera: `p_cam = object_to_camera * p_obj`, mm.
    pub object_to_camera: Isometry3<f64>,
    /// Reprojection RMS over the identified markers, pixels.
    pub reprojection_rms_px: f64,
}

/// Per-stage wall-clock times, milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Timing {
    /// Reading and decoding the image file.
    pub decode: f64,
    /// MSER candidates and their features.
    pub candidates: f64,
    /// The candidate filter.
    pub filter: f64,
    /// Identification (the identifier and the P3P search).
    pub identify: f64,
    /// Pose estimation and verification.
    pub pose: f64,
    /// Everything.
    pub total: f64,
}

/// The detection result of one image (what the data contract's object
/// says, plus its optional fields; serialised by [`crate::wire`]).
#[derive(Clone, Debug, PartialEq)]
pub struct DetectionResult {
    /// The image, as given.
    pub file: String,
    /// The frame's index in a tracked sequence (0-based), when tracked.
    pub frame: Option<u64>,
    /// What happened.
    pub status: Status,
    /// What was wrong with the input (only with status `error`).
    pub error: Option<String>,
    /// Identified markers (empty unless `identified`), by id.
    pub markers: Vec<IdentifiedMarker>,
    /// The pose (only when `identified`).
    pub pose: Option<PoseResult>,
    /// Candidates found.
    pub candidates: usize,
    /// Candidates the filter kept.
    pub kept: usize,
    /// Per-stage times.
    pub timing_ms: Timing,
    /// Optional: the bound on false alarms of the accepted identification,
    /// when `identified`: an expected number of false identifications per
    /// frame of clutter alone, not a probability (see
    /// `itertag_pipeline::verify`).
    pub false_alarm_bound: Option<f64>,
    /// Optional: the smallest false-alarm bound of any hypothesis that
    /// reached the acceptance test, accepted or not (any status but
    /// `error`, when some hypothesis got that far): what the calibration
    /// on null data records.
    pub best_false_alarm_bound: Option<f64>,
    /// Optional: the bound of the strongest hypothesis that gives the best
    /// hypothesis' candidates other ids (the uniqueness test's runner-up),
    /// when one was found.
    pub runner_up_false_alarm_bound: Option<f64>,
    /// Optional: how the identification was found.
    pub method: Option<Method>,
    /// Optional: for coplanar marks, true when the second IPPE pose also
    /// verifies with the same ids (the pose, not the ids, is ambiguous).
    pub pose_ambiguous: Option<bool>,
    /// Optional: why the image was rejected or not found.
    pub reason: Option<String>,
    /// Optional: identification hypotheses verified for this image
    /// ([`crate::Outcome::hypotheses`]); absent when the image was not
    /// decoded.
    pub hypotheses: Option<usize>,
}

/// The `reason` of a frame that ran out of its time budget.
pub const TIME_BUDGET: &str = "time budget";

impl DetectionResult {
    /// A frame that ran out of its time budget before its candidates were
    /// scored: `rejected`, reason [`TIME_BUDGET`]; `candidates` and `kept`
    /// are 0 (the stage did not finish), `hypotheses` absent.
    pub fn over_budget(file: &str, timing_ms: Timing) -> Self {
        DetectionResult {
            status: Status::Rejected,
            error: None,
            reason: Some(TIME_BUDGET.into()),
            ..DetectionResult::error(file, String::new(), timing_ms)
        }
    }

    /// A result for an image that could not be processed.
    pub fn error(file: &str, message: String, timing_ms: Timing) -> Self {
        DetectionResult {
            file: file.to_string(),
            frame: None,
            status: Status::Error,
            error: Some(message),
            markers: Vec::new(),
            pose: None,
            candidates: 0,
            kept: 0,
            timing_ms,
            false_alarm_bound: None,
            best_false_alarm_bound: None,
            runner_up_false_alarm_bound: None,
            method: None,
            pose_ambiguous: None,
            reason: None,
            hypotheses: None,
        }
    }
}
