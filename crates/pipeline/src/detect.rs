//! One call per image: decode -> candidates -> filter -> identify -> pose
//! -> verify.
//!
//! Hypotheses, cheapest first, each checked by [`crate::verify`]:
//!
//! 1. **The identifier.** The best-scored kept candidates (as many as the
//!    constellation has marks) are identified by the network and the exact
//!    assignment; the pose from them (and, for coplanar marks, IPPE's second
//!    pose) is verified. Subsets of `N` and of `N - 1` candidates (at least
//!    4) among the best `N + extra_candidates` kept ones are tried, best
//!    summed score first, at most `max_subsets` (so a spurious point can be
//!    dropped and a missing mark tolerated). When no subset's best
//!    assignment verifies, the network's runners-up (Murty's k-best
//!    assignments, `assignments_per_subset` in all) are tried for the best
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

use std::path::Path;
use std::time::Instant;

use nalgebra::{Isometry3, Point3};

use itertag_candidates::{CandidateDetector, read_image};
use itertag_core::pose::rvec_tvec;
use itertag_core::{Constellation, GrayImage, GrayView, ScoredCandidate};
use itertag_pose::native_p3p::grunert;
use itertag_pose::{Correspondence, PoseOptions, estimate};

use crate::bundle::ModelBundle;
use crate::result::{DetectionResult, IdentifiedMarker, PoseResult, Status, Timing};
use crate::verify::{Background, Refusal, Verified, VerifyParams, verify};

/// Subsets (best summed score first) whose runner-up assignments are tried
/// when no subset's best assignment verified.
const RUNNER_UP_SUBSETS: usize = 10;

/// P3P-search poses verified per ranking (by kept hits; by all hits).
const SEARCH_POSES: usize = 6;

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

/// A loaded model, ready to detect. Immutable: one `Pipeline` can serve
/// many threads at once (it is `Sync`).
#[derive(Debug)]
pub struct Pipeline {
    bundle: ModelBundle,
    detector: CandidateDetector,
}

/// The identification outcome for a set of scored candidates.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// `Identified`, `Rejected` or `NotFound`.
    pub status: Status,
    /// The accepted hypothesis, when identified.
    pub verified: Option<Verified>,
    /// How it was found.
    pub method: Option<&'static str>,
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
    /// The smallest false-alarm bound of any hypothesis that reached the
    /// acceptance test, accepted or not (for calibrating the bound on
    /// null data).
    pub best_bound: Option<f64>,
    /// The bound of the strongest hypothesis giving the reported (or
    /// best) candidates other ids, when one was found.
    pub runner_up_bound: Option<f64>,
}

fn choose(n: usize, k: usize) -> f64 {
    (1..=k).map(|i| (n + 1 - i) as f64 / i as f64).product()
}

fn falling(n: usize, k: usize) -> f64 {
    (0..k).map(|i| (n - i) as f64).product()
}

/// All `k`-subsets of `0..n` in lexicographic order.
fn subsets(n: usize, k: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    let mut idx: Vec<usize> = (0..k).collect();
    if k > n {
        return out;
    }
    loop {
        out.push(idx.clone());
        let mut i = k;
        loop {
            if i == 0 {
                return out;
            }
            i -= 1;
            if idx[i] != i + n - k {
                break;
            }
        }
        idx[i] += 1;
        for j in i + 1..k {
            idx[j] = idx[j - 1] + 1;
        }
    }
}

impl Pipeline {
    /// Prepares a pipeline from a loaded bundle.
    pub fn new(bundle: ModelBundle) -> Self {
        let detector = CandidateDetector::new(&bundle.constellation, bundle.candidates);
        Pipeline { bundle, detector }
    }

    /// The bundle in use.
    pub fn bundle(&self) -> &ModelBundle {
        &self.bundle
    }

    /// Candidates and filter scores of an image, with their times (ms).
    ///
    /// Outside [`parallel::map`](crate::parallel::map)'s workers the MSER
    /// bands of the frame run on all cores (lower latency for one camera);
    /// inside them on the worker's thread only (frames already fill the
    /// cores). The result is the same either way.
    pub fn score<'a>(
        &self,
        image: impl Into<GrayView<'a>>,
    ) -> Result<(Vec<ScoredCandidate>, f64, f64), String> {
        let image = image.into();
        let t0 = Instant::now();
        let threads = if crate::parallel::in_worker() { 1 } else { 0 };
        let candidates = self
            .detector
            .detect_threads(image, threads)
            .map_err(|e| e.to_string())?;
        let t1 = Instant::now();
        let scored = self
            .bundle
            .filter
            .score(candidates)
            .map_err(|e| format!("filter: {e}"))?;
        let t2 = Instant::now();
        Ok((scored, ms(t1 - t0), ms(t2 - t1)))
    }

    /// Runs the whole pipeline on an image file; never fails: a bad file
    /// gives status `error`. `name` is what the result's `file` says.
    pub fn detect_file(&self, path: &Path, name: &str) -> DetectionResult {
        self.detect_file_annotated(path, name, None)
    }

    /// As [`Pipeline::detect_file`], also writing an annotated PNG to
    /// `annotate` (see [`crate::annotate`]); a failure to annotate is
    /// printed as a warning and does not change the result.
    pub fn detect_file_annotated(
        &self,
        path: &Path,
        name: &str,
        annotate: Option<&Path>,
    ) -> DetectionResult {
        let (result, scored, image) = self.decode_and_run(path, name);
        if let (Some(out), Some(image)) = (annotate, image) {
            let marks: Vec<(f64, f64, bool)> = scored
                .iter()
                .map(|s| (s.candidate.centre_px.x, s.candidate.centre_px.y, s.kept))
                .collect();
            if let Err(e) = crate::annotate::write_detection(
                out,
                &image,
                &self.bundle.constellation,
                &result,
                &marks,
            ) {
                eprintln!(
                    "warning: {}: cannot write annotated image: {e}",
                    out.display()
                );
            }
        }
        result
    }

    /// As [`Pipeline::detect_file`], also returning the scored candidates
    /// (empty on error), for evaluation.
    pub fn detect_file_scored(
        &self,
        path: &Path,
        name: &str,
    ) -> (DetectionResult, Vec<ScoredCandidate>) {
        let (result, scored, _) = self.decode_and_run(path, name);
        (result, scored)
    }

    /// Decodes a file and runs the pipeline, with the decoding time in the
    /// result; the image is returned when it could be decoded.
    fn decode_and_run(
        &self,
        path: &Path,
        name: &str,
    ) -> (DetectionResult, Vec<ScoredCandidate>, Option<GrayImage>) {
        let t0 = Instant::now();
        let image = match read_image(path) {
            Ok(image) => image,
            Err(e) => {
                let decode = ms(t0.elapsed());
                let timing = Timing {
                    decode,
                    total: decode,
                    ..Timing::default()
                };
                return (
                    DetectionResult::error(name, e.to_string(), timing),
                    Vec::new(),
                    None,
                );
            }
        };
        let decode = ms(t0.elapsed());
        let (mut result, scored) = self.run_image(image.view(), name);
        result.timing_ms.decode = decode;
        result.timing_ms.total += decode;
        (result, scored, Some(image))
    }

    /// Runs the pipeline on a decoded image: an owned [`GrayImage`] or a
    /// strided [`GrayView`] of a buffer the caller holds (read in place).
    pub fn detect_image<'a>(&self, image: impl Into<GrayView<'a>>, name: &str) -> DetectionResult {
        self.run_image(image.into(), name).0
    }

    fn run_image(
        &self,
        image: GrayView<'_>,
        name: &str,
    ) -> (DetectionResult, Vec<ScoredCandidate>) {
        let t0 = Instant::now();
        let cam = &self.bundle.constellation.camera;
        if image.width() != cam.width as usize || image.height() != cam.height as usize {
            let timing = Timing {
                total: ms(t0.elapsed()),
                ..Timing::default()
            };
            let message = format!(
                "image is {}x{} but the model's camera is {}x{}: use the camera the model was made for (no rescaling: it would change the intrinsics)",
                image.width(),
                image.height(),
                cam.width,
                cam.height
            );
            return (DetectionResult::error(name, message, timing), Vec::new());
        }
        let (scored, t_cand, t_filter) = match self.score(image) {
            Ok(s) => s,
            Err(e) => {
                let timing = Timing {
                    total: ms(t0.elapsed()),
                    ..Timing::default()
                };
                return (DetectionResult::error(name, e, timing), Vec::new());
            }
        };
        let outcome = self.identify(&scored);
        let mut result = self.result(name, &scored, &outcome);
        result.timing_ms = Timing {
            decode: 0.0,
            candidates: t_cand,
            filter: t_filter,
            identify: outcome.identify_ms,
            pose: outcome.pose_ms,
            total: ms(t0.elapsed()),
        };
        (result, scored)
    }

    /// The detection result object for an outcome (timings left at zero).
    pub fn result(
        &self,
        name: &str,
        scored: &[ScoredCandidate],
        outcome: &Outcome,
    ) -> DetectionResult {
        let c = &self.bundle.constellation;
        let (markers, pose) = match (&outcome.status, &outcome.verified) {
            (Status::Identified, Some(v)) => {
                let mut markers: Vec<IdentifiedMarker> = v
                    .matches
                    .iter()
                    .map(|&(k, m)| IdentifiedMarker {
                        id: c.markers[m].id,
                        x: scored[k].candidate.centre_px.x,
                        y: scored[k].candidate.centre_px.y,
                        score: scored[k].score.clamp(0.0, 1.0),
                    })
                    .collect();
                markers.sort_by_key(|m| m.id);
                let (rvec, tvec) = rvec_tvec(&v.object_to_camera);
                (
                    markers,
                    Some(PoseResult {
                        rvec,
                        tvec,
                        reprojection_rms_px: v.reprojection_rms_px,
                    }),
                )
            }
            _ => (Vec::new(), None),
        };
        let identified = outcome.status == Status::Identified;
        DetectionResult {
            file: name.to_string(),
            status: outcome.status,
            error: None,
            markers,
            pose,
            candidates: scored.len(),
            kept: scored.iter().filter(|s| s.kept).count(),
            timing_ms: Timing::default(),
            false_alarm_bound: outcome
                .verified
                .as_ref()
                .filter(|_| identified)
                .map(|v| v.nfa),
            best_false_alarm_bound: outcome.best_bound,
            runner_up_false_alarm_bound: outcome.runner_up_bound,
            method: outcome.method.filter(|_| identified),
            pose_ambiguous: identified.then_some(outcome.pose_ambiguous),
            reason: outcome.reason.clone(),
            hypotheses: Some(outcome.hypotheses),
        }
    }

    /// Identification, pose and verification on scored candidates.
    pub fn identify(&self, scored: &[ScoredCandidate]) -> Outcome {
        let c = &self.bundle.constellation;
        let params = &self.bundle.verification;
        let n = c.markers.len();
        let mut kept: Vec<usize> = (0..scored.len()).filter(|&i| scored[i].kept).collect();
        kept.sort_by(|&a, &b| scored[b].score.total_cmp(&scored[a].score).then(a.cmp(&b)));
        let mut outcome = Outcome {
            status: Status::NotFound,
            verified: None,
            method: None,
            pose_ambiguous: false,
            reason: None,
            identify_ms: 0.0,
            pose_ms: 0.0,
            hypotheses: 0,
            best_bound: None,
            runner_up_bound: None,
        };
        if kept.len() < 3 {
            outcome.reason = Some(format!(
                "{} candidates kept by the filter; a pose needs 4 (3 kept and the rest doubted for a P3P-search pose)",
                kept.len()
            ));
            return outcome;
        }
        let background = Background::new(c, scored);
        let mut findings = Findings::default();

        // 1. The identifier on subsets of the best kept candidates.
        let pool = &kept[..kept.len().min(n + params.extra_candidates)];
        // Subsets of N and N - 1 candidates (at least 4), best summed score
        // first, at most `max_subsets` of them.
        let mut sets: Vec<Vec<usize>> = Vec::new();
        for size in [n.min(pool.len()), (n - 1).min(pool.len() - 1)] {
            if size < 4 || sets.first().is_some_and(|s| s.len() == size) {
                continue;
            }
            for idx in subsets(pool.len(), size) {
                sets.push(idx.iter().map(|&i| pool[i]).collect());
            }
        }
        let total = |set: &Vec<usize>| set.iter().map(|&k| scored[k].score).sum::<f64>();
        sets.sort_by(|a, b| total(b).total_cmp(&total(a)).then(b.len().cmp(&a.len())));
        sets.truncate(params.max_subsets);
        // Pass 0 tries the network's best assignment of every subset; only
        // when none verifies, pass 1 tries the runners-up
        // (`assignments_per_subset`; `T` already counts every assignment).
        let ranked = params.assignments_per_subset.max(1);
        'search: for pass in 0..2 {
            if pass == 1 && (!findings.found.is_empty() || ranked < 2) {
                break;
            }
            // The runners-up only for the best-scored subsets: they cost a
            // pose fit each, and the gain is in the subsets most likely to
            // be marks.
            let limit = if pass == 0 {
                sets.len()
            } else {
                RUNNER_UP_SUBSETS
            };
            for set in sets.iter().take(limit) {
                let t = Instant::now();
                let points: Vec<_> = set.iter().map(|&k| scored[k].candidate.centre_px).collect();
                let answers = if pass == 0 {
                    self.bundle.identifier.identify(&points).map(|a| vec![a])
                } else {
                    self.bundle
                        .identifier
                        .identify_ranked(&points, ranked)
                        .map(|a| a.into_iter().skip(1).collect())
                };
                outcome.identify_ms += ms(t.elapsed());
                let Ok(answers) = answers else { continue };
                for answer in answers {
                    let t = Instant::now();
                    // `T`: the subsets of this size the identifier is
                    // shown (drawn from the best kept candidates, by score
                    // alone) times every assignment of ids to them.
                    let shown = sets.iter().filter(|s| s.len() == set.len()).count();
                    let family = shown as f64 * falling(n, set.len());
                    self.verify_answer(
                        scored,
                        &background,
                        set,
                        &answer.ids,
                        family,
                        &mut findings,
                    );
                    outcome.pose_ms += ms(t.elapsed());
                    if stops_early(c, params, scored, &kept, &findings.found) {
                        break 'search;
                    }
                }
            }
        }

        // 2. P3P search.
        if findings.found.is_empty() {
            let t = Instant::now();
            let hypotheses = p3p_search(c, params, scored, &kept);
            outcome.identify_ms += ms(t.elapsed());
            let t = Instant::now();
            // `T`: the triples of the candidates the search draws from
            // times the ordered marker triples.
            let drawn = kept.len().min(params.search_candidates);
            let family = choose(drawn, 3) * falling(n, 3);
            for (pose, seeds) in hypotheses {
                findings.hypotheses += 1;
                match verify(c, params, &background, scored, &pose, family, &seeds) {
                    Ok(v)
                        if v.matches.len() >= params.min_search_confirmations.min(n)
                            || v.expected <= v.matches.len() + params.thin_max_unconfirmed =>
                    {
                        findings.found.push((v, "p3p_search", false));
                    }
                    Ok(v) => findings.note(Refusal::TooFewConfirmed(v.matches.len())),
                    Err(r) => findings.note(r),
                }
            }
            outcome.pose_ms += ms(t.elapsed());
        }

        let Findings {
            mut found,
            best_refusal,
            hypotheses,
        } = findings;
        outcome.hypotheses = hypotheses;
        let refused_bound = match best_refusal {
            Some(Refusal::Chance(v)) => Some(v),
            _ => None,
        };
        outcome.best_bound = found
            .iter()
            .map(|f| f.0.nfa)
            .chain(refused_bound)
            .min_by(f64::total_cmp);
        if found.is_empty() {
            outcome.status = Status::Rejected;
            outcome.reason = Some(match best_refusal {
                Some(Refusal::Chance(v)) => format!(
                    "no hypothesis verified: the best agreement could be chance (false-alarm bound {v:.2e} >= {:.0e})",
                    params.max_false_alarms
                ),
                Some(Refusal::TooFewConfirmed(k)) => {
                    let search = params.min_search_confirmations.min(n);
                    if search > 4 {
                        format!(
                            "no hypothesis verified: at most {k} markers confirmed, 4 needed ({search} for a P3P-search pose)"
                        )
                    } else {
                        format!("no hypothesis verified: at most {k} markers confirmed, 4 needed")
                    }
                }
                Some(Refusal::OutOfRange) => {
                    "no hypothesis verified: poses outside the working range".into()
                }
                Some(Refusal::Pose(e)) => format!("no hypothesis verified: {e}"),
                Some(Refusal::Inconsistent) => {
                    "no hypothesis verified: the confirmed marks fit the pose too loosely".into()
                }
                None => "no hypothesis could be formed".into(),
            });
            return outcome;
        }
        found.sort_by(|a, b| a.0.nfa.total_cmp(&b.0.nfa));
        let (best, method, pose_ambiguous) = found[0].clone();
        if let Some((other, _, _)) = found[1..].iter().find(|(v, _, _)| conflicts(&best, v)) {
            outcome.status = Status::Rejected;
            outcome.runner_up_bound = Some(other.nfa);
            outcome.reason = Some(format!(
                "ambiguous: two different identifications verify (false-alarm bounds {:.1e} and {:.1e})",
                best.nfa, other.nfa
            ));
            return outcome;
        }
        // Uniqueness: the best runner-up that gives the same candidates
        // other ids (any pose inside the working range) must be far weaker.
        let t = Instant::now();
        let runner_up = if params.uniqueness_test {
            runner_up(c, params, &background, scored, &best)
        } else {
            None
        };
        outcome.pose_ms += ms(t.elapsed());
        outcome.runner_up_bound = runner_up.as_ref().map(|v| v.nfa);
        if let Some(other) = runner_up.filter(|v| !unique(params, &best, v)) {
            outcome.status = Status::Rejected;
            outcome.reason = Some(format!(
                "ambiguous: another assignment of ids is confirmed nearly as well (false-alarm bounds {:.1e} and {:.1e}; the runner-up must be {:.0e} times weaker)",
                best.nfa, other.nfa, UNIQUENESS_RATIO
            ));
            return outcome;
        }
        outcome.status = Status::Identified;
        outcome.verified = Some(best);
        outcome.method = Some(method);
        outcome.pose_ambiguous = pose_ambiguous;
        outcome
    }

    /// Fits, verifies and records one identifier answer (`ids` for the
    /// candidates `set`): both IPPE poses when the fit has an alternative.
    fn verify_answer(
        &self,
        scored: &[ScoredCandidate],
        background: &Background,
        set: &[usize],
        ids: &[u32],
        family: f64,
        findings: &mut Findings,
    ) {
        let c = &self.bundle.constellation;
        let params = &self.bundle.verification;
        let corr: Vec<Correspondence> = set
            .iter()
            .zip(ids)
            .filter_map(|(&k, id)| {
                let m = c.markers.iter().position(|m| m.id == *id)?;
                Some(Correspondence {
                    marker: m,
                    pixel: scored[k].candidate.centre_px,
                })
            })
            .collect();
        // An answer that an accepted hypothesis already contains adds
        // nothing: skip its (costly) verification.
        let known = findings.found.iter().any(|(v, _, _)| {
            set.iter()
                .zip(&corr)
                .all(|(&k, cc)| v.matches.contains(&(k, cc.marker)))
        });
        if known {
            return;
        }
        // An answer its own points do not fit (one spurious point, or ids
        // mixed up) is left to the subsets without that point.
        let fits = |e: &itertag_pose::PoseEstimate| {
            e.reprojection_rms_px <= params.gather_factor * params.min_radius_px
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
            match verify(c, params, background, scored, pose, family, &[]) {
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
                            > 1f64.to_radians();
                        findings.found.push((f, "identifier", same && apart));
                        if !same {
                            findings.found.push((v, "identifier", false));
                        }
                    } else {
                        findings.found.push((v, "identifier", false));
                    }
                }
                Err(r) => findings.note(r),
            }
        }
        if let Some(f) = first {
            findings.found.push((f, "identifier", false));
        }
    }
}

/// P3P hypotheses from triples of the best kept candidates: the best
/// [`SEARCH_POSES`] by how many expected markers land on kept
/// candidates (then on any), then the best by how many land on any
/// candidate plus how many on kept ones, each with its three seed
/// candidates.
fn p3p_search(
    c: &Constellation,
    params: &VerifyParams,
    scored: &[ScoredCandidate],
    kept: &[usize],
) -> Vec<(Isometry3<f64>, [usize; 3])> {
    let cam = &c.camera;
    let n = c.markers.len();
    let pool = &kept[..kept.len().min(params.search_candidates)];
    let mut scoredposes: Vec<SearchPose> = Vec::new();
    // Every candidate's centre and whether it was kept, by x (each
    // prediction looks only at the strip within its reach).
    let mut points: Vec<(nalgebra::Point2<f64>, bool)> = scored
        .iter()
        .map(|s| (s.candidate.centre_px, s.kept))
        .collect();
    points.sort_by(|a, b| a.0.x.total_cmp(&b.0.x));
    let models: Vec<Point3<f64>> = c.markers.iter().map(|m| m.position_mm).collect();
    for t in subsets(pool.len(), 3) {
        // Rays through the three candidates (distortion removed once).
        let rays = [
            cam.ray(&scored[pool[t[0]]].candidate.centre_px),
            cam.ray(&scored[pool[t[1]]].candidate.centre_px),
            cam.ray(&scored[pool[t[2]]].candidate.centre_px),
        ];
        for a in 0..n {
            for b in 0..n {
                for d in 0..n {
                    if a == b || b == d || a == d {
                        continue;
                    }
                    let triple = [a, b, d];
                    let poses = grunert(&[models[a], models[b], models[d]], &rays);
                    // Physical only: the three marks in front and facing
                    // the camera.
                    let poses = poses.into_iter().filter(|pose| {
                        triple.iter().all(|&m| {
                            let p: Point3<f64> = pose * models[m];
                            let nrm = pose.rotation * c.markers[m].normal.into_inner();
                            p.z > 0.0 && nrm.dot(&p.coords) < 0.0
                        })
                    });
                    for pose in poses {
                        let (mut kept_hits, mut hits) = (0usize, 0usize);
                        let mut err = 0.0;
                        for (mi, m) in c.markers.iter().enumerate() {
                            // The seed marks sit on their own candidates.
                            if triple.contains(&mi) {
                                kept_hits += 1;
                                continue;
                            }
                            let p: Point3<f64> = pose * m.position_mm;
                            let nrm = pose.rotation * m.normal.into_inner();
                            if p.z <= 0.0 || nrm.dot(&p.coords) >= 0.0 {
                                continue;
                            }
                            let Some(q) = cam.project(&p) else { continue };
                            let dpx = cam.fx * c.marker.diameter_mm / p.z;
                            let r = 3.0 * params.min_radius_px.max(params.radius_fraction * dpx);
                            // The nearest kept candidate in reach, else
                            // the nearest doubted one.
                            let mut near = (f64::INFINITY, false);
                            let from = points.partition_point(|p| p.0.x < q.x - r);
                            for &(k, is_kept) in
                                points[from..].iter().take_while(|p| p.0.x <= q.x + r)
                            {
                                let dd = (k - q).norm();
                                let better =
                                    (is_kept && !near.1) || (is_kept == near.1 && dd < near.0);
                                if dd <= r && better {
                                    near = (dd, is_kept);
                                }
                            }
                            if near.0.is_finite() {
                                hits += 1;
                                kept_hits += usize::from(near.1);
                                err += near.0;
                            }
                        }
                        if hits >= 1 {
                            let seeds = [pool[t[0]], pool[t[1]], pool[t[2]]];
                            scoredposes.push(SearchPose {
                                kept_hits,
                                hits,
                                err,
                                pose,
                                seeds,
                            });
                        }
                    }
                }
            }
        }
    }
    // The best by kept hits, then the best by all hits (on any
    // candidate, kept ones counted twice): a part whose marks the
    // filter mostly doubted, beside kept clutter, lands few kept hits
    // but many doubted ones.
    // `T` counts every pose the search can form, so verifying more of
    // them costs time, not safety.
    let mut order: Vec<usize> = (0..scoredposes.len()).collect();
    order.sort_by(|&a, &b| {
        let (a, b) = (&scoredposes[a], &scoredposes[b]);
        b.kept_hits
            .cmp(&a.kept_hits)
            .then(b.hits.cmp(&a.hits))
            .then(a.err.total_cmp(&b.err))
    });
    let mut chosen: Vec<usize> = order.iter().copied().take(SEARCH_POSES).collect();
    order.sort_by(|&a, &b| {
        let (a, b) = (&scoredposes[a], &scoredposes[b]);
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
        .map(|i| (scoredposes[i].pose, scoredposes[i].seeds))
        .collect()
}

/// How much weaker than the best hypothesis (in false-alarm bound) the
/// runner-up must be for the best to be reported: a different assignment
/// of ids that explains the image at most a hundred times worse is, in
/// Lowe's sense, not distinct from it.
pub const UNIQUENESS_RATIO: f64 = 100.0;

/// Runner-up poses (the best by how many of the best hypothesis'
/// candidates they land on) that the uniqueness test verifies.
const RUNNER_UP_POSES: usize = 6;

/// Whether `best` is unique against `runner_up` (a hypothesis giving some
/// candidate another id): the runner-up would not itself be accepted, and
/// its bound is at least [`UNIQUENESS_RATIO`] times the best's, both
/// counted against the best's family of hypotheses.
fn unique(params: &VerifyParams, best: &Verified, runner_up: &Verified) -> bool {
    runner_up.nfa >= params.max_false_alarms && runner_up.nfa >= UNIQUENESS_RATIO * best.nfa
}

/// The strongest hypothesis that explains `best`'s confirmed candidates
/// with other ids: every ordered marker triple on the three confirmed
/// candidates spanning the widest triangle, each P3P pose (physical and
/// inside the working range) ranked by how many of the other confirmed
/// candidates it puts a mark on, the best [`RUNNER_UP_POSES`] taken
/// through every verification step but the acceptance threshold, with
/// `best`'s family. A symmetric layout's twin, or any near-twin, is found
/// this way whatever the search that found `best`.
fn runner_up(
    c: &Constellation,
    params: &VerifyParams,
    background: &Background,
    scored: &[ScoredCandidate],
    best: &Verified,
) -> Option<Verified> {
    let cam = &c.camera;
    let n = c.markers.len();
    let points: Vec<nalgebra::Point2<f64>> = best
        .matches
        .iter()
        .map(|&(k, _)| scored[k].candidate.centre_px)
        .collect();
    let [i0, i1, i2] = widest_triple(&points)?;
    let seeds = [best.matches[i0].0, best.matches[i1].0, best.matches[i2].0];
    let rays = seeds.map(|k| cam.ray(&scored[k].candidate.centre_px));
    let models: Vec<Point3<f64>> = c.markers.iter().map(|m| m.position_mm).collect();
    let mut ranked: Vec<(usize, f64, Isometry3<f64>)> = Vec::new();
    for a in 0..n {
        for b in 0..n {
            for d in 0..n {
                if a == b || b == d || a == d {
                    continue;
                }
                for pose in grunert(&[models[a], models[b], models[d]], &rays) {
                    if !c.working_range.admits(&pose) {
                        continue;
                    }
                    let (mut hits, mut err) = (0usize, 0.0);
                    let mut same = true;
                    for &(k, m_best) in &best.matches {
                        let p = scored[k].candidate.centre_px;
                        let nearest = (0..n)
                            .filter_map(|m| {
                                let q: Point3<f64> = pose * models[m];
                                let nrm = pose.rotation * c.markers[m].normal.into_inner();
                                if q.z <= 0.0 || nrm.dot(&q.coords) >= 0.0 {
                                    return None;
                                }
                                let d = cam.fx * c.marker.diameter_mm / q.z;
                                let r = params.min_radius_px.max(params.radius_fraction * d);
                                let e = (cam.project(&q)? - p).norm();
                                (e <= params.gather_factor * r).then_some((m, e))
                            })
                            .min_by(|x, y| x.1.total_cmp(&y.1));
                        if let Some((m, e)) = nearest {
                            hits += 1;
                            err += e;
                            same &= m == m_best;
                        } else {
                            same = false;
                        }
                    }
                    if !same && hits >= 4 {
                        ranked.push((hits, err, pose));
                    }
                }
            }
        }
    }
    ranked.sort_by(|x, y| y.0.cmp(&x.0).then(x.1.total_cmp(&y.1)));
    ranked
        .iter()
        .take(RUNNER_UP_POSES)
        .filter_map(|(_, _, pose)| {
            crate::verify::evidence(c, params, background, scored, pose, best.family, &seeds).ok()
        })
        .filter(|v| conflicts(best, v))
        .min_by(|x, y| x.nfa.total_cmp(&y.nfa))
}

/// The three of `points` spanning the widest triangle (indices); `None`
/// for fewer than three.
fn widest_triple(points: &[nalgebra::Point2<f64>]) -> Option<[usize; 3]> {
    let mut best: Option<([usize; 3], f64)> = None;
    for i in 0..points.len() {
        for j in i + 1..points.len() {
            for k in j + 1..points.len() {
                let area = (points[j] - points[i]).perp(&(points[k] - points[i])).abs();
                if best.is_none_or(|b| area > b.1) {
                    best = Some(([i, j, k], area));
                }
            }
        }
    }
    best.map(|b| b.0)
}

/// Whether `pixel` lies within the gathering radius of where `v`'s pose
/// puts a mark it expects (in front, facing the camera, in the image) but
/// did not confirm.
/// Verified hypotheses so far (with how each was found and whether its pose
/// is ambiguous), and the most telling refusal.
#[derive(Default)]
struct Findings {
    found: Vec<(Verified, &'static str, bool)>,
    best_refusal: Option<Refusal>,
    /// Poses verified (a count for the result).
    hypotheses: usize,
}

impl Findings {
    /// Remembers a refusal: the closest call on chance wins, else the first.
    fn note(&mut self, r: Refusal) {
        if let Refusal::Chance(v) = r {
            if self
                .best_refusal
                .as_ref()
                .is_none_or(|b| !matches!(b, Refusal::Chance(w) if *w <= v))
            {
                self.best_refusal = Some(r);
            }
        } else if self.best_refusal.is_none() {
            self.best_refusal = Some(r);
        }
    }
}

/// Whether the identifier stage may stop: some verified hypothesis
/// explains every strong (score >= 0.5) kept candidate, or is overwhelming.
fn stops_early(
    c: &Constellation,
    params: &VerifyParams,
    scored: &[ScoredCandidate],
    kept: &[usize],
    found: &[(Verified, &'static str, bool)],
) -> bool {
    // Stop early only when a verified hypothesis explains every strong
    // candidate (score >= 0.5) that was kept: then no other subset can tell
    // a different story with them. A strong candidate lying where the
    // hypothesis expects a mark it did not confirm (the refused fragment of
    // a partly hidden mark) counts as explained.
    let strong: Vec<usize> = kept
        .iter()
        .copied()
        .filter(|&k| scored[k].score >= 0.5)
        .collect();
    let explains_strong = |v: &Verified| {
        strong.iter().all(|&k| {
            v.matches.iter().any(|&(cand, _)| cand == k)
                || at_unconfirmed_mark(c, params, v, &scored[k].candidate.centre_px)
        })
    };
    // Or when one confirms every expected marker but at most one (at least
    // 4, of 5 or more expected) with a false-alarm bound a million times
    // below the threshold: a competing identification would need the same
    // candidates under other ids, which `itertag lint` rules out for the
    // shipped layouts even with any one mark missing.
    let overwhelming = |v: &Verified| {
        v.expected >= 5
            && v.matches.len() >= 4
            && v.matches.len() + 1 >= v.expected
            && v.nfa < 1e-6 * params.max_false_alarms
    };
    found
        .iter()
        .any(|(v, _, _)| explains_strong(v) || overwhelming(v))
}

fn at_unconfirmed_mark(
    c: &Constellation,
    params: &VerifyParams,
    v: &Verified,
    pixel: &nalgebra::Point2<f64>,
) -> bool {
    let cam = &c.camera;
    c.markers.iter().enumerate().any(|(m, marker)| {
        if v.matches.iter().any(|&(_, mm)| mm == m) {
            return false;
        }
        let p: Point3<f64> = v.object_to_camera * marker.position_mm;
        let n = v.object_to_camera.rotation * marker.normal.into_inner();
        if p.z <= 0.0 || n.dot(&p.coords) >= 0.0 {
            return false;
        }
        let Some(q) = cam.project(&p).filter(|q| cam.contains(q)) else {
            return false;
        };
        let d = cam.fx * c.marker.diameter_mm / p.z;
        let r = params.min_radius_px.max(params.radius_fraction * d);
        (q - pixel).norm() <= params.gather_factor * r
    })
}

/// Whether two verified hypotheses give the same ids to the same candidates.
fn same_ids(a: &Verified, b: &Verified) -> bool {
    let mut x = a.matches.clone();
    let mut y = b.matches.clone();
    x.sort_unstable();
    y.sort_unstable();
    x == y
}

/// Whether two verified hypotheses disagree on some candidate's id or some
/// id's candidate.
fn conflicts(a: &Verified, b: &Verified) -> bool {
    a.matches.iter().any(|&(ka, ma)| {
        b.matches
            .iter()
            .any(|&(kb, mb)| (ka == kb && ma != mb) || (ma == mb && ka != kb))
    })
}

fn ms(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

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
        let params = VerifyParams {
            // `f` of the pipe-flange bundle.
            null_admissible_rate: Some(0.0324),
            ..VerifyParams::default()
        };
        let scored = &f.candidates;
        let mut kept: Vec<usize> = (0..scored.len()).filter(|&i| scored[i].kept).collect();
        kept.sort_by(|&a, &b| scored[b].score.total_cmp(&scored[a].score).then(a.cmp(&b)));
        assert_eq!(kept.len(), 6, "the fixture keeps six candidates");
        let hypotheses = p3p_search(&c, &params, scored, &kept);
        let background = Background::new(&c, scored);
        let family = choose(kept.len().min(params.search_candidates), 3) * falling(8, 3);
        let verified: Vec<Option<Verified>> = hypotheses
            .iter()
            .map(|(pose, seeds)| {
                verify(&c, &params, &background, scored, pose, family, seeds)
                    .ok()
                    .filter(|v| v.matches.len() >= params.min_search_confirmations)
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
        for &(k, m) in &v.matches {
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
