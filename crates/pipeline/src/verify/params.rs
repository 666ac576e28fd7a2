//! Verification settings, stored in the model bundle, and the constants
//! of the verifier that are not settings.

use serde::{Deserialize, Serialize};

/// Fewest confirmed marks a hypothesis needs: a pose has six degrees of
/// freedom, so three marks fix it exactly (up to P3P's few solutions) and
/// only a fourth can check it.
pub const MIN_CONFIRMED: usize = 4;

/// Confirmations the acceptance test discounts as the pose's anchors
/// (three points can always be fitted), and the size of a minimal
/// (exact) pose fit.
pub const ANCHORS: usize = 3;

/// Fewest confirmations at which each must also be predicted by the pose
/// fitted to the others (leave-one-out), and at which one dragging the pose
/// may be dropped: with four, the other three fix the pose exactly and
/// their prediction of the fourth is too noisy to judge.
pub const MIN_FOR_LEAVE_ONE_OUT: usize = 5;

/// Match-and-refit rounds of the gathering step: the first gathers within
/// `gather_factor` confirmation radii of the initial pose; the next two,
/// from the refined pose, within [`REGATHER_FACTOR`]. Two refits bring a
/// P3P pose's predictions within a fraction of a radius of the marks.
pub const GATHER_ROUNDS: usize = 3;

/// Gathering radius after the first round, in confirmation radii: the
/// refined pose predicts the marks well, and a wider reach would gather
/// clutter beside them.
pub const REGATHER_FACTOR: f64 = 1.5;

/// Most poses P3P yields for one triple: the bound on `f`, admissible
/// poses per hypothesis.
pub const MAX_P3P_POSES: f64 = 4.0;

/// Fewest visible-share measurements (half-maximum blobs) for the
/// visibility gate, and the size agreement, to have a median to compare
/// against.
pub const MIN_SHARES_FOR_MEDIAN: usize = 3;

/// Smallest chance the acceptance test takes for one confirmation (so its
/// logarithm stays finite; far below any threshold in use).
pub const MIN_CHANCE: f64 = 1e-300;

/// Reach of the look-alike gate around an unconfirmed mark's prediction,
/// in projected mark diameters: a mark moved by up to 3 diameters (a part
/// that only resembles the model), seen under a pose bent by as much to
/// fit the part's other moved marks, or another part's mark this close,
/// refuses the hypothesis. It was 4 until a development near-miss (seed
/// 2, frame 314 of 1 250) was identified wrong on 4 marks, one of them
/// moved 3 diameters, with the fifth, moved too, 5.2 diameters from where
/// the bent pose put it; at 6 the development knuckle lost 1 right answer
/// of 320 (a mark-like spot 5 diameters from a hidden mark's prediction),
/// the other rendered sets and the real video's development half none.
pub const LOOKALIKE_DIAMETERS: f64 = 6.0;

/// Distance from an unconfirmed mark's prediction, in projected mark
/// diameters, inside which a look-alike must also be *whole* (not
/// clipped, and as round as a matching candidate must be): there the
/// candidate overlaps the predicted disc, and a fragment of the mark
/// itself, partly hidden, shows a biased centre. A whole mark there,
/// outside its confirmation radius, says the pose is bent.
pub const LOOKALIKE_WHOLE_DIAMETERS: f64 = 1.0;

/// How far, as a factor either way, a look-alike within
/// [`LOOKALIKE_WHOLE_DIAMETERS`] of its prediction may lie from the
/// confirmations' median share of their predicted discs: a whole mark's
/// size. Nearer than [`LOOKALIKE_SHARE_RATIO`] allows beyond: there a
/// candidate about half the others' share is the mark itself, partly
/// hidden, its centre pulled off, and for marks under
/// `shape_min_diameter_px` its shape cannot say so. On seed 17001's
/// bridging link (development data since its full run) four right answers
/// were refused by their own mark 2, 0.17-0.24 diameters off, at 0.51-0.59
/// of the median share (marks 7.5-11.7 px); at 1.5 they stand, and the
/// near-miss sets of seeds 2, 15001 and 17001 have no more wrong answers.
pub const LOOKALIKE_WHOLE_SHARE_RATIO: f64 = 1.5;

/// Filter score a look-alike needs within [`LOOKALIKE_WHOLE_DIAMETERS`] of
/// its prediction: the filter's own decision boundary (the candidate is
/// more likely a mark than not). There a candidate the filter doubts is
/// more often a fragment of the mark itself, off centre (on development
/// seed 2's knuckle, two right answers had one at a fifth of a diameter,
/// scored 0.25 and 0.27), and it does not refuse a hypothesis.
pub const LOOKALIKE_MIN_SCORE: f64 = 0.5;

/// Filter score a look-alike needs from [`LOOKALIKE_WHOLE_DIAMETERS`] out
/// to [`LOOKALIKE_DIAMETERS`]: a candidate of the marks' size there, even
/// one the filter doubts, says the pose is bent. The filter scores a mark from its own
/// pixels, and a part's mark seen at another angle or in another light
/// may score well under 0.5: on seed 15001's knuckle near-misses, two
/// poses bent to two moved marks left the part's own unmoved mark 2-3
/// diameters from its prediction, scored 0.28 and 0.40, and were
/// identified wrong. Chosen on development data (seeds 2 and 15001), at
/// a reach of 4 diameters: at 0.25 the rendered use cases lost at most 1
/// of 320 frames per set and the real video's development half none; at
/// the bundle's `confident_score` (0.05) the knuckle lost 7.
pub const LOOKALIKE_FAR_MIN_SCORE: f64 = 0.25;

/// How far a look-alike's share of its predicted disc (half-maximum blob
/// area over the foreshortened disc's) may lie from the confirmations'
/// median share, as a factor either way: a whole mark of the kind, not a
/// fragment or a larger blob.
pub const LOOKALIKE_SHARE_RATIO: f64 = 2.0;

/// Size evidence: a further confirmation whose share of its predicted disc
/// (half-maximum blob area over the foreshortened disc's) lies within this
/// factor, either way, of the anchors' median share earns the chance of a
/// candidate that sized (the `verify` module's docs). Fixed before any
/// measurement: the band's width only trades how often a true mark earns
/// the evidence against how much it earns, never the bound's honesty.
pub const SIZE_EVIDENCE_RATIO: f64 = 1.5;

/// Size agreement: the largest share of its predicted disc (half-maximum
/// blob area over the foreshortened disc's) a confirmation may show over
/// the median share of the hypothesis' confirmations. The marks of one
/// image share blur and exposure, and occlusion only shrinks a blob, so a
/// mark much larger than the pose predicts, beside the others, says the
/// pose is bent: it was fitted to a layout that only resembles the part's,
/// its depth wrong mark by mark. On development data (seeds 1-3, the real
/// video's development half) right answers reached 1.13; two 4-dot
/// near-miss answers of seed 12001, a moved mark absorbed by a pose tilted
/// 7-12 degrees wrong, showed 1.35 and 1.38.
pub const SIZE_AGREEMENT_RATIO: f64 = 1.25;

/// Widening of the hypothesis' footprint on each side, in projected mark
/// diameters: a mark's own candidate and its near neighbours fall inside.
pub const FOOTPRINT_MARGIN_DIAMETERS: f64 = 2.0;

/// Verification settings (stored in the model bundle, format
/// `itertag-model/2`): how much searching a frame may cost, and what a
/// hypothesis must pass to be accepted. Every field has a default (the one
/// `itertag train` writes) and is checked by [`VerifyParams::check`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VerifyParams {
    /// How many hypotheses a frame may try.
    pub search: SearchBudget,
    /// What a hypothesis must pass.
    pub gates: AcceptanceGates,
}

/// How many hypotheses a frame may try: more costs time, never safety (the
/// acceptance test counts every hypothesis a search could form).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchBudget {
    /// Kept candidates (best scores first) the identifier's subsets draw
    /// from, beyond the constellation's marker count. Default 1; any count.
    /// Every subset of that pool counts in the test's `T`, so a larger pool
    /// costs every answer evidence: with 2, `T` was 2.7 times larger for
    /// a 5-mark part, and 8 of 320 right 4-mark knuckle answers (development
    /// seed 2) missed 1e-3 by that factor or less; with 1, none did, and no
    /// development set lost a frame.
    pub extra_candidates: usize,
    /// Most candidate subsets given to the identifier per frame. Default
    /// 60; at least 1.
    pub max_subsets: usize,
    /// Assignments per subset tried when no subset's best verifies: the
    /// network's runners-up by summed probability (1: the best only).
    /// Default 24 (every assignment of 4 marks); at least 1.
    pub assignments_per_subset: usize,
    /// Kept candidates (best first) whose triples seed the P3P search.
    /// Default 6; at least 3.
    pub search_candidates: usize,
}

impl Default for SearchBudget {
    fn default() -> Self {
        SearchBudget {
            extra_candidates: 1,
            max_subsets: 60,
            // Every assignment of 4 points to 4 marks: `T` counts them all
            // anyway, so trying them costs the bound nothing, and a
            // network that happens to be wrong on a part's poses no longer
            // decides the frame. With 3, the real 4-dot video's
            // development half gave 100 / 89.0 / 20.6 % for identifiers
            // trained with seeds 1 / 2 / 3; with 24, 100 / 98.2 / 98.6 %.
            assignments_per_subset: 24,
            search_candidates: 6,
        }
    }
}

/// What a hypothesis must pass to be accepted (see the `verify` module's
/// docs for how each is used).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AcceptanceGates {
    /// Smallest confirmation radius, pixels. Default 0.75; positive.
    pub min_radius_px: f64,
    /// Confirmation radius as a fraction of the projected mark diameter:
    /// `r = max(min_radius_px, radius_fraction * d)`. Default 0.08; >= 0.
    pub radius_fraction: f64,
    /// Gathering radius (how far from its prediction a candidate is
    /// considered at all) in confirmation radii. Default 3; >= 1.
    pub gather_factor: f64,
    /// Accepted range of a matched candidate's area over the predicted
    /// (foreshortened) area of the mark: a fragment of a mostly hidden
    /// mark, or a blob of another size, confirms nothing. Default
    /// [0.02, 2]; 0 <= low < high.
    pub area_ratio: [f64; 2],
    /// How much flatter than the predicted ellipse (axis ratio: the cosine
    /// of the viewing angle) a matched candidate may be: `max(shape_tolerance,
    /// shape_tolerance_px / d)` (small marks measure their shape poorly).
    /// Default 0.25; in [0, 1].
    pub shape_tolerance: f64,
    /// See `shape_tolerance`, pixels. Default 3; >= 0.
    pub shape_tolerance_px: f64,
    /// Marks smaller than this (projected diameter, pixels) are not
    /// shape-checked, nor do they earn shape evidence, nor are their blob
    /// areas compared by the size agreement (nor judged whole or not by
    /// the look-alike check): a few pixels say little about an ellipse or
    /// an area. Default 10; >= 0.
    pub shape_min_diameter_px: f64,
    /// Smallest share a confirmation's half-maximum blob may cover of its
    /// predicted disc, relative to the median share over the hypothesis'
    /// confirmations: a sliver of a mark more than half hidden confirms
    /// nothing. Default 0.5; in [0, 1).
    pub min_visible_fraction: f64,
    /// How far on the seen side of its cut the pose fitted to the other
    /// confirmations must put a clipped mark's centre, pixels. The labels'
    /// rule (a mark is visible when its centre is seen) is fuzzy by about
    /// a pixel at an edge, and the cut found in the image is itself a few
    /// tenths of a pixel off: on the rendered sets, marks labelled hidden
    /// had true centres up to 1.22 px (predicted: 1.06 px) on the seen
    /// side of the found cut, and marks labelled visible from 0.3 px.
    /// Default 1.5; >= 0.
    pub cut_margin_px: f64,
    /// Largest accepted reprojection RMS of the confirmations, as a
    /// fraction of their mean confirmation radius (good centres fit far
    /// better than the radius allows for one). Default 0.6; positive.
    pub max_rms_fraction: f64,
    /// Markers a P3P-search identification must confirm (at most `N`),
    /// unless it is *complete*: at least 4 confirmed and at most
    /// `thin_max_unconfirmed` expected markers unconfirmed. Default 5; at
    /// least 4.
    pub min_search_confirmations: usize,
    /// Expected markers a thin hypothesis may leave unconfirmed: one whose
    /// pose rests on only 3 candidates the filter kept (the others
    /// doubted), or a P3P-search pose below `min_search_confirmations`.
    /// Default 1; any count.
    pub thin_max_unconfirmed: usize,
    /// Accepted bound on the expected number of false alarms per frame.
    /// Default 1e-3; in (0, 1).
    pub max_false_alarms: f64,
    /// Smallest `eps` of the test, pixels: fits tighter than the centres'
    /// precision earn no more. Default 0.1; positive.
    pub precision_floor_px: f64,
    /// `f` of the test: expected admissible poses per hypothesis under the
    /// null, measured on part-sized clutter by
    /// [`null_admissible_rate`](super::null_admissible_rate) (`None`: 1,
    /// the most conservative). Default `None` (`itertag train` measures
    /// it); in (0, 4].
    pub null_admissible_rate: Option<f64>,
    /// Whether each confirmation's shape, and each further confirmation's
    /// size against the anchors', count as evidence in the acceptance test
    /// (see the `verify` module's docs). Default on.
    pub shape_evidence: bool,
    /// Largest difference of axis ratios (minor over major) for a shape to
    /// agree with its prediction. Default 0.1; >= 0.
    pub shape_evidence_ratio: f64,
    /// Largest angle between the major axes, degrees, where the predicted
    /// ellipse is elongated. Default 10; in [0, 90].
    pub shape_evidence_angle_deg: f64,
    /// Predicted axis ratio at or above which the direction is not judged
    /// (a near-round ellipse has none to speak of). Default 0.85; in [0, 1].
    pub shape_evidence_round: f64,
    /// The filter's decision threshold
    /// (`itertag_filtering::FilterModel::decision_threshold`; `itertag
    /// train` records it): the filter keeps candidates down to a quarter
    /// of it, and a hypothesis whose candidates all score at least this is
    /// counted among such hypotheses only
    /// ([`score_level_families`](crate::search::score_level_families)).
    /// Default `None`: one level, every hypothesis counted among all
    /// (bundles trained before it); in (0, 1].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confident_score: Option<f64>,
    /// Whether an identification must pass the uniqueness test (the
    /// runner-up giving the same candidates other ids is at least
    /// [`UNIQUENESS_RATIO`](crate::search::UNIQUENESS_RATIO) times weaker).
    /// Default on; off only to measure what the test prevents.
    pub uniqueness_test: bool,
}

impl Default for AcceptanceGates {
    fn default() -> Self {
        AcceptanceGates {
            min_radius_px: 0.75,
            radius_fraction: 0.08,
            gather_factor: 3.0,
            area_ratio: [0.02, 2.0],
            shape_tolerance: 0.25,
            shape_tolerance_px: 3.0,
            shape_min_diameter_px: 10.0,
            min_visible_fraction: 0.5,
            cut_margin_px: 1.5,
            max_rms_fraction: 0.6,
            min_search_confirmations: 5,
            thin_max_unconfirmed: 1,
            max_false_alarms: 1e-3,
            precision_floor_px: 0.1,
            null_admissible_rate: None,
            shape_evidence: true,
            shape_evidence_ratio: 0.1,
            shape_evidence_angle_deg: 10.0,
            shape_evidence_round: 0.85,
            confident_score: None,
            uniqueness_test: true,
        }
    }
}

impl AcceptanceGates {
    /// The confirmation radius of a mark of projected diameter
    /// `diameter_px`: `max(min_radius_px, radius_fraction * diameter_px)`,
    /// pixels.
    pub fn confirmation_radius(&self, diameter_px: f64) -> f64 {
        self.min_radius_px.max(self.radius_fraction * diameter_px)
    }

    /// The gathering radius of a mark of projected diameter
    /// `diameter_px`: `gather_factor` confirmation radii, pixels (how far
    /// from its prediction a candidate may be to be considered at all).
    pub fn gathering_radius(&self, diameter_px: f64) -> f64 {
        self.gather_factor * self.confirmation_radius(diameter_px)
    }

    /// The smallest half-maximum axis ratio a candidate may show to match
    /// a mark of projected diameter `diameter_px` seen at viewing cosine
    /// `cos_view`: `cos_view - max(shape_tolerance, shape_tolerance_px /
    /// diameter_px)`, or 0 (no shape judged) under
    /// `shape_min_diameter_px`.
    pub fn min_axis_ratio(&self, diameter_px: f64, cos_view: f64) -> f64 {
        if diameter_px >= self.shape_min_diameter_px {
            cos_view
                - self
                    .shape_tolerance
                    .max(self.shape_tolerance_px / diameter_px)
        } else {
            0.0
        }
    }
}

/// `Ok` when `ok`, else the error naming `field` and what was `expected`.
fn need(ok: bool, field: &str, expected: &str) -> Result<(), String> {
    if ok {
        Ok(())
    } else {
        Err(format!("{field}`: expected {expected}"))
    }
}

impl VerifyParams {
    /// Checks every setting (`search.extra_candidates` and
    /// `gates.thin_max_unconfirmed` take any count); the error names the bad field (as
    /// `search.x` or `gates.x`) and what was expected.
    pub fn check(&self) -> Result<(), String> {
        let s = &self.search;
        need(s.max_subsets >= 1, "search.max_subsets", "at least 1")?;
        need(
            s.assignments_per_subset >= 1,
            "search.assignments_per_subset",
            "at least 1",
        )?;
        need(
            s.search_candidates >= 3,
            "search.search_candidates",
            "at least 3",
        )?;
        self.gates.check_matching()?;
        self.gates.check_test()
    }
}

impl AcceptanceGates {
    /// Checks the settings that match candidates to marks.
    fn check_matching(&self) -> Result<(), String> {
        let g = self;
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let at_least = |v: f64, low: f64| v.is_finite() && v >= low;
        let within = |v: f64, low: f64, high: f64| v.is_finite() && (low..=high).contains(&v);
        need(
            positive(g.min_radius_px),
            "gates.min_radius_px",
            "a positive number",
        )?;
        need(
            at_least(g.radius_fraction, 0.0),
            "gates.radius_fraction",
            "a number >= 0",
        )?;
        need(
            at_least(g.gather_factor, 1.0),
            "gates.gather_factor",
            "a number >= 1",
        )?;
        let [low, high] = g.area_ratio;
        need(
            low >= 0.0 && low < high && high.is_finite(),
            "gates.area_ratio",
            "[low, high] with 0 <= low < high",
        )?;
        need(
            within(g.shape_tolerance, 0.0, 1.0),
            "gates.shape_tolerance",
            "a number in [0, 1]",
        )?;
        need(
            at_least(g.shape_tolerance_px, 0.0),
            "gates.shape_tolerance_px",
            "a number >= 0",
        )?;
        need(
            at_least(g.shape_min_diameter_px, 0.0),
            "gates.shape_min_diameter_px",
            "a number >= 0",
        )?;
        need(
            g.min_visible_fraction.is_finite() && (0.0..1.0).contains(&g.min_visible_fraction),
            "gates.min_visible_fraction",
            "a number in [0, 1)",
        )?;
        need(
            at_least(g.cut_margin_px, 0.0),
            "gates.cut_margin_px",
            "a number >= 0",
        )?;
        need(
            positive(g.max_rms_fraction),
            "gates.max_rms_fraction",
            "a positive number",
        )?;
        need(
            g.min_search_confirmations >= MIN_CONFIRMED,
            "gates.min_search_confirmations",
            "at least 4",
        )?;
        Ok(())
    }

    /// Checks the settings of the acceptance test.
    fn check_test(&self) -> Result<(), String> {
        let g = self;
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let at_least = |v: f64, low: f64| v.is_finite() && v >= low;
        let within = |v: f64, low: f64, high: f64| v.is_finite() && (low..=high).contains(&v);
        need(
            positive(g.max_false_alarms) && g.max_false_alarms < 1.0,
            "gates.max_false_alarms",
            "a number in (0, 1)",
        )?;
        need(
            positive(g.precision_floor_px),
            "gates.precision_floor_px",
            "a positive number",
        )?;
        need(
            g.null_admissible_rate
                .is_none_or(|f| positive(f) && f <= MAX_P3P_POSES),
            "gates.null_admissible_rate",
            "a number in (0, 4]",
        )?;
        need(
            g.confident_score.is_none_or(|s| positive(s) && s <= 1.0),
            "gates.confident_score",
            "a number in (0, 1]",
        )?;
        need(
            at_least(g.shape_evidence_ratio, 0.0),
            "gates.shape_evidence_ratio",
            "a number >= 0",
        )?;
        need(
            within(g.shape_evidence_angle_deg, 0.0, 90.0),
            "gates.shape_evidence_angle_deg",
            "degrees in [0, 90]",
        )?;
        need(
            within(g.shape_evidence_round, 0.0, 1.0),
            "gates.shape_evidence_round",
            "a number in [0, 1]",
        )
    }
}
