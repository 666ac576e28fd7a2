//! Tracking a part across the frames of a video: the last verified poses
//! say where to look, never what the answer is.
//!
//! After a frame is identified, a constant-velocity model (the last two
//! verified poses' relative motion applied once more, or the last pose
//! when only one is known) predicts the part's pose in the next frame. The
//! candidate stage then runs only in windows around the predicted marks
//! ([`itertag_candidates::CandidateDetector::detect_in_windows`]), the
//! filter scores those
//! candidates, and the normal hypothesis search runs on them
//! ([`crate::search::identify_within`]): the identifier, the P3P search,
//! every verification step and the uniqueness test, with the acceptance
//! test's candidate densities counted over the area searched. The
//! prediction is never a hypothesis and never evidence: it picks pixels to
//! look at; which mark is which, and whether to believe it, come from this
//! frame's candidates in the windows. So a wrong prior hides marks (the
//! frame is then not identified in the windows) or puts the windows on
//! other marks, which must verify on their own.
//!
//! A tracked answer is accepted only when every mark its pose expects on
//! the image lies, with the verifier's gathering reach, inside the searched
//! windows, and so do the marks of every pose the decision weighed it
//! against (other verified hypotheses, the uniqueness test's runner-up
//! poses: [`Outcome::weighed`]), so the verifier saw every place any of
//! them looked for a candidate; otherwise, and whenever the windows give
//! no identification, the frame gets a full detection
//! ([`Pipeline::detect_with`]), which also starts a new track. A frame not
//! identified ends the track; a frame that failed to decode leaves it (the
//! next prediction spans the gap).
//!
//! What the windows cannot show: a competing identification the search
//! never formed because its candidates lie outside them (another instance
//! of the part, a near-twin assignment of ids that no runner-up pose
//! reaches) is not weighed, where a full detection might have rejected
//! the frame as ambiguous. And a frame whose windows' attempt failed is
//! tested twice (the windows, then the full frame): its false-alarm bound
//! is the sum of the two tests' (union bound), and its result reports it
//! so: `false_alarm_bound` is the full test's bound plus the windows'
//! threshold (what that test could have spent), so it can reach twice
//! the threshold, and `best_false_alarm_bound` is the windows' best where
//! it was below the threshold, else the threshold plus the full test's
//! best. `itertag track
//! --null-priors` measures the windows' attempt alone on null data.
//!
//! Adding the prior as evidence (a pose hypothesis of its own) would need
//! a null-data calibration showing the false-alarm bound still holds; it
//! is not done.

use std::path::Path;
use std::time::Instant;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use itertag_candidates::{Roi, read_image};
use itertag_core::{Constellation, GrayView, Rng};

use crate::detect::{DetectOptions, NoObserver, Observer, Pipeline, Stage};
use crate::result::{DetectionResult, Status, Timing};
use crate::search::{Outcome, identify_within, ms};
use crate::verify::{AcceptanceGates, Method, REGATHER_FACTOR};

/// The smallest margin around a predicted mark's disc, pixels: what a
/// constant-velocity prediction misses by on a slow sequence (on the real
/// 4-dot video's development half, 95% of predictions of the labelled
/// centres are within 1.0 px and 99% within 3.2 px; the rest are jumps a
/// full detection picks up).
pub const MIN_MARGIN_PX: f64 = 6.0;

/// The margin's share of a mark's predicted motion since the last frame:
/// a faster mark is predicted less well.
pub const MARGIN_PER_MOTION: f64 = 1.0;

/// Each window's half-size beyond the margin and the gathering radius, in
/// the mark's projected diameters: the disc (the candidate stage sees
/// beyond the window by about a diameter more, for MSER's comparisons and
/// the features' surrounding ring).
pub const WINDOW_DIAMETERS: f64 = 0.5;

/// The reason of a windows' identification refused because its pose
/// expects a mark outside the windows ([`Tracker::try_prior`]).
pub const OUTSIDE_WINDOWS: &str = "the answer expects marks outside the windows searched";

/// Frames of gap (failed decodes) past which a track is dropped.
pub const MAX_GAP_FRAMES: u64 = 2;

/// What a tracker knows of the part: its last verified pose and motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prior {
    /// The last verified object-to-camera pose.
    pub pose: Isometry3<f64>,
    /// The camera-frame motion from the frame before it to it (`pose =
    /// velocity * previous`), when both were verified in a row.
    pub velocity: Option<Isometry3<f64>>,
    /// Frames since `pose` was verified (1 for the next frame).
    pub age: u64,
}

impl Prior {
    /// A prior of one pose, for the next frame, without motion.
    pub fn at(pose: Isometry3<f64>) -> Self {
        Prior {
            pose,
            velocity: None,
            age: 1,
        }
    }

    /// The predicted pose: the motion applied `age` times (at most
    /// [`MAX_GAP_FRAMES`] + 1).
    pub fn predicted(&self) -> Isometry3<f64> {
        let mut pose = self.pose;
        if let Some(v) = self.velocity {
            // A track is dropped past MAX_GAP_FRAMES; a larger age set by
            // hand extrapolates no further.
            for _ in 0..self.age.min(MAX_GAP_FRAMES + 1) {
                pose = v * pose;
            }
        }
        pose
    }
}

/// A prior at a random pose of `range`, moving a little
/// ([`random_motion`] of up to 4 mm and 1.5 degrees per frame): the null
/// priors of `itertag track --null-priors` and of the calibration test.
pub fn random_prior(range: &itertag_core::WorkingRange, rng: &mut Rng) -> Prior {
    let pose = range.sample_object_to_camera(rng);
    Prior {
        pose,
        velocity: Some(random_motion(rng, 4.0, 1.5)),
        age: 1,
    }
}

/// A random camera-frame motion of up to `max_mm` along each axis and
/// `max_deg` about a random axis: a prior's velocity for checking the
/// windows' attempt on null data (`itertag track --null-priors`, the
/// calibration test), so that windows get motion-sized margins.
pub fn random_motion(rng: &mut Rng, max_mm: f64, max_deg: f64) -> Isometry3<f64> {
    let t = Vector3::new(
        rng.range(-max_mm, max_mm),
        rng.range(-max_mm, max_mm),
        rng.range(-max_mm, max_mm),
    );
    let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal());
    let angle = rng.range(0.0, max_deg.to_radians());
    let r = UnitQuaternion::from_scaled_axis(axis.normalize() * angle);
    Isometry3::from_parts(t.into(), r)
}

/// Follows one part through a sequence of frames (see the module docs).
/// Holds the model by reference; one tracker per video stream.
#[derive(Debug)]
pub struct Tracker<'p> {
    pipeline: &'p Pipeline,
    options: DetectOptions,
    prior: Option<Prior>,
    frame: u64,
}

impl<'p> Tracker<'p> {
    /// A tracker of `pipeline`'s part, each frame detected with `options`
    /// (threads, time budget: the budget covers the tracked attempt and
    /// the full detection after it).
    pub fn new(pipeline: &'p Pipeline, options: DetectOptions) -> Self {
        Tracker {
            pipeline,
            options,
            prior: None,
            frame: 0,
        }
    }

    /// What the next frame will be predicted from, if anything.
    pub fn prior(&self) -> Option<&Prior> {
        self.prior.as_ref()
    }

    /// Replaces what the next frame is predicted from (`None`: the next
    /// frame gets a full detection). The prior only places the windows: it
    /// never gives ids, and a wrong one mostly costs a full detection (see
    /// the module docs for what windows cannot show).
    pub fn set_prior(&mut self, prior: Option<Prior>) {
        self.prior = prior;
    }

    /// The index (0-based) the next frame will get.
    pub fn next_frame(&self) -> u64 {
        self.frame
    }

    /// Forgets the part and restarts the frame count (a new sequence).
    pub fn reset(&mut self) {
        self.prior = None;
        self.frame = 0;
    }

    /// Reads, decodes and tracks the next frame from a file; a file that
    /// cannot be read gives status `error` (with the frame index) and the
    /// track goes on past it.
    pub fn track_file(&mut self, path: &Path, name: &str) -> DetectionResult {
        let t0 = Instant::now();
        match read_image(path) {
            Ok(image) => {
                let decode = ms(t0.elapsed());
                let mut result = self.track(image.view(), name);
                result.timing_ms.decode = decode;
                result.timing_ms.total += decode;
                result
            }
            Err(e) => self.skip(name, e.to_string(), ms(t0.elapsed())),
        }
    }

    /// Records a frame that could not be decoded: an `error` result with
    /// its index; the track spans it (dropped after [`MAX_GAP_FRAMES`]).
    pub fn skip(&mut self, name: &str, message: String, decode_ms: f64) -> DetectionResult {
        let timing = Timing {
            decode: decode_ms,
            total: decode_ms,
            ..Timing::default()
        };
        let mut result = DetectionResult::error(name, message, timing);
        result.frame = Some(self.frame);
        self.frame += 1;
        if let Some(p) = &mut self.prior {
            p.age += 1;
            if p.age > MAX_GAP_FRAMES + 1 {
                self.prior = None;
            }
        }
        result
    }

    /// Tracks the next frame (see the module docs). Never fails: a frame
    /// of the wrong size gives status `error` and ends the track.
    pub fn track<'a>(&mut self, image: impl Into<GrayView<'a>>, name: &str) -> DetectionResult {
        self.track_with(image, name, &mut NoObserver)
    }

    /// [`Tracker::track`] with an observer (each stage's time, the scored
    /// candidates of the attempt that gave the result).
    pub fn track_with<'a>(
        &mut self,
        image: impl Into<GrayView<'a>>,
        name: &str,
        observer: &mut impl Observer,
    ) -> DetectionResult {
        let image = image.into();
        let t0 = Instant::now();
        let deadline = self.options.budget.and_then(|b| t0.checked_add(b));
        let attempt = match (&self.prior, self.pipeline.check_size(image)) {
            (Some(prior), Ok(())) => self.attempt(image, name, prior, deadline, t0, observer),
            _ => None,
        };
        let (tracked, windows_best) = match attempt {
            Some((r, true)) => (Some(r), None),
            // The windows' test ran and did not identify: the frame is
            // tested a second time, in full.
            Some((r, false)) => (None, Some(r.best_false_alarm_bound)),
            None => (None, None),
        };
        let mut result = match tracked {
            Some(r) => r,
            None => {
                let options = DetectOptions {
                    threads: self.options.threads,
                    // What is left of the frame's budget.
                    budget: deadline.map(|d| d.saturating_duration_since(Instant::now())),
                };
                let spent = ms(t0.elapsed());
                let mut r = self.pipeline.detect_with(image, name, &options, observer);
                r.timing_ms.total += spent;
                if let Some(windows_best) = windows_best {
                    tested_twice(&mut r, windows_best, self.pipeline.max_false_alarms());
                }
                r
            }
        };
        result.frame = Some(self.frame);
        self.frame += 1;
        self.prior = match (&result.status, &result.pose) {
            (Status::Identified, Some(p)) => {
                let velocity = self
                    .prior
                    .as_ref()
                    .filter(|q| q.age == 1)
                    .map(|q| p.object_to_camera * q.pose.inverse());
                Some(Prior {
                    pose: p.object_to_camera,
                    velocity,
                    age: 1,
                })
            }
            _ => None,
        };
        result
    }

    /// The windows' attempt alone: what [`Tracker::track`] would make of
    /// this frame from `prior` before any full detection (which does not
    /// run), whatever its status; the tracker's own state is untouched.
    /// For checking the tracked attempt's false-alarm bound on null data
    /// (`itertag track --null-priors`): its `best_false_alarm_bound` is
    /// the smallest bound any hypothesis in the windows reached. An
    /// identification whose marks are not all inside the windows is
    /// `rejected` here (`track` would detect the frame in full).
    pub fn try_prior<'a>(
        &self,
        image: impl Into<GrayView<'a>>,
        name: &str,
        prior: &Prior,
    ) -> DetectionResult {
        let image = image.into();
        let t0 = Instant::now();
        let timing = |t0: Instant| Timing {
            total: ms(t0.elapsed()),
            ..Timing::default()
        };
        if let Err(message) = self.pipeline.check_size(image) {
            return DetectionResult::error(name, message, timing(t0));
        }
        let deadline = self.options.budget.and_then(|b| t0.checked_add(b));
        match self.attempt(image, name, prior, deadline, t0, &mut NoObserver) {
            Some((r, _)) => r,
            None => {
                let mut r = DetectionResult::error(name, String::new(), timing(t0));
                r.status = Status::NotFound;
                r.error = None;
                r.reason = Some(format!(
                    "no windows' attempt: fewer than {} of the prior's marks fall on the image, the time ran out in the candidate stage, or the filter failed",
                    crate::verify::MIN_CONFIRMED
                ));
                r
            }
        }
    }

    /// The windows' attempt: its result, and whether it is accepted
    /// (identified, its marks all inside the windows); `None` when too
    /// few windows fall on the image, the time ran out in the candidate
    /// stage or a stage failed (a full detection follows).
    fn attempt(
        &self,
        image: GrayView<'_>,
        name: &str,
        prior: &Prior,
        deadline: Option<Instant>,
        t0: Instant,
        observer: &mut impl Observer,
    ) -> Option<(DetectionResult, bool)> {
        let bundle = self.pipeline.bundle();
        let c = &bundle.constellation;
        let windows = self.windows(image, &prior.predicted(), prior);
        if windows.len() < crate::verify::MIN_CONFIRMED {
            return None;
        }
        let (candidates, searched) = self
            .pipeline
            .detector()
            .detect_in_windows(image, &windows, deadline)
            .ok()??;
        let t1 = Instant::now();
        let scored = bundle.filter.score(candidates).ok()?;
        let t2 = Instant::now();
        let mut outcome = identify_within(
            c,
            &bundle.verification,
            &bundle.identifier,
            &scored,
            Some(&searched),
            deadline,
        );
        let identified = outcome.status == Status::Identified;
        let accepted = identified && self.covered(&outcome, &searched);
        if identified && !accepted {
            outcome.status = Status::Rejected;
            outcome.reason = Some(OUTSIDE_WINDOWS.into());
        }
        let (t_cand, t_filter) = (ms(t1 - t0), ms(t2 - t1));
        if accepted {
            observer.stage_done(Stage::Candidates, t_cand);
            observer.stage_done(Stage::Filter, t_filter);
            observer.scored(&scored);
            observer.stage_done(Stage::Identify, outcome.identify_ms);
            observer.stage_done(Stage::Pose, outcome.pose_ms);
        }
        let mut result = self.pipeline.result(name, &scored, &outcome);
        if accepted {
            result.method = Some(Method::Tracked);
        }
        result.timing_ms = Timing {
            decode: 0.0,
            candidates: t_cand,
            filter: t_filter,
            identify: outcome.identify_ms,
            pose: outcome.pose_ms,
            total: ms(t0.elapsed()),
        };
        Some((result, accepted))
    }

    /// A window around each mark `predicted` expects facing the camera
    /// near the image: half-size [`WINDOW_DIAMETERS`] projected diameters,
    /// plus the gathering radius, plus a margin for the prediction's error
    /// ([`MIN_MARGIN_PX`], or the mark's predicted motion when larger).
    fn windows(&self, image: GrayView<'_>, predicted: &Isometry3<f64>, prior: &Prior) -> Vec<Roi> {
        let c = &self.pipeline.bundle().constellation;
        let gates = &self.pipeline.bundle().verification.gates;
        let last = c.expected_marks(&prior.pose);
        c.expected_marks(predicted)
            .iter()
            .zip(&last)
            .filter_map(|(e, l)| {
                let q = e.facing_centre()?;
                if e.camera_mm.z <= 0.0 {
                    return None;
                }
                let motion = l.centre_px.map_or(0.0, |p| (q - p).norm());
                let half = WINDOW_DIAMETERS * e.diameter_px
                    + gates.gathering_radius(e.diameter_px)
                    + MIN_MARGIN_PX.max(MARGIN_PER_MOTION * motion);
                let roi = Roi::around(
                    q.x - half,
                    q.y - half,
                    q.x + half,
                    q.y + half,
                    image.width(),
                    image.height(),
                );
                (!roi.is_empty()).then_some(roi)
            })
            .collect()
    }

    /// Whether the answer and every pose the decision weighed it against
    /// ([`Outcome::weighed`]: other verified hypotheses, the uniqueness
    /// test's runner-up poses) expect their marks inside the searched
    /// windows: the verifier then saw every place any of them looked for
    /// a candidate. Otherwise the full frame must decide.
    fn covered(&self, outcome: &Outcome, searched: &[Roi]) -> bool {
        let bundle = self.pipeline.bundle();
        let Some(v) = &outcome.verified else {
            return false;
        };
        std::iter::once(&v.object_to_camera)
            .chain(&outcome.weighed)
            .all(|pose| {
                marks_inside(
                    &bundle.constellation,
                    &bundle.verification.gates,
                    pose,
                    searched,
                )
            })
    }
}

/// The bounds of a frame tested twice: first in its windows at threshold
/// `threshold` (not identified there; `windows_best` the smallest bound a
/// hypothesis reached), then in full (`r`). By the union bound the frame's
/// false alarms are those of both tests: the answer's bound is its own
/// plus what the windows' test could have spent (`threshold`), and the
/// best bound is the windows' own where that test would have accepted it,
/// else `threshold` plus the full test's best. Under the null either way
/// at most `s` frames in expectation get a bound `<= s`, for every `s`.
fn tested_twice(r: &mut DetectionResult, windows_best: Option<f64>, threshold: f64) {
    r.false_alarm_bound = r.false_alarm_bound.map(|b| b + threshold);
    let full = r.best_false_alarm_bound.map(|b| b + threshold);
    let windows = windows_best.filter(|&b| b < threshold);
    r.best_false_alarm_bound = match (windows, full) {
        (Some(w), Some(f)) => Some(w.min(f)),
        (w, f) => w.or(f),
    };
}

/// Whether every mark `pose` expects on the image lies, with the reach of
/// the verifier's gathering around it (the widest of its rounds) and its
/// disc, inside one of `searched` (clipped to the image, as the windows
/// are).
pub fn marks_inside(
    c: &Constellation,
    gates: &AcceptanceGates,
    pose: &Isometry3<f64>,
    searched: &[Roi],
) -> bool {
    let (w, h) = (
        f64::from(c.camera.width) - 1.0,
        f64::from(c.camera.height) - 1.0,
    );
    c.expected_marks(pose).iter().all(|e| {
        let Some(q) = e.visible_centre(c) else {
            return true;
        };
        let reach =
            gates.gather_factor.max(REGATHER_FACTOR) * gates.confirmation_radius(e.diameter_px);
        let r = 0.5 * e.diameter_px + reach;
        let (x0, y0) = ((q.x - r).max(0.0), (q.y - r).max(0.0));
        let (x1, y1) = ((q.x + r).min(w), (q.y + r).min(h));
        searched
            .iter()
            .any(|s| s.contains(x0, y0) && s.contains(x1, y1))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    fn flange() -> Constellation {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        Constellation::load(root.join("../../configs/pipe_flange.json")).expect("config")
    }

    #[test]
    fn a_frame_tested_twice_reports_the_sum_of_its_tests() {
        let with = |bound: Option<f64>, best: Option<f64>| {
            let mut r = DetectionResult::error("f", String::new(), Timing::default());
            r.false_alarm_bound = bound;
            r.best_false_alarm_bound = best;
            r
        };
        let t = 1e-3;
        // Identified in full after the windows' test: the windows' share
        // (up to the threshold) is added to its bound.
        let mut r = with(Some(2e-4), Some(2e-4));
        tested_twice(&mut r, Some(5e-2), t);
        assert_eq!(r.false_alarm_bound, Some(2e-4 + t));
        assert_eq!(r.best_false_alarm_bound, Some(2e-4 + t));
        // The windows held a hypothesis below the threshold (refused for
        // another reason): the best bound is that one.
        let mut r = with(None, Some(4e-1));
        tested_twice(&mut r, Some(4e-4), t);
        assert_eq!(r.false_alarm_bound, None);
        assert_eq!(r.best_false_alarm_bound, Some(4e-4));
        // Nothing reached either test.
        let mut r = with(None, None);
        tested_twice(&mut r, None, t);
        assert_eq!(r.best_false_alarm_bound, None);
        // Only the windows' test, above the threshold: it cannot count.
        let mut r = with(None, None);
        tested_twice(&mut r, Some(2e-3), t);
        assert_eq!(r.best_false_alarm_bound, None);
    }

    #[test]
    fn the_prediction_applies_the_motion_once_per_frame_of_age() {
        let pose = Isometry3::translation(0.0, 0.0, 600.0);
        let step = Isometry3::translation(2.0, -1.0, 0.5);
        let mut prior = Prior {
            pose,
            velocity: Some(step),
            age: 1,
        };
        let close = |a: Isometry3<f64>, b: Vector3<f64>| (a.translation.vector - b).norm() < 1e-9;
        assert!(close(prior.predicted(), Vector3::new(2.0, -1.0, 600.5)));
        prior.age = 3;
        assert!(close(prior.predicted(), Vector3::new(6.0, -3.0, 601.5)));
        // An age past a dropped track's extrapolates no further.
        prior.age = u64::MAX;
        let most = (MAX_GAP_FRAMES + 1) as f64;
        assert!(close(
            prior.predicted(),
            Vector3::new(2.0 * most, -most, 600.0 + 0.5 * most)
        ));
        assert_eq!(Prior::at(pose).predicted(), pose);
    }

    #[test]
    fn marks_are_inside_only_with_their_whole_reach() {
        let c = flange();
        let gates = AcceptanceGates::default();
        let pose = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 700.0),
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let marks: Vec<_> = c
            .expected_marks(&pose)
            .into_iter()
            .filter_map(|e| e.visible_centre(&c).map(|q| (q, e.diameter_px)))
            .collect();
        assert!(marks.len() >= 4, "the flange is seen head-on");
        let window = |q: nalgebra::Point2<f64>, half: f64| {
            Roi::around(
                q.x - half,
                q.y - half,
                q.x + half,
                q.y + half,
                c.camera.width as usize,
                c.camera.height as usize,
            )
        };
        let reach = |d: f64| {
            0.5 * d + gates.gather_factor.max(REGATHER_FACTOR) * gates.confirmation_radius(d)
        };
        let wide: Vec<Roi> = marks
            .iter()
            .map(|&(q, d)| window(q, reach(d) + 1.0))
            .collect();
        assert!(marks_inside(&c, &gates, &pose, &wide));
        // One window a pixel short of its mark's reach: not inside.
        let mut short = wide.clone();
        short[0] = window(marks[0].0, reach(marks[0].1) - 1.5);
        assert!(!marks_inside(&c, &gates, &pose, &short));
        // One mark without a window: not inside.
        assert!(!marks_inside(&c, &gates, &pose, &wide[1..]));
    }
}
