//! The detection result as the data contract's JSON object (`formats.md`,
//! detection result): what `itertag detect` writes one per line, and what
//! the C ABI's `itertag_result_json` returns. The library's own
//! [`DetectionResult`] is typed; this is its form on the wire, built at the
//! edge that writes it.

use serde::Serialize;

use itertag_core::pose::rvec_tvec;

use crate::result::{DetectionResult, Status, Timing};

/// One identified marker, as the contract spells it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MarkerJson {
    /// Constellation id.
    pub id: u32,
    /// Image centre, pixels.
    pub x: f64,
    /// Image centre, pixels.
    pub y: f64,
    /// The filter's probability that the candidate is a mark, in `[0, 1]`.
    pub score: f64,
}

/// The pose, as the contract spells it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoseJson {
    /// Rodrigues rotation, radians (`p_cam = R(rvec) p_obj + tvec`).
    pub rvec: [f64; 3],
    /// Translation, mm.
    pub tvec: [f64; 3],
    /// Reprojection RMS over the identified markers, pixels.
    pub reprojection_rms_px: f64,
}

/// The contract's detection result object (its optional fields omitted
/// when absent), in the contract's field order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DetectionJson {
    /// The image, as given.
    pub file: String,
    /// The frame's index in a tracked sequence (0-based; `itertag track`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<u64>,
    /// What happened.
    pub status: Status,
    /// What was wrong with the input (only with status `error`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Identified markers (empty unless `identified`), by id.
    pub markers: Vec<MarkerJson>,
    /// The pose (only when `identified`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pose: Option<PoseJson>,
    /// Candidates found.
    pub candidates: usize,
    /// Candidates the filter kept.
    pub kept: usize,
    /// Per-stage times, ms.
    pub timing_ms: Timing,
    /// See [`DetectionResult::false_alarm_bound`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub false_alarm_bound: Option<f64>,
    /// See [`DetectionResult::best_false_alarm_bound`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub best_false_alarm_bound: Option<f64>,
    /// See [`DetectionResult::runner_up_false_alarm_bound`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub runner_up_false_alarm_bound: Option<f64>,
    /// `identifier`, `p3p_search` or `tracked`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub method: Option<&'static str>,
    /// See [`DetectionResult::pose_ambiguous`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pose_ambiguous: Option<bool>,
    /// See [`DetectionResult::reason`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// See [`DetectionResult::hypotheses`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hypotheses: Option<usize>,
}

impl From<&DetectionResult> for DetectionJson {
    fn from(r: &DetectionResult) -> Self {
        DetectionJson {
            file: r.file.clone(),
            frame: r.frame,
            status: r.status,
            error: r.error.clone(),
            markers: r
                .markers
                .iter()
                .map(|m| MarkerJson {
                    id: m.id,
                    x: m.x,
                    y: m.y,
                    score: m.score,
                })
                .collect(),
            pose: r.pose.as_ref().map(|p| {
                let (rvec, tvec) = rvec_tvec(&p.object_to_camera);
                PoseJson {
                    rvec,
                    tvec,
                    reprojection_rms_px: p.reprojection_rms_px,
                }
            }),
            candidates: r.candidates,
            kept: r.kept,
            timing_ms: r.timing_ms,
            false_alarm_bound: r.false_alarm_bound,
            best_false_alarm_bound: r.best_false_alarm_bound,
            runner_up_false_alarm_bound: r.runner_up_false_alarm_bound,
            method: r.method.map(|m| m.as_str()),
            pose_ambiguous: r.pose_ambiguous,
            reason: r.reason.clone(),
            hypotheses: r.hypotheses,
        }
    }
}

impl DetectionResult {
    /// The contract's JSON object on one line (no newline).
    pub fn to_json_line(&self) -> String {
        serde_json::to_string(&DetectionJson::from(self)).unwrap_or_default()
    }
}
