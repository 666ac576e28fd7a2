//! Verification: is a pose hypothesis confirmed by the image, beyond chance?
//!
//! Given a pose, every marker that faces the camera and projects into the
//! image is *expected*. Each expected marker is matched to the nearest
//! candidate (any candidate, kept by the filter or not) within its
//! *gathering radius*; the pose is refined (Levenberg-Marquardt) on the
//! matches and the matching repeated. A match is a *confirmation* when its
//! candidate lies within the confirmation radius
//! `r = max(min_radius_px, radius_fraction * d)` of the prediction (`d`: the
//! mark's projected diameter). Candidates much larger than the mark's
//! predicted, foreshortened disc (`area_ratio`; MSER keeps the smallest
//! region, often the mark's core, so small ones are allowed) cannot match,
//! nor can candidates much flatter than the predicted ellipse (the
//! fragment a mostly hidden mark leaves: its half-maximum axis ratio falls
//! below `cos(view angle) - max(shape_tolerance, shape_tolerance_px / d)`;
//! marks under `shape_min_diameter_px` are too small to judge). A
//! confirmation whose half-maximum blob covers, of its predicted disc, less
//! than `min_visible_fraction` (0.5) of the median share over the
//! confirmations is dropped (a mark more than half hidden is not visible by
//! the labels' rule, whatever its size).
//! A fit that leaves some match outside its radius is retried without each
//! match in turn (the refit confirming the most wins; of equals, the one
//! fitting its matches tightest); with 5 or more confirmations each must
//! also be predicted by the pose fitted to the others (leave-one-out), so
//! that a fragment of a hidden mark cannot pull the pose onto itself; a
//! *clipped* candidate (centred by the arc of a cut outline) must lie
//! within its confirmation radius of the pose fitted to the others,
//! whenever they are at least 3, and that pose must put the mark's centre
//! on the seen side of the cut by `cut_margin_px` (1.5 px: a mark whose
//! centre is hidden is not visible, and near the cut the pixels cannot
//! tell; the arc's own centre is biased to the seen side there); the
//! pose must rest on at least 4 candidates the filter kept (others are
//! only recovered where that pose predicts them) or, for a *thin*
//! hypothesis, on 3: these fix the pose exactly, every doubted
//! confirmation must lie within its radius of where that exact pose
//! predicts it (no fit bends to it), at least 4 must be confirmed and at
//! most `thin_max_unconfirmed` (1) expected markers may go unconfirmed;
//! and the confirmations' reprojection RMS must stay below
//! `max_rms_fraction` of their radius (with 5 or more, when it does not,
//! the tightest refit without one of them may stand in if it passes and
//! keeps the rest inside their radii: the one dropped is typically the
//! fragment of a partly hidden mark dragging the pose).
//!
//! **The acceptance test (a-contrario).** Under the null hypothesis that
//! the candidates are clutter unrelated to the constellation, a predicted
//! position lands within `eps` of a candidate scoring at least `s` with
//! probability `p(eps, s) = 1 - exp(-rho(s) pi eps^2)`. `rho(s)` is the
//! density of candidates scoring `>= s`: image-wide, or around the
//! hypothesis (the bounding box of the projected marks widened by two mark
//! diameters, not counting the three anchoring confirmations) where it is
//! higher there: another part's marks or a dotted pattern crowd where the
//! hypothesis is, and make chance agreement likelier than an image-wide
//! density says. A confirmation by a candidate the filter trusts is thus
//! strong evidence, one by a doubtful candidate weak. `eps` is the largest
//! residual of the confirmations, at least `precision_floor_px` (0.1 px)
//! and at most each one's confirmation radius: a fit as tight as the
//! centres' precision is strong evidence, a loose one weak (as in
//! a-contrario RANSAC; choosing `eps` from the data costs a factor of the
//! number of confirmations `k`). Three confirmations can always be had (a
//! pose has six degrees of freedom), so three are discounted: a P3P
//! hypothesis' seeds (its pose sits on them by construction), otherwise
//! the strongest (the bound must hold whichever three anchor the pose). With `m` expected markers and `c = k - 3` further
//! confirmations of probabilities `p_i`, the number of false alarms is
//! bounded by
//!
//! `NFA = T * f * k * C(m - 3, c) * prod p_i * prod q_j`,
//!
//! where `T` counts every hypothesis the search could have produced (for an
//! identifier answer: the candidate subsets it was shown times the
//! `N! / (N - n)!` ways of giving `n` points distinct ids; for the P3P
//! search: candidate triples times ordered marker triples), and `f` is the
//! expected number of *admissible* poses per hypothesis under the null (in
//! front of the camera, marks facing it, admitted by the working range),
//! the `q_j` are the confirmations' shape evidence (below), and `f` is
//! measured once per model by [`null_admissible_rate`] from random triples
//! of part-sized clutter and random marker triples through P3P (up to 4
//! poses each; 1 when not measured). A hypothesis is accepted when
//! `NFA < max_false_alarms` (default 1e-3: fewer than one false
//! identification per thousand clutter-only frames even before the further
//! checks), when at least 4 markers are confirmed, when the refined pose
//! passes the pose checks (finite, in front, identified marks facing the
//! camera, well conditioned)
//! and when the working range admits it.
//!
//! **Shape evidence.** A pose predicts each mark's ellipse (axis ratio and
//! direction of the projected disc, [`predicted_shape`]). Where the
//! prediction is elongated (axis ratio below `shape_evidence_round`) and
//! the mark large enough to measure (`shape_min_diameter_px`), a
//! confirmation whose half-maximum blob agrees with it (axis ratios within
//! `shape_evidence_ratio`, directions within `shape_evidence_angle_deg`)
//! earns `q_j`: the share of the image's candidates whose major axis lies
//! that close to the predicted direction (a candidate without a measured
//! shape counts as aligned), or of the candidates inside the hypothesis'
//! footprint where that is larger. Only a *complete* hypothesis (every
//! expected mark confirmed) earns it: another part's circular marks that
//! fit a pose share its viewing geometry, so their shapes agree with the
//! prediction whatever their ids (a bridging-link model on a knuckle frame
//! of fresh seed 8001 was identified so, 4 of 6 expected marks confirmed). The anchors count too: P3P and the fits use
//! positions only. The filter's features do not depend on direction, so
//! the share over all candidates holds for candidates as strong as the
//! confirmation; it bounds the chance of the joint event. Measured on the
//! real 4-dot video's verified marks: blob axis ratios within 0.05 of the
//! prediction (1st-99th percentile) and directions within 11 degrees
//! (99th percentile); on tilted real frames this is what lets four marks
//! (one confirmation beyond the three anchors) beat chance.
//! The bound is an expected number
//! of false alarms per frame, not a probability: no `confidence` is derived
//! from it.

use nalgebra::{Isometry3, Point2, Point3};
use serde::{Deserialize, Serialize};

use itertag_core::{Constellation, ScoredCandidate};
use itertag_pose::{Correspondence, PoseOptions, refine, refine_minimal};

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
    /// Largest accepted reprojection RMS of the confirmations, as a
    /// fraction of their mean confirmation radius (good centres fit far
    /// better than the radius allows for one).
    pub max_rms_fraction: f64,
    /// How much flatter than the predicted ellipse (axis ratio `cos` of
    /// the viewing angle) a matched candidate may be: `max(shape_tolerance,
    /// shape_tolerance_px / d)` (small marks measure their shape poorly).
    pub shape_tolerance: f64,
    /// See `shape_tolerance`, pixels.
    pub shape_tolerance_px: f64,
    /// Marks smaller than this (projected diameter, pixels) are not
    /// shape-checked: a few pixels say little about an ellipse.
    pub shape_min_diameter_px: f64,
    /// Smallest share a confirmation's half-maximum blob may cover of its
    /// predicted (foreshortened) disc, relative to the median share over
    /// the hypothesis' confirmations: a sliver of a mark more than half
    /// hidden confirms nothing.
    pub min_visible_fraction: f64,
    /// How far on the seen side of its cut the pose fitted to the other
    /// confirmations must put a clipped mark's centre, pixels. The labels'
    /// rule (a mark is visible when its centre is seen) is fuzzy by about
    /// a pixel at an edge (the rule looks at the centre's rounded pixel),
    /// and the cut found in the image is itself a few tenths of a pixel
    /// off. On the rendered sets, marks labelled hidden had true centres
    /// up to 1.22 px (predicted: 1.06 px) on the seen side of the found
    /// cut, and marks labelled visible from 0.3 px.
    pub cut_margin_px: f64,
    /// Accepted range of a matched candidate's area over the predicted
    /// (foreshortened) area of the mark: a fragment of a mostly hidden
    /// mark, or a blob of another size, confirms nothing.
    pub area_ratio: [f64; 2],
    /// Kept candidates (best scores first) the identifier's subsets and the
    /// P3P search draw from, beyond the constellation's marker count.
    pub extra_candidates: usize,
    /// Most candidate subsets given to the identifier per image.
    pub max_subsets: usize,
    /// Assignments per subset tried when no subset's best verifies: the
    /// network's runners-up by summed probability (1: the best only).
    pub assignments_per_subset: usize,
    /// Kept candidates (best first) whose triples seed the P3P search.
    pub search_candidates: usize,
    /// Markers a P3P-search identification must confirm (at most `N`),
    /// unless it is *complete*: at least 4 confirmed and at most
    /// `thin_max_unconfirmed` expected markers unconfirmed.
    pub min_search_confirmations: usize,
    /// Expected markers a thin hypothesis may leave unconfirmed: one whose
    /// pose rests on only 3 candidates the filter kept (the others
    /// doubted), or a P3P-search pose below `min_search_confirmations`.
    pub thin_max_unconfirmed: usize,
    /// Smallest `eps` of the test, pixels: fits tighter than the centres'
    /// precision earn no more.
    pub precision_floor_px: f64,
    /// `f` of the test: expected admissible poses per hypothesis under the
    /// null, measured by [`null_admissible_rate`] (`None`: 1, the most
    /// conservative).
    pub null_admissible_rate: Option<f64>,
    /// Whether `null_admissible_rate` was measured on part-sized clutter
    /// (as [`null_admissible_rate`] now does). Bundles written before lack
    /// the field: their `f`, measured on points spread over the whole
    /// image, understates chance, and loading re-measures it.
    #[serde(default)]
    pub null_part_sized: bool,
    /// Whether each confirmation's shape counts as evidence in the
    /// acceptance test: the chance that a candidate as strong agrees with
    /// the ellipse the pose predicts, measured as the share of the image's
    /// candidates that do (see the module docs). Default on; bundles
    /// written before it lack the field and keep it off.
    #[serde(default)]
    pub shape_evidence: bool,
    /// Largest difference of axis ratios (minor over major) for a shape to
    /// agree with its prediction. Default 0.1.
    #[serde(default = "default_shape_evidence_ratio")]
    pub shape_evidence_ratio: f64,
    /// Largest angle between the major axes, degrees, where the predicted
    /// ellipse is elongated. Default 10.
    #[serde(default = "default_shape_evidence_angle_deg")]
    pub shape_evidence_angle_deg: f64,
    /// Predicted axis ratio at or above which the direction is not judged
    /// (a near-round ellipse has none to speak of). Default 0.85.
    #[serde(default = "default_shape_evidence_round")]
    pub shape_evidence_round: f64,
    /// Whether an identification must pass the uniqueness test (the
    /// runner-up giving the same candidates other ids is at least
    /// [`crate::detect::UNIQUENESS_RATIO`] times weaker). Default on, also
    /// for bundles written before the field; off only to measure what the
    /// test prevents.
    #[serde(default = "default_true")]
    pub uniqueness_test: bool,
}

fn default_true() -> bool {
    true
}

fn default_shape_evidence_ratio() -> f64 {
    0.1
}

fn default_shape_evidence_angle_deg() -> f64 {
    10.0
}

fn default_shape_evidence_round() -> f64 {
    0.85
}

impl Default for VerifyParams {
    fn default() -> Self {
        VerifyParams {
            min_radius_px: 0.75,
            radius_fraction: 0.08,
            gather_factor: 3.0,
            area_ratio: [0.02, 2.0],
            cut_margin_px: 1.5,
            min_visible_fraction: 0.5,
            max_rms_fraction: 0.6,
            shape_tolerance: 0.25,
            shape_tolerance_px: 3.0,
            shape_min_diameter_px: 10.0,
            max_false_alarms: 1e-3,
            extra_candidates: 2,
            max_subsets: 60,
            assignments_per_subset: 3,
            search_candidates: 6,
            min_search_confirmations: 5,
            thin_max_unconfirmed: 1,
            precision_floor_px: 0.1,
            null_admissible_rate: None,
            null_part_sized: true,
            shape_evidence: true,
            shape_evidence_ratio: default_shape_evidence_ratio(),
            shape_evidence_angle_deg: default_shape_evidence_angle_deg(),
            shape_evidence_round: default_shape_evidence_round(),
            uniqueness_test: true,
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
        if !(self.max_rms_fraction.is_finite() && self.max_rms_fraction > 0.0) {
            return Err("max_rms_fraction`: expected a positive number".into());
        }
        if !(self.gather_factor.is_finite() && self.gather_factor >= 1.0) {
            return Err("gather_factor`: expected a number >= 1".into());
        }
        if !(positive(self.max_false_alarms) && self.max_false_alarms < 1.0) {
            return Err("max_false_alarms`: expected a number in (0, 1)".into());
        }
        if !(self.area_ratio[0] >= 0.0
            && self.area_ratio[0] < self.area_ratio[1]
            && self.area_ratio[1].is_finite())
        {
            return Err("area_ratio`: expected [low, high] with 0 <= low < high".into());
        }
        if !(self.min_visible_fraction.is_finite()
            && (0.0..1.0).contains(&self.min_visible_fraction))
        {
            return Err("min_visible_fraction`: expected a number in [0, 1)".into());
        }
        if !(self.cut_margin_px.is_finite() && self.cut_margin_px >= 0.0) {
            return Err("cut_margin_px`: expected a number >= 0".into());
        }
        if !positive(self.precision_floor_px) {
            return Err("precision_floor_px`: expected a positive number".into());
        }
        if self.search_candidates < 3 {
            return Err("search_candidates`: expected at least 3".into());
        }
        if !(self.shape_evidence_ratio.is_finite() && self.shape_evidence_ratio >= 0.0) {
            return Err("shape_evidence_ratio`: expected a number >= 0".into());
        }
        if !(self.shape_evidence_angle_deg.is_finite()
            && (0.0..=90.0).contains(&self.shape_evidence_angle_deg))
        {
            return Err("shape_evidence_angle_deg`: expected degrees in [0, 90]".into());
        }
        if !(self.shape_evidence_round.is_finite()
            && (0.0..=1.0).contains(&self.shape_evidence_round))
        {
            return Err("shape_evidence_round`: expected a number in [0, 1]".into());
        }
        if let Some(f) = self.null_admissible_rate {
            if !(f.is_finite() && f > 0.0 && f <= 4.0) {
                return Err("null_admissible_rate`: expected a number in (0, 4]".into());
            }
        }
        Ok(())
    }
}

/// Per-image facts the test needs: candidate densities by score.
#[derive(Clone, Debug)]
pub struct Background {
    /// Candidate scores, best first.
    sorted_scores: Vec<f64>,
    /// Every candidate's centre and score, in candidate order.
    points: Vec<(Point2<f64>, f64)>,
    area_px: f64,
}

/// An image rectangle `[x0, x1] x [y0, y1]`, pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    /// Left edge.
    pub x0: f64,
    /// Top edge.
    pub y0: f64,
    /// Right edge.
    pub x1: f64,
    /// Bottom edge.
    pub y1: f64,
}

impl Window {
    fn area(&self) -> f64 {
        (self.x1 - self.x0).max(0.0) * (self.y1 - self.y0).max(0.0)
    }

    fn contains(&self, p: &Point2<f64>) -> bool {
        (self.x0..=self.x1).contains(&p.x) && (self.y0..=self.y1).contains(&p.y)
    }
}

impl Background {
    /// From the image's scored candidates.
    pub fn new(constellation: &Constellation, candidates: &[ScoredCandidate]) -> Self {
        let mut sorted_scores: Vec<f64> = candidates.iter().map(|c| c.score).collect();
        sorted_scores.sort_by(|a, b| b.total_cmp(a));
        let cam = &constellation.camera;
        Background {
            sorted_scores,
            points: candidates
                .iter()
                .map(|c| (c.candidate.centre_px, c.score))
                .collect(),
            area_px: f64::from(cam.width) * f64::from(cam.height),
        }
    }

    /// Density (per pixel) of candidates scoring at least `score`.
    pub fn density(&self, score: f64) -> f64 {
        let n = self.sorted_scores.partition_point(|&s| s >= score);
        n.max(1) as f64 / self.area_px
    }

    /// The larger of [`Background::density`] and the density of candidates
    /// scoring at least `score` inside `window`, not counting `exclude`
    /// (the confirmations anchoring the hypothesis' pose): where candidates
    /// crowd around a
    /// hypothesis (another part's marks, a dotted pattern) chance agreement
    /// is that much likelier than the image-wide density says.
    pub fn density_near(&self, score: f64, window: &Window, exclude: &[usize]) -> f64 {
        let area = window.area();
        let global = self.density(score);
        if area < 1.0 {
            return global;
        }
        let n = self
            .points
            .iter()
            .enumerate()
            .filter(|(i, (p, s))| *s >= score && window.contains(p) && !exclude.contains(i))
            .count();
        global.max(n as f64 / area)
    }
}

/// Where a pose puts the constellation: the bounding box of the markers'
/// projections, widened on each side by two projected mark diameters,
/// clipped to the image.
pub fn footprint(constellation: &Constellation, pose: &Isometry3<f64>) -> Window {
    let cam = &constellation.camera;
    let (mut x0, mut y0, mut x1, mut y1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    let mut d_max: f64 = 0.0;
    for m in &constellation.markers {
        let p: Point3<f64> = pose * m.position_mm;
        if p.z <= 0.0 {
            continue;
        }
        let Some(q) = cam.project(&p) else { continue };
        (x0, y0, x1, y1) = (x0.min(q.x), y0.min(q.y), x1.max(q.x), y1.max(q.y));
        d_max = d_max.max(cam.fx * constellation.marker.diameter_mm / p.z);
    }
    let margin = 2.0 * d_max;
    Window {
        x0: (x0 - margin).max(0.0),
        y0: (y0 - margin).max(0.0),
        x1: (x1 + margin).min(f64::from(cam.width)),
        y1: (y1 + margin).min(f64::from(cam.height)),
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
    /// The `T` of the test: hypotheses the search that produced it could
    /// have formed.
    pub family: f64,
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
    /// The confirmed marks fit the pose too loosely: their reprojection RMS
    /// exceeds `max_rms_fraction` of their mean radius.
    Inconsistent,
}

fn ln_choose(n: usize, k: usize) -> f64 {
    (1..=k).map(|i| ((n + 1 - i) as f64 / i as f64).ln()).sum()
}

/// Verifies a pose hypothesis (see the module docs). `family` is the `T`
/// of the test for the search that produced it; `seeds` are the candidates
/// a P3P pose was computed from (empty for a fitted hypothesis).
pub fn verify(
    constellation: &Constellation,
    params: &VerifyParams,
    background: &Background,
    candidates: &[ScoredCandidate],
    initial: &Isometry3<f64>,
    family: f64,
    seeds: &[usize],
) -> Result<Verified, Refusal> {
    let v = evidence(
        constellation,
        params,
        background,
        candidates,
        initial,
        family,
        seeds,
    )?;
    if v.nfa >= params.max_false_alarms {
        return Err(Refusal::Chance(v.nfa));
    }
    Ok(v)
}

/// Every step of [`verify`] but the last: the hypothesis' confirmations,
/// refined pose and false-alarm bound, whether or not the bound passes
/// `max_false_alarms` (a refusal for any other reason is an error). The
/// uniqueness test weighs a runner-up's bound with it.
pub fn evidence(
    constellation: &Constellation,
    params: &VerifyParams,
    background: &Background,
    candidates: &[ScoredCandidate],
    initial: &Isometry3<f64>,
    family: f64,
    seeds: &[usize],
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
            let View { d, cos_view, area } = view(constellation, &pose, m);
            let r = params.min_radius_px.max(params.radius_fraction * d);
            let gather = if round == 0 {
                params.gather_factor * r
            } else {
                1.5 * r
            };
            // The candidate's area must be comparable with the disc's; a
            // disc seen at this angle has axis ratio cos_view, and a mark
            // mostly hidden leaves a much flatter fragment.
            let min_axis = if d >= params.shape_min_diameter_px {
                cos_view - params.shape_tolerance.max(params.shape_tolerance_px / d)
            } else {
                0.0
            };
            let nearest =
                nearest_candidate(candidates, &q, gather, area, params.area_ratio, min_axis);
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
    // Final confirmations under the refined pose. When some gathered
    // match misses its radius, the pose may have been dragged by one bad
    // match (e.g. the fragment of a mostly hidden mark): refit without each
    // match in turn and keep the fit confirming the most (ties: the
    // tightest); a match still outside its radius then confirms nothing.
    let residual = |pose: &Isometry3<f64>, c: usize, m: usize| -> f64 {
        let p: Point3<f64> = pose * constellation.markers[m].position_mm;
        cam.project(&p).map_or(f64::INFINITY, |q| {
            (q - candidates[c].candidate.centre_px).norm()
        })
    };
    let within = |pose: &Isometry3<f64>, skip: Option<usize>| -> usize {
        matches
            .iter()
            .enumerate()
            .filter(|&(i, &(c, m, _, r))| Some(i) != skip && residual(pose, c, m) <= r)
            .count()
    };
    let mut skip: Option<usize> = None;
    if within(&pose, None) < matches.len() && matches.len() >= 5 {
        // Ties (as many confirmed) go to the tighter fit: leaving out a
        // clutter candidate gathered at a hidden mark fits the marks far
        // better than leaving out a good mark and keeping the clutter.
        let spread = |pose: &Isometry3<f64>, skip: Option<usize>| -> f64 {
            matches
                .iter()
                .enumerate()
                .filter(|&(i, _)| Some(i) != skip)
                .map(|(_, &(c, m, _, _))| residual(pose, c, m).powi(2))
                .sum::<f64>()
        };
        let mut best = (within(&pose, None), 0usize, pose, f64::INFINITY);
        for j in 0..matches.len() {
            let others: Vec<Correspondence> = matches
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != j)
                .map(|(_, &(c, m, _, _))| Correspondence {
                    marker: m,
                    pixel: candidates[c].candidate.centre_px,
                })
                .collect();
            if let Ok(est) = refine(constellation, &others, &pose, &options) {
                let k = within(&est.object_to_camera, Some(j));
                let e = spread(&est.object_to_camera, Some(j));
                if k > best.0 || (k == best.0 && best.1 > 0 && e < best.3) {
                    best = (k, j + 1, est.object_to_camera, e);
                }
            }
        }
        if best.1 > 0 {
            skip = Some(best.1 - 1);
            pose = best.2;
        }
    }
    let mut confirmed: Vec<(usize, usize, f64)> = Vec::new(); // (cand, marker, radius)
    for (i, &(c, m, _, r)) in matches.iter().enumerate() {
        if Some(i) != skip && residual(&pose, c, m) <= r {
            confirmed.push((c, m, r));
        }
    }
    // Visibility: a confirmation's half-maximum blob over its predicted
    // (foreshortened) disc, against the median of that ratio over the
    // confirmations (the marks of one image share blur and appearance):
    // below `min_visible_fraction` of it, the mark is more than half hidden
    // (not visible by the labels' rule), whatever its size.
    let shown: Vec<Option<f64>> = confirmed
        .iter()
        .map(|&(c, m, _)| {
            let blob = candidates[c].candidate.half_max_blob?;
            Some(blob.area_px / view(constellation, &pose, m).area)
        })
        .collect();
    let mut known: Vec<f64> = shown.iter().flatten().copied().collect();
    if known.len() >= 3 {
        known.sort_by(f64::total_cmp);
        let floor = params.min_visible_fraction * known[known.len() / 2];
        confirmed = confirmed
            .into_iter()
            .zip(&shown)
            .filter(|(_, s)| s.is_none_or(|v| v >= floor))
            .map(|(x, _)| x)
            .collect();
    }
    if confirmed.len() < 4 {
        return Err(Refusal::TooFewConfirmed(confirmed.len()));
    }
    // Leave-one-out (with 5 or more confirmations; with 4, three points
    // fix the pose exactly and the prediction of the fourth is too noisy
    // to judge, except for a clipped mark, see below): each confirmation
    // must also be predicted, within
    // `gather_factor` times its radius, by the pose fitted to the others (so
    // no single point, e.g. the fragment of an occluded mark, drags the pose
    // onto itself).
    let all: Vec<Correspondence> = confirmed
        .iter()
        .map(|&(c, m, _)| Correspondence {
            marker: m,
            pixel: candidates[c].candidate.centre_px,
        })
        .collect();
    // A clipped mark's centre (from the arc of its outline) is checked
    // this way whenever the others can fix a pose, and must lie within its
    // confirmation radius of their prediction: an arc fit over little more
    // than half the outline can be off by a pixel or more.
    let loo_ok: Vec<bool> = (0..confirmed.len())
        .map(|i| {
            let (c, m, r) = confirmed[i];
            let cut = candidates[c].candidate.cut;
            if confirmed.len() < 5 && cut.is_none() {
                return true;
            }
            let others: Vec<Correspondence> = all
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, c)| *c)
                .collect();
            let reach = if cut.is_some() {
                r
            } else {
                params.gather_factor * r
            };
            refine_minimal(constellation, &others, &pose).is_some_and(|p| {
                let q: Point3<f64> = p * constellation.markers[m].position_mm;
                let seen = |q: &Point2<f64>| {
                    cut.is_none_or(|cut| cut.seen_side_px(q) >= params.cut_margin_px)
                };
                cam.project(&q).is_some_and(|q| {
                    (q - candidates[c].candidate.centre_px).norm() <= reach && seen(&q)
                })
            })
        })
        .collect();
    let confirmed: Vec<(usize, usize, f64)> = confirmed
        .into_iter()
        .zip(&loo_ok)
        .filter(|(_, ok)| **ok)
        .map(|(x, _)| x)
        .collect();
    if confirmed.len() < 4 {
        return Err(Refusal::TooFewConfirmed(confirmed.len()));
    }
    let correspondences = |set: &[(usize, usize, f64)], kept_only: bool| -> Vec<Correspondence> {
        set.iter()
            .filter(|&&(c, _, _)| !kept_only || candidates[c].kept)
            .map(|&(c, m, _)| Correspondence {
                marker: m,
                pixel: candidates[c].candidate.centre_px,
            })
            .collect()
    };
    // The pose rests on kept candidates only: at least 4 of them. A
    // candidate the filter did not keep is reported (recovered) only when
    // that pose predicts it within its radius.
    let kept_corr = correspondences(&confirmed, true);
    // A thin hypothesis: three kept candidates fix the pose exactly, so
    // only marks the filter doubted can check it. Each must then lie where
    // that exact pose predicts it (no fit bends to it), and at most
    // `thin_max_unconfirmed` expected markers may go unconfirmed.
    let thin = kept_corr.len() == 3;
    if kept_corr.len() < 3 || (thin && expected > confirmed.len() + params.thin_max_unconfirmed) {
        return Err(Refusal::TooFewConfirmed(kept_corr.len()));
    }
    if thin {
        match refine_minimal(constellation, &kept_corr, &pose) {
            Some(p) => pose = p,
            None => {
                return Err(Refusal::Pose(
                    "the three kept marks fit no physical pose".into(),
                ));
            }
        }
    } else {
        match refine(constellation, &kept_corr, &pose, &options) {
            Ok(est) => pose = est.object_to_camera,
            Err(e) => return Err(Refusal::Pose(e.to_string())),
        }
    }
    let mut confirmed: Vec<(usize, usize, f64)> = confirmed
        .into_iter()
        .filter(|&(c, m, r)| candidates[c].kept || residual(&pose, c, m) <= r)
        .collect();
    if thin {
        // Still thin enough? Then the pose uses every confirmation.
        if confirmed.len() < 4 || expected > confirmed.len() + params.thin_max_unconfirmed {
            return Err(Refusal::TooFewConfirmed(confirmed.len()));
        }
        match refine(
            constellation,
            &correspondences(&confirmed, false),
            &pose,
            &options,
        ) {
            Ok(est) => pose = est.object_to_camera,
            Err(e) => return Err(Refusal::Pose(e.to_string())),
        }
    }
    let fit_rms = |pose: &Isometry3<f64>, set: &[(usize, usize, f64)]| -> f64 {
        let sum: f64 = set
            .iter()
            .map(|&(c, m, _)| residual(pose, c, m).powi(2))
            .sum();
        (sum / set.len().max(1) as f64).sqrt()
    };
    let mut rms = fit_rms(&pose, &confirmed);
    let limit = |set: &[(usize, usize, f64)]| {
        params.max_rms_fraction * set.iter().map(|x| x.2).sum::<f64>() / set.len().max(1) as f64
    };
    // Too loose with 5 or more: one confirmation (typically the fragment of
    // a partly hidden mark, still inside its radius) may be dragging the
    // pose. Refit without each in turn; keep the tightest fit if it passes.
    if rms > limit(&confirmed) && confirmed.len() >= 5 {
        let mut best: Option<(f64, usize, Isometry3<f64>)> = None;
        for j in 0..confirmed.len() {
            let mut rest = confirmed.clone();
            rest.remove(j);
            let corr = correspondences(&rest, true);
            if corr.len() < 4 {
                continue;
            }
            let Ok(est) = refine(constellation, &corr, &pose, &options) else {
                continue;
            };
            let e = fit_rms(&est.object_to_camera, &rest);
            if best.as_ref().is_none_or(|b| e < b.0) {
                best = Some((e, j, est.object_to_camera));
            }
        }
        if let Some((e, j, p)) = best {
            let mut rest = confirmed.clone();
            rest.remove(j);
            let rest_ok = rest.iter().all(|&(c, m, r)| residual(&p, c, m) <= r);
            if e <= limit(&rest) && rest_ok {
                confirmed = rest;
                pose = p;
                rms = e;
            }
        }
    }
    if rms > limit(&confirmed) {
        return Err(Refusal::Inconsistent);
    }
    if !constellation.working_range.admits(&pose) {
        return Err(Refusal::OutOfRange);
    }
    // The chance of each confirmation under the null (module docs), with
    // the density of candidates around the hypothesis when they crowd there.
    let window = footprint(constellation, &pose);
    // A confirmation is as strong as the fit is tight: the chance is that
    // of landing within `eps` of the prediction, `eps` the largest residual
    // of the confirmations (at least `precision_floor_px`, at most the
    // radius). Choosing `eps` from the data costs a factor of the number of
    // confirmations in the bound.
    let eps = confirmed
        .iter()
        .map(|&(c, m, _)| residual(&pose, c, m))
        .fold(params.precision_floor_px, f64::max);
    // Three confirmations are discounted: the hypothesis' seeds (a P3P
    // pose sits on them by construction) first, then the strongest (by
    // their image-wide chance): the bound must hold whichever three anchor
    // the pose, so the weakest are the ones counted. The others could have
    // landed on any candidate near the hypothesis, themselves included.
    let global = |&(c, _, r): &(usize, usize, f64)| -> f64 {
        let e = eps.min(r);
        background.density(candidates[c].score) * std::f64::consts::PI * e * e
    };
    let mut order: Vec<&(usize, usize, f64)> = confirmed.iter().collect();
    order.sort_by(|a, b| {
        seeds
            .contains(&b.0)
            .cmp(&seeds.contains(&a.0))
            .then(global(a).total_cmp(&global(b)))
    });
    let anchors: Vec<usize> = order[..3].iter().map(|x| x.0).collect();
    let ln_chances: f64 = order[3..]
        .iter()
        .map(|&&(c, _, r)| {
            let rho = background.density_near(candidates[c].score, &window, &anchors);
            let e = eps.min(r);
            (1.0 - (-rho * std::f64::consts::PI * e * e).exp())
                .max(1e-300)
                .ln()
        })
        .sum();
    // Each confirmation's shape: the ellipse its blob draws against the
    // one the pose predicts for that mark (the anchors' too: no pose is
    // fitted to shapes). Only for a complete hypothesis, one confirming
    // every mark it expects: another part's circular marks that happen to
    // fit a pose share its viewing geometry, so their shapes agree with it
    // whatever their ids, and such a pose leaves predicted marks
    // unconfirmed unless the layouts coincide.
    let complete = confirmed.len() >= expected;
    let ln_shapes: f64 = if complete {
        confirmed
            .iter()
            .map(|&(c, m, _)| {
                shape_chance(constellation, params, candidates, &pose, &window, c, m).ln()
            })
            .sum()
    } else {
        0.0
    };
    let ln_chances = ln_chances + ln_shapes;
    let c = confirmed.len() - 3;
    let f = params.null_admissible_rate.unwrap_or(1.0);
    let ln_nfa = family.max(1.0).ln()
        + f.ln()
        + (confirmed.len() as f64).ln()
        + ln_choose(expected.max(confirmed.len()) - 3, c)
        + ln_chances;
    Ok(Verified {
        object_to_camera: pose,
        matches: confirmed.iter().map(|&(c, m, _)| (c, m)).collect(),
        reprojection_rms_px: rms,
        nfa: ln_nfa.exp(),
        family,
        expected,
    })
}

/// How a marker appears under a pose: its projected diameter `d` (pixels),
/// the cosine of its viewing angle (clamped to `[0.05, 1]`) and the area of
/// its foreshortened disc (pixels).
struct View {
    d: f64,
    cos_view: f64,
    area: f64,
}

fn view(constellation: &Constellation, pose: &Isometry3<f64>, m: usize) -> View {
    let marker = &constellation.markers[m];
    let p: Point3<f64> = pose * marker.position_mm;
    let n = pose.rotation * marker.normal.into_inner();
    let d = constellation.camera.fx * constellation.marker.diameter_mm / p.z;
    let cos_view = (-n.dot(&p.coords.normalize())).clamp(0.05, 1.0);
    View {
        d,
        cos_view,
        area: std::f64::consts::FRAC_PI_4 * d * d * cos_view,
    }
}

/// The ellipse a pose predicts for marker `m`'s disc: `(minor over major
/// axis, major-axis direction in radians from the image's x axis towards
/// y)`, from the projections of the disc's rim at its two in-plane axes
/// (distortion included, locally affine). `None` for a mark behind the
/// camera.
pub fn predicted_shape(
    constellation: &Constellation,
    pose: &Isometry3<f64>,
    m: usize,
) -> Option<(f64, f64)> {
    let cam = &constellation.camera;
    let marker = &constellation.markers[m];
    let n = marker.normal.into_inner();
    let helper = if n.x.abs() < 0.9 {
        nalgebra::Vector3::x()
    } else {
        nalgebra::Vector3::y()
    };
    let u = n.cross(&helper).normalize();
    let v = n.cross(&u);
    let r = 0.5 * constellation.marker.diameter_mm;
    let at = |d: nalgebra::Vector3<f64>| -> Option<Point2<f64>> {
        let p: Point3<f64> = pose * (marker.position_mm + d);
        if p.z <= 0.0 { None } else { cam.project(&p) }
    };
    let a = (at(u * r)? - at(-u * r)?) * 0.5;
    let b = (at(v * r)? - at(-v * r)?) * 0.5;
    // Covariance of the rim: M M^T with M = [a b].
    let (sxx, syy, sxy) = (
        a.x * a.x + b.x * b.x,
        a.y * a.y + b.y * b.y,
        a.x * a.y + b.x * b.y,
    );
    let tr = sxx + syy;
    let disc = ((sxx - syy).powi(2) + 4.0 * sxy * sxy).sqrt();
    let major = 0.5 * (tr + disc);
    if major <= 0.0 {
        return None;
    }
    let ratio = ((0.5 * (tr - disc)).max(0.0) / major).sqrt();
    Some((ratio, 0.5 * (2.0 * sxy).atan2(sxx - syy)))
}

/// The measured ellipse of a candidate for the shape evidence: the
/// half-maximum blob's axis ratio and major-axis direction (`None` when
/// not measured, or for a clipped candidate, whose blob the cut flattens).
fn measured_shape(c: &itertag_core::Candidate) -> Option<(f64, f64)> {
    if c.cut.is_some() {
        return None;
    }
    let blob = c.half_max_blob?;
    Some((blob.axis_ratio, blob.major_axis_rad?))
}

/// The angle between two axes (directions modulo pi), radians.
fn axis_angle(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::PI);
    d.min(std::f64::consts::PI - d)
}

/// The chance, under the null, that the candidate at a prediction has a
/// shape as close to the ellipse `pose` predicts for marker `m` as
/// candidate `c`'s. Evidence only where the prediction is elongated (axis
/// ratio below `shape_evidence_round`), the mark large enough to measure
/// (`shape_min_diameter_px`), and `c`'s blob agrees with it (axis
/// ratios within `shape_evidence_ratio`, major axes within
/// `shape_evidence_angle_deg`); otherwise 1. The chance is the share of
/// the image's candidates whose major axis lies within the angle (one
/// without a measured shape counts as agreeing). The filter's features
/// are rotation invariant, so a candidate's direction says nothing of its
/// score: the share over all candidates holds for those as strong as `c`,
/// and it bounds the chance of the joint event (direction and ratio).
fn shape_chance(
    constellation: &Constellation,
    params: &VerifyParams,
    candidates: &[ScoredCandidate],
    pose: &Isometry3<f64>,
    window: &Window,
    c: usize,
    m: usize,
) -> f64 {
    if !params.shape_evidence {
        return 1.0;
    }
    let Some(predicted) = predicted_shape(constellation, pose, m) else {
        return 1.0;
    };
    // Too small a mark, or too round a prediction: its direction is noise.
    if predicted.0 >= params.shape_evidence_round
        || view(constellation, pose, m).d < params.shape_min_diameter_px
    {
        return 1.0;
    }
    let tolerance = params.shape_evidence_angle_deg.to_radians();
    let agrees = measured_shape(&candidates[c].candidate).is_some_and(|s| {
        (s.0 - predicted.0).abs() <= params.shape_evidence_ratio
            && axis_angle(s.1, predicted.1) <= tolerance
    });
    if !agrees {
        return 1.0;
    }
    let is_aligned = |o: &&ScoredCandidate| {
        measured_shape(&o.candidate).is_none_or(|s| axis_angle(s.1, predicted.1) <= tolerance)
    };
    let share = |population: &[&ScoredCandidate]| {
        let aligned = population.iter().filter(|o| is_aligned(o)).count();
        aligned.max(1) as f64 / population.len().max(1) as f64
    };
    let all: Vec<&ScoredCandidate> = candidates.iter().collect();
    // Where the hypothesis lies, its own confirmations included: another
    // part's marks (or a dotted pattern) share one viewing geometry, so
    // their shapes agree with each other and with a pose fitted to them,
    // which the image-wide share cannot see.
    let near: Vec<&ScoredCandidate> = candidates
        .iter()
        .filter(|o| window.contains(&o.candidate.centre_px))
        .collect();
    share(&all).max(share(&near))
}

/// How round a candidate's half-maximum profile is: the larger of the
/// window's half-maximum axis ratio (lowered when a neighbouring blob falls
/// in the window) and the connected blob's (lowered when noise cuts a faint
/// mark's blob apart). A fragment of a hidden mark is flat in both. For a
/// clipped candidate, the ellipse through its visible arc (the mark's
/// outline, where the cut flattens the blob): its centre is then held to
/// the stricter leave-one-out and seen-side rules instead.
fn half_max_roundness(c: &itertag_core::Candidate) -> f64 {
    if let Some(ratio) = c.cut.and_then(|cut| cut.axis_ratio) {
        return ratio;
    }
    let window = c.features.half_max_axis_ratio;
    c.half_max_blob
        .map_or(window, |blob| blob.axis_ratio.max(window))
}

/// The candidate nearest `q` within `radius` that passes the size and shape
/// gates.
fn nearest_candidate(
    candidates: &[ScoredCandidate],
    q: &Point2<f64>,
    radius: f64,
    area_px: f64,
    area_ratio: [f64; 2],
    min_axis_ratio: f64,
) -> Option<(usize, f64)> {
    let mut best: Option<(usize, f64)> = None;
    for (i, c) in candidates.iter().enumerate() {
        let d = (c.candidate.centre_px - q).norm();
        let ratio = c.candidate.area_px as f64 / area_px.max(1.0);
        let sized = ratio >= area_ratio[0]
            && ratio <= area_ratio[1]
            && half_max_roundness(&c.candidate) >= min_axis_ratio;
        if d <= radius && sized && best.is_none_or(|(_, b)| d < b) {
            best = Some((i, d));
        }
    }
    best
}

/// Measures `f` of the acceptance test: over `trials` random triples of
/// image points each given a random ordered triple of markers, the mean
/// number of P3P poses that are physical (in front, those marks facing the
/// camera) and admitted by the working range. The points are drawn as
/// clutter that looks like a part would: uniformly within a square the
/// size of the constellation's image at mid working distance, placed
/// uniformly on the image, at least 10 px apart (another part's marks or a
/// dotted pattern; uniform points over the whole image would rarely admit
/// a pose, and would understate `f` tens of times). Seeded; a floor of
/// `1 / trials` keeps it positive.
pub fn null_admissible_rate(constellation: &Constellation, trials: usize, seed: u64) -> f64 {
    let mut rng = itertag_core::Rng::for_stream(seed, 0xadd1);
    let cam = &constellation.camera;
    let n = constellation.markers.len();
    let w = &constellation.working_range;
    let span = constellation
        .markers
        .iter()
        .flat_map(|a| {
            constellation
                .markers
                .iter()
                .map(move |b| (a.position_mm - b.position_mm).norm())
        })
        .fold(0.0, f64::max);
    let (width, height) = (f64::from(cam.width) - 1.0, f64::from(cam.height) - 1.0);
    let side = (cam.fx * span / (0.5 * (w.distance_mm[0] + w.distance_mm[1])))
        .clamp(20.0, width.min(height));
    let mut admitted = 0usize;
    let mut done = 0usize;
    while done < trials {
        let (x0, y0) = (rng.range(0.0, width - side), rng.range(0.0, height - side));
        let pts: Vec<Point2<f64>> = (0..3)
            .map(|_| Point2::new(x0 + rng.range(0.0, side), y0 + rng.range(0.0, side)))
            .collect();
        if (pts[0] - pts[1]).norm() < 10.0
            || (pts[1] - pts[2]).norm() < 10.0
            || (pts[0] - pts[2]).norm() < 10.0
        {
            continue;
        }
        let a = rng.below(n);
        let mut b = rng.below(n - 1);
        if b >= a {
            b += 1;
        }
        let mut c = rng.below(n - 2);
        for taken in [a.min(b), a.max(b)] {
            if c >= taken {
                c += 1;
            }
        }
        done += 1;
        let triple = [
            Correspondence {
                marker: a,
                pixel: pts[0],
            },
            Correspondence {
                marker: b,
                pixel: pts[1],
            },
            Correspondence {
                marker: c,
                pixel: pts[2],
            },
        ];
        if let Ok(poses) = itertag_pose::p3p(constellation, &triple) {
            admitted += poses
                .iter()
                .filter(|p| constellation.working_range.admits(p))
                .count();
        }
    }
    (admitted as f64 / trials as f64).max(1.0 / trials as f64)
}
