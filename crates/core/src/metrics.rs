//! The candidate and filter rows of the paper's Table II, computed from
//! labels and scored candidates. One implementation serves the reports and
//! the tests.

use serde::Serialize;

use crate::candidate::{Candidate, ScoredCandidate};
use crate::config::Constellation;
use crate::dataset::ImageLabel;

/// Counts accumulated over images.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CandidateCounts {
    /// Visible labelled marks.
    pub visible_marks: usize,
    /// Visible marks matched by at least one candidate.
    pub detected_marks: usize,
    /// Candidates.
    pub candidates: usize,
    /// Candidates matching no visible mark.
    pub false_candidates: usize,
    /// Candidates matching a visible mark that the filter kept.
    pub mark_candidates_kept: usize,
    /// Candidates kept by the filter.
    pub kept: usize,
    /// Kept candidates matching no visible mark.
    pub kept_false: usize,
    /// Sum of centre errors of detected marks (nearest matching candidate), pixels.
    pub centre_error_sum_px: f64,
    /// Largest centre error, pixels.
    pub centre_error_max_px: f64,
    /// Calibration of the filter's scores: per tenth of the score range,
    /// `[candidates, of which matching a visible mark]`.
    pub score_bins: [[usize; 2]; 10],
}

/// The rates of Table II's candidate and filter rows; `None` where the
/// denominator is zero (never a made-up number).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CandidateRates {
    /// Visible marks matched by at least one candidate / visible marks.
    pub candidate_detection_rate: Option<f64>,
    /// Candidates matching no visible mark / candidates.
    pub false_candidate_rate: Option<f64>,
    /// Mark candidates kept / mark candidates.
    pub filter_true_positive_rate: Option<f64>,
    /// Kept candidates that are not marks / kept candidates.
    pub filter_false_positive_rate: Option<f64>,
    /// Mean centre error of detected marks, pixels.
    pub centre_error_mean_px: Option<f64>,
    /// Largest centre error of detected marks, pixels.
    pub centre_error_max_px: Option<f64>,
    /// Share of marks among candidates per tenth of the score range
    /// (`None` for an empty bin): a calibrated filter has about 0.05 in
    /// the first bin, 0.15 in the second, ..., 0.95 in the last.
    pub score_calibration: [Option<f64>; 10],
}

/// For each constellation marker (config order), the index of the
/// candidate centre that detects it: the nearest centre matching that
/// visible labelled mark within the match tolerance; `None` when the mark is
/// not visible or no centre matches it.
pub fn detected_marks(
    constellation: &Constellation,
    label: &ImageLabel,
    centres: &[nalgebra::Point2<f64>],
    tolerance_override_px: Option<f64>,
) -> Vec<Option<usize>> {
    let mut best: Vec<Option<(f64, usize)>> = vec![None; constellation.markers.len()];
    for (i, c) in centres.iter().enumerate() {
        let Some(id) = label.matching_marker(constellation, c, tolerance_override_px) else {
            continue;
        };
        let Some(k) = constellation.markers.iter().position(|m| m.id == id) else {
            continue;
        };
        let Some(truth) = label.marker(id).and_then(|m| m.centre_px) else {
            continue;
        };
        let d = (c - truth).norm();
        if best[k].is_none_or(|(bd, _)| d < bd) {
            best[k] = Some((d, i));
        }
    }
    best.into_iter().map(|b| b.map(|(_, i)| i)).collect()
}

/// Automatic training labels for a filter: for each visible labelled mark,
/// its nearest candidate within the match tolerance is a mark (`Some(true)`);
/// candidates matching no visible mark are not (`Some(false)`); further
/// candidates beside a mark (fragments) are left out (`None`) rather than
/// taught as marks or as clutter.
pub fn training_labels(
    constellation: &Constellation,
    label: &ImageLabel,
    candidates: &[Candidate],
) -> Vec<Option<bool>> {
    let matched: Vec<Option<u32>> = candidates
        .iter()
        .map(|k| label.matching_marker(constellation, &k.centre_px, None))
        .collect();
    let mut best: std::collections::BTreeMap<u32, (f64, usize)> = Default::default();
    for (i, (k, id)) in candidates.iter().zip(&matched).enumerate() {
        let Some(id) = *id else { continue };
        let Some(truth) = label.marker(id).and_then(|m| m.centre_px) else {
            continue;
        };
        let d = (k.centre_px - truth).norm();
        let entry = best.entry(id).or_insert((d, i));
        if d < entry.0 {
            *entry = (d, i);
        }
    }
    matched
        .iter()
        .enumerate()
        .map(|(i, id)| {
            if best.values().any(|&(_, j)| j == i) {
                Some(true)
            } else if id.is_none() {
                Some(false)
            } else {
                None
            }
        })
        .collect()
}

/// Whether a reported marker is right: the visible labelled mark with that
/// id lies within the match tolerance of the reported centre.
pub fn reported_marker_is_right(
    constellation: &Constellation,
    label: &ImageLabel,
    id: u32,
    centre_px: &nalgebra::Point2<f64>,
    tolerance_override_px: Option<f64>,
) -> bool {
    let Some(m) = label.marker(id).filter(|m| m.visible) else {
        return false;
    };
    let Some(truth) = m.centre_px else {
        return false;
    };
    let tol = tolerance_override_px.unwrap_or_else(|| label.match_tolerance_px(constellation, id));
    (truth - centre_px).norm() <= tol
}

/// The end-to-end judgement of one image's identification (the pipeline
/// rows of the evaluation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Judgement {
    /// Identified, at least 4 marks reported, every one right.
    Right,
    /// Identified with some reported mark wrong.
    Wrong,
    /// Identified with fewer than 4 marks, all right (counts as neither).
    TooFew,
    /// Not identified (rejected, not found or error).
    NotIdentified,
}

/// Judges an image's reported markers `(id, centre)`; `identified` is
/// whether the status was `identified`.
pub fn judge_identification(
    constellation: &Constellation,
    label: &ImageLabel,
    identified: bool,
    reported: &[(u32, nalgebra::Point2<f64>)],
    tolerance_override_px: Option<f64>,
) -> Judgement {
    if !identified {
        return Judgement::NotIdentified;
    }
    let all_right = reported.iter().all(|(id, c)| {
        reported_marker_is_right(constellation, label, *id, c, tolerance_override_px)
    });
    match (all_right, reported.len() >= 4) {
        (false, _) => Judgement::Wrong,
        (true, true) => Judgement::Right,
        (true, false) => Judgement::TooFew,
    }
}

fn ratio(num: usize, den: usize) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}

impl CandidateCounts {
    /// Adds one image's scored candidates.
    pub fn add_image(
        &mut self,
        constellation: &Constellation,
        label: &ImageLabel,
        scored: &[ScoredCandidate],
        tolerance_override_px: Option<f64>,
    ) {
        let matches: Vec<Option<u32>> = scored
            .iter()
            .map(|s| {
                label.matching_marker(constellation, &s.candidate.centre_px, tolerance_override_px)
            })
            .collect();
        for m in label.markers.iter().filter(|m| m.visible) {
            let Some(truth) = m.centre_px else { continue };
            self.visible_marks += 1;
            let best = scored
                .iter()
                .zip(&matches)
                .filter(|(_, id)| **id == Some(m.id))
                .map(|(s, _)| (s.candidate.centre_px - truth).norm())
                .fold(None, |acc: Option<f64>, d| {
                    Some(acc.map_or(d, |a| a.min(d)))
                });
            if let Some(err) = best {
                self.detected_marks += 1;
                self.centre_error_sum_px += err;
                self.centre_error_max_px = self.centre_error_max_px.max(err);
            }
        }
        for (s, id) in scored.iter().zip(&matches) {
            let bin = ((s.score * 10.0) as usize).min(9);
            self.score_bins[bin][0] += 1;
            self.score_bins[bin][1] += usize::from(id.is_some());
            self.candidates += 1;
            if id.is_none() {
                self.false_candidates += 1;
            }
            if s.kept {
                self.kept += 1;
                if id.is_some() {
                    self.mark_candidates_kept += 1;
                } else {
                    self.kept_false += 1;
                }
            }
        }
    }

    /// The rates.
    pub fn rates(&self) -> CandidateRates {
        CandidateRates {
            candidate_detection_rate: ratio(self.detected_marks, self.visible_marks),
            false_candidate_rate: ratio(self.false_candidates, self.candidates),
            filter_true_positive_rate: ratio(
                self.mark_candidates_kept,
                self.candidates - self.false_candidates,
            ),
            filter_false_positive_rate: ratio(self.kept_false, self.kept),
            centre_error_mean_px: (self.detected_marks > 0)
                .then(|| self.centre_error_sum_px / self.detected_marks as f64),
            centre_error_max_px: (self.detected_marks > 0).then_some(self.centre_error_max_px),
            score_calibration: self.score_bins.map(|[n, marks]| ratio(marks, n)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::candidate::{Candidate, CandidateFeatures};
    use crate::dataset::{ImageLabel, MarkerLabel, Split};
    use nalgebra::Point2;

    fn candidate(x: f64, score: f64, kept: bool) -> ScoredCandidate {
        let f = CandidateFeatures {
            normalized_area: 0.0,
            circularity: 0.0,
            solidity: 0.0,
            extent: 0.0,
            mean_intensity: 0.0,
            centroid_x: 0.0,
            centroid_y: 0.0,
            contrast: 0.0,
            peak_contrast: 0.0,
            axis_ratio: 0.0,
            inside_std: 0.0,
            ring_std: 0.0,
            saturated_fraction: 0.0,
            outer_contrast: 0.0,
            profile_flatness: 0.0,
            half_max_area: 0.0,
            half_max_axis_ratio: 0.0,
            area_outside_range: 0.0,
            half_max_area_outside_range: 0.0,
        };
        ScoredCandidate {
            candidate: Candidate {
                centre_px: Point2::new(x, 10.0),
                area_px: 9,
                bbox_px: [0, 0, 3, 3],
                features: f,
                half_max_blob: None,
                cut: None,
            },
            score,
            kept,
        }
    }

    #[test]
    fn table_two_rows_follow_their_definitions() {
        let text = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/knuckle.json"),
        )
        .expect("config");
        let c = Constellation::from_json_str(&text, std::path::Path::new("k.json")).expect("valid");
        let mark = |id, x: f64, visible| MarkerLabel {
            id,
            centre_px: Some(Point2::new(x, 10.0)),
            visible,
        };
        let label = ImageLabel {
            file: "a.png".into(),
            split: Split::Test,
            object_to_camera: None, // tolerance 3 px
            pose_group: None,
            markers: vec![
                mark(1, 100.0, true),
                mark(2, 200.0, true),
                mark(3, 300.0, false),
                mark(4, 400.0, true),
                mark(5, 500.0, true),
            ],
            labelled: true,
        };
        let scored = [
            candidate(101.0, 0.95, true),  // mark 1, kept
            candidate(198.5, 0.15, false), // mark 2, rejected
            candidate(300.0, 0.9, true),   // invisible mark 3: a false candidate, kept
            candidate(650.0, 0.05, false), // clutter, rejected
        ];
        let mut counts = CandidateCounts::default();
        counts.add_image(&c, &label, &scored, None);
        let r = counts.rates();
        assert_eq!(r.candidate_detection_rate, Some(0.5)); // 2 of 4 visible
        assert_eq!(r.false_candidate_rate, Some(0.5)); // 2 of 4 candidates
        assert_eq!(r.filter_true_positive_rate, Some(0.5)); // 1 of 2 mark candidates kept
        assert_eq!(r.filter_false_positive_rate, Some(0.5)); // 1 of 2 kept is false
        assert_eq!(r.centre_error_max_px, Some(1.5));
        assert_eq!(r.centre_error_mean_px, Some(1.25));
        assert_eq!(r.score_calibration[9], Some(0.5));
        assert_eq!(r.score_calibration[1], Some(1.0));
        assert_eq!(r.score_calibration[0], Some(0.0));
        assert_eq!(r.score_calibration[5], None);
        assert_eq!(
            CandidateCounts::default().rates().false_candidate_rate,
            None
        );
    }
}
