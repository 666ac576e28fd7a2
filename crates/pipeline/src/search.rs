//! Identification, pose and verification of an image's scored candidates:
//! the hypothesis search.
//!
//! Hypotheses, cheapest first, each checked by [`crate::verify`]:
//!
//! 1. **The identifier.** The best-scored kept candidates (as many as the
//!    constellation has marks) are identified by the network and the exact
//!    assignment; the pose from them (and, for coplanar marks, IPPE's second
//!    pose) is verified. Subsets of `N` and of `N - 1` candidates (at least
//!    4) among the best `N + extra_candidates` kept ones are tried, best
//!    summed score first, at most `max_subsets` (so a spurious point can be
//!    dropped and a missing mark tolerated); and the subsets the pool's
//!    candidates the filter is confident of would give alone, of the sizes
//!    not tried yet. When no subset's best
//!    assignment verifies, the network's runners-up (Murty's k-best
//!    assignments, `assignments_per_subset` in all; by default 24, every
//!    assignment of four marks: `T` counts every assignment anyway, so
//!    trying them costs the bound nothing) are tried for the best
//!    `RUNNER_UP_SUBSETS` subsets.
//! 2. **P3P search** (only when nothing above verified, and also with only
//!    3 kept candidates): every triple of the best `search_candidates` kept
//!    candidates against every ordered triple of markers (P3P in Rust,
//!    [`itertag_pose::native_p3p`]: the search makes thousands of calls per
//!    frame); each P3P pose is scored by how many other expected markers
//!    land on kept candidates, then on any candidate, and the best few are
//!    verified, the triple's candidates as the seeds the test discounts. A
//!    search result must confirm `min_search_confirmations` markers (5), or
//!    at least 4 with at most `thin_max_unconfirmed` (1) expected markers
//!    unconfirmed: its hypotheses are many (with any 4 allowed, and
//!    candidates from a trial choice of MSER region, a rendered pipe-flange
//!    frame gave a wrong pose through three right marks and one clutter
//!    candidate, 4 of 8 expected markers confirmed, at a false-alarm bound
//!    of 2e-3 under the test as it then was). A pose on three kept
//!    candidates and a doubted one is a thin hypothesis
//!    ([`crate::verify`]). This copes when clutter confuses the network
//!    and when the filter doubts a good mark.
//!
//! The identifier stage stops early only once a verified hypothesis
//! explains every kept candidate scoring at least 0.5 (or finds it where it
//! expects a mark it did not confirm), or confirms every expected marker but
//! at most one (at least 4 of 5 or more) with a false-alarm bound a million
//! times below the threshold; otherwise all its subsets are verified, so
//! that a competing identification is seen.
//!
//! Every verified hypothesis is kept; the one with the smallest false-alarm
//! bound is reported, unless another verified hypothesis gives some
//! candidate a different id: then the frame is `rejected` as ambiguous.
//!
//! **Uniqueness test.** The best hypothesis is then weighed against its
//! runner-up: the strongest hypothesis that explains the same confirmed
//! candidates with other ids (every ordered marker triple on the widest
//! triangle of them, through P3P, any pose the working range admits, taken
//! through every verification step but the threshold). Unless the runner-up
//! would itself be refused and its bound is at least [`UNIQUENESS_RATIO`]
//! (100) times the best's, the frame is `rejected` as ambiguous: a
//! symmetric layout (a square, a ring) or a near-symmetric view makes both
//! assignments equally good, and no image can say which ids are right
//! (Lowe's ratio test, in spirit). The runner-up's bound is reported
//! (`runner_up_false_alarm_bound`).
//! Nothing unverified is ever reported as identified.
//!
//! [`identify`] reads as its steps: rank the kept candidates, the
//! identifier stage, the P3P search, then the decision (ambiguity between
//! verified hypotheses, the uniqueness test).

use std::time::Instant;

use nalgebra::{Isometry3, Point2, Point3};

use itertag_candidates::Roi;
use itertag_core::{Constellation, ScoredCandidate};
use itertag_identification::Identifier;
use itertag_pose::native_p3p::grunert;
use itertag_pose::{Correspondence, PoseOptions, estimate};

use crate::result::{Status, TIME_BUDGET};
use crate::verify::{
    ANCHORS, Background, MIN_CONFIRMED, Method, Refusal, Verified, VerifyParams, evidence, judge,
};

/// The share of the acceptance threshold the identifier stage spends. A
/// frame's expected false alarms are the sum over the stages that test it
/// (a union bound): each stage's hypotheses are counted against the
/// threshold times its share, i.e. its bound is its own count of
/// hypotheses divided by the share. The identifier stage, which finds
/// nearly every part a frame holds with few hypotheses, gets most of it.
pub const IDENTIFIER_SHARE: f64 = 0.9;

/// The share of the acceptance threshold the P3P search spends (see
/// [`IDENTIFIER_SHARE`]; the two sum to 1). Its hypotheses are thousands
/// per frame and it runs where the identifier found nothing, often on
/// clutter alone: on the rendered 60-spot fields of fresh seed 7001 the
/// two wrong identifications were P3P-search answers with bounds of
/// 1.7e-4 and 2.0e-4 counted against the whole threshold.
pub const P3P_SHARE: f64 = 1.0 - IDENTIFIER_SHARE;

/// Subsets (best summed score first) whose runner-up assignments are tried
/// when no subset's best assignment verified: they cost a pose fit each,
/// and the gain is in the subsets most likely to be marks.
const RUNNER_UP_SUBSETS: usize = 10;

/// P3P-search poses verified per ranking (by kept hits; by all hits).
const SEARCH_POSES: usize = 6;

/// How much weaker than the best hypothesis (in false-alarm bound) the
/// runner-up must be for the best to be reported: a different assignment
/// of ids that explains the image at most a hundred times worse is, in
/// Lowe's sense, not distinct from it.
pub const UNIQUENESS_RATIO: f64 = 100.0;

/// Runner-up poses (the best by how many of the best hypothesis'
/// candidates they land on) that the uniqueness test verifies.
const RUNNER_UP_POSES: usize = 6;

/// Filter score at or above which a kept candidate is *strong*: the
/// identifier stage stops early only once a verified hypothesis explains
/// every strong kept candidate (the filter's own decision boundary).
const STRONG_SCORE: f64 = 0.5;

/// The families `T` of a stage's hypotheses at its two score levels, from
/// `all` (every hypothesis it could form) and `confident` (those whose
/// candidates, the identifier's subset or a P3P search's seeds, all score
/// at least the filter's decision threshold, `gates.confident_score`):
/// `(for the others, for the confident ones)`.
///
/// A hypothesis on confident candidates is counted among the confident
/// ones' hypotheses only, any other among them all, and both are
/// multiplied by `c = 2 - confident / all`. Under the null, a level's
/// hypotheses pass a threshold `t` at most `t / (c T)` each, so the
/// expected false alarms are at most `t / c * (confident / confident +
/// (all - confident) / all) = t`: a union bound over the levels, which
/// costs nothing (`c = 1`) when every candidate is confident. The filter
/// keeps candidates down to a quarter of its decision threshold
/// ([`itertag_filtering::THRESHOLD_MARGIN`]) so that verification can use
/// a doubted mark; without the levels every doubted candidate kept would
/// multiply the family of hypotheses made of confident marks (on the
/// occluded bridging link of development seed 2 the lower threshold took 4
/// kept candidates to 7, and the bounds of 7 identified frames rose 8-60
/// fold, past the threshold).
pub fn score_level_families(all: f64, confident: f64) -> (f64, f64) {
    if all <= 0.0 {
        return (all, confident);
    }
    let c = 2.0 - (confident / all).clamp(0.0, 1.0);
    (c * all, c * confident)
}

/// How far below `max_false_alarms` the bound of a hypothesis confirming
/// every expected marker but at most one must be for the identifier stage
/// to stop at it (a million times: a competitor would need the same
/// candidates under other ids, which `itertag lint` rules out for the
/// shipped layouts even with any one mark missing).
const OVERWHELMING_FACTOR: f64 = 1e-6;

/// Fewest expected markers for the "overwhelming" early stop (with 4, one
/// missing leaves only three, which fix any pose).
const OVERWHELMING_MIN_EXPECTED: usize = 5;

/// Angle between IPPE's two poses above which both verifying with the
/// same ids makes the pose ambiguous, degrees (below, they are one pose).
const IPPE_APART_DEG: f64 = 1.0;

/// The identification outcome for a set of scored candidates.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// `Identified`, `Rejected` or `NotFound`.
    pub status: Status,
    /// The accepted hypothesis, when identified.
    pub verified: Option<Verified>,
    /// How it was found.
    pub method: Option<Method>,
    /// Whether IPPE's other pose verified too (coplanar marks).
    pub pose_ambiguous: bool,
    /// Why it was rejected or not found.
    pub reason: Option<String>,
    /// Time in the identifier and the P3P search, ms.
    pub identify_ms: f64,
    /// Time in pose estimation and verification, ms.
    pub pose_ms: f64,
    /// Hypotheses verified.
    pub hypotheses: usize,
    /// Of them, those that reached the acceptance test (every earlier step
    /// of the verification passed, so their bound was computed): how much
    /// a null frame tests the bound.
    pub tested: usize,
    /// The smallest false-alarm bound of any hypothesis that reached the
    /// acceptance test, accepted or not (for calibrating the bound on
    /// null data).
    pub best_bound: Option<f64>,
    /// The bound of the strongest hypothesis giving the reported (or
    /// best) candidates other ids, when one was found.
    pub runner_up_bound: Option<f64>,
    /// The poses the decision weighed the reported identification
    /// against: every other verified hypothesis, and the uniqueness test's
    /// runner-up poses (each taken through the verification, whether or
    /// not it verified). A tracker needs their marks inside its windows
    /// too: their evidence outside them was never looked at.
    pub weighed: Vec<Isometry3<f64>>,
}

impl Outcome {
    fn not_found() -> Self {
        Outcome {
            status: Status::NotFound,
            verified: None,
            method: None,
            pose_ambiguous: false,
            reason: None,
            identify_ms: 0.0,
            pose_ms: 0.0,
            hypotheses: 0,
            tested: 0,
            best_bound: None,
            runner_up_bound: None,
            weighed: Vec::new(),
        }
    }

    fn rejected(mut self, reason: String) -> Self {
        self.status = Status::Rejected;
        self.reason = Some(reason);
        self
    }
}

/// `C(n, k)`, as a float.
pub(crate) fn choose(n: usize, k: usize) -> f64 {
    (1..=k).map(|i| (n + 1 - i) as f64 / i as f64).product()
}

/// `n! / (n - k)!`: the ordered choices of `k` of `n`, as a float.
pub(crate) fn falling(n: usize, k: usize) -> f64 {
    (0..k).map(|i| (n - i) as f64).product()
}

/// The `k`-subsets of `0..n` in lexicographic order (none when `k > n`).
///
/// ```
/// use itertag_pipeline::search::Subsets;
///
/// let all: Vec<Vec<usize>> = Subsets::new(4, 2).collect();
/// assert_eq!(all, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]);
/// assert_eq!(Subsets::new(2, 3).count(), 0);
/// ```
#[derive(Clone, Debug)]
pub struct Subsets {
    n: usize,
    next: Option<Vec<usize>>,
}

impl Subsets {
    /// The `k`-subsets of `0..n`.
    pub fn new(n: usize, k: usize) -> Self {
        Subsets {
            n,
            next: (k <= n).then(|| (0..k).collect()),
        }
    }
}

impl Iterator for Subsets {
    type Item = Vec<usize>;

    fn next(&mut self) -> Option<Vec<usize>> {
        let current = self.next.take()?;
        let (n, k) = (self.n, current.len());
        // The last index that can still move right, moved, and the ones
        // after it packed behind it.
        let mut idx = current.clone();
        if let Some(i) = (0..k).rev().find(|&i| idx[i] != i + n - k) {
            idx[i] += 1;
            for j in i + 1..k {
                idx[j] = idx[j - 1] + 1;
            }
            self.next = Some(idx);
        }
        Some(current)
    }
}

/// The ordered triples of distinct indices of `0..n` (`n (n-1) (n-2)`).
fn ordered_triples(n: usize) -> impl Iterator<Item = [usize; 3]> {
    (0..n).flat_map(move |a| {
        (0..n).flat_map(move |b| {
            (0..n)
                .filter(move |&d| a != b && b != d && a != d)
                .map(move |d| [a, b, d])
        })
    })
}

/// A verified hypothesis, how it was found, and whether IPPE's other pose
/// verified with the same ids (the pose is then ambiguous).
#[derive(Clone, Debug)]
struct Found {
    verified: Verified,
    method: Method,
    pose_ambiguous: bool,
}

/// Verified hypotheses so far and the most telling refusal.
#[derive(Default)]
struct Findings {
    found: Vec<Found>,
    best_refusal: Option<Refusal>,
    /// Poses verified (a count for the result).
    hypotheses: usize,
    /// Of them, those that reached the acceptance test.
    tested: usize,
    /// The frame's time budget ran out before the search was done.
    over_budget: bool,
    /// Hypotheses whose bound passed but which left a look-alike beside
    /// an unconfirmed mark ([`Refusal::LookAlike`]) or whose marks' sizes
    /// disagree with the pose ([`Refusal::SizesDisagree`]): each is a
    /// competitor no answer giving some candidate another id may be
    /// reported beside.
    look_alikes: Vec<Verified>,
}

impl Findings {
    /// Remembers a refusal: of those that reached the acceptance test, the
    /// smallest bound wins (the closest call on chance, or a look-alike's
    /// or size disagreement's), else the first.
    fn note(&mut self, r: Refusal) {
        if let Some(v) = tested_bound(&r) {
            if self
                .best_refusal
                .as_ref()
                .is_none_or(|b| tested_bound(b).is_none_or(|w| w > v))
            {
                self.best_refusal = Some(r);
            }
        } else if self.best_refusal.is_none() {
            self.best_refusal = Some(r);
        }
    }

    /// Counts `verdict` as tested when it reached the acceptance test, and
    /// keeps a look-alike's (or size disagreement's) hypothesis as a
    /// competitor.
    fn weigh(&mut self, verdict: &Result<Verified, (Refusal, Option<Box<Verified>>)>) {
        match verdict {
            Ok(_) => self.tested += 1,
            Err((r, v)) => {
                if tested_bound(r).is_some() {
                    self.tested += 1;
                }
                if let Some(v) = v {
                    self.look_alikes.push(Verified::clone(v));
                }
            }
        }
    }

    fn push(&mut self, verified: Verified, method: Method, pose_ambiguous: bool) {
        self.found.push(Found {
            verified,
            method,
            pose_ambiguous,
        });
    }
}

/// The bound of a refused hypothesis that reached the acceptance test (a
/// bound too large, a look-alike beside an unconfirmed mark, or
/// disagreeing sizes).
fn tested_bound(r: &Refusal) -> Option<f64> {
    match r {
        Refusal::Chance(v) | Refusal::LookAlike(v) | Refusal::SizesDisagree(v) => Some(*v),
        _ => None,
    }
}

/// What every step of the search reads.
struct Search<'a> {
    c: &'a Constellation,
    params: &'a VerifyParams,
    identifier: &'a Identifier,
    scored: &'a [ScoredCandidate],
    /// Kept candidates, best score first (ties: candidate order).
    kept: Vec<usize>,
    background: Background,
    /// When the frame's time budget ends.
    deadline: Option<Instant>,
}

/// Which of the network's assignments the identifier stage tries.
#[derive(Clone, Copy)]
enum Answers {
    /// The best assignment of each subset.
    Best,
    /// The runners-up (second to `k`-th best) of each subset.
    RunnersUp(usize),
}

/// Identification, pose and verification on scored candidates (see the
/// module docs). Past `deadline` the search stops and the frame is
/// `rejected` with reason [`TIME_BUDGET`].
pub fn identify(
    c: &Constellation,
    params: &VerifyParams,
    identifier: &Identifier,
    scored: &[ScoredCandidate],
    deadline: Option<Instant>,
) -> Outcome {
    identify_within(c, params, identifier, scored, None, deadline)
}

/// [`identify`] on the candidates of a frame searched only in `searched`
/// (disjoint windows: a tracked frame), when given: the acceptance test's
/// candidate densities are then over the area searched
/// ([`Background::within`]).
pub fn identify_within(
    c: &Constellation,
    params: &VerifyParams,
    identifier: &Identifier,
    scored: &[ScoredCandidate],
    searched: Option<&[Roi]>,
    deadline: Option<Instant>,
) -> Outcome {
    let mut outcome = Outcome::not_found();
    // Step 1: the kept candidates, best first.
    let mut kept: Vec<usize> = (0..scored.len()).filter(|&i| scored[i].kept).collect();
    kept.sort_by(|&a, &b| scored[b].score.total_cmp(&scored[a].score).then(a.cmp(&b)));
    if kept.len() < ANCHORS {
        outcome.reason = Some(format!(
            "{} candidates kept by the filter; a pose needs {MIN_CONFIRMED} ({ANCHORS} kept and the rest doubted for a P3P-search pose)",
            kept.len()
        ));
        return outcome;
    }
    let search = Search {
        c,
        params,
        identifier,
        scored,
        kept,
        background: match searched {
            Some(rois) => Background::within(c, scored, rois),
            None => Background::new(c, scored),
        },
        deadline,
    };
    let mut findings = Findings::default();
    // Step 2: the identifier on subsets of the best kept candidates.
    search.identifier_stage(&mut findings, &mut outcome);
    // Step 3: the P3P search, when the identifier found nothing.
    if findings.found.is_empty() && findings.look_alikes.is_empty() && !findings.over_budget {
        search.p3p_stage(&mut findings, &mut outcome);
    }
    // Step 4: the decision.
    search.decide(findings, outcome)
}

impl Search<'_> {
    /// [`crate::verify::verify`], also handing back the hypothesis a
    /// look-alike or disagreeing sizes refused (its bound passed: a
    /// competitor for the decision).
    fn check(
        &self,
        pose: &Isometry3<f64>,
        family: f64,
        seeds: &[usize],
    ) -> Result<Verified, (Refusal, Option<Box<Verified>>)> {
        let v = evidence(
            self.c,
            self.params,
            &self.background,
            self.scored,
            pose,
            family,
            seeds,
        )
        .map_err(|r| (r, None))?;
        judge(self.params, v)
    }

    /// Whether candidate `k` scores at least the filter's decision
    /// threshold (`gates.confident_score`; without one, no candidate is
    /// confident and the families have one level).
    fn confident(&self, k: usize) -> bool {
        self.params
            .gates
            .confident_score
            .is_some_and(|s| self.scored[k].score >= s)
    }

    /// [`score_level_families`] when the bundle records the filter's
    /// decision threshold; one level (`all` for every hypothesis) when it
    /// does not.
    fn families(&self, all: f64, confident: f64) -> (f64, f64) {
        if self.params.gates.confident_score.is_some() {
            score_level_families(all, confident)
        } else {
            (all, all)
        }
    }

    /// Whether every candidate of `set` is confident
    /// ([`Search::confident`]).
    fn all_confident(&self, set: &[usize]) -> bool {
        set.iter().all(|&k| self.confident(k))
    }

    /// Whether the frame's time budget has run out.
    fn over(&self) -> bool {
        self.deadline.is_some_and(|d| Instant::now() >= d)
    }

    /// Subsets of `N` and `N - 1` of the best `N + extra_candidates` kept
    /// candidates (at least [`MIN_CONFIRMED`]), and those the pool's
    /// confident candidates ([`Search::confident`]) alone give, of sizes
    /// not given yet; best summed score first (ties: the larger), at most
    /// `max_subsets`.
    ///
    /// The confident pool is what the pool was before the filter kept
    /// doubted candidates too: a part with 4 of its 6 marks in view and 3
    /// doubted candidates kept beside them gives subsets of 6 and 5 only,
    /// none of them its 4 marks (7 frames of the occluded bridging link of
    /// development seed 2 were lost so).
    fn candidate_sets(&self) -> Vec<Vec<usize>> {
        let n = self.c.markers.len();
        let pool = &self.kept[..self.kept.len().min(n + self.params.search.extra_candidates)];
        let mut sets: Vec<Vec<usize>> = Vec::new();
        for size in [n.min(pool.len()), (n - 1).min(pool.len() - 1)] {
            if size < MIN_CONFIRMED || sets.first().is_some_and(|s| s.len() == size) {
                continue;
            }
            sets.extend(
                Subsets::new(pool.len(), size).map(|idx| idx.iter().map(|&i| pool[i]).collect()),
            );
        }
        // The subsets the pool of confident candidates alone would give,
        // of the sizes not given yet.
        let confident: Vec<usize> = pool
            .iter()
            .copied()
            .filter(|&k| self.confident(k))
            .collect();
        let given: Vec<usize> = sets.iter().map(Vec::len).collect();
        let m = confident.len();
        for size in [n.min(m), (n - 1).min(m.saturating_sub(1))] {
            if size < MIN_CONFIRMED || given.contains(&size) {
                continue;
            }
            sets.extend(
                Subsets::new(m, size).map(|idx| idx.iter().map(|&i| confident[i]).collect()),
            );
        }
        let total = |set: &Vec<usize>| set.iter().map(|&k| self.scored[k].score).sum::<f64>();
        sets.sort_by(|a, b| total(b).total_cmp(&total(a)).then(b.len().cmp(&a.len())));
        sets.truncate(self.params.search.max_subsets);
        sets
    }

    /// The identifier stage: the network's best assignment of every
    /// subset; only when none verifies, the runners-up
    /// (`assignments_per_subset`; `T` already counts every assignment) of
    /// the best [`RUNNER_UP_SUBSETS`].
    fn identifier_stage(&self, findings: &mut Findings, outcome: &mut Outcome) {
        let sets = self.candidate_sets();
        if self.try_subsets(&sets, sets.len(), Answers::Best, findings, outcome) {
            return;
        }
        let ranked = self.params.search.assignments_per_subset.max(1);
        if findings.found.is_empty() && ranked >= 2 {
            self.try_subsets(
                &sets,
                RUNNER_UP_SUBSETS,
                Answers::RunnersUp(ranked),
                findings,
                outcome,
            );
        }
    }

    /// Verifies `answers` of the first `limit` of `sets`; `true` when the
    /// stage may stop early ([`Search::stops_early`]).
    fn try_subsets(
        &self,
        sets: &[Vec<usize>],
        limit: usize,
        answers: Answers,
        findings: &mut Findings,
        outcome: &mut Outcome,
    ) -> bool {
        let n = self.c.markers.len();
        // `T`: every subset the identifier is shown (drawn from the best
        // kept candidates, by score alone) times every assignment of ids
        // to it, over both subset sizes, against the stage's share; at
        // each score level (a subset of confident candidates is counted
        // among those: [`Search::families`]).
        let family_of = |confident_only: bool| {
            sets.iter()
                .filter(|s| !confident_only || self.all_confident(s))
                .map(|s| falling(n, s.len()))
                .sum::<f64>()
                / IDENTIFIER_SHARE
        };
        let (family_all, family_confident) = self.families(family_of(false), family_of(true));
        for set in sets.iter().take(limit) {
            let family = if self.all_confident(set) {
                family_confident
            } else {
                family_all
            };
            if self.over() {
                findings.over_budget = true;
                return true;
            }
            let t = Instant::now();
            let points: Vec<_> = set
                .iter()
                .map(|&k| self.scored[k].candidate.centre_px)
                .collect();
            let ids = match answers {
                Answers::Best => self.identifier.identify(&points).map(|a| vec![a]),
                Answers::RunnersUp(k) => self
                    .identifier
                    .identify_ranked(&points, k)
                    .map(|a| a.into_iter().skip(1).collect()),
            };
            outcome.identify_ms += ms(t.elapsed());
            let Ok(ids) = ids else { continue };
            for answer in ids {
                let t = Instant::now();
                self.verify_answer(set, &answer.ids, family, findings);
                outcome.pose_ms += ms(t.elapsed());
                if self.stops_early(&findings.found) {
                    return true;
                }
            }
        }
        false
    }

    /// Fits, verifies and records one identifier answer (`ids` for the
    /// candidates `set`): both IPPE poses when the fit has an alternative.
    fn verify_answer(&self, set: &[usize], ids: &[u32], family: f64, findings: &mut Findings) {
        let (c, params) = (self.c, self.params);
        let corr: Vec<Correspondence> = set
            .iter()
            .zip(ids)
            .filter_map(|(&k, id)| {
                let m = c.markers.iter().position(|m| m.id == *id)?;
                Some(Correspondence {
                    marker: m,
                    pixel: self.scored[k].candidate.centre_px,
                })
            })
            .collect();
        // An answer that an accepted hypothesis already contains adds
        // nothing: skip its (costly) verification.
        let known = findings.found.iter().any(|f| {
            set.iter()
                .zip(&corr)
                .all(|(&k, cc)| f.verified.pairs(k, cc.marker))
        });
        if known {
            return;
        }
        // An answer its own points do not fit (one spurious point, or ids
        // mixed up) is left to the subsets without that point.
        let fits = |e: &itertag_pose::PoseEstimate| {
            e.reprojection_rms_px <= params.gates.gather_factor * params.gates.min_radius_px
        };
        let Ok(est) = estimate(c, &corr, &PoseOptions::default())
            .map_err(|_| ())
            .and_then(|e| if fits(&e) { Ok(e) } else { Err(()) })
        else {
            return;
        };
        let mut poses = vec![est.object_to_camera];
        if let Some((alt, _)) = est.alternative {
            poses.push(alt);
        }
        let mut first: Option<Verified> = None;
        for (i, pose) in poses.iter().enumerate() {
            findings.hypotheses += 1;
            let verdict = self.check(pose, family, &[]);
            findings.weigh(&verdict);
            match verdict.map_err(|(r, _)| r) {
                Ok(v) => {
                    if i == 0 {
                        first = Some(v);
                    } else if let Some(f) = first.take() {
                        let same = same_ids(&f, &v);
                        // Both IPPE poses verify with the same ids: the pose
                        // is ambiguous when they stayed apart.
                        let apart = (f.object_to_camera.rotation.inverse()
                            * v.object_to_camera.rotation)
                            .angle()
                            > IPPE_APART_DEG.to_radians();
                        findings.push(f, Method::Identifier, same && apart);
                        if !same {
                            findings.push(v, Method::Identifier, false);
                        }
                    } else {
                        findings.push(v, Method::Identifier, false);
                    }
                }
                Err(r) => findings.note(r),
            }
        }
        if let Some(f) = first {
            findings.push(f, Method::Identifier, false);
        }
    }

    /// Whether the identifier stage may stop: some verified hypothesis
    /// explains every strong kept candidate (score >= [`STRONG_SCORE`]; one
    /// lying where it expects a mark it did not confirm, the refused
    /// fragment of a partly hidden mark, counts as explained: then no other
    /// subset can tell a different story with them), or confirms every
    /// expected marker but at most one (at least [`MIN_CONFIRMED`], of
    /// [`OVERWHELMING_MIN_EXPECTED`] or more expected) with a bound
    /// [`OVERWHELMING_FACTOR`] times the threshold.
    fn stops_early(&self, found: &[Found]) -> bool {
        let strong: Vec<usize> = self
            .kept
            .iter()
            .copied()
            .filter(|&k| self.scored[k].score >= STRONG_SCORE)
            .collect();
        let explains_strong = |v: &Verified| {
            strong.iter().all(|&k| {
                v.uses_candidate(k)
                    || self.at_unconfirmed_mark(v, &self.scored[k].candidate.centre_px)
            })
        };
        let overwhelming = |v: &Verified| {
            v.expected >= OVERWHELMING_MIN_EXPECTED
                && v.matches.len() >= MIN_CONFIRMED
                && v.matches.len() + 1 >= v.expected
                && v.nfa < OVERWHELMING_FACTOR * self.params.gates.max_false_alarms
        };
        found
            .iter()
            .any(|f| explains_strong(&f.verified) || overwhelming(&f.verified))
    }

    /// Whether `pixel` lies within the gathering radius of where `v`'s pose
    /// puts a mark it expects (facing the camera, on the image) but did not
    /// confirm.
    fn at_unconfirmed_mark(&self, v: &Verified, pixel: &Point2<f64>) -> bool {
        self.c
            .expected_marks(&v.object_to_camera)
            .iter()
            .filter(|e| !v.confirms_marker(e.marker))
            .any(|e| {
                e.visible_centre(self.c).is_some_and(|q| {
                    (q - pixel).norm() <= self.params.gates.gathering_radius(e.diameter_px)
                })
            })
    }

    /// The P3P search ([`p3p_search`]), its poses verified with the
    /// triple's candidates as seeds. A result must confirm
    /// `min_search_confirmations` markers, or leave at most
    /// `thin_max_unconfirmed` expected ones unconfirmed.
    fn p3p_stage(&self, findings: &mut Findings, outcome: &mut Outcome) {
        let (c, params) = (self.c, self.params);
        let n = c.markers.len();
        let t = Instant::now();
        let hypotheses = p3p_search(c, params, self.scored, &self.kept, self.deadline);
        outcome.identify_ms += ms(t.elapsed());
        let Some(hypotheses) = hypotheses else {
            findings.over_budget = true;
            return;
        };
        let t = Instant::now();
        // `T`: the triples of the candidates the search draws from times
        // the ordered marker triples, against the stage's share; at each
        // score level (confident seeds are counted among the confident
        // ones: [`Search::families`]).
        let pool = &self.kept[..self.kept.len().min(params.search.search_candidates)];
        let confident = pool.iter().filter(|&&k| self.confident(k)).count();
        let family_of = |drawn: usize| choose(drawn, 3) * falling(n, 3) / P3P_SHARE;
        let (family_all, family_confident) =
            self.families(family_of(pool.len()), family_of(confident));
        for (pose, seeds) in hypotheses {
            if self.over() {
                findings.over_budget = true;
                break;
            }
            let family = if self.all_confident(&seeds) {
                family_confident
            } else {
                family_all
            };
            findings.hypotheses += 1;
            let verdict = self.check(&pose, family, &seeds);
            findings.weigh(&verdict);
            let verdict = verdict.map_err(|(r, _)| r);
            match verdict {
                Ok(v)
                    if v.matches.len() >= params.gates.min_search_confirmations.min(n)
                        || v.expected <= v.matches.len() + params.gates.thin_max_unconfirmed =>
                {
                    findings.push(v, Method::P3pSearch, false);
                }
                Ok(v) => findings.note(Refusal::TooFewConfirmed(v.matches.len())),
                Err(r) => findings.note(r),
            }
        }
        outcome.pose_ms += ms(t.elapsed());
    }

    /// The decision on the verified hypotheses: none is a rejection (with
    /// the most telling refusal); the best (smallest bound) is reported
    /// unless another verified hypothesis gives some candidate a different
    /// id, or the uniqueness test finds a runner-up not
    /// [`UNIQUENESS_RATIO`] times weaker.
    fn decide(&self, findings: Findings, mut outcome: Outcome) -> Outcome {
        let params = self.params;
        let Findings {
            mut found,
            best_refusal,
            hypotheses,
            tested,
            over_budget,
            look_alikes,
        } = findings;
        outcome.hypotheses = hypotheses;
        outcome.tested = tested;
        let refused_bound = best_refusal.as_ref().and_then(tested_bound);
        outcome.best_bound = found
            .iter()
            .map(|f| f.verified.nfa)
            .chain(refused_bound)
            .min_by(f64::total_cmp);
        // A search cut short may have missed a competing identification.
        if over_budget {
            return outcome.rejected(TIME_BUDGET.into());
        }
        if found.is_empty() {
            let reason = self.refusal_reason(best_refusal.as_ref());
            return outcome.rejected(reason);
        }
        found.sort_by(|a, b| a.verified.nfa.total_cmp(&b.verified.nfa));
        let best = found[0].clone();
        outcome.weighed = found[1..]
            .iter()
            .map(|f| f.verified.object_to_camera)
            .collect();
        // A hypothesis refused only for a look-alike beside an unconfirmed
        // mark, or for disagreeing sizes, passed its bound: a competitor
        // like any verified one.
        if let Some(other) = look_alikes.iter().find(|v| conflicts(&best.verified, v)) {
            outcome.runner_up_bound = Some(other.nfa);
            let why = if other.look_alike {
                "leaves a mark-like spot beside a mark it expects (a look-alike part or a moved mark in view)"
            } else {
                "has a mark far larger than its pose predicts beside the others (a layout that only resembles the part's)"
            };
            let reason = format!(
                "ambiguous: another identification (false-alarm bound {:.1e}) passes the test but {why}",
                other.nfa
            );
            return outcome.rejected(reason);
        }
        if let Some(other) = found[1..]
            .iter()
            .find(|f| conflicts(&best.verified, &f.verified))
        {
            outcome.runner_up_bound = Some(other.verified.nfa);
            let reason = format!(
                "ambiguous: two different identifications verify (false-alarm bounds {:.1e} and {:.1e})",
                best.verified.nfa, other.verified.nfa
            );
            return outcome.rejected(reason);
        }
        // Uniqueness: the best runner-up that gives the same candidates
        // other ids (any pose inside the working range) must be far weaker.
        let t = Instant::now();
        let runner_up = if params.gates.uniqueness_test {
            let (runner_up, poses) = runner_up(
                self.c,
                params,
                &self.background,
                self.scored,
                &best.verified,
                self.deadline,
            );
            outcome.weighed.extend(poses);
            runner_up
        } else {
            None
        };
        outcome.pose_ms += ms(t.elapsed());
        if self.over() {
            // The uniqueness test may have been cut short.
            return outcome.rejected(TIME_BUDGET.into());
        }
        outcome.runner_up_bound = runner_up.as_ref().map(|v| v.nfa);
        if let Some(other) = runner_up.filter(|v| !unique(params, &best.verified, v)) {
            let reason = format!(
                "ambiguous: another assignment of ids is confirmed nearly as well (false-alarm bounds {:.1e} and {:.1e}; the runner-up must be {:.0e} times weaker)",
                best.verified.nfa, other.nfa, UNIQUENESS_RATIO
            );
            return outcome.rejected(reason);
        }
        outcome.status = Status::Identified;
        outcome.verified = Some(best.verified);
        outcome.method = Some(best.method);
        outcome.pose_ambiguous = best.pose_ambiguous;
        outcome
    }

    /// Why nothing verified, from the most telling refusal.
    fn refusal_reason(&self, refusal: Option<&Refusal>) -> String {
        let params = self.params;
        match refusal {
            Some(Refusal::Chance(v)) => format!(
                "no hypothesis verified: the best agreement could be chance (false-alarm bound {v:.2e} >= {:.0e})",
                params.gates.max_false_alarms
            ),
            Some(Refusal::TooFewConfirmed(k)) => {
                let search = params
                    .gates
                    .min_search_confirmations
                    .min(self.c.markers.len());
                if search > MIN_CONFIRMED {
                    format!(
                        "no hypothesis verified: at most {k} markers confirmed, {MIN_CONFIRMED} needed ({search} for a P3P-search pose)"
                    )
                } else {
                    format!(
                        "no hypothesis verified: at most {k} markers confirmed, {MIN_CONFIRMED} needed"
                    )
                }
            }
            Some(Refusal::OutOfRange) => {
                "no hypothesis verified: poses outside the working range".into()
            }
            Some(Refusal::Pose(e)) => format!("no hypothesis verified: {e}"),
            Some(Refusal::Inconsistent) => {
                "no hypothesis verified: the confirmed marks fit the pose too loosely".into()
            }
            Some(Refusal::LookAlike(_)) => {
                "no hypothesis verified: a mark-like spot lies beside a mark the pose expects but nothing confirms (a moved mark, or another part's)".into()
            }
            Some(Refusal::SizesDisagree(_)) => {
                "no hypothesis verified: a confirmed mark is far larger than the pose predicts beside the others (a layout that only resembles the part's)".into()
            }
            None => "no hypothesis could be formed".into(),
        }
    }
}

/// A P3P-search pose and how well the candidates agree with it.
struct SearchPose {
    /// Expected markers on a kept candidate, the three seeds included.
    kept_hits: usize,
    /// Other expected markers on any candidate.
    hits: usize,
    /// Summed distance of those candidates from their predictions, pixels.
    err: f64,
    pose: Isometry3<f64>,
    /// The three seed candidates.
    seeds: [usize; 3],
}

/// Every candidate's centre and whether it was kept, by `x` (so that a
/// prediction looks only at the strip within its reach).
struct Strip {
    points: Vec<(Point2<f64>, bool)>,
}

impl Strip {
    fn new(scored: &[ScoredCandidate]) -> Self {
        let mut points: Vec<(Point2<f64>, bool)> = scored
            .iter()
            .map(|s| (s.candidate.centre_px, s.kept))
            .collect();
        points.sort_by(|a, b| a.0.x.total_cmp(&b.0.x));
        Strip { points }
    }

    /// The nearest kept candidate within `r` of `q`, else the nearest
    /// doubted one: `(distance, kept)`, `None` when none is in reach.
    fn nearest(&self, q: &Point2<f64>, r: f64) -> Option<(f64, bool)> {
        let mut near = (f64::INFINITY, false);
        let from = self.points.partition_point(|p| p.0.x < q.x - r);
        for &(k, is_kept) in self.points[from..].iter().take_while(|p| p.0.x <= q.x + r) {
            let dd = (k - q).norm();
            let better = (is_kept && !near.1) || (is_kept == near.1 && dd < near.0);
            if dd <= r && better {
                near = (dd, is_kept);
            }
        }
        near.0.is_finite().then_some(near)
    }
}

/// How the candidates agree with a P3P pose on the seed `triple`: the seed
/// marks sit on their own (kept) candidates; every other facing marker
/// counts a hit on the nearest candidate within its gathering radius
/// (a kept one first). `None` without any hit.
fn score_search_pose(
    c: &Constellation,
    params: &VerifyParams,
    strip: &Strip,
    triple: &[usize; 3],
    pose: &Isometry3<f64>,
    seeds: [usize; 3],
) -> Option<SearchPose> {
    let (mut kept_hits, mut hits) = (0usize, 0usize);
    let mut err = 0.0;
    for m in 0..c.markers.len() {
        if triple.contains(&m) {
            kept_hits += 1;
            continue;
        }
        let e = c.expected_mark(pose, m);
        let Some(q) = e.facing_centre() else { continue };
        if let Some((dd, is_kept)) = strip.nearest(&q, params.gates.gathering_radius(e.diameter_px))
        {
            hits += 1;
            kept_hits += usize::from(is_kept);
            err += dd;
        }
    }
    (hits >= 1).then_some(SearchPose {
        kept_hits,
        hits,
        err,
        pose: *pose,
        seeds,
    })
}

/// P3P hypotheses from triples of the best kept candidates: every triple
/// of the best `search_candidates` against every ordered triple of markers
/// (physical poses only: the three marks in front of and facing the
/// camera), scored by [`score_search_pose`]; the best [`SEARCH_POSES`] by
/// how many expected markers land on kept candidates (then on any), then
/// the best by how many land on any candidate plus how many on kept ones,
/// each with its three seed candidates.
fn p3p_search(
    c: &Constellation,
    params: &VerifyParams,
    scored: &[ScoredCandidate],
    kept: &[usize],
    deadline: Option<Instant>,
) -> Option<Vec<(Isometry3<f64>, [usize; 3])>> {
    let cam = &c.camera;
    let n = c.markers.len();
    let pool = &kept[..kept.len().min(params.search.search_candidates)];
    let strip = Strip::new(scored);
    let models: Vec<Point3<f64>> = c.markers.iter().map(|m| m.position_mm).collect();
    let mut poses: Vec<SearchPose> = Vec::new();
    for t in Subsets::new(pool.len(), 3) {
        if deadline.is_some_and(|d| Instant::now() >= d) {
            return None;
        }
        let seeds = [pool[t[0]], pool[t[1]], pool[t[2]]];
        // Rays through the three candidates (distortion removed once).
        let rays = seeds.map(|k| cam.ray(&scored[k].candidate.centre_px));
        for triple in ordered_triples(n) {
            let [a, b, d] = triple;
            for pose in grunert(&[models[a], models[b], models[d]], &rays) {
                if !triple.iter().all(|&m| c.expected_mark(&pose, m).facing) {
                    continue;
                }
                poses.extend(score_search_pose(c, params, &strip, &triple, &pose, seeds));
            }
        }
    }
    Some(choose_search_poses(poses))
}

/// The best [`SEARCH_POSES`] by kept hits, then the best by all hits (on
/// any candidate, kept ones counted twice): a part whose marks the filter
/// mostly doubted, beside kept clutter, lands few kept hits but many
/// doubted ones. `T` counts every pose the search can form, so verifying
/// more of them costs time, not safety.
fn choose_search_poses(poses: Vec<SearchPose>) -> Vec<(Isometry3<f64>, [usize; 3])> {
    let mut order: Vec<usize> = (0..poses.len()).collect();
    order.sort_by(|&a, &b| {
        let (a, b) = (&poses[a], &poses[b]);
        b.kept_hits
            .cmp(&a.kept_hits)
            .then(b.hits.cmp(&a.hits))
            .then(a.err.total_cmp(&b.err))
    });
    let mut chosen: Vec<usize> = order.iter().copied().take(SEARCH_POSES).collect();
    order.sort_by(|&a, &b| {
        let (a, b) = (&poses[a], &poses[b]);
        (b.hits + b.kept_hits)
            .cmp(&(a.hits + a.kept_hits))
            .then(a.err.total_cmp(&b.err))
    });
    for &i in order.iter().take(SEARCH_POSES) {
        if !chosen.contains(&i) {
            chosen.push(i);
        }
    }
    chosen
        .into_iter()
        .map(|i| (poses[i].pose, poses[i].seeds))
        .collect()
}

/// Whether `best` is unique against `runner_up` (a hypothesis giving some
/// candidate another id): the runner-up would not itself be accepted, and
/// its bound is at least [`UNIQUENESS_RATIO`] times the best's, both
/// counted against the best's family of hypotheses.
fn unique(params: &VerifyParams, best: &Verified, runner_up: &Verified) -> bool {
    runner_up.nfa >= params.gates.max_false_alarms && runner_up.nfa >= UNIQUENESS_RATIO * best.nfa
}

/// How a runner-up pose explains `best`'s confirmed candidates: how many
/// of them lie within the gathering radius of some facing mark's
/// prediction, their summed distance, and whether each such nearest mark
/// is the one `best` gave it. `None` when every candidate keeps its id.
fn runner_up_hits(
    c: &Constellation,
    params: &VerifyParams,
    scored: &[ScoredCandidate],
    best: &Verified,
    pose: &Isometry3<f64>,
) -> Option<(usize, f64)> {
    let marks = c.expected_marks(pose);
    let (mut hits, mut err) = (0usize, 0.0);
    let mut same = true;
    for x in &best.matches {
        let p = scored[x.candidate].candidate.centre_px;
        let nearest = marks
            .iter()
            .filter_map(|e| {
                let q = e.facing_centre()?;
                let d = (q - p).norm();
                (d <= params.gates.gathering_radius(e.diameter_px)).then_some((e.marker, d))
            })
            .min_by(|x, y| x.1.total_cmp(&y.1));
        if let Some((m, d)) = nearest {
            hits += 1;
            err += d;
            same &= m == x.marker;
        } else {
            same = false;
        }
    }
    (!same).then_some((hits, err))
}

/// The strongest hypothesis that explains `best`'s confirmed candidates
/// with other ids: every ordered marker triple on the three confirmed
/// candidates spanning the widest triangle, each P3P pose (physical and
/// inside the working range) ranked by how many of the other confirmed
/// candidates it puts a mark on ([`runner_up_hits`], at least
/// [`MIN_CONFIRMED`]), the best [`RUNNER_UP_POSES`] taken through every
/// verification step but the acceptance threshold, with `best`'s family.
/// A symmetric layout's twin, or any near-twin, is found this way whatever
/// the search that found `best`. Also returns the poses taken through the
/// verification.
fn runner_up(
    c: &Constellation,
    params: &VerifyParams,
    background: &Background,
    scored: &[ScoredCandidate],
    best: &Verified,
    deadline: Option<Instant>,
) -> (Option<Verified>, Vec<Isometry3<f64>>) {
    let cam = &c.camera;
    let points: Vec<Point2<f64>> = best
        .matches
        .iter()
        .map(|x| scored[x.candidate].candidate.centre_px)
        .collect();
    let Some([i0, i1, i2]) = widest_triple(&points) else {
        return (None, Vec::new());
    };
    let seeds = [i0, i1, i2].map(|i| best.matches[i].candidate);
    let rays = seeds.map(|k| cam.ray(&scored[k].candidate.centre_px));
    let models: Vec<Point3<f64>> = c.markers.iter().map(|m| m.position_mm).collect();
    let mut ranked: Vec<(usize, f64, Isometry3<f64>)> = Vec::new();
    for [a, b, d] in ordered_triples(c.markers.len()) {
        if deadline.is_some_and(|t| Instant::now() >= t) {
            break;
        }
        for pose in grunert(&[models[a], models[b], models[d]], &rays) {
            if !c.working_range.admits(&pose) {
                continue;
            }
            match runner_up_hits(c, params, scored, best, &pose) {
                Some((hits, err)) if hits >= MIN_CONFIRMED => ranked.push((hits, err, pose)),
                _ => {}
            }
        }
    }
    ranked.sort_by(|x, y| y.0.cmp(&x.0).then(x.1.total_cmp(&y.1)));
    ranked.truncate(RUNNER_UP_POSES);
    let strongest = ranked
        .iter()
        .filter_map(|(_, _, pose)| {
            evidence(c, params, background, scored, pose, best.family, &seeds).ok()
        })
        .filter(|v| conflicts(best, v))
        .min_by(|x, y| x.nfa.total_cmp(&y.nfa));
    (
        strongest,
        ranked.into_iter().map(|(_, _, pose)| pose).collect(),
    )
}

/// The three of `points` spanning the widest triangle (indices); `None`
/// for fewer than three.
fn widest_triple(points: &[Point2<f64>]) -> Option<[usize; 3]> {
    let mut best: Option<([usize; 3], f64)> = None;
    for t in Subsets::new(points.len(), 3) {
        let [i, j, k] = [t[0], t[1], t[2]];
        let area = (points[j] - points[i]).perp(&(points[k] - points[i])).abs();
        if best.is_none_or(|b| area > b.1) {
            best = Some(([i, j, k], area));
        }
    }
    best.map(|b| b.0)
}

/// Whether two verified hypotheses give the same ids to the same candidates.
fn same_ids(a: &Verified, b: &Verified) -> bool {
    let pairs = |v: &Verified| {
        let mut x: Vec<(usize, usize)> =
            v.matches.iter().map(|x| (x.candidate, x.marker)).collect();
        x.sort_unstable();
        x
    };
    pairs(a) == pairs(b)
}

/// Whether two verified hypotheses disagree on some candidate's id or some
/// id's candidate.
fn conflicts(a: &Verified, b: &Verified) -> bool {
    a.matches.iter().any(|x| {
        b.matches.iter().any(|y| {
            (x.candidate == y.candidate && x.marker != y.marker)
                || (x.marker == y.marker && x.candidate != y.candidate)
        })
    })
}

/// A duration in milliseconds.
pub(crate) fn ms(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::verify::verify;
    use serde::Deserialize;
    use std::path::Path;

    #[test]
    fn score_levels_cost_nothing_without_doubted_candidates_and_keep_the_union_bound() {
        // Every candidate confident: one level, the family of them all.
        assert_eq!(score_level_families(360.0, 360.0), (360.0, 360.0));
        // No confident hypothesis: the others' family doubles at most.
        assert_eq!(score_level_families(5040.0, 0.0), (10080.0, 0.0));
        for (all, strong) in [(5600.0, 400.0), (48.0, 24.0), (1e6, 1.0)] {
            let (weak_t, strong_t) = score_level_families(all, strong);
            // A confident hypothesis is counted among far fewer.
            assert!(strong_t < weak_t);
            // Each level's hypotheses pass t at most t / T each: the
            // expected false alarms over both levels stay at most t.
            let spent = strong / strong_t + (all - strong) / weak_t;
            assert!((spent - 1.0).abs() < 1e-12, "{spent}");
        }
    }

    #[derive(Deserialize)]
    struct Mark {
        id: u32,
        visible: bool,
        x: f64,
        y: f64,
    }

    #[derive(Deserialize)]
    struct Fixture {
        markers: Vec<Mark>,
        candidates: Vec<ScoredCandidate>,
    }

    /// Occluded pipe flange image 262 (fixture): all 8 marks are
    /// candidates (centred to 0.13 px), but the filter kept only 3 of them,
    /// beside 3 kept clutter candidates; the right pose (3 kept and 5
    /// doubted hits) ranks below poses with one kept clutter hit. The
    /// search must still offer it, and only through its second ranking
    /// (by all hits): none of the poses first by kept hits verifies.
    #[test]
    fn the_search_offers_a_pose_the_filter_mostly_doubted() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let c = Constellation::load(root.join("../../configs/pipe_flange.json")).expect("config");
        let text =
            std::fs::read_to_string(root.join("tests/fixtures/pipe_flange_occluded_000262.json"))
                .expect("fixture");
        let f: Fixture = serde_json::from_str(&text).expect("fixture json");
        let params = {
            let mut p = VerifyParams::default();
            // `f` of a pipe-flange bundle, as `itertag train` measures it.
            p.gates.null_admissible_rate = Some(crate::verify::null_admissible_rate(
                &c,
                crate::bundle::NULL_TRIALS,
                1,
            ));
            p
        };
        let scored = &f.candidates;
        let mut kept: Vec<usize> = (0..scored.len()).filter(|&i| scored[i].kept).collect();
        kept.sort_by(|&a, &b| scored[b].score.total_cmp(&scored[a].score).then(a.cmp(&b)));
        assert_eq!(kept.len(), 6, "the fixture keeps six candidates");
        let hypotheses = p3p_search(&c, &params, scored, &kept, None).expect("no deadline");
        let background = Background::new(&c, scored);
        let family = choose(kept.len().min(params.search.search_candidates), 3) * falling(8, 3);
        let verified: Vec<Option<Verified>> = hypotheses
            .iter()
            .map(|(pose, seeds)| {
                verify(&c, &params, &background, scored, pose, family, seeds)
                    .ok()
                    .filter(|v| v.matches.len() >= params.gates.min_search_confirmations)
            })
            .collect();
        assert!(
            verified[..SEARCH_POSES.min(verified.len())]
                .iter()
                .all(Option::is_none),
            "a pose first by kept hits verifies: the fixture no longer needs the second ranking"
        );
        let v = verified
            .iter()
            .flatten()
            .next()
            .expect("a pose from the second ranking verifies");
        assert_eq!(v.matches.len(), 8);
        for &crate::verify::Match {
            candidate: k,
            marker: m,
            ..
        } in &v.matches
        {
            let truth = f
                .markers
                .iter()
                .find(|t| t.id == c.markers[m].id)
                .expect("label");
            let p = scored[k].candidate.centre_px;
            assert!(truth.visible && (p.x - truth.x).hypot(p.y - truth.y) < 1.0);
        }
    }
}
