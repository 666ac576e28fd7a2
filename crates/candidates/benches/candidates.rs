//! The candidate stage against bare default OpenCV MSER and PNG decoding,
//! on the same rendered 720 x 576 frames, in one run. Compare the times as
//! ratios: "stage / bare MSER" is the figure the issue sets a target for.

use std::path::Path;

use criterion::{Criterion, criterion_main};
use itertag_candidates::{CandidateDetector, CandidateParams, bare_default_mser, decode_image};
use itertag_core::Constellation;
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

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
use group::benches;
criterion_main!(benches);
