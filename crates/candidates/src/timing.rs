//! Where the stage's time goes, step by step, against bare default MSER on
//! the same frames (an ignored test, run by hand):
//!
//! ```text
//! cargo test --release -p itertag-candidates --lib timing -- --ignored --nocapture
//! ```

use std::path::{Path, PathBuf};
use std::time::Instant;

use itertag_core::{Appearance, Constellation, GrayImage};
use itertag_synth::{Renderer, SceneOptions};

use crate::{CandidateDetector, CandidateParams, features, mser};

/// Runs of each frame set (the fastest counts).
const ROUNDS: usize = 5;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn video() -> (Constellation, Vec<GrayImage>) {
    let dir = root().join("tests/fixtures/four_dots_video");
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir.join("frames"))
        .expect("frames")
        .map(|e| e.expect("entry").path())
        .collect();
    paths.sort();
    let frames = paths
        .iter()
        .map(|p| crate::read_image(p).expect("frame"))
        .collect();
    let c = Constellation::load(dir.join("constellation.json")).expect("config");
    (c, frames)
}

fn rendered(name: &str, n: u64) -> (Constellation, Vec<GrayImage>) {
    let c = Constellation::load(root().join(format!("configs/{name}.json"))).expect("config");
    let renderer = Renderer::new(&c, 1);
    let options = SceneOptions {
        occlusion_probability: 0.3,
        no_marks: false,
    };
    let frames = (0..n)
        .map(|i| {
            let r = renderer.render(i, i, &options);
            GrayImage::new(r.width, r.height, r.pixels).expect("image")
        })
        .collect();
    (c, frames)
}

/// Busy frames (as the bench's): grey noise of 20 levels over a sine
/// texture, thousands of MSER regions, with the knuckle's settings.
fn busy(n: u64) -> (Constellation, Vec<GrayImage>) {
    let c = Constellation::load(root().join("configs/knuckle.json")).expect("config");
    let frames = (0..n)
        .map(|seed| {
            let mut rng = itertag_core::Rng::new(seed);
            let (w, h) = (720usize, 576usize);
            let pixels = (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f64, (i / w) as f64);
                    let noise: f64 = (0..4).map(|_| rng.uniform() - 0.5).sum::<f64>() * 34.6;
                    (128.0 + 30.0 * (0.11 * x).sin() * (0.07 * y).cos() + noise)
                        .round()
                        .clamp(0.0, 255.0) as u8
                })
                .collect();
            GrayImage::new(w, h, pixels).expect("image")
        })
        .collect();
    (c, frames)
}

/// Milliseconds per frame of each step, and the counts behind them.
#[derive(Default)]
struct Split {
    bare: f64,
    detect: f64,
    noise: f64,
    mser: f64,
    nesting: f64,
    quick: f64,
    describe: f64,
    regions: usize,
    members: usize,
    candidates: usize,
    nests: usize,
    described_px: usize,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// The detector's settings on the frames' size, printed once.
fn print_settings(d: &CandidateDetector, image: &GrayImage) {
    let view = image.view();
    println!(
        "  {}x{}: band overlap {} rows, {} bands asked, smoothing sigma {:.2} px, area limits {:?}",
        view.width(),
        view.height(),
        d.band_overlap_px(),
        d.params.mser_bands,
        d.smoothing_sigma_px(view),
        d.area_limits_px
    );
}

fn split(constellation: &Constellation, frames: &[GrayImage]) -> Split {
    let d = CandidateDetector::new(constellation, CandidateParams::default());
    let sign = match d.expected.appearance {
        Appearance::Bright => 1.0,
        Appearance::Dark => -1.0,
    };
    let mut s = Split::default();
    if let Some(image) = frames.first() {
        print_settings(&d, image);
    }
    // Per frame and step, the fastest of the rounds (the VM is shared).
    let mut best = vec![[f64::INFINITY; 7]; frames.len()];
    for _ in 0..ROUNDS {
        for (image, best) in frames.iter().zip(&mut best) {
            let mut times = [0.0; 7];
            let view = image.view();
            let t = Instant::now();
            std::hint::black_box(crate::bare_default_mser(image).expect("mser"));
            times[0] = ms(t);
            let t = Instant::now();
            let found = d.detect(image).expect("detect");
            times[1] = ms(t);
            let t = Instant::now();
            let sigma = d.smoothing_sigma_px(view);
            times[2] = ms(t);
            let t = Instant::now();
            let mut regions = mser::regions(
                view,
                d.expected.appearance,
                &d.params,
                d.area_limits_px,
                sigma,
                d.band_overlap_px(),
                1,
            )
            .expect("mser");
            times[3] = ms(t);
            s.regions += regions.len();
            let t = Instant::now();
            let nests = d.nests(view, sign, &mut regions);
            times[4] = ms(t);
            s.nests += nests.len();
            let t = Instant::now();
            let mut chosen = Vec::with_capacity(nests.len());
            for nest in &nests {
                s.members += nest.len();
                chosen.push(d.choose(view, nest, &regions, sign));
            }
            times[5] = ms(t);
            let t = Instant::now();
            let mut n = 0;
            for &ri in &chosen {
                s.described_px += regions[ri].len();
                n += features::describe(
                    view,
                    &regions[ri],
                    d.expected.appearance,
                    d.expected.typical_area_px(),
                    d.expected.mark_area_range_px(),
                )
                .is_some() as usize;
            }
            times[6] = ms(t);
            assert_eq!(n, found.len());
            s.candidates += n;
            for (b, t) in best.iter_mut().zip(times) {
                *b = b.min(t);
            }
        }
    }
    let k = frames.len() as f64;
    for (i, v) in [
        &mut s.bare,
        &mut s.detect,
        &mut s.noise,
        &mut s.mser,
        &mut s.nesting,
        &mut s.quick,
        &mut s.describe,
    ]
    .into_iter()
    .enumerate()
    {
        *v = best.iter().map(|b| b[i]).sum::<f64>() / k;
    }
    s.regions /= ROUNDS * frames.len();
    s.members /= ROUNDS * frames.len();
    s.candidates /= ROUNDS * frames.len();
    s.described_px /= s.nests.max(1);
    s.nests /= ROUNDS * frames.len();
    s
}

#[test]
#[ignore = "a measurement, run by hand with --nocapture"]
fn timing_split() {
    println!(
        "| frames | bare MSER | detect | ratio | noise est. | MSER+blur | nests | nest choice | describe | regions | nests | nest members | mean area described | candidates |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (name, (c, frames)) in [
        ("video 384x288 (16)", video()),
        ("knuckle 720x576 (16)", rendered("knuckle", 16)),
        ("pipe_flange 720x576 (16)", rendered("pipe_flange", 16)),
        ("busy noise 720x576 (4)", busy(4)),
    ] {
        let s = split(&c, &frames);
        println!(
            "| {name} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} | {} | {} | {} |",
            s.bare,
            s.detect,
            s.detect / s.bare,
            s.noise,
            s.mser,
            s.nesting,
            s.quick,
            s.describe,
            s.regions,
            s.nests,
            s.members,
            s.described_px,
            s.candidates
        );
    }
}

/// `detect` alone on the video frames, many times: a target for `perf
/// record` (`--test-threads 1`, `ITERTAG_PROFILE_SET=knuckle` or
/// `pipe_flange` for rendered frames, `busy` for busy ones).
#[test]
#[ignore = "a profiling target, run by hand"]
fn detect_loop() {
    let (c, frames) = match std::env::var("ITERTAG_PROFILE_SET").as_deref() {
        Ok(name @ ("knuckle" | "pipe_flange")) => rendered(name, 16),
        Ok("busy") => busy(4),
        _ => video(),
    };
    let d = CandidateDetector::new(&c, CandidateParams::default());
    for _ in 0..40 {
        for image in &frames {
            std::hint::black_box(d.detect(image).expect("detect"));
        }
    }
}
