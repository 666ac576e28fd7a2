//! The candidate stage against bare default OpenCV MSER and PNG decoding,
//! on the same rendered 720 x 576 frames, in one run. Compare the times as
//! ratios: "stage / bare MSER" is the figure the issue sets a target for.
//! Also both on frame sets, cycling through them: the 16 committed frames
//! of the real 384 x 288 video, and 16 rendered frames with occluders per
//! use case.

use std::path::Path;

use criterion::{Criterion, criterion_main};
use itertag_candidates::{
    CandidateDetector, CandidateParams, bare_default_mser, decode_image, read_image,
};
use itertag_core::{Constellation, GrayImage};
use itertag_synth::{Renderer, SceneOptions};

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("candidates");
    group.sample_size(20);
    for (name, size) in [
        ("knuckle", None),
        ("pipe_flange", None),
        ("knuckle", Some((1280, 1024))),
    ] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs")
            .join(format!("{name}.json"));
        let mut constellation = Constellation::load(path).expect("config");
        let name = match size {
            // The same use case seen by a 1280 x 1024 camera of the same field of view.
            Some((w, h)) => {
                let cam = &mut constellation.camera;
                let s = f64::from(w) / f64::from(cam.width);
                (cam.width, cam.height) = (w, h);
                (cam.fx, cam.fy) = (cam.fx * s, cam.fy * s);
                (cam.cx, cam.cy) = ((f64::from(w) - 1.0) / 2.0, (f64::from(h) - 1.0) / 2.0);
                format!("{name}_{w}x{h}")
            }
            None => format!("{name}_720x576"),
        };
        let rendered = Renderer::new(&constellation, 1).render(3, 3, &SceneOptions::default());
        let png = Renderer::encode_png(&rendered).expect("png");
        let image = decode_image(&png, Path::new("bench.png")).expect("decode");
        let detector = CandidateDetector::new(&constellation, CandidateParams::default());
        group.bench_function(format!("decode_png/{name}"), |b| {
            b.iter(|| decode_image(&png, Path::new("bench.png")).expect("decode"))
        });
        group.bench_function(format!("bare_default_mser/{name}"), |b| {
            b.iter(|| bare_default_mser(&image).expect("mser"))
        });
        group.bench_function(format!("candidate_stage/{name}"), |b| {
            b.iter(|| detector.detect(&image).expect("detect"))
        });
    }
    group.finish();
}

/// Frames per rendered set.
const SET_FRAMES: u64 = 16;

/// Bare MSER and the stage on each frame set, cycling through its frames.
fn frame_sets(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut sets: Vec<(String, Constellation, Vec<GrayImage>)> = Vec::new();
    let video = root.join("tests/fixtures/four_dots_video");
    let mut paths: Vec<_> = std::fs::read_dir(video.join("frames"))
        .expect("frames")
        .map(|e| e.expect("entry").path())
        .collect();
    paths.sort();
    sets.push((
        "four_dots_video_384x288".into(),
        Constellation::load(video.join("constellation.json")).expect("config"),
        paths
            .iter()
            .map(|p| read_image(p).expect("frame"))
            .collect(),
    ));
    for name in ["knuckle", "pipe_flange"] {
        let constellation =
            Constellation::load(root.join(format!("configs/{name}.json"))).expect("config");
        let renderer = Renderer::new(&constellation, 1);
        let options = SceneOptions {
            occlusion_probability: 0.3,
            no_marks: false,
        };
        let frames = (0..SET_FRAMES)
            .map(|i| {
                let r = renderer.render(i, i, &options);
                GrayImage::new(r.width, r.height, r.pixels).expect("image")
            })
            .collect();
        sets.push((format!("{name}_720x576_occluded"), constellation, frames));
    }
    // Busy frames: grey noise of 20 levels around mid-grey over a sine
    // texture (thousands of MSER regions), with the knuckle's settings.
    let constellation = Constellation::load(root.join("configs/knuckle.json")).expect("config");
    let frames = (0..4)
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
    sets.push(("busy_noise_720x576".into(), constellation, frames));
    let mut group = c.benchmark_group("frame_sets");
    group.sample_size(30);
    for (name, constellation, frames) in &sets {
        let detector = CandidateDetector::new(constellation, CandidateParams::default());
        let mut k = 0;
        group.bench_function(format!("bare_default_mser/{name}"), |b| {
            b.iter(|| {
                k = (k + 1) % frames.len();
                bare_default_mser(&frames[k]).expect("mser")
            })
        });
        let mut k = 0;
        group.bench_function(format!("candidate_stage/{name}"), |b| {
            b.iter(|| {
                k = (k + 1) % frames.len();
                detector.detect(&frames[k]).expect("detect")
            })
        });
    }
    group.finish();
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench, super::frame_sets);
}
use group::benches;
criterion_main!(benches);
