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

/// How one reported marker of an `identified` result is judged (the data
/// contract's Scoring section).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MarkerVerdict {
    /// Its id's label is visible and the reported centre matches it.
    Right,
    /// Neither required nor penalised: its id's label is `difficult`, or
    /// is hidden but the centre still matches the label's `x, y` (a cut
    /// mark found where it truly is, with its own id).
    Excused,
    /// Anything else: another mark's id, clutter, or a hidden mark
    /// reported somewhere it is not.
    Wrong,
}

/// Judges one reported marker `(id, centre)` against the image's labels.
/// "Right" is tested first, so a difficult mark reported where it is
/// counts as right; reported anywhere else it is excused.
pub fn judge_marker(
    constellation: &Constellation,
    label: &ImageLabel,
    id: u32,
    centre_px: &nalgebra::Point2<f64>,
    tolerance_override_px: Option<f64>,
) -> MarkerVerdict {
    let Some(m) = label.marker(id) else {
        return MarkerVerdict::Wrong;
    };
    let tol = tolerance_override_px.unwrap_or_else(|| label.match_tolerance_px(constellation, id));
    let matches = m
        .centre_px
        .is_some_and(|truth| (truth - centre_px).norm() <= tol);
    if m.visible && matches {
        MarkerVerdict::Right
    } else if (m.visible && m.difficult) || (!m.visible && matches) {
        MarkerVerdict::Excused
    } else {
        MarkerVerdict::Wrong
    }
}

/// The end-to-end judgement of one image's identification (the pipeline
/// rows of the evaluation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Judgement {
    /// Identified with at least [`MIN_RIGHT_MARKERS`] right markers and no
    /// wrong one (excused markers do not count towards the 4).
    Right,
    /// Identified with some reported marker wrong.
    Wrong,
    /// Identified with no wrong marker but fewer than
    /// [`MIN_RIGHT_MARKERS`] right ones: counted in neither rate (listed as
    /// `identified_with_too_few_marks`).
    TooFew,
    /// Not identified (rejected, not found or error).
    NotIdentified,
}

/// Right markers an identified image needs to be identified right (a pose
/// needs 4 correspondences).
pub const MIN_RIGHT_MARKERS: usize = 4;

/// The markers of one identified result, judged.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MarkerTally {
    /// Right markers (distinct ids).
    pub right: usize,
    /// Excused markers.
    pub excused: usize,
    /// Wrong markers.
    pub wrong: usize,
}

/// Judges every reported marker `(id, centre)` of one result. A right id
/// reported twice counts once (a result names each id once anyway).
pub fn tally_markers(
    constellation: &Constellation,
    label: &ImageLabel,
    reported: &[(u32, nalgebra::Point2<f64>)],
    tolerance_override_px: Option<f64>,
) -> MarkerTally {
    let mut tally = MarkerTally::default();
    let mut right_ids = std::collections::BTreeSet::new();
    for (id, c) in reported {
        match judge_marker(constellation, label, *id, c, tolerance_override_px) {
            MarkerVerdict::Right => {
                right_ids.insert(*id);
            }
            MarkerVerdict::Excused => tally.excused += 1,
            MarkerVerdict::Wrong => tally.wrong += 1,
        }
    }
    tally.right = right_ids.len();
    tally
}

/// Judges an image's reported markers `(id, centre)` by the image rule;
/// `identified` is whether the status was `identified`.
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
    let t = tally_markers(constellation, label, reported, tolerance_override_px);
    if t.wrong > 0 {
        Judgement::Wrong
    } else if t.right >= MIN_RIGHT_MARKERS {
        Judgement::Right
    } else {
        Judgement::TooFew
    }
}

/// Whether an image is identifiable: at least [`MIN_RIGHT_MARKERS`]
/// visible, non-difficult marks.
pub fn identifiable(label: &ImageLabel) -> bool {
    label.markers.iter().filter(|m| m.required()).count() >= MIN_RIGHT_MARKERS
}

/// The `q`-quantile (`0..=1`) of ascending `sorted` values by linear
/// interpolation between order statistics (NumPy's default); `None` when
/// empty.
pub fn percentile(sorted: &[f64], q: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let h = last as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(last);
    Some(sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo]))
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
            difficult: false,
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

    fn knuckle() -> Constellation {
        let text = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/knuckle.json"),
        )
        .expect("config");
        Constellation::from_json_str(&text, std::path::Path::new("k.json")).expect("valid")
    }

    /// Marks 1..=5 at x = 100, 200, ..., 500 (y = 10); no pose, so every
    /// match tolerance is 3 px. Mark 3 hidden, mark 5 difficult.
    fn scoring_label() -> ImageLabel {
        let mark = |id: u32, visible, difficult| MarkerLabel {
            id,
            centre_px: Some(Point2::new(f64::from(id) * 100.0, 10.0)),
            visible,
            difficult,
        };
        ImageLabel {
            file: "a.png".into(),
            split: Split::Test,
            object_to_camera: None,
            pose_group: None,
            markers: vec![
                mark(1, true, false),
                mark(2, true, false),
                mark(3, false, false),
                mark(4, true, false),
                mark(5, true, true),
            ],
            labelled: true,
        }
    }

    fn at(id: u32, x: f64) -> (u32, Point2<f64>) {
        (id, Point2::new(x, 10.0))
    }

    #[test]
    fn reported_markers_are_right_excused_or_wrong() {
        let c = knuckle();
        let l = scoring_label();
        let v = |id, x| judge_marker(&c, &l, id, &Point2::new(x, 10.0), None);
        // Within the 3 px tolerance of its own visible label, inclusive.
        assert_eq!(v(1, 100.0), MarkerVerdict::Right);
        assert_eq!(v(1, 103.0), MarkerVerdict::Right);
        assert_eq!(v(1, 103.01), MarkerVerdict::Wrong);
        // Another mark's id at this mark, and clutter.
        assert_eq!(v(2, 100.0), MarkerVerdict::Wrong);
        assert_eq!(v(4, 650.0), MarkerVerdict::Wrong);
        // Hidden mark 3: excused where it truly is, wrong anywhere else.
        assert_eq!(v(3, 301.0), MarkerVerdict::Excused);
        assert_eq!(v(3, 310.0), MarkerVerdict::Wrong);
        // Difficult mark 5: right where it is, excused anywhere else.
        assert_eq!(v(5, 500.5), MarkerVerdict::Right);
        assert_eq!(v(5, 510.0), MarkerVerdict::Excused);
        assert_eq!(v(5, 100.0), MarkerVerdict::Excused);
        // An id that is not in the labels.
        assert_eq!(v(9, 100.0), MarkerVerdict::Wrong);
        // A tolerance override applies to every mark.
        assert_eq!(
            judge_marker(&c, &l, 1, &Point2::new(104.0, 10.0), Some(5.0)),
            MarkerVerdict::Right
        );
    }

    #[test]
    fn the_image_rule_needs_four_right_and_no_wrong() {
        let c = knuckle();
        let l = scoring_label();
        let j =
            |reported: &[(u32, Point2<f64>)]| judge_identification(&c, &l, true, reported, None);
        let four = [at(1, 100.0), at(2, 201.0), at(4, 399.0), at(5, 500.0)];
        assert_eq!(j(&four), Judgement::Right);
        // Excused extras change nothing.
        let mut plus = four.to_vec();
        plus.push(at(3, 300.0));
        assert_eq!(j(&plus), Judgement::Right);
        // One wrong marker makes the image wrong, however many are right.
        plus.push(at(3, 250.0));
        assert_eq!(j(&plus), Judgement::Wrong);
        assert_eq!(
            j(&[
                at(1, 100.0),
                at(2, 200.0),
                at(4, 400.0),
                at(5, 500.0),
                (3, Point2::new(300.0, 40.0))
            ]),
            Judgement::Wrong
        );
        // Two ids swapped: both wrong.
        assert_eq!(
            j(&[at(2, 100.0), at(1, 200.0), at(4, 400.0), at(5, 500.0)]),
            Judgement::Wrong
        );
        // Excused markers do not count towards the 4: too few.
        let t = [
            at(1, 100.0),
            at(2, 200.0),
            at(4, 400.0),
            at(3, 300.0),
            at(5, 540.0),
        ];
        assert_eq!(j(&t), Judgement::TooFew);
        assert_eq!(
            tally_markers(&c, &l, &t, None),
            MarkerTally {
                right: 3,
                excused: 2,
                wrong: 0
            }
        );
        assert_eq!(j(&[]), Judgement::TooFew);
        // Not identified: judged as such whatever was reported.
        assert_eq!(
            judge_identification(&c, &l, false, &four, None),
            Judgement::NotIdentified
        );
        // A right id reported twice counts once.
        assert_eq!(
            j(&[at(1, 100.0), at(1, 101.0), at(2, 200.0), at(4, 400.0)]),
            Judgement::TooFew
        );
    }

    #[test]
    fn identifiable_counts_visible_non_difficult_marks() {
        let mut l = scoring_label();
        // Visible 1, 2, 4, 5 but 5 is difficult: 3 required.
        assert!(!identifiable(&l));
        l.markers[4].difficult = false;
        assert!(identifiable(&l));
    }

    #[test]
    fn percentiles_interpolate_linearly() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile(&v, 0.5), Some(2.5));
        // NumPy: np.percentile([1, 2, 3, 4], 95) == 3.85
        assert!((percentile(&v, 0.95).expect("p95") - 3.85).abs() < 1e-12);
        assert_eq!(percentile(&v, 0.0), Some(1.0));
        assert_eq!(percentile(&v, 1.0), Some(4.0));
        assert_eq!(percentile(&[7.0], 0.95), Some(7.0));
        assert_eq!(percentile(&[], 0.5), None);
    }
}
