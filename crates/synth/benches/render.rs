//! Rendering speed: one 720 x 576 image (scene + optics + sensor), PNG
//! encoding, and a whole dataset on all cores, in one run.
//!
//! `cargo bench -p itertag-synth` prints time per image; images per second
//! is its inverse (criterion's `thrpt` line). Results are recorded in the
//! crate's BENCHMARKS.md.

use std::path::Path;

use criterion::{Criterion, Throughput, criterion_main};
use itertag_core::Constellation;
use itertag_synth::{DatasetRequest, Renderer, SceneOptions, write_dataset};

fn config(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(format!("{name}.json"))
}

fn bench(c: &mut Criterion) {
    let options = SceneOptions {
        occlusion_probability: 0.3,
        no_marks: false,
    };
    let mut group = c.benchmark_group("synth");
    group.throughput(Throughput::Elements(1));
    group.sample_size(20);
    for name in ["knuckle", "pipe_flange"] {
        let constellation = Constellation::load(config(name)).expect("config");
        let renderer = Renderer::new(&constellation, 1);
        let mut i = 0u64;
        group.bench_function(format!("render_one_image/{name}"), |b| {
            b.iter(|| {
                i += 1;
                renderer.render(i, i, &options)
            })
        });
        let image = renderer.render(1, 1, &options);
        group.bench_function(format!("encode_png/{name}"), |b| {
            b.iter(|| Renderer::encode_png(&image).expect("png"))
        });
    }
    const IMAGES: usize = 40;
    group.throughput(Throughput::Elements(IMAGES as u64));
    group.sample_size(10);
    let tmp = tempfile::tempdir().expect("tmp");
    for threads in [1, 2] {
        group.bench_function(
            format!("write_dataset_{IMAGES}_images/{threads}_threads"),
            |b| {
                b.iter(|| {
                    let request = DatasetRequest {
                        config_path: config("knuckle"),
                        out: tmp.path().join("ds"),
                        images: IMAGES,
                        train: 8,
                        seed: 1,
                        scene: options,
                        repeats: 1,
                        threads,
                        force: true,
                        impostor: None,
                    };
                    write_dataset(&request, &|| {}).expect("dataset")
                })
            },
        );
    }
    group.finish();
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
use group::benches;
criterion_main!(benches);
