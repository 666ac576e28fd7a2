//! Verification: is a pose hypothesis confirmed by the image, beyond chance?
//!
//! Given a pose, every marker that faces the camera and projects into the
//! image is *expected*. Each expected marker is matched to the nearest
//! candidate (any candidate, kept by the filter or not) within its
//! *gathering radius*; the pose is refined (Levenberg-Marquardt) on the
//! matches and the matching repeated. A match is a *confirmation* when its
//! candidate lies within the confirmation radius
//! `r = max(min_radius_px, radius_fraction * d)` of the prediction (`d`: the
//! mark's projected diameter).
//!
//! **The acceptance test (a-contrario).** Under the null hypothesis that
//! the candidates are clutter unrelated to the constellation, a predicted
//! position lands within `r` of a candidate scoring at least `s` with
//! probability `p(r, s) = 1 - exp(-rho(s) pi r^2)`, where `rho(s)` is the
//! image's density of candidates scoring `>= s` (so a confirmation by a
//! candidate the filter trusts is strong evidence, one by a doubtful
//! candidate weak). Three confirmations can always be had (a pose has six
//! degrees of freedom), so the three weakest are discounted. With `m`
//! expected markers and `c` further confirmations of probabilities `p_i`,
//! the number of false alarms is bounded by
//!
//! `NFA = T * C(m - 3, c) * prod p_i`,
//!
//! where `T` counts every hypothesis the search could have produced (for an
//! identifier answer: the candidate subsets it was shown times the
//! `N! / (N - n)!` ways of giving `n` points distinct ids; for the P3P
//! search: candidate triples times ordered marker triples times 4
//! solutions). A hypothesis is accepted when `NFA < max_false_alarms`
//! (default 0.01: fewer than one false identification per hundred
//! clutter-only frames even before the further checks), when at least 4
//! markers are confirmed, when the refined pose passes the pose checks
//! (finite, in front, identified marks facing the camera, well conditioned)
//! and when the working range admits it. `confidence = 1 - NFA`.

use nalgebra::{Isometry3, Point2, Point3};
use serde::{Deserialize, Serialize};

use itertag_core::{Constellation, ScoredCandidate};
use itertag_pose::{Correspondence, PoseOptions, refine};

/// Verification settings (stored in the model bundle).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct VerifyParams {
    /// Smallest confirmation radius, pixels.
    pub min_radius_px: f64,
    /// Confirmation radius as a fraction of the projected mark diameter.
    pub radius_fraction: f64,
    /// Gathering radius (for refinement) as a multiple of the confirmation
    /// radius.
    pub gather_factor: f64,
    /// Accepted bound on the number of false alarms (see the module docs).
    pub max_false_alarms: f64,
    /// Kept candidates (best scores first) the identifier's subsets and the
    /// P3P search draw from, beyond the constellation's marker count.
    pub extra_candidates: usize,
    /// Kept candidates (best first) whose triples seed the P3P search.
    pub search_candidates: usize,
}

impl Default for VerifyParams {
    fn default() -> Self {
        VerifyParams {
            min_radius_px: 0.75,
            radius_fraction: 0.08,
            gather_factor: 3.0,
            max_false_alarms: 0.01,
            extra_candidates: 2,
            search_candidates: 7,
        }
    }
}

impl VerifyParams {
    /// Checks the settings; the error names the bad field.
    pub fn check(&self) -> Result<(), String> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.min_radius_px) {
            return Err("min_radius_px`: expected a positive number".into());
        }
        if !(self.radius_fraction.is_finite() && self.radius_fraction >= 0.0) {
            return Err("radius_fraction`: expected a number >= 0".into());
        }
        if !(self.gather_factor.is_finite() && self.gather_factor >= 1.0) {
            return Err("gather_factor`: expected a number >= 1".into());
        }
        if !(positive(self.max_false_alarms) && self.max_false_alarms < 1.0) {
            return Err("max_false_alarms`: expected a number in (0, 1)".into());
        }
        if self.search_candidates < 3 {
            return Err("search_candidates`: expected at least 3".into());
        }
        Ok(())
    }
}

/// Per-image facts the test needs: candidate densities by score.
#[derive(Clone, Debug)]
pub struct Background {
    /// Candidate scores, best first.
    sorted_scores: Vec<f64>,
    area_px: f64,
}

impl Background {
    /// From the image's scored candidates.
    pub fn new(constellation: &Constellation, candidates: &[ScoredCandidate]) -> Self {
        let mut sorted_scores: Vec<f64> = candidates.iter().map(|c| c.score).collect();
        sorted_scores.sort_by(|a, b| b.total_cmp(a));
        let cam = &constellation.camera;
        Background {
            sorted_scores,
            area_px: f64::from(cam.width) * f64::from(cam.height),
        }
    }

    /// Density (per pixel) of candidates scoring at least `score`.
    pub fn density(&self, score: f64) -> f64 {
        let n = self.sorted_scores.partition_point(|&s| s >= score);
        n.max(1) as f64 / self.area_px
    }
}

/// A verified identification.
#[derive(Clone, Debug)]
pub struct Verified {
    /// The refined pose.
    pub object_to_camera: Isometry3<f64>,
    /// `(candidate index, marker index)` of every confirmed marker.
    pub matches: Vec<(usize, usize)>,
    /// Reprojection RMS over the confirmed markers, pixels.
    pub reprojection_rms_px: f64,
    /// The bound on false alarms (see the module docs).
    pub nfa: f64,
    /// Markers expected in view under the pose.
    pub expected: usize,
}

/// Why a hypothesis was not accepted.
#[derive(Clone, Debug, PartialEq)]
pub enum Refusal {
    /// Fewer than 4 markers confirmed.
    TooFewConfirmed(usize),
    /// The pose failed its checks.
    Pose(String),
    /// The working range does not admit the pose.
    OutOfRange,
    /// The agreement could be chance.
    Chance(f64),
}

fn ln_choose(n: usize, k: usize) -> f64 {
    (1..=k).map(|i| ((n + 1 - i) as f64 / i as f64).ln()).sum()
}

/// Verifies a pose hypothesis (see the module docs). `family` is the `T`
/// of the test for the search that produced it.
pub fn verify(
    constellation: &Constellation,
    params: &VerifyParams,
    background: &Background,
    candidates: &[ScoredCandidate],
    initial: &Isometry3<f64>,
    family: f64,
) -> Result<Verified, Refusal> {
    let cam = &constellation.camera;
    let options = PoseOptions::default();
    let mut pose = *initial;
    let mut matches: Vec<(usize, usize, f64, f64)> = Vec::new(); // (cand, marker, dist, radius)
    let mut expected = 0;
    for round in 0..3 {
        expected = 0;
        let mut claimed: Vec<Option<(usize, f64, f64)>> = vec![None; candidates.len()];
        for (m, marker) in constellation.markers.iter().enumerate() {
            let p: Point3<f64> = pose * marker.position_mm;
            let n = pose.rotation * marker.normal.into_inner();
            if p.z <= 0.0 || n.dot(&p.coords) >= 0.0 {
                continue;
            }
            let Some(q) = cam.project(&p).filter(|q| cam.contains(q)) else {
                continue;
            };
            expected += 1;
            let d = cam.fx * constellation.marker.diameter_mm / p.z;
            let r = params.min_radius_px.max(params.radius_fraction * d);
            let gather = if round == 0 { params.gather_factor * r } else { 1.5 * r };
            let nearest = nearest_candidate(candidates, &q, gather);
            if let Some((c, dist)) = nearest {
                if claimed[c].is_none_or(|(_, best, _)| dist < best) {
                    claimed[c] = Some((m, dist, r));
                }
            }
        }
        matches = claimed
            .iter()
            .enumerate()
            .filter_map(|(c, v)| v.map(|(m, d, r)| (c, m, d, r)))
            .collect();
        if matches.len() < 4 {
            return Err(Refusal::TooFewConfirmed(matches.len()));
        }
        let corr: Vec<Correspondence> = matches
            .iter()
            .map(|&(c, m, _, _)| Correspondence {
                marker: m,
                pixel: candidates[c].candidate.centre_px,
            })
            .collect();
        match refine(constellation, &corr, &pose, &options) {
            Ok(est) => pose = est.object_to_camera,
            Err(e) => return Err(Refusal::Pose(e.to_string())),
        }
    }
    // Final confirmations under the refined pose.
    let mut confirmed: Vec<(usize, usize, f64)> = Vec::new(); // (cand, marker, p)
    for &(c, m, _, r) in &matches {
        let p: Point3<f64> = pose * constellation.markers[m].position_mm;
        let Some(q) = cam.project(&p) else { continue };
        let dist = (q - candidates[c].candidate.centre_px).norm();
        if dist <= r {
            let rho = background.density(candidates[c].score);
            let prob = 1.0 - (-rho * std::f64::consts::PI * r * r).exp();
            confirmed.push((c, m, prob));
        }
    }
    if confirmed.len() < 4 {
        return Err(Refusal::TooFewConfirmed(confirmed.len()));
    }
    let corr: Vec<Correspondence> = confirmed
        .iter()
        .map(|&(c, m, _)| Correspondence {
            marker: m,
            pixel: candidates[c].candidate.centre_px,
        })
        .collect();
    let rms = match refine(constellation, &corr, &pose, &options) {
        Ok(est) => {
            pose = est.object_to_camera;
            est.reprojection_rms_px
        }
        Err(e) => return Err(Refusal::Pose(e.to_string())),
    };
    if !constellation.working_range.admits(&pose) {
        return Err(Refusal::OutOfRange);
    }
    let mut probs: Vec<f64> = confirmed.iter().map(|x| x.2).collect();
    probs.sort_by(f64::total_cmp);
    let c = probs.len() - 3; // the three weakest are discounted
    let ln_nfa = family.max(1.0).ln()
        + ln_choose(expected.max(probs.len()) - 3, c)
        + probs[..c].iter().map(|p| p.max(1e-300).ln()).sum::<f64>();
    let nfa = ln_nfa.exp();
    if nfa >= params.max_false_alarms {
        return Err(Refusal::Chance(nfa));
    }
    Ok(Verified {
        object_to_camera: pose,
        matches: confirmed.iter().map(|&(c, m, _)| (c, m)).collect(),
        reprojection_rms_px: rms,
        nfa,
        expected,
    })
}

fn nearest_candidate(
    candidates: &[ScoredCandidate],
    q: &Point2<f64>,
    radius: f64,
) -> Option<(usize, f64)> {
    let mut best: Option<(usize, f64)> = None;
    for (i, c) in candidates.iter().enumerate() {
        let d = (c.candidate.centre_px - q).norm();
        if d <= radius && best.is_none_or(|(_, b)| d < b) {
            best = Some((i, d));
        }
    }
    best
}
