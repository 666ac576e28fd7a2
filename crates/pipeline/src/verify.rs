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
//! number of confirmations `k`). For a P3P hypothesis, a further
//! confirmation's reach is also at least its residual under the exact
//! pose through the three seeds (at most its gathering reach): the refit
//! on all of them absorbs 6 of their `2k` coordinates, and its residuals
//! understate how far the search's pose missed them. Three confirmations can always be had (a
//! pose has six degrees of freedom), so three are discounted: a P3P
//! hypothesis' seeds (its pose sits on them by construction), otherwise
//! the strongest (the bound must hold whichever three anchor the pose). With `m` expected markers and `c = k - 3` further
//! confirmations of probabilities `p_i`, the number of false alarms is
//! bounded by
//!
//! `NFA = T * f * k * C(m - 3, c) * prod p_i * prod q_j`,
//!
//! where `T` counts every hypothesis the search stage could have produced,
//! divided by the stage's share of the threshold (for an identifier answer:
//! every candidate subset it was shown times the `N! / (N - n)!` ways of
//! giving its `n` points distinct ids, over 0.9; for the P3P search:
//! candidate triples times ordered marker triples, over 0.1: a frame's
//! false alarms are the sum over the stages that test it,
//! [`crate::search::IDENTIFIER_SHARE`]; both counted at two score levels,
//! a hypothesis on candidates the filter is confident of among those only,
//! with a union bound over the levels,
//! [`crate::search::score_level_families`]), and `f` is the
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
//! and when the working range admits it, and when no expected mark left
//! unconfirmed has a *look-alike* beside it (a kept candidate of the
//! confirmed marks' appearance within [`LOOKALIKE_DIAMETERS`] of its
//! prediction: a moved mark, another part's, or a field of mark-like
//! spots the pose happens to line up with), and when no confirmation's
//! blob is far larger, for the disc the pose predicts, than the others'
//! ([`SIZE_AGREEMENT_RATIO`] times their median share: a pose bent to fit
//! a layout that only resembles the part's gets the marks' depths wrong).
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
//! **Size evidence.** The pose also predicts each mark's foreshortened
//! disc; the marks of one image share blur and exposure, so their
//! half-maximum blobs cover similar shares of their discs. A further
//! confirmation whose share lies within [`SIZE_EVIDENCE_RATIO`] (1.5) of
//! the anchors' median earns the share, among the candidates scoring at
//! least as high, of those whose share of that disc lies in the band
//! (image-wide, or within the footprint where larger: a field of
//! mark-sized spots earns nothing). The filter's features include size,
//! so the population is the one the position chance counts. Switched with
//! the shape evidence (`shape_evidence`).
//!
//! The bound is an expected number
//! of false alarms per frame, not a probability: no `confidence` is derived
//! from it.
//!
//! **The steps.** [`evidence`] runs them in order, each a function of its
//! own returning the matches it keeps or the [`Refusal`] that ends the
//! hypothesis: `gather`, `drop_dragging_match`, `visibility_gate`,
//! `leave_one_out`, `anchor`, `tighten`, the working range,
//! `has_lookalike`, `sizes_disagree` and `acceptance_bound` (private functions of this module, each unit-tested).

mod background;
mod null;
mod params;
mod shape;

use nalgebra::{Isometry3, Point2};

use itertag_core::{Constellation, ScoredCandidate};
use itertag_pose::{Correspondence, PoseOptions, refine, refine_minimal};

pub use background::{Background, Window, footprint};
pub use null::null_admissible_rate;
pub use params::{
    ANCHORS, AcceptanceGates, FOOTPRINT_MARGIN_DIAMETERS, GATHER_ROUNDS, LOOKALIKE_DIAMETERS,
    LOOKALIKE_FAR_MIN_SCORE, LOOKALIKE_MIN_SCORE, LOOKALIKE_SHARE_RATIO, LOOKALIKE_WHOLE_DIAMETERS,
    LOOKALIKE_WHOLE_SHARE_RATIO, MAX_P3P_POSES, MIN_CHANCE, MIN_CONFIRMED, MIN_FOR_LEAVE_ONE_OUT,
    MIN_SHARES_FOR_MEDIAN, REGATHER_FACTOR, SIZE_AGREEMENT_RATIO, SIZE_EVIDENCE_RATIO,
    SearchBudget, VerifyParams,
};
pub use shape::predicted_shape;

use shape::{half_max_roundness, shape_chance, view};

/// A candidate matched to a marker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// Index of the candidate (in the image's scored candidates).
    pub candidate: usize,
    /// Index of the marker (in the constellation's markers).
    pub marker: usize,
    /// Distance of the candidate's centre from the marker's prediction
    /// under the pose the match was last judged by, pixels.
    pub residual_px: f64,
    /// The marker's confirmation radius under that pose, pixels.
    pub radius_px: f64,
}

/// How a hypothesis was formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// The identifier network's answer for a subset of kept candidates.
    Identifier,
    /// The P3P search over triples of kept candidates.
    P3pSearch,
    /// Found by a [`crate::track::Tracker`] among the candidates of windows
    /// around the marks its last frames predict (then verified as any).
    Tracked,
}

impl Method {
    /// The name the detection result's `method` field gives it.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Identifier => "identifier",
            Method::P3pSearch => "p3p_search",
            Method::Tracked => "tracked",
        }
    }
}

/// A verified identification.
#[derive(Clone, Debug)]
pub struct Verified {
    /// The refined pose.
    pub object_to_camera: Isometry3<f64>,
    /// Every confirmed marker, residuals under the refined pose, in
    /// candidate order.
    pub matches: Vec<Match>,
    /// Reprojection RMS over the confirmed markers, pixels.
    pub reprojection_rms_px: f64,
    /// The bound on false alarms (see the module docs).
    pub nfa: f64,
    /// The `T` of the test: hypotheses the search that produced it could
    /// have formed.
    pub family: f64,
    /// Markers expected in view under the pose.
    pub expected: usize,
    /// Whether an expected marker left unconfirmed has a look-alike beside
    /// its prediction (see [`LOOKALIKE_DIAMETERS`]): [`verify`] refuses
    /// such a hypothesis whatever its bound; the uniqueness test weighs a
    /// runner-up's bound regardless.
    pub look_alike: bool,
    /// Whether some confirmation's blob is much larger, for its predicted
    /// disc, than the others' (see [`SIZE_AGREEMENT_RATIO`]): the pose is
    /// bent to a layout that only resembles the part's. Refused and
    /// weighed like a look-alike.
    pub sizes_disagree: bool,
}

impl Verified {
    /// Whether candidate `candidate` confirms marker `marker`.
    pub fn pairs(&self, candidate: usize, marker: usize) -> bool {
        self.matches
            .iter()
            .any(|x| x.candidate == candidate && x.marker == marker)
    }

    /// Whether some confirmation uses candidate `candidate`.
    pub fn uses_candidate(&self, candidate: usize) -> bool {
        self.matches.iter().any(|x| x.candidate == candidate)
    }

    /// Whether some confirmation is of marker `marker`.
    pub fn confirms_marker(&self, marker: usize) -> bool {
        self.matches.iter().any(|x| x.marker == marker)
    }
}

/// Why a hypothesis was not accepted.
#[derive(Clone, Debug, PartialEq)]
pub enum Refusal {
    /// Fewer than [`MIN_CONFIRMED`] markers confirmed.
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
    /// A mark the pose expects but nothing confirms has a look-alike near
    /// its prediction (see [`LOOKALIKE_DIAMETERS`]): a moved mark, or
    /// another part's. Carries the hypothesis' bound, which passed.
    LookAlike(f64),
    /// A confirmation's blob is much larger, for the disc the pose
    /// predicts, than the others' (see [`SIZE_AGREEMENT_RATIO`]): the pose
    /// is bent to a layout that only resembles the part's. Carries the
    /// hypothesis' bound, which passed.
    SizesDisagree(f64),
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
    judge(params, v).map_err(|(r, _)| r)
}

/// The last step of [`verify`] on a hypothesis' [`evidence`]: refused when
/// its bound is not below `max_false_alarms`, or when it left a look-alike
/// beside an unconfirmed mark or its marks' sizes disagree (the hypothesis
/// is then handed back with the refusal: its bound passed, so the search
/// weighs it as a competitor).
pub(crate) fn judge(
    params: &VerifyParams,
    v: Verified,
) -> Result<Verified, (Refusal, Option<Box<Verified>>)> {
    if v.nfa >= params.gates.max_false_alarms {
        return Err((Refusal::Chance(v.nfa), None));
    }
    if v.look_alike {
        return Err((Refusal::LookAlike(v.nfa), Some(Box::new(v))));
    }
    if v.sizes_disagree {
        return Err((Refusal::SizesDisagree(v.nfa), Some(Box::new(v))));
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
    let scene = Scene {
        constellation,
        params,
        candidates,
    };
    // Step 1: match every expected marker to its nearest candidate, refit.
    let Gathered {
        pose,
        matches,
        expected,
    } = gather(&scene, initial)?;
    // Step 2: a fit dragged off by one match is refitted without it.
    let (pose, confirmed) = drop_dragging_match(&scene, pose, &matches);
    // Step 3: a sliver of a mark more than half hidden confirms nothing.
    let confirmed = at_least_four(visibility_gate(&scene, &pose, confirmed))?;
    // Step 4: each confirmation must be predicted by the others.
    let confirmed = at_least_four(leave_one_out(&scene, &pose, confirmed))?;
    // Step 5: the pose rests on the candidates the filter kept.
    let (pose, confirmed) = anchor(&scene, pose, confirmed, expected)?;
    // Step 6: the confirmations must fit the pose tightly.
    let (pose, confirmed, rms) = tighten(&scene, pose, confirmed)?;
    // Step 7: the working range must admit the pose.
    if !constellation.working_range.admits(&pose) {
        return Err(Refusal::OutOfRange);
    }
    // Step 8: whether an unconfirmed mark has a look-alike beside it.
    let look_alike = has_lookalike(&scene, &pose, &confirmed);
    // Step 9: whether the marks' sizes disagree with the pose.
    let sizes_disagree = sizes_disagree(&scene, &pose, &confirmed);
    // Step 10: the acceptance test's bound.
    let nfa = acceptance_bound(
        &scene, background, &pose, &confirmed, expected, family, seeds,
    );
    Ok(Verified {
        object_to_camera: pose,
        matches: confirmed
            .iter()
            .map(|x| Match {
                residual_px: scene.residual(&pose, x),
                ..*x
            })
            .collect(),
        reprojection_rms_px: rms,
        nfa,
        family,
        expected,
        look_alike,
        sizes_disagree,
    })
}

/// What every step reads: the constellation, the settings and the image's
/// scored candidates.
struct Scene<'a> {
    constellation: &'a Constellation,
    params: &'a VerifyParams,
    candidates: &'a [ScoredCandidate],
}

impl Scene<'_> {
    /// Distance of a match's candidate from where `pose` puts its marker,
    /// pixels (infinite when the marker is behind the camera).
    fn residual(&self, pose: &Isometry3<f64>, x: &Match) -> f64 {
        self.constellation
            .expected_mark(pose, x.marker)
            .centre_px
            .map_or(f64::INFINITY, |q| {
                (q - self.candidates[x.candidate].candidate.centre_px).norm()
            })
    }

    /// Whether a match's candidate lies within its radius of `pose`'s
    /// prediction.
    fn confirms(&self, pose: &Isometry3<f64>, x: &Match) -> bool {
        self.residual(pose, x) <= x.radius_px
    }

    /// The matches as pose correspondences (only the kept candidates'
    /// when `kept_only`).
    fn correspondences(&self, set: &[Match], kept_only: bool) -> Vec<Correspondence> {
        set.iter()
            .filter(|x| !kept_only || self.candidates[x.candidate].kept)
            .map(|x| Correspondence {
                marker: x.marker,
                pixel: self.candidates[x.candidate].candidate.centre_px,
            })
            .collect()
    }

    /// The pose refined (Levenberg-Marquardt) on `correspondences` from
    /// `pose`.
    fn refit(
        &self,
        correspondences: &[Correspondence],
        pose: &Isometry3<f64>,
    ) -> Result<Isometry3<f64>, Refusal> {
        refine(
            self.constellation,
            correspondences,
            pose,
            &PoseOptions::default(),
        )
        .map(|est| est.object_to_camera)
        .map_err(|e| Refusal::Pose(e.to_string()))
    }

    /// Reprojection RMS of `set` under `pose`, pixels.
    fn rms(&self, pose: &Isometry3<f64>, set: &[Match]) -> f64 {
        let sum: f64 = set.iter().map(|x| self.residual(pose, x).powi(2)).sum();
        (sum / set.len().max(1) as f64).sqrt()
    }

    /// The largest reprojection RMS `set` may have: `max_rms_fraction` of
    /// its mean confirmation radius.
    fn rms_limit(&self, set: &[Match]) -> f64 {
        self.params.gates.max_rms_fraction * set.iter().map(|x| x.radius_px).sum::<f64>()
            / set.len().max(1) as f64
    }
}

/// `set`, or a refusal when it holds fewer than [`MIN_CONFIRMED`].
fn at_least_four(set: Vec<Match>) -> Result<Vec<Match>, Refusal> {
    if set.len() < MIN_CONFIRMED {
        Err(Refusal::TooFewConfirmed(set.len()))
    } else {
        Ok(set)
    }
}

/// The outcome of the gathering step.
#[derive(Debug)]
struct Gathered {
    /// The pose refined on the last round's matches.
    pose: Isometry3<f64>,
    /// The last round's matches, in candidate order.
    matches: Vec<Match>,
    /// Markers the pose expects in view (facing the camera, on the image).
    expected: usize,
}

/// Step 1, gathering: [`GATHER_ROUNDS`] times, every expected marker is
/// matched to the nearest candidate within its gathering radius that
/// passes the size and shape gates (a candidate claimed by two markers
/// goes to the nearer), and the pose is refined on the matches.
fn gather(scene: &Scene, initial: &Isometry3<f64>) -> Result<Gathered, Refusal> {
    let (c, params, candidates) = (scene.constellation, scene.params, scene.candidates);
    let mut pose = *initial;
    let mut matches: Vec<Match> = Vec::new();
    let mut expected = 0;
    for round in 0..GATHER_ROUNDS {
        expected = 0;
        let mut claimed: Vec<Option<Match>> = vec![None; candidates.len()];
        for e in c.expected_marks(&pose) {
            let Some(q) = e.visible_centre(c) else {
                continue;
            };
            expected += 1;
            let shape::View { d, cos_view, area } = view(c, &pose, e.marker);
            let r = params.gates.confirmation_radius(d);
            let reach = if round == 0 {
                params.gates.gather_factor * r
            } else {
                REGATHER_FACTOR * r
            };
            // The candidate's area must be comparable with the disc's; a
            // disc seen at this angle has axis ratio cos_view, and a mark
            // mostly hidden leaves a much flatter fragment.
            let min_axis = params.gates.min_axis_ratio(d, cos_view);
            let nearest = nearest_candidate(
                candidates,
                &q,
                reach,
                area,
                params.gates.area_ratio,
                min_axis,
            );
            if let Some((k, dist)) = nearest {
                if claimed[k].is_none_or(|x| dist < x.residual_px) {
                    claimed[k] = Some(Match {
                        candidate: k,
                        marker: e.marker,
                        residual_px: dist,
                        radius_px: r,
                    });
                }
            }
        }
        matches = claimed.into_iter().flatten().collect();
        if matches.len() < MIN_CONFIRMED {
            return Err(Refusal::TooFewConfirmed(matches.len()));
        }
        pose = scene.refit(&scene.correspondences(&matches, false), &pose)?;
    }
    Ok(Gathered {
        pose,
        matches,
        expected,
    })
}

/// Step 2, dropping a dragging match: when some gathered match misses its
/// confirmation radius under the refined pose (with at least
/// [`MIN_FOR_LEAVE_ONE_OUT`] matches), the pose may have been dragged by
/// one bad match (the fragment of a mostly hidden mark, clutter gathered at
/// a hidden mark). The pose is refitted without each match in turn and the
/// refit confirming the most is kept (of equals, the tightest: leaving out
/// a clutter candidate fits the marks far better than leaving out a good
/// mark and keeping the clutter). Returns the pose and the matches within
/// their radii of it, the one left out excluded.
fn drop_dragging_match(
    scene: &Scene,
    pose: Isometry3<f64>,
    matches: &[Match],
) -> (Isometry3<f64>, Vec<Match>) {
    let within = |pose: &Isometry3<f64>, skip: Option<usize>| -> usize {
        matches
            .iter()
            .enumerate()
            .filter(|&(i, x)| Some(i) != skip && scene.confirms(pose, x))
            .count()
    };
    let spread = |pose: &Isometry3<f64>, skip: usize| -> f64 {
        matches
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != skip)
            .map(|(_, x)| scene.residual(pose, x).powi(2))
            .sum::<f64>()
    };
    let mut pose = pose;
    let mut skip: Option<usize> = None;
    if within(&pose, None) < matches.len() && matches.len() >= MIN_FOR_LEAVE_ONE_OUT {
        let mut most = within(&pose, None);
        // The refit chosen so far: (left out, pose, summed squared residuals).
        let mut chosen: Option<(usize, Isometry3<f64>, f64)> = None;
        for j in 0..matches.len() {
            let others: Vec<Match> = without(matches, j);
            let Ok(refit) = scene.refit(&scene.correspondences(&others, false), &pose) else {
                continue;
            };
            let k = within(&refit, Some(j));
            let e = spread(&refit, j);
            let tighter = chosen.as_ref().is_some_and(|b| e < b.2);
            if k > most || (k == most && tighter) {
                most = k;
                chosen = Some((j, refit, e));
            }
        }
        if let Some((j, refit, _)) = chosen {
            skip = Some(j);
            pose = refit;
        }
    }
    let confirmed = matches
        .iter()
        .enumerate()
        .filter(|&(i, x)| Some(i) != skip && scene.confirms(&pose, x))
        .map(|(_, x)| *x)
        .collect();
    (pose, confirmed)
}

/// `set` without its `j`-th element.
fn without(set: &[Match], j: usize) -> Vec<Match> {
    set.iter()
        .enumerate()
        .filter(|&(i, _)| i != j)
        .map(|(_, x)| *x)
        .collect()
}

/// Step 3, the visibility gate: a confirmation's half-maximum blob over its
/// predicted (foreshortened) disc, against the median of that share over
/// the confirmations (the marks of one image share blur and appearance):
/// below `min_visible_fraction` of it, the mark is more than half hidden
/// (not visible by the labels' rule), whatever its size. Needs
/// [`MIN_SHARES_FOR_MEDIAN`] measured blobs; otherwise nothing is dropped.
fn visibility_gate(scene: &Scene, pose: &Isometry3<f64>, confirmed: Vec<Match>) -> Vec<Match> {
    let shown: Vec<Option<f64>> = confirmed
        .iter()
        .map(|x| {
            let blob = scene.candidates[x.candidate].candidate.half_max_blob?;
            Some(blob.area_px / view(scene.constellation, pose, x.marker).area)
        })
        .collect();
    let mut known: Vec<f64> = shown.iter().flatten().copied().collect();
    if known.len() < MIN_SHARES_FOR_MEDIAN {
        return confirmed;
    }
    known.sort_by(f64::total_cmp);
    let floor = scene.params.gates.min_visible_fraction * known[known.len() / 2];
    confirmed
        .into_iter()
        .zip(&shown)
        .filter(|(_, s)| s.is_none_or(|v| v >= floor))
        .map(|(x, _)| x)
        .collect()
}

/// Step 4, leave-one-out: with [`MIN_FOR_LEAVE_ONE_OUT`] or more
/// confirmations, each must also be predicted, within `gather_factor`
/// times its radius, by the exact pose fitted to the others (so no single
/// point, e.g. the fragment of an occluded mark, drags the pose onto
/// itself). A *clipped* mark's centre (from the arc of its outline) is
/// checked whenever the others can fix a pose, more strictly: within its
/// confirmation radius (an arc fit over little more than half the outline
/// can be off by a pixel or more), and that pose must put the centre on
/// the seen side of the cut by `cut_margin_px`.
fn leave_one_out(scene: &Scene, pose: &Isometry3<f64>, confirmed: Vec<Match>) -> Vec<Match> {
    let (c, params) = (scene.constellation, scene.params);
    let all = scene.correspondences(&confirmed, false);
    let predicted_by_others = |i: usize| -> bool {
        let x = &confirmed[i];
        let candidate = &scene.candidates[x.candidate].candidate;
        let cut = candidate.cut;
        if confirmed.len() < MIN_FOR_LEAVE_ONE_OUT && cut.is_none() {
            return true;
        }
        let others: Vec<Correspondence> = all
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, c)| *c)
            .collect();
        let reach = if cut.is_some() {
            x.radius_px
        } else {
            params.gates.gather_factor * x.radius_px
        };
        let seen = |q: &Point2<f64>| {
            cut.is_none_or(|cut| cut.seen_side_px(q) >= params.gates.cut_margin_px)
        };
        refine_minimal(c, &others, pose).is_some_and(|p| {
            c.expected_mark(&p, x.marker)
                .centre_px
                .is_some_and(|q| (q - candidate.centre_px).norm() <= reach && seen(&q))
        })
    };
    let ok: Vec<bool> = (0..confirmed.len()).map(predicted_by_others).collect();
    confirmed
        .into_iter()
        .zip(ok)
        .filter(|(_, ok)| *ok)
        .map(|(x, _)| x)
        .collect()
}

/// Step 5, anchoring: the pose is refitted on the confirmations whose
/// candidates the filter kept (at least [`MIN_CONFIRMED`] of them); a
/// doubted candidate stays a confirmation (is *recovered*) only where that
/// pose predicts it within its radius. A *thin* hypothesis rests on
/// [`ANCHORS`] kept candidates: they fix the pose exactly, so only the
/// doubted marks can check it. Each must then lie where that exact pose
/// predicts it (no fit bends to it), at least [`MIN_CONFIRMED`] must be
/// confirmed and at most `thin_max_unconfirmed` expected markers may go
/// unconfirmed; the pose is then refitted on all of them.
fn anchor(
    scene: &Scene,
    pose: Isometry3<f64>,
    confirmed: Vec<Match>,
    expected: usize,
) -> Result<(Isometry3<f64>, Vec<Match>), Refusal> {
    let params = scene.params;
    let kept = scene.correspondences(&confirmed, true);
    let thin = kept.len() == ANCHORS;
    let too_sparse = |set: &[Match]| expected > set.len() + params.gates.thin_max_unconfirmed;
    if kept.len() < ANCHORS || (thin && too_sparse(&confirmed)) {
        return Err(Refusal::TooFewConfirmed(kept.len()));
    }
    let pose = if thin {
        refine_minimal(scene.constellation, &kept, &pose)
            .ok_or_else(|| Refusal::Pose("the three kept marks fit no physical pose".into()))?
    } else {
        scene.refit(&kept, &pose)?
    };
    let confirmed: Vec<Match> = confirmed
        .into_iter()
        .filter(|x| scene.candidates[x.candidate].kept || scene.confirms(&pose, x))
        .collect();
    if !thin {
        return Ok((pose, confirmed));
    }
    // Still thin enough? Then the pose uses every confirmation.
    if confirmed.len() < MIN_CONFIRMED || too_sparse(&confirmed) {
        return Err(Refusal::TooFewConfirmed(confirmed.len()));
    }
    let pose = scene.refit(&scene.correspondences(&confirmed, false), &pose)?;
    Ok((pose, confirmed))
}

/// Step 6, tightening: the confirmations' reprojection RMS must stay below
/// `max_rms_fraction` of their mean radius. With
/// [`MIN_FOR_LEAVE_ONE_OUT`] or more, when it does not, one confirmation
/// (typically the fragment of a partly hidden mark, still inside its
/// radius) may be dragging the pose: the tightest refit on the kept
/// candidates without one of them stands in if it passes and keeps the
/// rest inside their radii. Returns the pose, the confirmations and their
/// RMS.
fn tighten(
    scene: &Scene,
    pose: Isometry3<f64>,
    confirmed: Vec<Match>,
) -> Result<(Isometry3<f64>, Vec<Match>, f64), Refusal> {
    let rms = scene.rms(&pose, &confirmed);
    if rms <= scene.rms_limit(&confirmed) {
        return Ok((pose, confirmed, rms));
    }
    if confirmed.len() < MIN_FOR_LEAVE_ONE_OUT {
        return Err(Refusal::Inconsistent);
    }
    // The tightest refit without one: (its RMS, the one left out, pose).
    let mut best: Option<(f64, usize, Isometry3<f64>)> = None;
    for j in 0..confirmed.len() {
        let rest = without(&confirmed, j);
        let kept = scene.correspondences(&rest, true);
        if kept.len() < MIN_CONFIRMED {
            continue;
        }
        let Ok(refit) = scene.refit(&kept, &pose) else {
            continue;
        };
        let e = scene.rms(&refit, &rest);
        if best.as_ref().is_none_or(|b| e < b.0) {
            best = Some((e, j, refit));
        }
    }
    if let Some((e, j, refit)) = best {
        let rest = without(&confirmed, j);
        let rest_ok = rest.iter().all(|x| scene.confirms(&refit, x));
        if e <= scene.rms_limit(&rest) && rest_ok {
            return Ok((refit, rest, e));
        }
    }
    Err(Refusal::Inconsistent)
}

/// A candidate's share of marker `m`'s predicted disc under `pose`: its
/// half-maximum blob's area (the region's own where no blob was measured)
/// over the foreshortened disc's.
fn disc_share(scene: &Scene, pose: &Isometry3<f64>, k: usize, m: usize) -> f64 {
    let candidate = &scene.candidates[k].candidate;
    let area = candidate
        .half_max_blob
        .map_or(candidate.area_px as f64, |b| b.area_px);
    area / view(scene.constellation, pose, m).area
}

/// For a P3P hypothesis whose three seeds all confirm: the largest
/// residual of the other confirmations under the exact pose through the
/// seeds (the solution nearest `pose`), as the search formed it; 0
/// otherwise. The refined pose is fitted to every confirmation, so it
/// absorbs 6 of their `2k` coordinates and shrinks their residuals: with
/// 5 marks (10 coordinates), a mark-like spot 2 px from a prediction can
/// end 0.5 px from the refit's. On a development 60-spot field (seed 2's
/// bridging-link model) a wrong 5-mark answer fitted to 0.49 px rms had a
/// bound of 1.7e-5 on its refit residuals. The seed pose's residuals are
/// the ones the a-contrario count is about (as in ORSA: the model from the
/// minimal sample, the others' residuals against it).
fn seed_residual(
    scene: &Scene,
    pose: &Isometry3<f64>,
    confirmed: &[Match],
    seeds: &[usize],
) -> f64 {
    let (at_seeds, others): (Vec<Match>, Vec<Match>) =
        confirmed.iter().partition(|x| seeds.contains(&x.candidate));
    if at_seeds.len() != ANCHORS {
        return 0.0;
    }
    let corr = scene.correspondences(&at_seeds, false);
    refine_minimal(scene.constellation, &corr, pose).map_or(0.0, |exact| {
        others
            .iter()
            .map(|x| scene.residual(&exact, x))
            .fold(0.0, f64::max)
    })
}

/// The anchors' median share of their predicted discs ([`disc_share`]):
/// the size the further confirmations are held to.
fn size_reference(scene: &Scene, pose: &Isometry3<f64>, anchors: &[&Match]) -> f64 {
    let mut shares: Vec<f64> = anchors
        .iter()
        .map(|x| disc_share(scene, pose, x.candidate, x.marker))
        .collect();
    shares.sort_by(f64::total_cmp);
    shares[shares.len() / 2]
}

/// Size evidence, the chance under the null that a further confirmation's
/// size agrees with the anchors' as well as `x`'s does: when its share of
/// its predicted disc lies within [`SIZE_EVIDENCE_RATIO`] of `reference`
/// (the anchors' median: the marks of one image share blur and exposure,
/// and the pose predicts each one's foreshortened disc), the share of
/// the candidates scoring at least as high as `x`'s whose share of that
/// same disc lies in the band (image-wide, or within the hypothesis'
/// footprint where that is larger: a field of mark-sized spots, or another
/// part's marks, agree in size too); otherwise 1. The filter's features
/// include sizes, so the share is over candidates as strong as the
/// confirmation, the population its position chance counts: the product
/// is the chance of a candidate that strong, that close and that sized.
fn size_chance(
    scene: &Scene,
    pose: &Isometry3<f64>,
    window: &Window,
    reference: f64,
    x: &Match,
) -> f64 {
    let band = reference / SIZE_EVIDENCE_RATIO..=reference * SIZE_EVIDENCE_RATIO;
    if !band.contains(&disc_share(scene, pose, x.candidate, x.marker)) {
        return 1.0;
    }
    let score = scene.candidates[x.candidate].score;
    let strong: Vec<usize> = (0..scene.candidates.len())
        .filter(|&k| scene.candidates[k].score >= score)
        .collect();
    let share = |population: &[usize]| {
        let sized = population
            .iter()
            .filter(|&&k| band.contains(&disc_share(scene, pose, k, x.marker)))
            .count();
        sized.max(1) as f64 / population.len().max(1) as f64
    };
    let near: Vec<usize> = strong
        .iter()
        .copied()
        .filter(|&k| window.contains(&scene.candidates[k].candidate.centre_px))
        .collect();
    share(&strong).max(share(&near))
}

/// Step 8, the look-alike check: an expected marker that no candidate
/// confirms must not have a *look-alike* beyond its confirmation radius
/// and within [`LOOKALIKE_DIAMETERS`] projected diameters of its
/// prediction: a candidate the filter kept with a score of at least
/// [`LOOKALIKE_MIN_SCORE`] ([`LOOKALIKE_FAR_MIN_SCORE`] beyond
/// [`LOOKALIKE_WHOLE_DIAMETERS`]), used by no confirmation, whose share of the
/// predicted disc ([`disc_share`]) is within [`LOOKALIKE_SHARE_RATIO`] of
/// the confirmations' median (the marks of one image share blur and
/// appearance: a whole mark, not a fragment of a hidden one). A real part's
/// mark is where its pose puts it, or hidden; a mark-like spot beside that
/// place says the layout only resembles the part's (a mark moved, as on a
/// look-alike part) or that the pose rests on mark-like spots that happen
/// to line up (a field of them, another part's marks). Either way
/// [`verify`] refuses the hypothesis: a rejected frame is safe, a
/// confident wrong pose is not. On fresh seed 7001 a knuckle with one mark moved by about 16 px was
/// identified on its 4 other marks' fit, the fifth mark missing with a kept
/// spot 2-3 diameters from its prediction.
///
/// The ring starts at the confirmation radius: a whole mark (unclipped,
/// as round as a match must be) under [`LOOKALIKE_WHOLE_DIAMETERS`] from
/// its prediction yet outside the radius says the pose is bent; a
/// fragment there is the mark itself, partly hidden, its centre off. A
/// whole mark is told by its shape where the mark is large enough to
/// judge one (round, unclipped) and by its size everywhere (a share within
/// [`LOOKALIKE_WHOLE_SHARE_RATIO`] of the median, nearer than the factor
/// [`LOOKALIKE_SHARE_RATIO`] allowed beyond).
/// Four marks fix a pose up to 2 coordinates, so a pose can bend to fit a
/// moved mark and leave a true one just outside its radius. On development near-miss sets (bridging link, seed 31) two
/// 4-mark answers reported the moved mark this way, the true mark 3 lying
/// 2.5 and 3.5 px (a quarter and half a diameter) from its prediction,
/// with bounds of 8.9e-4 and 8.5e-4.
fn has_lookalike(scene: &Scene, pose: &Isometry3<f64>, confirmed: &[Match]) -> bool {
    let c = scene.constellation;
    let mut shares: Vec<f64> = confirmed
        .iter()
        .map(|x| disc_share(scene, pose, x.candidate, x.marker))
        .collect();
    shares.sort_by(f64::total_cmp);
    let median = shares[shares.len() / 2];
    let (low, high) = (
        median / LOOKALIKE_SHARE_RATIO,
        median * LOOKALIKE_SHARE_RATIO,
    );
    let used = |k: usize| confirmed.iter().any(|x| x.candidate == k);
    for e in c.expected_marks(pose) {
        let Some(q) = e.visible_centre(c) else {
            continue;
        };
        if confirmed.iter().any(|x| x.marker == e.marker) {
            continue;
        }
        let gates = &scene.params.gates;
        // Outside the confirmation radius: a whole mark nearer than that
        // would have confirmed.
        let ring = gates.confirmation_radius(e.diameter_px)..=LOOKALIKE_DIAMETERS * e.diameter_px;
        // Overlapping the predicted disc, only a whole mark counts: a
        // fragment of this one, partly hidden, has its centre off. It is
        // told by its shape where the mark is large enough to judge one,
        // and by its size everywhere.
        let min_axis = gates.min_axis_ratio(e.diameter_px, view(c, pose, e.marker).cos_view);
        let whole_size =
            median / LOOKALIKE_WHOLE_SHARE_RATIO..=median * LOOKALIKE_WHOLE_SHARE_RATIO;
        let whole = |s: &ScoredCandidate, share: f64| {
            s.candidate.cut.is_none()
                && half_max_roundness(&s.candidate) >= min_axis
                && whole_size.contains(&share)
        };
        let lookalike = scene.candidates.iter().enumerate().any(|(k, s)| {
            let dist = (s.candidate.centre_px - q).norm();
            let far = dist >= LOOKALIKE_WHOLE_DIAMETERS * e.diameter_px;
            let min_score = if far {
                LOOKALIKE_FAR_MIN_SCORE
            } else {
                LOOKALIKE_MIN_SCORE
            };
            if !(s.kept && s.score >= min_score && !used(k) && ring.contains(&dist)) {
                return false;
            }
            let share = disc_share(scene, pose, k, e.marker);
            (low..=high).contains(&share) && (far || whole(s, share))
        });
        if lookalike {
            return true;
        }
    }
    false
}

/// Step 9, size agreement: whether some confirmation's share of its
/// predicted disc ([`disc_share`]; measured blobs of marks at least
/// `shape_min_diameter_px` across only: a smaller blob's area is too
/// coarse, the pipe flange's 5-8 px marks spreading 0.58-1.13 in one
/// right answer; clipped marks left out: the cut shrinks theirs)
/// exceeds [`SIZE_AGREEMENT_RATIO`] times the median share (with [`MIN_SHARES_FOR_MEDIAN`] or more). The
/// marks of one image share blur and exposure, and occlusion only shrinks
/// a blob: a mark far larger than the others for its predicted disc says
/// the pose gets its depth wrong, bent to fit a layout that only resembles
/// the part's. Four coplanar marks fix a pose up to 2 coordinates, so a
/// mark moved 1-2 diameters can be absorbed by a pose tilted differently:
/// on seed 12001's near-misses of the 4-dot part, two answers tilted
/// 7-12 degrees wrong showed shares of 0.93-1.75 and 0.77-1.45 of their
/// predicted discs (1.35 and 1.38 times the median), where the true poses
/// give 1.11-1.14 and 0.98-1.03.
fn sizes_disagree(scene: &Scene, pose: &Isometry3<f64>, confirmed: &[Match]) -> bool {
    let mut shares: Vec<f64> = confirmed
        .iter()
        .filter(|x| {
            let c = &scene.candidates[x.candidate].candidate;
            c.cut.is_none()
                && c.half_max_blob.is_some()
                && view(scene.constellation, pose, x.marker).d
                    >= scene.params.gates.shape_min_diameter_px
        })
        .map(|x| disc_share(scene, pose, x.candidate, x.marker))
        .collect();
    if shares.len() < MIN_SHARES_FOR_MEDIAN {
        return false;
    }
    shares.sort_by(f64::total_cmp);
    let n = shares.len();
    let median = 0.5 * (shares[(n - 1) / 2] + shares[n / 2]);
    shares[n - 1] > SIZE_AGREEMENT_RATIO * median
}

/// Step 10, the acceptance test: the bound on the number of false alarms of
/// a hypothesis whose refined pose `pose` the matches `confirmed` support
/// (see the module docs), from the family size `family` and the P3P seeds
/// `seeds` (discounted first).
fn acceptance_bound(
    scene: &Scene,
    background: &Background,
    pose: &Isometry3<f64>,
    confirmed: &[Match],
    expected: usize,
    family: f64,
    seeds: &[usize],
) -> f64 {
    let (c, params, candidates) = (scene.constellation, scene.params, scene.candidates);
    // The chance of each confirmation under the null, with the density of
    // candidates around the hypothesis when they crowd there.
    let window = footprint(c, pose);
    // A confirmation is as strong as the fit is tight: the chance is that
    // of landing within `eps` of the prediction, `eps` the largest residual
    // of the confirmations (at least `precision_floor_px`, at most the
    // radius). Choosing `eps` from the data costs a factor of the number of
    // confirmations in the bound.
    let eps = confirmed
        .iter()
        .map(|x| scene.residual(pose, x))
        .fold(params.gates.precision_floor_px, f64::max);
    // A P3P hypothesis' further confirmations as its seeds' exact pose
    // predicted them: at most the gathering reach, where it found them.
    let seeded = seed_residual(scene, pose, confirmed, seeds);
    // Each confirmation's reach: `eps`, at most its own radius (or the
    // seed pose's miss, at most its gathering reach, when larger).
    let reach = |x: &Match| {
        eps.min(x.radius_px)
            .max(seeded.min(params.gates.gather_factor * x.radius_px))
    };
    use std::f64::consts::PI;
    // Three confirmations are discounted: the hypothesis' seeds (a P3P
    // pose sits on them by construction) first, then the strongest (by
    // their image-wide chance): the bound must hold whichever three anchor
    // the pose, so the weakest are the ones counted. The others could have
    // landed on any candidate near the hypothesis, themselves included.
    let global = |x: &Match| {
        let e = reach(x);
        background.density(candidates[x.candidate].score) * PI * e * e
    };
    let mut order: Vec<&Match> = confirmed.iter().collect();
    order.sort_by(|a, b| {
        seeds
            .contains(&b.candidate)
            .cmp(&seeds.contains(&a.candidate))
            .then(global(a).total_cmp(&global(b)))
    });
    let anchors: Vec<usize> = order[..ANCHORS].iter().map(|x| x.candidate).collect();
    let ln_chances: f64 = order[ANCHORS..]
        .iter()
        .map(|x| {
            let rho = background.density_near(candidates[x.candidate].score, &window, &anchors);
            let e = reach(x);
            (1.0 - (-rho * PI * e * e).exp()).max(MIN_CHANCE).ln()
        })
        .sum();
    // Each further confirmation's size against the anchors'.
    let ln_sizes: f64 = if params.gates.shape_evidence {
        let reference = size_reference(scene, pose, &order[..ANCHORS]);
        order[ANCHORS..]
            .iter()
            .map(|x| size_chance(scene, pose, &window, reference, x).ln())
            .sum()
    } else {
        0.0
    };
    let ln_chances = ln_chances + ln_sizes;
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
            .map(|x| shape_chance(c, params, candidates, pose, &window, x.candidate, x.marker).ln())
            .sum()
    } else {
        0.0
    };
    let ln_chances = ln_chances + ln_shapes;
    let further = confirmed.len() - ANCHORS;
    let f = params.gates.null_admissible_rate.unwrap_or(1.0);
    let ln_nfa = family.max(1.0).ln()
        + f.ln()
        + (confirmed.len() as f64).ln()
        + ln_choose(expected.max(confirmed.len()) - ANCHORS, further)
        + ln_chances;
    ln_nfa.exp()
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

#[cfg(test)]
mod tests {
    //! Each step on a hand-built scene: the pipe flange's 8 marks seen
    //! head-on from 400 mm, a candidate exactly at each mark (unless a test
    //! moves it), blobs the size the pose predicts.
    use super::*;
    use itertag_core::{Candidate, CandidateFeatures, Cut, HalfMaxBlob};
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn flange() -> Constellation {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        Constellation::load(root.join("../../configs/pipe_flange.json")).expect("config")
    }

    /// Head-on at 400 mm, turned 20 degrees about the optical axis.
    fn truth(c: &Constellation) -> Isometry3<f64> {
        let roll = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 20f64.to_radians());
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let pose = Isometry3::from_parts(Translation3::new(5.0, -3.0, 400.0), roll * tilt);
        if !c.working_range.admits(&pose) {
            // The other way up: the marks' normal faces the camera.
            let pose = Isometry3::from_parts(Translation3::new(5.0, -3.0, 400.0), roll);
            assert!(c.working_range.admits(&pose), "test pose outside the range");
            return pose;
        }
        pose
    }

    /// A kept, mark-like candidate at `centre` for marker `m` under `pose`.
    fn candidate(
        c: &Constellation,
        pose: &Isometry3<f64>,
        m: usize,
        offset: (f64, f64),
    ) -> ScoredCandidate {
        let q = c.expected_mark(pose, m).centre_px.expect("in front");
        let area = view(c, pose, m).area;
        ScoredCandidate {
            candidate: Candidate {
                centre_px: Point2::new(q.x + offset.0, q.y + offset.1),
                area_px: area.round() as usize,
                bbox_px: [q.x as i32 - 3, q.y as i32 - 3, 7, 7],
                features: CandidateFeatures {
                    half_max_axis_ratio: 1.0,
                    ..CandidateFeatures::default()
                },
                half_max_blob: Some(HalfMaxBlob {
                    axis_ratio: 1.0,
                    area_px: area,
                    major_axis_rad: None,
                }),
                cut: None,
            },
            score: 0.9,
            kept: true,
        }
    }

    fn scene_of<'a>(
        constellation: &'a Constellation,
        params: &'a VerifyParams,
        candidates: &'a [ScoredCandidate],
    ) -> Scene<'a> {
        Scene {
            constellation,
            params,
            candidates,
        }
    }

    /// The flange, its test pose, the default settings and a candidate at
    /// every mark.
    fn setup() -> (
        Constellation,
        Isometry3<f64>,
        VerifyParams,
        Vec<ScoredCandidate>,
    ) {
        let c = flange();
        let pose = truth(&c);
        let candidates = exact(&c, &pose);
        (c, pose, VerifyParams::default(), candidates)
    }

    /// A candidate at every mark, exactly.
    fn exact(c: &Constellation, pose: &Isometry3<f64>) -> Vec<ScoredCandidate> {
        (0..c.markers.len())
            .map(|m| candidate(c, pose, m, (0.0, 0.0)))
            .collect()
    }

    /// Candidate `k` matched to marker `k`, with the radius the params give.
    fn matched(scene: &Scene, pose: &Isometry3<f64>, ks: &[usize]) -> Vec<Match> {
        ks.iter()
            .map(|&k| Match {
                candidate: k,
                marker: k,
                residual_px: 0.0,
                radius_px: scene
                    .params
                    .gates
                    .confirmation_radius(view(scene.constellation, pose, k).d),
            })
            .collect()
    }

    fn markers(set: &[Match]) -> Vec<usize> {
        set.iter().map(|x| x.marker).collect()
    }

    #[test]
    fn gathering_finds_every_mark_from_a_nearby_pose_and_refines_onto_them() {
        let c = flange();
        let pose = truth(&c);
        let candidates = exact(&c, &pose);
        let params = VerifyParams::default();
        let scene = scene_of(&c, &params, &candidates);
        // 0.5 mm off: about 1.1 px, inside the first round's reach (2.25 px).
        let start = Translation3::new(0.5, 0.25, 0.0) * pose;
        let g = gather(&scene, &start).expect("gathered");
        assert_eq!(g.expected, 8);
        assert_eq!(markers(&g.matches), (0..8).collect::<Vec<_>>());
        assert!(g.matches.iter().all(|x| x.candidate == x.marker));
        assert!(scene.rms(&g.pose, &g.matches) < 1e-3);
    }

    #[test]
    fn gathering_refuses_fewer_than_four_matches_and_oversized_candidates() {
        let (c, pose, params, mut candidates) = setup();
        // Five marks 10 px away (outside any reach), one three times the
        // predicted disc's area (the gate allows twice).
        for s in &mut candidates[..5] {
            s.candidate.centre_px.x += 10.0;
        }
        candidates[5].candidate.area_px *= 3;
        let scene = scene_of(&c, &params, &candidates);
        assert_eq!(
            gather(&scene, &pose).map(|g| g.matches.len()).unwrap_err(),
            Refusal::TooFewConfirmed(2)
        );
    }

    #[test]
    fn a_match_dragging_the_pose_is_dropped_and_the_others_confirm() {
        let (c, pose, params, mut candidates) = setup();
        // Mark 0's candidate 2 px off: inside the gathering reach, outside
        // its 0.75 px confirmation radius.
        candidates[0].candidate.centre_px.x += 2.0;
        let scene = scene_of(&c, &params, &candidates);
        let all = matched(&scene, &pose, &(0..8).collect::<Vec<_>>());
        // The fit to all eight is dragged towards the bad one.
        let dragged = scene
            .refit(&scene.correspondences(&all, false), &pose)
            .expect("fit");
        assert!(!scene.confirms(&dragged, &all[0]));
        let (fixed, confirmed) = drop_dragging_match(&scene, dragged, &all);
        assert_eq!(markers(&confirmed), (1..8).collect::<Vec<_>>());
        // No refit confirms more than the seven: the pose stays (ties go
        // to a refit only once one confirmed more).
        assert_eq!(fixed, dragged);
        // From a pose that confirms none (0.8 px off everywhere), the
        // refit without the bad match confirms the seven and is taken.
        let off = Translation3::new(0.4, 0.0, 0.0) * pose;
        let (refit, confirmed) = drop_dragging_match(&scene, off, &all);
        assert_eq!(markers(&confirmed), (1..8).collect::<Vec<_>>());
        assert!(scene.rms(&refit, &confirmed) < 1e-3);
        // With every match good, nothing is dropped.
        let good = exact(&c, &pose);
        let scene = Scene {
            candidates: &good,
            ..scene
        };
        let (_, confirmed) = drop_dragging_match(&scene, pose, &all);
        assert_eq!(confirmed.len(), 8);
    }

    #[test]
    fn the_visibility_gate_drops_a_sliver_and_needs_three_blobs_to_judge() {
        let (c, pose, params, mut candidates) = setup();
        // Mark 3's blob covers 30% of its disc (the median share is 1).
        if let Some(b) = candidates[3].candidate.half_max_blob.as_mut() {
            b.area_px *= 0.3;
        }
        let scene = scene_of(&c, &params, &candidates);
        let all = matched(&scene, &pose, &(0..8).collect::<Vec<_>>());
        let kept = visibility_gate(&scene, &pose, all.clone());
        assert_eq!(markers(&kept), vec![0, 1, 2, 4, 5, 6, 7]);
        // Blobs measured on two candidates only: no median, nothing dropped.
        let mut unmeasured = candidates.clone();
        for s in unmeasured.iter_mut().skip(4) {
            s.candidate.half_max_blob = None;
        }
        unmeasured[0].candidate.half_max_blob = None;
        unmeasured[1].candidate.half_max_blob = None;
        let scene = Scene {
            candidates: &unmeasured,
            ..scene
        };
        assert_eq!(visibility_gate(&scene, &pose, all).len(), 8);
    }

    #[test]
    fn leave_one_out_drops_a_mark_the_others_do_not_predict() {
        let (c, pose, params, mut candidates) = setup();
        // 3 px off: beyond gather_factor (3) times its 0.75 px radius.
        candidates[6].candidate.centre_px.y += 3.0;
        let scene = scene_of(&c, &params, &candidates);
        let all = matched(&scene, &pose, &(0..8).collect::<Vec<_>>());
        let kept = leave_one_out(&scene, &pose, all.clone());
        assert_eq!(markers(&kept), vec![0, 1, 2, 3, 4, 5, 7]);
        // With four, the three others fix the pose exactly: not judged.
        let four = matched(&scene, &pose, &[0, 2, 4, 6]);
        assert_eq!(leave_one_out(&scene, &pose, four).len(), 4);
    }

    #[test]
    fn a_clipped_mark_must_lie_on_the_seen_side_of_its_cut() {
        let (c, pose, params, mut candidates) = setup();
        let centre = candidates[2].candidate.centre_px;
        // A cut 1 px from the centre (less than cut_margin_px, 1.5 px).
        let near = Cut {
            point_px: Point2::new(centre.x - 1.0, centre.y),
            normal: [1.0, 0.0],
            axis_ratio: Some(1.0),
        };
        candidates[2].candidate.cut = Some(near);
        let scene = scene_of(&c, &params, &candidates);
        let four = matched(&scene, &pose, &[0, 2, 4, 6]);
        assert_eq!(
            markers(&leave_one_out(&scene, &pose, four.clone())),
            vec![0, 4, 6]
        );
        // 3 px away from the cut: seen, kept.
        let mut far = candidates.clone();
        far[2].candidate.cut = Some(Cut {
            point_px: Point2::new(centre.x - 3.0, centre.y),
            ..near
        });
        let scene = Scene {
            candidates: &far,
            ..scene
        };
        assert_eq!(leave_one_out(&scene, &pose, four).len(), 4);
    }

    #[test]
    fn anchoring_rests_on_kept_candidates_and_recovers_doubted_ones_only_where_predicted() {
        let (c, pose, params, mut candidates) = setup();
        // Marks 4-7 doubted by the filter; mark 7's candidate 1 px off
        // (outside its radius).
        for s in &mut candidates[4..] {
            s.kept = false;
            s.score = 0.1;
        }
        candidates[7].candidate.centre_px.x += 1.0;
        let scene = scene_of(&c, &params, &candidates);
        let all = matched(&scene, &pose, &(0..8).collect::<Vec<_>>());
        let (p, kept) = anchor(&scene, pose, all.clone(), 8).expect("anchored");
        assert_eq!(markers(&kept), (0..7).collect::<Vec<_>>());
        assert!(scene.rms(&p, &kept) < 1e-6);
        // Thin: three kept fix the pose; with 8 expected and 7 confirmed
        // (at most 1 unconfirmed) it stands.
        let mut thin = candidates.clone();
        thin[3].kept = false;
        let scene = Scene {
            candidates: &thin,
            ..scene
        };
        let (_, kept) = anchor(&scene, pose, all.clone(), 8).expect("thin anchored");
        assert_eq!(kept.len(), 7);
        // Thin with two expected marks unconfirmed: refused.
        let six = matched(&scene, &pose, &[0, 1, 2, 3, 4, 5]);
        assert!(matches!(
            anchor(&scene, pose, six, 8),
            Err(Refusal::TooFewConfirmed(_))
        ));
        // Two kept: nothing to rest on.
        let mut two = thin.clone();
        two[2].kept = false;
        let scene = Scene {
            candidates: &two,
            ..scene
        };
        assert_eq!(
            anchor(&scene, pose, all, 8).unwrap_err(),
            Refusal::TooFewConfirmed(2)
        );
    }

    #[test]
    fn tightening_refuses_a_loose_fit_and_drops_one_match_that_loosens_it() {
        let (c, pose, params, candidates) = setup();
        let scene = scene_of(&c, &params, &candidates);
        let all = matched(&scene, &pose, &(0..8).collect::<Vec<_>>());
        let (_, tight, rms) = tighten(&scene, pose, all.clone()).expect("tight");
        assert_eq!(tight.len(), 8);
        assert!(rms < 1e-9);
        // Every candidate 0.6 px off in a pattern no pose absorbs: RMS 0.6
        // px against a limit of 0.6 x 0.75 px.
        let mut loose = candidates.clone();
        for (k, s) in loose.iter_mut().enumerate() {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            s.candidate.centre_px.x += 0.6 * sign;
            s.candidate.centre_px.y += 0.6 * sign * if k % 4 < 2 { 1.0 } else { -1.0 };
        }
        let scene_loose = Scene {
            candidates: &loose,
            ..scene
        };
        assert_eq!(
            tighten(&scene_loose, pose, all.clone()).unwrap_err(),
            Refusal::Inconsistent
        );
        // One wide-radius match 3 px off loosens five: dropping it passes.
        let mut one_off = candidates.clone();
        one_off[4].candidate.centre_px.x += 3.0;
        let scene_one = Scene {
            candidates: &one_off,
            ..scene
        };
        let mut five = matched(&scene_one, &pose, &[0, 1, 2, 3, 4]);
        five[4].radius_px = 4.0;
        let (_, rest, rms) = tighten(&scene_one, pose, five).expect("rescued");
        assert_eq!(markers(&rest), vec![0, 1, 2, 3]);
        assert!(rms < 1e-6);
    }

    #[test]
    fn a_further_confirmation_sized_like_the_anchors_earns_the_share_of_clutter_so_sized() {
        let (c, pose, params, mut candidates) = setup();
        // 40 strong clutter blobs far from the marks, all four times a
        // mark's disc: a mark-sized confirmation is then rare.
        for i in 0..40 {
            let mut s = candidates[0].clone();
            s.candidate.centre_px = Point2::new(10.0 + 15.0 * i as f64, 15.0);
            if let Some(b) = s.candidate.half_max_blob.as_mut() {
                b.area_px *= 4.0;
            }
            candidates.push(s);
        }
        let bound = |cands: &[ScoredCandidate], params: &VerifyParams| {
            let scene = scene_of(&c, params, cands);
            let background = Background::new(&c, cands);
            let set = matched(&scene, &pose, &[0, 1, 2, 3]);
            acceptance_bound(&scene, &background, &pose, &set, 8, 1000.0, &[])
        };
        // Where only marks lie near the hypothesis, every candidate there
        // is mark-sized: the footprint's share is 1 and nothing is gained,
        // whatever the image holds elsewhere.
        let mut large = candidates.clone();
        if let Some(b) = large[3].candidate.half_max_blob.as_mut() {
            b.area_px *= 3.0;
        }
        let clean = bound(&large, &params) / bound(&candidates, &params);
        assert!((clean - 1.0).abs() < 1e-9, "{clean}");
        // With large blobs inside the footprint too, the larger of the two
        // shares of mark-sized candidates is the evidence; the fourth
        // mark's blob three times too large earns none.
        let mut crowded = candidates.clone();
        // Four large blobs at the layout's centre, inside the footprint.
        let mid = (0..8)
            .map(|m| {
                c.expected_mark(&pose, m)
                    .centre_px
                    .expect("in front")
                    .coords
            })
            .sum::<nalgebra::Vector2<f64>>()
            / 8.0;
        for i in 0..4 {
            let mut s = crowded[40].clone();
            s.candidate.centre_px = Point2::new(mid.x + 12.0 * i as f64 - 18.0, mid.y);
            crowded.push(s);
        }
        let mut crowded_large = crowded.clone();
        if let Some(b) = crowded_large[3].candidate.half_max_blob.as_mut() {
            b.area_px *= 3.0;
        }
        // Near the hypothesis 8 of the 12 strong candidates are mark-sized
        // (image-wide 8 of 52): the chance is 2/3.
        let gain = bound(&crowded_large, &params) / bound(&crowded, &params);
        assert!((gain - 1.5).abs() < 1e-9, "size evidence gained {gain}");
        // Off with the shape evidence (the paper-faithful variant).
        let plain = VerifyParams {
            gates: AcceptanceGates {
                shape_evidence: false,
                ..params.gates.clone()
            },
            ..params.clone()
        };
        let off = bound(&crowded_large, &plain) / bound(&crowded, &plain);
        assert!((off - 1.0).abs() < 1e-9, "{off}");
    }

    #[test]
    fn a_p3p_hypothesis_is_judged_by_its_seed_pose_residuals() {
        let (c, pose, params, mut candidates) = setup();
        // Mark 4's candidate 1 px off: the exact pose through marks 0-2
        // (the truth) misses it by 1 px; a refit on all five spreads that.
        candidates[4].candidate.centre_px.x += 1.0;
        let scene = scene_of(&c, &params, &candidates);
        let set = matched(&scene, &pose, &[0, 1, 2, 3, 4]);
        let refit = scene
            .refit(&scene.correspondences(&set, false), &pose)
            .expect("refit");
        let refit_max = set
            .iter()
            .map(|x| scene.residual(&refit, x))
            .fold(0.0, f64::max);
        let seeded = seed_residual(&scene, &refit, &set, &[0, 1, 2]);
        assert!((seeded - 1.0).abs() < 0.05, "{seeded}");
        assert!(refit_max < 0.9 * seeded, "{refit_max} vs {seeded}");
        // Not a P3P hypothesis, or a seed unconfirmed: nothing added.
        assert_eq!(seed_residual(&scene, &refit, &set, &[]), 0.0);
        assert_eq!(seed_residual(&scene, &refit, &set, &[0, 1, 7]), 0.0);
    }

    #[test]
    fn the_bound_falls_with_confirmations_and_rises_with_clutter() {
        let (c, pose, params, candidates) = setup();
        let scene = scene_of(&c, &params, &candidates);
        let background = Background::new(&c, &candidates);
        let bound = |scene: &Scene, background: &Background, ks: &[usize]| {
            let set = matched(scene, &pose, ks);
            acceptance_bound(scene, background, &pose, &set, 8, 1000.0, &[])
        };
        let eight = bound(&scene, &background, &(0..8).collect::<Vec<_>>());
        let five = bound(&scene, &background, &[0, 1, 2, 3, 4]);
        assert!(eight < five, "{eight:e} vs {five:e}");
        // 400 strong clutter candidates over the image: chance agreement
        // is likelier.
        let mut cluttered = candidates.clone();
        for i in 0..400 {
            let mut s = candidates[0].clone();
            s.candidate.centre_px =
                Point2::new((i % 20) as f64 * 35.0 + 10.0, (i / 20) as f64 * 28.0 + 10.0);
            cluttered.push(s);
        }
        let crowded = Background::new(&c, &cluttered);
        let scene_crowded = Scene {
            candidates: &cluttered,
            ..scene
        };
        let eight_crowded = bound(&scene_crowded, &crowded, &(0..8).collect::<Vec<_>>());
        assert!(eight_crowded > eight, "{eight_crowded:e} vs {eight:e}");
        // The bound scales with the family T.
        let set = matched(&scene, &pose, &(0..8).collect::<Vec<_>>());
        let t10 = acceptance_bound(&scene, &background, &pose, &set, 8, 10_000.0, &[]);
        assert!((t10 / eight - 10.0).abs() < 1e-9);
    }

    #[test]
    fn a_mark_far_larger_than_predicted_beside_the_others_refuses() {
        let (c, pose, small, all) = setup();
        // The test part's marks are under `shape_min_diameter_px`: judged
        // here as if large enough (and, below, left alone as they are).
        assert!(c.expected_mark(&pose, 3).diameter_px < small.gates.shape_min_diameter_px);
        let mut params = small.clone();
        params.gates.shape_min_diameter_px = 0.0;
        let grown = |k: usize, factor: f64, clipped: bool| {
            let mut cands = all.clone();
            let x = &mut cands[k].candidate;
            if let Some(b) = x.half_max_blob.as_mut() {
                b.area_px *= factor;
            }
            if clipped {
                x.cut = Some(Cut {
                    point_px: Point2::new(0.0, 0.0),
                    normal: [1.0, 0.0],
                    axis_ratio: None,
                });
            }
            cands
        };
        let disagree = |cands: &[ScoredCandidate]| {
            let scene = scene_of(&c, &params, cands);
            let set = matched(&scene, &pose, &(0..8).collect::<Vec<_>>());
            sizes_disagree(&scene, &pose, &set)
        };
        assert!(!disagree(&all));
        assert!(disagree(&grown(3, SIZE_AGREEMENT_RATIO + 0.05, false)));
        assert!(!disagree(&grown(3, SIZE_AGREEMENT_RATIO - 0.05, false)));
        // Smaller blobs are what occlusion leaves: no disagreement.
        assert!(!disagree(&grown(3, 0.5, false)));
        // A clipped mark's blob is not compared (the cut shrinks it).
        assert!(!disagree(&grown(3, 2.0, true)));
        // Fewer than three measured blobs: no median to compare against.
        let mut few = grown(3, 2.0, false);
        for (k, s) in few.iter_mut().enumerate() {
            if k != 3 && k != 0 {
                s.candidate.half_max_blob = None;
            }
        }
        assert!(!disagree(&few));
        // Three measured blobs are enough.
        let mut three = grown(3, 2.0, false);
        for (k, s) in three.iter_mut().enumerate() {
            if ![0, 1, 3].contains(&k) {
                s.candidate.half_max_blob = None;
            }
        }
        assert!(disagree(&three));
        // Against the median (the mean of the middle two), not either
        // middle one: four shares of 0.8, three of 1 (median 0.9).
        let spread = |last: f64| {
            let mut cands = all.clone();
            for (k, s) in cands.iter_mut().enumerate() {
                let factor = match k {
                    0..=3 => 0.8,
                    7 => last,
                    _ => 1.0,
                };
                if let Some(b) = s.candidate.half_max_blob.as_mut() {
                    b.area_px *= factor;
                }
            }
            cands
        };
        assert!(disagree(&spread(1.2)));
        assert!(!disagree(&spread(1.1)));
        // And `judge` refuses such a hypothesis, handing it back.
        let scene = scene_of(&c, &params, &all);
        let background = Background::new(&c, &all);
        let grown3 = grown(3, 2.0, false);
        let v = evidence(&c, &params, &background, &grown3, &pose, 1.0, &[]).expect("evidence");
        assert!(v.sizes_disagree);
        assert!(matches!(
            judge(&params, v),
            Err((Refusal::SizesDisagree(_), Some(_)))
        ));
        let v = evidence(&c, &params, &background, scene.candidates, &pose, 1.0, &[])
            .expect("evidence");
        assert!(!v.sizes_disagree);
        // Marks too small to measure an area are not compared.
        let scene = scene_of(&c, &small, &grown3);
        let set = matched(&scene, &pose, &(0..8).collect::<Vec<_>>());
        assert!(!sizes_disagree(&scene, &pose, &set));
    }

    #[test]
    fn a_whole_mark_beside_an_unconfirmed_one_refuses_and_a_fragment_does_not() {
        let (c, pose, params, all) = setup();
        // Mark 7 missing: the other seven confirm, mark 7 is unconfirmed.
        let seven: Vec<ScoredCandidate> = all[..7].to_vec();
        let scene = scene_of(&c, &params, &seven);
        let set = matched(&scene, &pose, &(0..7).collect::<Vec<_>>());
        assert!(!has_lookalike(&scene, &pose, &set));
        let d = c.expected_mark(&pose, 7).diameter_px;
        let with = |offset: f64, share: f64, kept: bool| {
            let mut extra = candidate(&c, &pose, 7, (offset * d, 0.0));
            extra.kept = kept;
            if let Some(b) = extra.candidate.half_max_blob.as_mut() {
                b.area_px *= share;
            }
            let mut cands = seven.clone();
            cands.push(extra);
            cands
        };
        let refuses =
            |cands: &[ScoredCandidate]| has_lookalike(&scene_of(&c, &params, cands), &pose, &set);
        // A whole mark of the kind, moved 2 diameters: refused.
        assert!(refuses(&with(2.0, 1.0, true)));
        // Just inside and just outside the ring.
        assert!(refuses(&with(LOOKALIKE_DIAMETERS - 0.1, 1.0, true)));
        assert!(!refuses(&with(LOOKALIKE_DIAMETERS + 0.1, 1.0, true)));
        // A mark moved 3 diameters, under a pose bent as much (seed 2's
        // near-miss left one 5.2 diameters off): inside the reach.
        assert!(refuses(&with(5.2, 1.0, true)));
        // Under a diameter but outside the confirmation radius: a whole
        // mark there says the pose is bent, refused too.
        let r = params.gates.confirmation_radius(d);
        assert!(r < 0.5 * d, "radius {r} vs diameter {d}");
        assert!(refuses(&with(0.5, 1.0, true)));
        assert!(refuses(&with((r + 0.2) / d, 1.0, true)));
        // Inside the radius it is no look-alike (it would have confirmed).
        assert!(!refuses(&with((r - 0.2) / d, 1.0, true)));
        // There a fragment of the mark itself, partly hidden, refuses
        // nothing: flattened (where the mark is large enough to judge its
        // shape) or clipped by an occluder. Beyond a diameter it would.
        let mut judged = params.clone();
        judged.gates.shape_min_diameter_px = 0.0;
        let refuses_judged =
            |cands: &[ScoredCandidate]| has_lookalike(&scene_of(&c, &judged, cands), &pose, &set);
        let flat = |offset: f64| {
            let mut cands = with(offset, 1.0, true);
            let x = &mut cands.last_mut().expect("pushed").candidate;
            x.features.half_max_axis_ratio = 0.3;
            x.half_max_blob.as_mut().expect("a blob").axis_ratio = 0.3;
            cands
        };
        assert!(!refuses_judged(&flat(0.5)));
        assert!(refuses_judged(&flat(1.5)));
        assert!(refuses_judged(&with(0.5, 1.0, true)));
        let mut clipped = with(0.5, 1.0, true);
        clipped.last_mut().expect("pushed").candidate.cut = Some(Cut {
            point_px: Point2::new(0.0, 0.0),
            normal: [1.0, 0.0],
            axis_ratio: None,
        });
        assert!(!refuses(&clipped));
        // A fragment (a quarter of the share) or a blob three times too
        // large is no look-alike; a whole mark the filter doubted neither.
        assert!(!refuses(&with(2.0, 0.25, true)));
        assert!(!refuses(&with(2.0, 3.0, true)));
        // Under a diameter, a whole mark's size is nearer the others': a
        // round blob of about half their share is the mark itself, partly
        // hidden (its shape cannot tell on a small mark). Beyond a
        // diameter the same blob refuses.
        assert!(!refuses(&with(0.5, 0.55, true)));
        assert!(refuses(&with(0.5, 0.8, true)));
        assert!(refuses(&with(2.0, 0.55, true)));
        assert!(!refuses(&with(2.0, 1.0, false)));
        // Beyond a diameter, a whole mark the filter doubts refuses (the
        // part's own mark in other light, left by a bent pose), down to
        // the far floor; under it, a candidate kept only as a doubt does
        // not.
        let scored = |offset: f64, score: f64| {
            let mut cands = with(offset, 1.0, true);
            cands.last_mut().expect("pushed").score = score;
            cands
        };
        assert!(refuses(&scored(2.0, LOOKALIKE_MIN_SCORE - 0.1)));
        assert!(refuses(&scored(2.0, LOOKALIKE_FAR_MIN_SCORE)));
        assert!(!refuses(&scored(2.0, LOOKALIKE_FAR_MIN_SCORE - 0.05)));
        // Under a diameter, a doubted candidate is more often a fragment
        // of the mark itself: it needs the filter's decision boundary.
        assert!(!refuses(&scored(0.5, LOOKALIKE_MIN_SCORE - 0.1)));
        assert!(refuses(&scored(0.5, LOOKALIKE_MIN_SCORE)));
        // The split lies at a diameter.
        let doubt = LOOKALIKE_MIN_SCORE - 0.1;
        assert!(!refuses(&scored(LOOKALIKE_WHOLE_DIAMETERS - 0.1, doubt)));
        assert!(refuses(&scored(LOOKALIKE_WHOLE_DIAMETERS + 0.1, doubt)));
        // The gate needs an unconfirmed mark: with all eight, nothing
        // refuses, whatever lies around.
        let mut eight = all.clone();
        eight.push(candidate(&c, &pose, 7, (2.0 * d, 0.0)));
        let scene8 = scene_of(&c, &params, &eight);
        let set8 = matched(&scene8, &pose, &(0..8).collect::<Vec<_>>());
        assert!(!has_lookalike(&scene8, &pose, &set8));
    }

    #[test]
    fn evidence_runs_every_step_and_accepts_a_clean_view() {
        let (c, pose, params, candidates) = setup();
        let background = Background::new(&c, &candidates);
        let v =
            verify(&c, &params, &background, &candidates, &pose, 1000.0, &[]).expect("verified");
        assert_eq!(v.matches.len(), 8);
        assert_eq!(v.expected, 8);
        assert!(v.nfa < params.gates.max_false_alarms);
        assert!(v.matches.iter().all(|x| x.residual_px < 1e-6));
        // Three candidates only: refused with the count.
        let three = candidates[..3].to_vec();
        let background = Background::new(&c, &three);
        assert_eq!(
            verify(&c, &params, &background, &three, &pose, 1000.0, &[]).unwrap_err(),
            Refusal::TooFewConfirmed(3)
        );
    }
}
