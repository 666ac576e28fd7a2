//! One call per image: decode -> candidates -> filter -> identify -> pose
//! -> verify. The identification and its verification are
//! [`crate::search`]'s; this module runs the stages on a file or a frame
//! and assembles the detection result.

use std::path::Path;
use std::time::Instant;

use itertag_candidates::{CandidateDetector, read_image};
use itertag_core::{GrayImage, GrayView, ScoredCandidate};

use crate::bundle::ModelBundle;
use crate::result::{DetectionResult, IdentifiedMarker, PoseResult, Status, Timing};
use crate::search::{Outcome, ms};

/// Options of one detection.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DetectOptions {
    /// Threads the candidate stage's MSER bands may use: 0 all cores (the
    /// lowest latency for one camera), 1 the caller's thread only (when
    /// frames already run in parallel). The result is the same for any
    /// count. Default 0.
    pub threads: usize,
    /// The most a frame may take, decoding excluded: past it a frame
    /// still working ends as `rejected` with reason `"time budget"`
    /// (checked between the candidate stage's nests of regions, before
    /// each identifier subset, P3P seed triple and P3P hypothesis, and in
    /// the uniqueness test; a search or test cut short never identifies).
    /// MSER itself and the filter run to their end, and a cut-short
    /// uniqueness test still verifies the runner-ups it found (up to 6),
    /// so a frame may overrun by those. A frame whose candidates all came
    /// before the deadline but number fewer than a pose needs is
    /// `not_found`, as without a budget. Such results depend on the
    /// machine's speed. Default `None`: no budget (also for a budget too
    /// long to add to the clock).
    pub budget: Option<std::time::Duration>,
}

/// A stage of a detection, as an [`Observer`] sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Reading and decoding the image file.
    Decode,
    /// OpenCV MSER and the candidates' features.
    Candidates,
    /// The candidate filter (random forest).
    Filter,
    /// The identifier network and the P3P search.
    Identify,
    /// Pose estimation and verification (the uniqueness test included).
    Pose,
}

/// Watches a detection: told each stage's time as it ends and shown what
/// later stages work on. Every method does nothing by default.
pub trait Observer {
    /// `stage` ended after `ms` milliseconds.
    fn stage_done(&mut self, _stage: Stage, _ms: f64) {}
    /// The decoded image (for a file).
    fn decoded(&mut self, _image: &GrayImage) {}
    /// The frame's candidates with the filter's verdicts.
    fn scored(&mut self, _scored: &[ScoredCandidate]) {}
}

/// An observer that watches nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoObserver;

impl Observer for NoObserver {}

/// An observer that keeps the frame's decoded image and scored candidates
/// (for annotating a result or evaluating the stages).
#[derive(Clone, Debug, Default)]
pub struct Keep {
    /// The decoded image, when the input was a file that decoded.
    pub image: Option<GrayImage>,
    /// The scored candidates (empty when the frame failed before them).
    pub scored: Vec<ScoredCandidate>,
    /// Each stage's time, in the order the stages ended, ms.
    pub stages: Vec<(Stage, f64)>,
}

impl Observer for Keep {
    fn stage_done(&mut self, stage: Stage, ms: f64) {
        self.stages.push((stage, ms));
    }

    fn decoded(&mut self, image: &GrayImage) {
        self.image = Some(image.clone());
    }

    fn scored(&mut self, scored: &[ScoredCandidate]) {
        self.scored = scored.to_vec();
    }
}

/// A loaded model, ready to detect. Immutable: one `Pipeline` can serve
/// many threads at once (it is `Sync`).
#[derive(Debug)]
pub struct Pipeline {
    bundle: ModelBundle,
    detector: CandidateDetector,
}

impl Pipeline {
    /// Prepares a pipeline from a loaded bundle.
    pub fn new(bundle: ModelBundle) -> Self {
        let detector = CandidateDetector::new(&bundle.constellation, bundle.candidates);
        Pipeline { bundle, detector }
    }

    /// The operating point: accept an identification only when its
    /// false-alarm bound is below `max_false_alarms` (an expected number of
    /// false identifications per frame of clutter), in place of the
    /// bundle's `verification.gates.max_false_alarms` (1e-3 unless trained
    /// otherwise). Every later detection, tracker and evaluation of this
    /// pipeline uses it. Refused unless in (0, 1), naming the value.
    pub fn with_max_false_alarms(mut self, max_false_alarms: f64) -> Result<Self, String> {
        if !(max_false_alarms.is_finite() && max_false_alarms > 0.0 && max_false_alarms < 1.0) {
            return Err(format!(
                "max_false_alarms: expected a number in (0, 1) (an expected number of false identifications per frame, e.g. 1e-3 or 1e-6), got {max_false_alarms}"
            ));
        }
        self.bundle.verification.gates.max_false_alarms = max_false_alarms;
        Ok(self)
    }

    /// The operating point in use (see [`Pipeline::with_max_false_alarms`]).
    pub fn max_false_alarms(&self) -> f64 {
        self.bundle.verification.gates.max_false_alarms
    }

    /// The bundle in use.
    pub fn bundle(&self) -> &ModelBundle {
        &self.bundle
    }

    /// The candidate stage in use.
    pub fn detector(&self) -> &CandidateDetector {
        &self.detector
    }

    /// `Ok` when a frame has the size of the model's camera, else the
    /// error message a result gives.
    pub fn check_size(&self, image: GrayView<'_>) -> Result<(), String> {
        let cam = &self.bundle.constellation.camera;
        if image.width() == cam.width as usize && image.height() == cam.height as usize {
            return Ok(());
        }
        Err(format!(
            "image is {}x{} but the model's camera is {}x{}: use the camera the model was made for (no rescaling: it would change the intrinsics)",
            image.width(),
            image.height(),
            cam.width,
            cam.height
        ))
    }

    /// Candidates and filter scores of an image, with their times (ms).
    /// `threads`: as [`DetectOptions::threads`] (the result is the same for
    /// any count).
    pub fn score<'a>(
        &self,
        image: impl Into<GrayView<'a>>,
        threads: usize,
    ) -> Result<(Vec<ScoredCandidate>, f64, f64), String> {
        Ok(self.score_until(image, threads, None)?.unwrap_or_default())
    }

    /// [`Pipeline::score`] that gives up (`None`) once `deadline` passes.
    pub fn score_until<'a>(
        &self,
        image: impl Into<GrayView<'a>>,
        threads: usize,
        deadline: Option<Instant>,
    ) -> Result<Option<(Vec<ScoredCandidate>, f64, f64)>, String> {
        let image = image.into();
        let t0 = Instant::now();
        let Some(candidates) = self
            .detector
            .detect_until(image, threads, deadline)
            .map_err(|e| e.to_string())?
        else {
            return Ok(None);
        };
        let t1 = Instant::now();
        let scored = self
            .bundle
            .filter
            .score(candidates)
            .map_err(|e| format!("filter: {e}"))?;
        let t2 = Instant::now();
        Ok(Some((scored, ms(t1 - t0), ms(t2 - t1))))
    }

    /// Runs the whole pipeline on an image file with the default options;
    /// never fails: a bad file gives status `error`. `name` is what the
    /// result's `file` says.
    pub fn detect_file(&self, path: &Path, name: &str) -> DetectionResult {
        self.detect_file_with(path, name, &DetectOptions::default(), &mut NoObserver)
    }

    /// Runs the pipeline on a decoded image with the default options: an
    /// owned [`GrayImage`] or a strided [`GrayView`] of a buffer the caller
    /// holds (read in place).
    pub fn detect_image<'a>(&self, image: impl Into<GrayView<'a>>, name: &str) -> DetectionResult {
        self.detect_with(image, name, &DetectOptions::default(), &mut NoObserver)
    }

    /// As [`Pipeline::detect_with`], on an image file (decoded with
    /// OpenCV; the decoding time is in the result and is reported to the
    /// observer as [`Stage::Decode`], with the decoded image).
    pub fn detect_file_with(
        &self,
        path: &Path,
        name: &str,
        options: &DetectOptions,
        observer: &mut impl Observer,
    ) -> DetectionResult {
        let t0 = Instant::now();
        let decoded = read_image(path);
        let decode = ms(t0.elapsed());
        observer.stage_done(Stage::Decode, decode);
        let image = match decoded {
            Ok(image) => image,
            Err(e) => {
                let timing = Timing {
                    decode,
                    total: decode,
                    ..Timing::default()
                };
                return DetectionResult::error(name, e.to_string(), timing);
            }
        };
        observer.decoded(&image);
        let mut result = self.detect_with(image.view(), name, options, observer);
        result.timing_ms.decode = decode;
        result.timing_ms.total += decode;
        result
    }

    /// The one detection entry point: candidates, filter, identification,
    /// pose and verification of a decoded frame, with `options`; `observer`
    /// sees each stage's time as it ends, and the scored candidates. Never
    /// fails: a frame of the wrong size or a failing stage gives status
    /// `error`. `name` is what the result's `file` says.
    pub fn detect_with<'a>(
        &self,
        image: impl Into<GrayView<'a>>,
        name: &str,
        options: &DetectOptions,
        observer: &mut impl Observer,
    ) -> DetectionResult {
        let image = image.into();
        let t0 = Instant::now();
        if let Err(message) = self.check_size(image) {
            let timing = Timing {
                total: ms(t0.elapsed()),
                ..Timing::default()
            };
            return DetectionResult::error(name, message, timing);
        }
        // A budget too long to add is no budget.
        let deadline = options.budget.and_then(|b| t0.checked_add(b));
        let (scored, t_cand, t_filter) = match self.score_until(image, options.threads, deadline) {
            Ok(Some(s)) => s,
            Ok(None) => {
                let timing = Timing {
                    total: ms(t0.elapsed()),
                    ..Timing::default()
                };
                return DetectionResult::over_budget(name, timing);
            }
            Err(e) => {
                let timing = Timing {
                    total: ms(t0.elapsed()),
                    ..Timing::default()
                };
                return DetectionResult::error(name, e, timing);
            }
        };
        observer.stage_done(Stage::Candidates, t_cand);
        observer.stage_done(Stage::Filter, t_filter);
        observer.scored(&scored);
        let outcome = crate::search::identify(
            &self.bundle.constellation,
            &self.bundle.verification,
            &self.bundle.identifier,
            &scored,
            deadline,
        );
        observer.stage_done(Stage::Identify, outcome.identify_ms);
        observer.stage_done(Stage::Pose, outcome.pose_ms);
        let mut result = self.result(name, &scored, &outcome);
        result.timing_ms = Timing {
            decode: 0.0,
            candidates: t_cand,
            filter: t_filter,
            identify: outcome.identify_ms,
            pose: outcome.pose_ms,
            total: ms(t0.elapsed()),
        };
        result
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
                    .map(|x| {
                        let s = &scored[x.candidate];
                        IdentifiedMarker {
                            id: c.markers[x.marker].id,
                            x: s.candidate.centre_px.x,
                            y: s.candidate.centre_px.y,
                            score: s.score.clamp(0.0, 1.0),
                        }
                    })
                    .collect();
                markers.sort_by_key(|m| m.id);
                (
                    markers,
                    Some(PoseResult {
                        object_to_camera: v.object_to_camera,
                        reprojection_rms_px: v.reprojection_rms_px,
                    }),
                )
            }
            _ => (Vec::new(), None),
        };
        let identified = outcome.status == Status::Identified;
        DetectionResult {
            file: name.to_string(),
            frame: None,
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

    /// Identification, pose and verification on scored candidates (see
    /// [`crate::search`]).
    pub fn identify(&self, scored: &[ScoredCandidate]) -> Outcome {
        crate::search::identify(
            &self.bundle.constellation,
            &self.bundle.verification,
            &self.bundle.identifier,
            scored,
            None,
        )
    }
}
