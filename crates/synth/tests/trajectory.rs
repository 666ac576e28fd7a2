//! Video sequences (`write_sequence`, `Renderer::sequence`): real renders,
//! real files. Motion bound and working range, scene constancy, fresh
//! noise, determinism, and the refusal of `repeats > 1`.

use std::path::{Path, PathBuf};

use itertag_core::sampling::{pose_geometry, pose_roll_deg};
use itertag_core::{Constellation, Dataset, Split};
use itertag_synth::{
    DatasetRequest, MAX_MARK_MOTION_PX_PER_FRAME, RenderedImage, Renderer, SceneOptions,
    SynthError, write_dataset, write_sequence,
};
use opencv::prelude::*;

/// Slack on the motion bound: re-timing measures the path on samples under
/// a pixel apart, so it errs by far less than this, pixels.
const MOTION_SLACK_PX: f64 = 0.05;
/// Every step of a sequence moves some mark by at least this (the slowest
/// speed is 0.5 px per frame; a curving path moves a little less), pixels.
const MIN_STEP_PX: f64 = 0.2;
/// Slack on the working range (the labels' rvec/tvec are rounded), degrees or mm.
const RANGE_SLACK: f64 = 1e-4;
/// Side of the blocks over which background differences are averaged:
/// pixel noise averages out (by 8x), a changed scene does not, pixels.
const BLOCK_PX: usize = 8;
/// Background blocks of two frames of one sequence differ by noise alone:
/// its block means have a spread of about 0.5 grey levels (measured medians
/// 0.38-0.45, 95th percentiles 1.0-1.3 on the three configs).
const SAME_SCENE_MEDIAN_GREY: f64 = 1.0;
/// ... and at the 95th percentile, grey levels (also covers clutter edges
/// under the slowly drifting defocus).
const SAME_SCENE_P95_GREY: f64 = 2.0;
/// Two independent images' backgrounds differ far more (measured medians
/// 29-37 grey levels): the measure tells a kept scene from a new one.
const NEW_SCENE_MEDIAN_GREY: f64 = 5.0;
/// Share of background pixels that must differ between two frames: sensor
/// noise is fresh every frame (measured 0.91-0.93).
const FRESH_NOISE_SHARE: f64 = 0.5;
/// Pixels next to the part (in either frame) left out of the background:
/// defocus, halos and glints reach a few pixels past its outline.
const PART_MARGIN_PX: usize = 6;

fn config_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(format!("{name}.json"))
}

fn request(name: &str, out: &Path, images: usize, threads: usize) -> DatasetRequest {
    request_for(config_path(name), out, images, threads)
}

fn request_for(config: PathBuf, out: &Path, images: usize, threads: usize) -> DatasetRequest {
    DatasetRequest {
        config_path: config,
        out: out.to_path_buf(),
        images,
        train: 2,
        seed: 9,
        scene: SceneOptions::default(),
        repeats: 1,
        threads,
        force: false,
        impostor: None,
    }
}

fn decode(path: &Path) -> Vec<u8> {
    let mat = opencv::imgcodecs::imread(
        path.display().to_string(),
        opencv::imgcodecs::IMREAD_UNCHANGED,
    )
    .expect("imread");
    assert_eq!(mat.channels(), 1, "{}", path.display());
    mat.data_bytes().expect("continuous").to_vec()
}

/// A seed whose speed profile has a fast stretch in the first frames
/// (the fastest step is 14.6 px), so that the motion bound is exercised.
const FAST_SEED: u64 = 3;

/// A copy of the knuckle config with a narrow working range, in `dir`: a
/// spline leaving the range shows at once, and the path crosses many
/// keyframes in a few frames.
fn narrow_config(dir: &Path) -> PathBuf {
    let mut config: serde_json::Value =
        serde_json::from_slice(&std::fs::read(config_path("knuckle")).expect("read"))
            .expect("json");
    config["working_range"] = serde_json::json!({
        "distance_mm": [680.0, 720.0],
        "max_tilt_deg": 6.0,
        "roll_deg": [-8.0, 12.0],
        "max_off_axis_deg": 1.5
    });
    let path = dir.join("narrow.json");
    std::fs::write(&path, config.to_string()).expect("write");
    path
}

#[test]
fn frames_move_smoothly_and_stay_in_the_working_range() {
    let dir = tempfile::tempdir().expect("tempdir");
    // knuckle: a limited roll range; pipe_flange: a full turn; narrow: see above.
    let configs = [
        ("knuckle", config_path("knuckle")),
        ("pipe_flange", config_path("pipe_flange")),
        ("narrow", narrow_config(dir.path())),
    ];
    for (name, config) in configs {
        let out = dir.path().join(name);
        let request = DatasetRequest {
            seed: FAST_SEED,
            ..request_for(config, &out, 32, 2)
        };
        write_sequence(&request, &|| {}).expect("render");
        let ds = Dataset::load(out.join("labels.json")).expect("load");
        let range = &ds.constellation.working_range;
        assert_eq!(ds.images.len(), 32);
        let mut steps = Vec::new();
        for (k, image) in ds.images.iter().enumerate() {
            assert_eq!(image.file, format!("images/{:06}.png", k + 1));
            assert_eq!(image.pose_group, Some(k as i64), "each frame its own group");
            let expected_split = if k < 2 { Split::Train } else { Split::Test };
            assert_eq!(image.split, expected_split);
            let pose = image.object_to_camera.expect("pose");
            let (tilt, off_axis, distance) = pose_geometry(&pose);
            assert!(
                tilt <= range.max_tilt_deg + RANGE_SLACK,
                "{name} {k}: tilt {tilt}"
            );
            assert!(
                off_axis <= range.max_off_axis_deg + RANGE_SLACK,
                "{name} {k}"
            );
            assert!(
                (range.distance_mm[0] - RANGE_SLACK..=range.distance_mm[1] + RANGE_SLACK)
                    .contains(&distance),
                "{name} {k}: {distance} mm"
            );
            if range.roll_deg[1] - range.roll_deg[0] < 360.0 {
                let roll = pose_roll_deg(&pose);
                assert!(
                    (range.roll_deg[0] - RANGE_SLACK..=range.roll_deg[1] + RANGE_SLACK)
                        .contains(&roll),
                    "{name} {k}: roll {roll}"
                );
            }
            if k > 0 {
                let before = &ds.images[k - 1];
                let step = image
                    .markers
                    .iter()
                    .zip(&before.markers)
                    .map(|(a, b)| {
                        assert_eq!(a.id, b.id);
                        (a.centre_px.expect("projected") - b.centre_px.expect("projected")).norm()
                    })
                    .fold(0.0, f64::max);
                steps.push(step);
            }
        }
        let worst = steps.iter().copied().fold(0.0, f64::max);
        let least = steps.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(
            worst <= MAX_MARK_MOTION_PX_PER_FRAME + MOTION_SLACK_PX,
            "{name}: a mark moved {worst} px in one frame"
        );
        assert!(
            least >= MIN_STEP_PX,
            "{name}: the part stood still ({least} px)"
        );
    }
}

/// Per block of background (away from the part in both images), the mean
/// grey-level difference between two images; and the share of background
/// pixels that differ at all.
fn background_differences(a: &RenderedImage, b: &RenderedImage) -> (Vec<f64>, f64) {
    let (w, h) = (a.width, a.height);
    // The part in either image, grown by the margin.
    let mut near_part = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            if a.part_mask[y * w + x] || b.part_mask[y * w + x] {
                let (y0, y1) = (
                    y.saturating_sub(PART_MARGIN_PX),
                    (y + PART_MARGIN_PX).min(h - 1),
                );
                let (x0, x1) = (
                    x.saturating_sub(PART_MARGIN_PX),
                    (x + PART_MARGIN_PX).min(w - 1),
                );
                for yy in y0..=y1 {
                    near_part[yy * w + x0..=yy * w + x1].fill(true);
                }
            }
        }
    }
    let (mut blocks, mut differing, mut counted) = (Vec::new(), 0usize, 0usize);
    for by in 0..h / BLOCK_PX {
        for bx in 0..w / BLOCK_PX {
            let idx: Vec<usize> = (0..BLOCK_PX * BLOCK_PX)
                .map(|i| (by * BLOCK_PX + i / BLOCK_PX) * w + bx * BLOCK_PX + i % BLOCK_PX)
                .collect();
            if idx.iter().any(|&i| near_part[i]) {
                continue;
            }
            let diff: f64 = idx
                .iter()
                .map(|&i| f64::from(a.pixels[i]) - f64::from(b.pixels[i]))
                .sum();
            blocks.push((diff / idx.len() as f64).abs());
            differing += idx.iter().filter(|&&i| a.pixels[i] != b.pixels[i]).count();
            counted += idx.len();
        }
    }
    (blocks, differing as f64 / counted.max(1) as f64)
}

fn percentile(values: &mut [f64], q: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn the_scene_stays_while_the_part_moves_and_noise_is_fresh() {
    for name in ["knuckle", "pipe_flange", "bridging_link"] {
        let c = Constellation::load(config_path(name)).expect("config");
        let renderer = Renderer::new(&c, 4);
        let sequence = renderer.sequence(12, &SceneOptions::default());
        let first = renderer.render_frame(&sequence, 0).expect("frame 0");
        let last = renderer.render_frame(&sequence, 11).expect("frame 11");
        let next = renderer.render_frame(&sequence, 1).expect("frame 1");
        let (mut blocks, differing) = background_differences(&first, &last);
        let (mut consecutive, _) = background_differences(&first, &next);
        // Two independent images of a dataset, for comparison.
        let (mut other, _) = background_differences(
            &renderer.render(0, 0, &SceneOptions::default()),
            &renderer.render(1, 1, &SceneOptions::default()),
        );
        let (p50, p95) = (percentile(&mut blocks, 0.5), percentile(&mut blocks, 0.95));
        let p95_next = percentile(&mut consecutive, 0.95);
        let other_p50 = percentile(&mut other, 0.5);
        let summary = format!(
            "{name}: {} blocks, median {p50:.2}, p95 {p95:.2} (consecutive {p95_next:.2}), \
             independent images' median {other_p50:.2}, differing pixels {differing:.2}",
            blocks.len()
        );
        eprintln!("{summary}");
        assert!(blocks.len() > 500, "too little background: {summary}");
        assert!(first.object_to_camera != last.object_to_camera, "{summary}");
        assert!(p50 <= SAME_SCENE_MEDIAN_GREY, "scene changed: {summary}");
        assert!(p95 <= SAME_SCENE_P95_GREY, "scene changed: {summary}");
        assert!(p95_next <= SAME_SCENE_P95_GREY, "scene changed: {summary}");
        assert!(
            other_p50 >= NEW_SCENE_MEDIAN_GREY,
            "measure blind: {summary}"
        );
        assert!(differing >= FRESH_NOISE_SHARE, "noise frozen: {summary}");
    }
}

fn folder_bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).expect("read_dir") {
            let path = entry.expect("entry").path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path
                    .strip_prefix(dir)
                    .expect("prefix")
                    .display()
                    .to_string();
                files.push((rel, std::fs::read(&path).expect("read")));
            }
        }
    }
    files.sort();
    files
}

#[test]
fn a_sequence_is_byte_identical_whatever_the_threads() {
    let dir = tempfile::tempdir().expect("tempdir");
    let occluded = |out: &Path, threads| DatasetRequest {
        scene: SceneOptions {
            occlusion_probability: 0.7,
            no_marks: false,
        },
        ..request("bridging_link", out, 8, threads)
    };
    let (one, two) = (dir.path().join("one"), dir.path().join("two"));
    write_sequence(&occluded(&one, 1), &|| {}).expect("1 thread");
    write_sequence(&occluded(&two, 2), &|| {}).expect("2 threads");
    let (a, b) = (folder_bytes(&one), folder_bytes(&two));
    assert_eq!(a.len(), 8 + 2, "8 frames, labels, config");
    assert!(a == b, "the threads changed the output");
    // The files are the frames the library renders.
    let c = Constellation::load(config_path("bridging_link")).expect("config");
    let renderer = Renderer::new(&c, 9);
    let sequence = renderer.sequence(8, &occluded(&one, 1).scene);
    for k in [0, 7] {
        let frame = renderer.render_frame(&sequence, k).expect("frame");
        let file = one.join(format!("images/{:06}.png", k + 1));
        assert!(
            decode(&file) == frame.pixels,
            "frame {k} differs from its file"
        );
    }
    assert!(renderer.render_frame(&sequence, 8).is_none());
    // Another seed, another sequence.
    let other = Renderer::new(&c, 10).sequence(8, &occluded(&one, 1).scene);
    assert!(other.object_to_camera(0) != sequence.object_to_camera(0));
}

#[test]
fn a_sequence_with_repeats_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("seq");
    let repeated = DatasetRequest {
        repeats: 2,
        ..request("knuckle", &out, 4, 1)
    };
    match write_sequence(&repeated, &|| {}) {
        Err(SynthError::Option { option, expected }) => {
            assert_eq!(option, "--repeats");
            assert!(expected.contains("--trajectory"), "{expected}");
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
    assert!(!out.exists());
    assert_eq!(std::fs::read_dir(dir.path()).expect("read_dir").count(), 0);
    // The same request is fine for a dataset of independent poses.
    write_dataset(&repeated, &|| {}).expect("repeats without --trajectory");
}
