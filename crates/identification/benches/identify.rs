//! Identification speed: features + forward pass + assignment for the
//! 8-mark pipe flange, against the 50 us target of the identification issue.

use criterion::Criterion;
use itertag_core::{Constellation, Rng};
use itertag_identification::{TrainingOptions, synthetic_views, train};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let root = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/pipe_flange.json"
    );
    let constellation = Constellation::load(root).expect("config");
    let options = TrainingOptions {
        views: 400,
        max_iterations: 30,
        ..TrainingOptions::improved()
    };
    let identifier = train(&constellation, &options, |_, _| {}).expect("train");
    let mut rng = Rng::new(5);
    let view = synthetic_views(&constellation, 200, 0.2, 0.0, &mut rng)
        .into_iter()
        .find(|v| v.points.len() == 8)
        .expect("a view with all 8 marks");
    c.bench_function("identify 8 marks (pipe flange)", |b| {
        b.iter(|| {
            identifier
                .identify(black_box(&view.points))
                .expect("identify")
        })
    });
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
criterion::criterion_main!(group::benches);
