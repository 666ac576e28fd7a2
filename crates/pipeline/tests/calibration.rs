//! The false-alarm bound keeps its promise on a small null set: frames of
//! dense random mark-like blobs (bright ellipses of random size, axis
//! ratio and direction, blurred, on a dark ground), detected with a bundle
//! trained on the committed real-video frames. An NFA is an expected
//! number of false alarms per frame: over `N` null frames, about `N t` at
//! most may have a best hypothesis with bound `<= t` (more than a Poisson
//! count of that mean exceeds with probability 1e-3 fails), and as many
//! as `N * max_false_alarms` allows may be identified (these are adversarial frames:
//! dozens of mark-like blobs in every orientation). (`scripts/reproduce`
//! runs the same check on over 10 000 null frames of rendered scenes,
//! other parts' marks and real photographs: `reports/calibration.md`.)

use std::path::Path;

use itertag_core::{
    Candidate, CandidateFeatures, Constellation, Dataset, GrayImage, HalfMaxBlob, Rng,
    ScoredCandidate,
};
use itertag_pipeline::verify::VerifyParams;
use itertag_pipeline::{Pipeline, Status};

mod common;

/// Null frames drawn.
const FRAMES: usize = 600;

/// A frame of `blobs` bright ellipses (semi-axes 3-10 px, any ratio down
/// to 0.25, any direction) on grey 40, box-blurred once (3x3).
fn clutter(rng: &mut Rng, width: usize, height: usize) -> GrayImage {
    clutter_with(rng, width, height, &[])
}

/// [`clutter`] with, besides, a bright disc of radius `r` at each `(x, y,
/// r)` of `extra` (squashed to a random axis ratio down to 0.6).
fn clutter_with(
    rng: &mut Rng,
    width: usize,
    height: usize,
    extra: &[(f64, f64, f64)],
) -> GrayImage {
    let mut pixels = vec![40u8; width * height];
    let blobs = 60 + rng.below(100);
    let mut ellipses = Vec::new();
    for _ in 0..blobs {
        let (cx, cy) = (
            rng.range(10.0, width as f64 - 10.0),
            rng.range(10.0, height as f64 - 10.0),
        );
        let a = rng.range(3.0, 10.0);
        let b = a * rng.range(0.25, 1.0);
        ellipses.push((cx, cy, a, b));
    }
    for &(cx, cy, r) in extra {
        ellipses.push((cx, cy, r, r * rng.range(0.6, 1.0)));
    }
    for (cx, cy, a, b) in ellipses {
        let th = rng.range(0.0, std::f64::consts::PI);
        let level = 150 + rng.below(106) as u8;
        let (c, s) = (th.cos(), th.sin());
        let reach = a.ceil() as i64 + 1;
        for y in (cy as i64 - reach)..=(cy as i64 + reach) {
            for x in (cx as i64 - reach)..=(cx as i64 + reach) {
                if x < 0 || y < 0 || x >= width as i64 || y >= height as i64 {
                    continue;
                }
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let (u, v) = (dx * c + dy * s, -dx * s + dy * c);
                if (u / a).powi(2) + (v / b).powi(2) <= 1.0 {
                    pixels[y as usize * width + x as usize] = level;
                }
            }
        }
    }
    let mut blurred = pixels.clone();
    for y in 1..height - 1 {
        for x in 1..width - 1 {
            let mut sum = 0u32;
            for (dx, dy) in (0..9).map(|k| (k % 3, k / 3)) {
                sum += u32::from(pixels[(y + dy - 1) * width + x + dx - 1]);
            }
            blurred[y * width + x] = (sum / 9) as u8;
        }
    }
    GrayImage::new(width, height, blurred).expect("frame")
}

/// The count a Poisson variable of mean `mean` exceeds with probability
/// under 1e-3: the most null frames under a threshold that are still
/// consistent with the bound's promise (an expected count).
fn poisson_limit(mean: f64) -> usize {
    // Terms summed from their logarithms: `exp(-mean)` underflows for
    // means in the hundreds.
    let (mut k, mut ln_term) = (0usize, -mean);
    let mut cumulative = ln_term.exp();
    while 1.0 - cumulative >= 1e-3 {
        k += 1;
        ln_term += (mean / k as f64).ln();
        cumulative += ln_term.exp();
    }
    k
}

#[test]
fn poisson_limits_are_right() {
    // P(X > 0) for mean 1e-4 is 1e-4; P(X > 4) for mean 0.6 is 3.9e-4 but
    // P(X > 3) is 3.4e-3.
    assert_eq!(poisson_limit(1e-4), 0);
    assert_eq!(poisson_limit(0.6), 4);
    assert_eq!(poisson_limit(6.0), 15);
    // A mean of 1400 (14 000 frames at 1e-1): about 3.1 standard
    // deviations above it, not an endless loop.
    let big = poisson_limit(1400.0);
    assert!((1500..1530).contains(&big), "{big}");
}

#[test]
fn the_bound_keeps_its_promise_on_dense_clutter() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/four_dots_video");
    let dataset = Dataset::load(&root).expect("the committed video frames");
    let pipeline = Pipeline::new(common::train_bundle(&dataset));
    let c = &dataset.constellation;
    let mut rng = Rng::for_stream(11, 0xca1);
    let (w, h) = (c.camera.width as usize, c.camera.height as usize);
    let mut bounds = Vec::new();
    let mut identified = 0;
    for k in 0..FRAMES {
        let frame = clutter(&mut rng, w, h);
        let r = pipeline.detect_image(&frame, &format!("clutter {k}"));
        identified += usize::from(r.status == Status::Identified);
        bounds.push(r.best_false_alarm_bound.unwrap_or(f64::INFINITY));
    }
    for t in [1e-1, 3e-2, 1e-2, 3e-3] {
        let observed = bounds.iter().filter(|&&b| b <= t).count();
        let promised = FRAMES as f64 * t;
        let limit = poisson_limit(promised);
        assert!(
            observed <= limit,
            "{observed} of {FRAMES} null frames have a bound <= {t:e}: the bound promises {promised:.1} on average, and more than {limit} has a chance under 1e-3"
        );
    }
    // The acceptance threshold (1e-3) promises at most one false
    // identification per thousand such frames.
    let promised = FRAMES as f64 * VerifyParams::default().gates.max_false_alarms;
    assert!(
        identified <= poisson_limit(promised),
        "{identified} of {FRAMES} clutter frames identified: the threshold promises {promised:.1} on average"
    );
    let reached = bounds.iter().filter(|b| b.is_finite()).count();
    println!("dense clutter frames: {FRAMES}, {reached} reached the test, {identified} identified");
    assert!(
        reached >= 5,
        "{reached} null frames produced a hypothesis that reached the acceptance test (5 needed): the check is vacuous"
    );
}

#[test]
fn the_tracked_attempt_keeps_its_promise_on_dense_clutter() {
    // The windows' attempt alone (`Tracker::try_prior`), from priors at
    // random poses of the working range moving a little, on the same kind
    // of frames with a mark-like blob in each window: its bound must keep
    // the same promise over the attempts.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/four_dots_video");
    let dataset = Dataset::load(&root).expect("the committed video frames");
    let pipeline = Pipeline::new(common::train_bundle(&dataset));
    let tracker = itertag_pipeline::Tracker::new(&pipeline, Default::default());
    let c = &dataset.constellation;
    let mut rng = Rng::for_stream(12, 0x7ac);
    let (w, h) = (c.camera.width as usize, c.camera.height as usize);
    let (mut bounds, mut identified) = (Vec::new(), 0);
    for _ in 0..FRAMES * 2 {
        let prior = itertag_pipeline::track::random_prior(&c.working_range, &mut rng);
        // The worst null for a tracker: the part gone, and a mark-sized
        // blob in every window, anywhere in it (up to the window's
        // half-size from the predicted centre), among the usual clutter.
        let blobs: Vec<(f64, f64, f64)> = c
            .expected_marks(&prior.predicted())
            .iter()
            .filter_map(|e| {
                let q = e.visible_centre(c)?;
                let off = 0.5 * e.diameter_px + 10.0;
                Some((
                    q.x + rng.range(-off, off),
                    q.y + rng.range(-off, off),
                    0.5 * e.diameter_px * rng.range(0.7, 1.3),
                ))
            })
            .collect();
        let frame = clutter_with(&mut rng, w, h, &blobs);
        let r = tracker.try_prior(&frame, "clutter", &prior);
        identified += usize::from(r.status == Status::Identified);
        bounds.push(r.best_false_alarm_bound.unwrap_or(f64::INFINITY));
    }
    let n = bounds.len();
    let reached = bounds.iter().filter(|b| b.is_finite()).count();
    for t in [1e-1, 3e-2, 1e-2, 3e-3] {
        let observed = bounds.iter().filter(|&&b| b <= t).count();
        // Counted over the attempts that reached the test (a stricter
        // check than over all of them).
        let promised = reached as f64 * t;
        let limit = poisson_limit(promised);
        assert!(
            observed <= limit,
            "{observed} of {reached} tracked attempts reaching the test (of {n}) have a bound <= {t:e}: the bound promises {promised:.1} on average, and more than {limit} has a chance under 1e-3"
        );
    }
    let promised = reached as f64 * VerifyParams::default().gates.max_false_alarms;
    assert!(
        identified <= poisson_limit(promised),
        "{identified} of {n} tracked attempts on clutter identified"
    );
    assert!(
        reached >= 5,
        "only {reached} of {n} tracked attempts reached the acceptance test: the check is too weak"
    );
    let mut finite: Vec<f64> = bounds.iter().copied().filter(|b| b.is_finite()).collect();
    finite.sort_by(f64::total_cmp);
    eprintln!(
        "tracked attempts on dense clutter: {n}, {reached} reached the test, {identified} identified; smallest bounds {:?}",
        &finite[..finite.len().min(5)]
    );
}

/// A decoy frame at the candidate level: `count` mark-like candidates
/// (round, the size the part's marks have at a pose drawn from the working
/// range, all kept with one score) placed uniformly over the part's
/// footprint at that pose widened by two mark diameters: the clutter the
/// acceptance test's null describes, crowded where a hypothesis looks.
fn decoy_candidates(c: &Constellation, rng: &mut Rng, count: usize) -> Vec<ScoredCandidate> {
    let pose = c.working_range.sample_object_to_camera(rng);
    let marks = c.expected_marks(&pose);
    let centres: Vec<_> = marks.iter().filter_map(|e| e.centre_px).collect();
    let d = marks.iter().map(|e| e.diameter_px).fold(0.0, f64::max);
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for q in &centres {
        (x0, y0, x1, y1) = (x0.min(q.x), y0.min(q.y), x1.max(q.x), y1.max(q.y));
    }
    let (w, h) = (
        f64::from(c.camera.width) - 1.0,
        f64::from(c.camera.height) - 1.0,
    );
    let (x0, y0) = ((x0 - 2.0 * d).max(0.0), (y0 - 2.0 * d).max(0.0));
    let (x1, y1) = ((x1 + 2.0 * d).min(w), (y1 + 2.0 * d).min(h));
    (0..count)
        .map(|_| {
            let (x, y) = (
                rng.range(x0, x1.max(x0 + 1.0)),
                rng.range(y0, y1.max(y0 + 1.0)),
            );
            let area = std::f64::consts::FRAC_PI_4 * (d * rng.range(0.8, 1.2)).powi(2);
            ScoredCandidate {
                candidate: Candidate {
                    centre_px: nalgebra::Point2::new(x, y),
                    area_px: area.round() as usize,
                    bbox_px: [x as i32 - 3, y as i32 - 3, 7, 7],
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
        })
        .collect()
}

/// Decoy frames drawn, and candidates in each.
const DECOY_FRAMES: usize = 14_000;
const DECOYS: usize = 60;
/// Hypotheses that must reach the acceptance test over the decoy frames
/// for the check to have power.
const MIN_TESTED: usize = 300;

#[test]
fn the_bound_keeps_its_promise_on_decoys_where_hypotheses_reach_the_test() {
    // Null data with power: target-free scenes hardly ever form a
    // hypothesis that passes every step before the acceptance test, so a
    // check on them says nothing of the test itself. Here mark-like
    // decoys crowd where the part would be, and hundreds of hypotheses
    // reach the test (printed); its promise is checked on them.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/four_dots_video");
    let dataset = Dataset::load(&root).expect("the committed video frames");
    let pipeline = Pipeline::new(common::train_bundle(&dataset));
    let c = &dataset.constellation;
    let mut rng = Rng::for_stream(25, 0xdec0);
    let (mut tested, mut identified) = (0, 0);
    let mut bounds = Vec::new();
    for _ in 0..DECOY_FRAMES {
        let outcome = pipeline.identify(&decoy_candidates(c, &mut rng, DECOYS));
        tested += outcome.tested;
        identified += usize::from(outcome.status == Status::Identified);
        bounds.push(outcome.best_bound.unwrap_or(f64::INFINITY));
    }
    let n = bounds.len();
    let reached = bounds.iter().filter(|b| b.is_finite()).count();
    eprintln!(
        "decoy frames: {n}, {tested} hypotheses reached the acceptance test (in {reached} frames), {identified} identified"
    );
    assert!(
        tested >= MIN_TESTED,
        "only {tested} hypotheses reached the acceptance test on {n} decoy frames (at least {MIN_TESTED} needed): the check has no power"
    );
    for t in [1e-1, 3e-2, 1e-2, 3e-3] {
        let observed = bounds.iter().filter(|&&b| b <= t).count();
        let promised = n as f64 * t;
        let limit = poisson_limit(promised);
        assert!(
            observed <= limit,
            "{observed} of {n} decoy frames have a bound <= {t:e}: the bound promises {promised:.1} on average, and more than {limit} has a chance under 1e-3"
        );
    }
    let promised = n as f64 * pipeline.max_false_alarms();
    assert!(
        identified <= poisson_limit(promised),
        "{identified} of {n} decoy frames identified: the threshold promises {promised:.2} on average"
    );
}
