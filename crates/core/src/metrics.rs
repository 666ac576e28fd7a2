//! The candidate and filter rows of the paper's Table II, computed from
//! labels and scored candidates. One implementation serves the reports and
//! the tests.

use serde::Serialize;

use crate::candidate::ScoredCandidate;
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
        }
    }
}
