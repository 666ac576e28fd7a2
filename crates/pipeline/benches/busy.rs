//! Busy frames: the whole pipeline on real photographs with hundreds to
//! thousands of MSER regions (`scripts/real_photos.py` writes them; not
//! committed), per frame against bare default OpenCV MSER on the same
//! frame, with and without a time budget; the median and 95th percentile of
//! the per-frame ratios, in one run.
//!
//! `cargo bench -p itertag-pipeline --bench busy -- [DIR] [BUDGET_MS]`:
//! DIR defaults to `datasets/real_photos/720x576` (from the workspace
//! root), BUDGET_MS to 25 (above a rendered knuckle frame's full detection,
//! about 17-20 ms on this VM: the budget is for the busy frames). Each frame's time is the median of 5 runs, on
//! one thread (MSER bands included), decoding excluded. The model is a
//! knuckle bundle trained on 40 rendered images, as `itertag train`
//! would make it. Skipped, with a note, when DIR is missing.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use itertag_candidates::{bare_default_mser, read_image};
use itertag_core::{Constellation, GrayImage};
use itertag_pipeline::train::{TrainOptions, train_bundle};
use itertag_pipeline::{DetectOptions, NoObserver, Pipeline};

/// Runs per measurement (the median is kept).
const RUNS: usize = 5;

fn median_ms(mut f: impl FnMut()) -> f64 {
    let mut times: Vec<f64> = (0..RUNS)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1000.0
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[RUNS / 2]
}

/// Linear interpolation between order statistics (NumPy's default).
fn percentile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let x = (v.len() - 1) as f64 * q;
    let i = x.floor() as usize;
    if i + 1 >= v.len() {
        return v[v.len() - 1];
    }
    v[i] + (v[i + 1] - v[i]) * (x - i as f64)
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    // Cargo passes `--bench`; the rest are ours.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let dir = args
        .first()
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("datasets/real_photos/720x576"));
    let budget_ms: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(25.0);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        eprintln!(
            "busy: skipped: {} is missing (run scripts/real_photos.py)",
            dir.display()
        );
        return;
    };
    let mut files: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    files.retain(|p| p.extension().is_some_and(|e| e == "png"));
    files.sort();
    let frames: Vec<GrayImage> = files.iter().filter_map(|p| read_image(p).ok()).collect();
    let constellation = Constellation::load(root.join("configs/knuckle.json")).expect("config");
    let tmp = std::env::temp_dir().join(format!("itertag-busy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let dataset = {
        let r = itertag_synth::DatasetRequest {
            config_path: root.join("configs/knuckle.json"),
            out: tmp.join("ds"),
            images: 40,
            train: 40,
            seed: 1,
            scene: itertag_synth::SceneOptions::default(),
            repeats: 1,
            threads: 0,
            force: true,
            impostor: None,
        };
        itertag_synth::write_dataset(&r, &|| {}).expect("render");
        itertag_core::Dataset::load(tmp.join("ds")).expect("dataset")
    };
    let bundle = train_bundle(&dataset, &TrainOptions::new(1), &|_| {}).expect("bundle");
    let pipeline = Pipeline::new(bundle);
    let frames: Vec<&GrayImage> = frames
        .iter()
        .filter(|f| {
            let c = &constellation.camera;
            f.width() == c.width as usize && f.height() == c.height as usize
        })
        .collect();
    let unbounded = DetectOptions {
        threads: 1,
        budget: None,
    };
    let bounded = DetectOptions {
        threads: 1,
        budget: Some(Duration::from_secs_f64(budget_ms / 1000.0)),
    };
    let (mut plain, mut capped, mut over, mut bare) = (Vec::new(), Vec::new(), 0usize, Vec::new());
    for frame in &frames {
        let mser = median_ms(|| {
            bare_default_mser(frame).expect("mser");
        });
        let full = median_ms(|| {
            pipeline.detect_with(*frame, "busy", &unbounded, &mut NoObserver);
        });
        let mut rejected = false;
        let cut = median_ms(|| {
            let r = pipeline.detect_with(*frame, "busy", &bounded, &mut NoObserver);
            rejected = r.reason.as_deref() == Some(itertag_pipeline::result::TIME_BUDGET);
        });
        over += usize::from(rejected);
        bare.push(mser);
        plain.push(full / mser);
        capped.push(cut / mser);
    }
    println!(
        "busy frames ({}, {} frames at the knuckle camera's size), whole pipeline / bare default MSER per frame:",
        dir.display(),
        frames.len()
    );
    println!(
        "  bare default MSER: median {:.1} ms, p95 {:.1} ms",
        percentile(&bare, 0.5),
        percentile(&bare, 0.95)
    );
    // The budget's cost on frames with the target: the rendered frames the
    // model was trained on, detected with the same budget.
    let rendered: Vec<GrayImage> = dataset
        .images
        .iter()
        .map(|l| read_image(&dataset.image_path(l)).expect("frame"))
        .collect();
    let cut_rendered = rendered
        .iter()
        .filter(|f| {
            let r = pipeline.detect_with(*f, "rendered", &bounded, &mut NoObserver);
            r.reason.as_deref() == Some(itertag_pipeline::result::TIME_BUDGET)
        })
        .count();
    println!(
        "  rendered knuckle frames ended by the {budget_ms} ms budget: {cut_rendered} of {}",
        rendered.len()
    );
    println!(
        "  no budget:        median {:.2}x, p95 {:.2}x, max {:.2}x",
        percentile(&plain, 0.5),
        percentile(&plain, 0.95),
        percentile(&plain, 1.0)
    );
    println!(
        "  budget {budget_ms} ms: median {:.2}x, p95 {:.2}x, max {:.2}x ({over} frames ended by the budget)",
        percentile(&capped, 0.5),
        percentile(&capped, 0.95),
        percentile(&capped, 1.0)
    );
    let _ = std::fs::remove_dir_all(&tmp);
}
