//! The whole pipeline per 720 x 576 image (PNG decoding included) against
//! bare default OpenCV MSER on the same image, a tracked frame against a
//! full detection of it, and batch throughput on one thread against all
//! cores, in one run. Compare as ratios: the pipeline
//! issue's targets are "pipeline / bare MSER <= 0.7" and "batch speed-up
//! with 2 cores > 1.8".

use std::path::Path;

use criterion::{Criterion, criterion_main};
use itertag_candidates::{CandidateDetector, CandidateParams, bare_default_mser, decode_image};
use itertag_core::metrics::training_labels;
use itertag_core::{Constellation, FeatureSet, GrayImage, ImageLabel, Split};
use itertag_filtering::{FilterModel, ForestParams};
use itertag_identification::{TrainingOptions, train};
use itertag_pipeline::verify::{VerifyParams, null_admissible_rate};
use itertag_pipeline::{
    DetectOptions, ModelBundle, NoObserver, Pipeline, Prior, Tracker, parallel,
};
use itertag_synth::{Renderer, SceneOptions};
use nalgebra::Isometry3;

/// Training images per use case (as `scripts/reproduce`'s train splits).
const TRAIN: usize = 80;
/// Test frames per use case, occluders included.
const TEST: usize = 16;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("pipeline");
    group.sample_size(20);
    for name in ["knuckle", "pipe_flange"] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../configs/{name}.json"));
        let constellation = Constellation::load(path).expect("config");
        let renderer = Renderer::new(&constellation, 1);
        let options = SceneOptions {
            occlusion_probability: 0.3,
            no_marks: false,
        };
        let renders: Vec<_> = (0..(TRAIN + TEST) as u64)
            .map(|i| renderer.render(i, i, &options))
            .collect();
        let pngs: Vec<Vec<u8>> = renders
            .iter()
            .map(|r| Renderer::encode_png(r).expect("png"))
            .collect();
        // A model trained like `itertag train` does: the filter on the
        // first 80 images, the identifier with its default views.
        let detector = CandidateDetector::new(&constellation, CandidateParams::default());
        let mut samples = Vec::new();
        let mut images = Vec::new();
        for (i, (r, png)) in renders.iter().zip(&pngs).take(TRAIN).enumerate() {
            let image = decode_image(png, Path::new("bench.png")).expect("decode");
            let label = ImageLabel {
                file: String::new(),
                split: Split::Train,
                object_to_camera: Some(r.object_to_camera),
                pose_group: None,
                markers: r.markers.clone(),
                labelled: true,
            };
            let cands = detector.detect(&image).expect("detect");
            let labels = training_labels(&constellation, &label, &cands);
            let before = samples.len();
            samples.extend(
                cands
                    .into_iter()
                    .zip(labels)
                    .filter_map(|(c, l)| l.map(|l| (c, l))),
            );
            images.resize(images.len() + samples.len() - before, i);
        }
        let filter = FilterModel::train_grouped(
            &samples,
            &images,
            FeatureSet::Extended,
            constellation.marker.appearance,
            &ForestParams::default(),
        )
        .expect("filter");
        let identifier =
            train(&constellation, &TrainingOptions::improved(), |_, _| {}).expect("identifier");
        let pipeline = Pipeline::new(ModelBundle {
            verification: {
                let mut p = VerifyParams::default();
                p.gates.null_admissible_rate = Some(null_admissible_rate(&constellation, 5000, 1));
                p
            },
            constellation: constellation.clone(),
            candidates: CandidateParams::default(),
            filter,
            identifier,
            format: itertag_pipeline::bundle::BUNDLE_FORMAT,
            assumed: Vec::new(),
            camera_file: None,
            augment: None,
        });
        let test: Vec<Vec<u8>> = pngs[TRAIN..].to_vec();
        let image = decode_image(&test[0], Path::new("bench.png")).expect("decode");
        group.bench_function(format!("bare_default_mser/{name}"), |b| {
            b.iter(|| bare_default_mser(&image).expect("mser"))
        });
        let mut k = 0;
        group.bench_function(format!("whole_pipeline_with_decode/{name}"), |b| {
            b.iter(|| {
                // Cycle through the test frames (easy and hard ones alike).
                k = (k + 1) % test.len();
                let image = decode_image(&test[k], Path::new("bench.png")).expect("decode");
                pipeline.detect_image(&image, "bench")
            })
        });
        let decoded: Vec<GrayImage> = test
            .iter()
            .map(|png| decode_image(png, Path::new("bench.png")).expect("decode"))
            .collect();
        let poses: Vec<_> = renders[TRAIN..]
            .iter()
            .map(|r| r.object_to_camera)
            .collect();
        bench_tracking(&mut group, name, &pipeline, &decoded, &poses);
        for (label, threads) in [("batch16_1_thread", 1), ("batch16_all_cores", 0)] {
            group.bench_function(format!("{label}/{name}"), |b| {
                b.iter(|| {
                    parallel::map(&test, threads, |png| {
                        let image = decode_image(png, Path::new("bench.png")).expect("decode");
                        // The frames fill the cores: each on one thread.
                        let one = DetectOptions {
                            threads: 1,
                            ..DetectOptions::default()
                        };
                        pipeline
                            .detect_with(&image, "bench", &one, &mut NoObserver)
                            .status
                    })
                })
            });
        }
    }
    // The committed frames of the real 4-dot video (384 x 288): a bundle
    // trained on its 8 train frames by the library's `train_bundle`, the
    // whole pipeline on its 8 test frames against bare MSER on them.
    let video = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/four_dots_video");
    let dataset = itertag_core::Dataset::load(&video).expect("video fixture");
    let options = itertag_pipeline::train::TrainOptions::new(1);
    let bundle =
        itertag_pipeline::train::train_bundle(&dataset, &options, &|_| {}).expect("video bundle");
    let pipeline = Pipeline::new(bundle);
    let frames: Vec<_> = dataset
        .images
        .iter()
        .filter(|l| l.split == Split::Test)
        .map(|l| itertag_candidates::read_image(&dataset.image_path(l)).expect("frame"))
        .collect();
    let mut k = 0;
    group.bench_function("bare_default_mser/four_dots_video", |b| {
        b.iter(|| {
            k = (k + 1) % frames.len();
            bare_default_mser(&frames[k]).expect("mser")
        })
    });
    let poses: Vec<_> = dataset
        .images
        .iter()
        .filter(|l| l.split == Split::Test)
        .map(|l| l.object_to_camera.expect("labelled pose"))
        .collect();
    bench_tracking(&mut group, "four_dots_video", &pipeline, &frames, &poses);
    // Every committed frame (16), one thread per frame, on one core and on
    // all: the video's 2-core speed-up.
    let all: Vec<GrayImage> = dataset
        .images
        .iter()
        .map(|l| itertag_candidates::read_image(&dataset.image_path(l)).expect("frame"))
        .collect();
    for (label, threads) in [("batch16_1_thread", 1), ("batch16_all_cores", 0)] {
        group.bench_function(format!("{label}/four_dots_video"), |b| {
            b.iter(|| {
                parallel::map(&all, threads, |image| {
                    let one = DetectOptions {
                        threads: 1,
                        ..DetectOptions::default()
                    };
                    pipeline
                        .detect_with(image, "bench", &one, &mut NoObserver)
                        .status
                })
            })
        });
    }
    group.finish();
}

/// `whole_pipeline/NAME`: a full detection of a decoded frame (the MSER
/// bands on all cores), cycling through `frames`. Then, on the frames a
/// tracker finds in its windows from a prior at their own labelled pose (a
/// tracker after a still frame; the others would be detected in full, and
/// are counted on stderr): `tracked_frame/NAME`, the tracked frame, and
/// `full_detection_of_tracked/NAME`, the full detection of the same frames.
fn bench_tracking(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    pipeline: &Pipeline,
    frames: &[GrayImage],
    poses: &[Isometry3<f64>],
) {
    let mut k = 0;
    group.bench_function(format!("whole_pipeline/{name}"), |b| {
        b.iter(|| {
            k = (k + 1) % frames.len();
            pipeline.detect_image(&frames[k], "bench")
        })
    });
    let mut tracker = Tracker::new(pipeline, DetectOptions::default());
    let tracked: Vec<usize> = (0..frames.len())
        .filter(|&k| {
            let r = tracker.try_prior(&frames[k], "bench", &Prior::at(poses[k]));
            r.method == Some(itertag_pipeline::verify::Method::Tracked)
        })
        .collect();
    eprintln!(
        "{name}: {} of {} frames found in the windows of a prior at their own pose",
        tracked.len(),
        frames.len()
    );
    if tracked.is_empty() {
        return;
    }
    let mut k = 0;
    group.bench_function(format!("full_detection_of_tracked/{name}"), |b| {
        b.iter(|| {
            k = (k + 1) % tracked.len();
            pipeline.detect_image(&frames[tracked[k]], "bench")
        })
    });
    let mut k = 0;
    group.bench_function(format!("tracked_frame/{name}"), |b| {
        b.iter(|| {
            k = (k + 1) % tracked.len();
            let i = tracked[k];
            tracker.set_prior(Some(Prior::at(poses[i])));
            tracker.track(&frames[i], "bench")
        })
    });
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
use group::benches;
criterion_main!(benches);
