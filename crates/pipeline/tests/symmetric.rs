//! Layouts whose ids no image can reveal: a square of 4 marks and a ring of
//! 12 marks at the corners and thirds of a square's sides, roll free over
//! 360 degrees. Rendered, detected with a bundle built through the library
//! (`itertag train` refuses them), no frame may be identified; without the
//! uniqueness test some are (so the test is what refuses them).

use std::path::Path;

use itertag_core::{Dataset, Split};
use itertag_pipeline::{ModelBundle, Pipeline, Status};

mod common;
use itertag_synth::{DatasetRequest, SceneOptions, write_dataset};

/// Half the square's side, mm.
const HALF_SIDE_MM: f64 = 40.0;

fn write_config(dir: &Path, name: &str, points: &[(f64, f64)]) -> std::path::PathBuf {
    let markers: Vec<String> = points
        .iter()
        .enumerate()
        .map(|(i, (x, y))| format!(r#"{{"id": {}, "position_mm": [{x}, {y}, 0.0]}}"#, i + 1))
        .collect();
    let text = format!(
        r#"{{"format": "itertag-constellation/1", "name": "{name}",
        "marker": {{"appearance": "bright", "diameter_mm": 8.0}},
        "markers": [{}],
        "camera": {{"width": 720, "height": 576, "fx": 1150.0, "fy": 1150.0, "cx": 359.5, "cy": 287.5}},
        "working_range": {{"distance_mm": [500.0, 1000.0], "max_tilt_deg": 35.0,
            "roll_deg": [-180.0, 180.0], "max_off_axis_deg": 7.0}}}}"#,
        markers.join(",")
    );
    let path = dir.join(format!("{name}.json"));
    std::fs::write(&path, text).expect("write config");
    path
}

fn square() -> Vec<(f64, f64)> {
    let s = HALF_SIDE_MM;
    vec![(-s, -s), (s, -s), (s, s), (-s, s)]
}

fn ring() -> Vec<(f64, f64)> {
    let corners = square();
    let mut points = Vec::new();
    for i in 0..4 {
        let (a, b) = (corners[i], corners[(i + 1) % 4]);
        for t in [0.0, 1.0 / 3.0, 2.0 / 3.0] {
            points.push((a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t));
        }
    }
    points
}

/// A dataset of `images` frames (`train` of them train) of the layout
/// `points`, rendered into `dir/ds` (seed 3, no occlusion).
fn render(dir: &Path, name: &str, points: &[(f64, f64)], images: usize, train: usize) -> Dataset {
    let request = DatasetRequest {
        config_path: write_config(dir, name, points),
        out: dir.join("ds"),
        images,
        train,
        seed: 3,
        scene: SceneOptions {
            occlusion_probability: 0.0,
            no_marks: false,
        },
        repeats: 1,
        threads: 0,
        force: false,
        impostor: None,
    };
    write_dataset(&request, &|| {}).expect("render");
    Dataset::load(dir.join("ds")).expect("dataset")
}

/// Frames identified with the uniqueness test on and off.
fn identified(name: &str, points: &[(f64, f64)]) -> (usize, usize, usize) {
    let tmp = tempfile::tempdir().expect("tmp");
    let dataset = render(tmp.path(), name, points, 50, 10);
    common::train_bundle(&dataset)
        .save(tmp.path().join("model"), false)
        .expect("save");
    let bundle = |uniqueness_test: bool| {
        let mut b = ModelBundle::load(tmp.path().join("model")).expect("load");
        b.verification.gates.uniqueness_test = uniqueness_test;
        b
    };
    let count = |pipeline: &Pipeline| {
        dataset
            .images
            .iter()
            .filter(|l| l.split == Split::Test)
            .filter(|l| {
                let r = pipeline.detect_file(&dataset.image_path(l), &l.file);
                r.status == Status::Identified
            })
            .count()
    };
    let tests = dataset
        .images
        .iter()
        .filter(|l| l.split == Split::Test)
        .count();
    (
        count(&Pipeline::new(bundle(true))),
        count(&Pipeline::new(bundle(false))),
        tests,
    )
}

#[test]
fn a_square_with_free_roll_is_never_identified() {
    let (with, without, tests) = identified("square4", &square());
    assert_eq!(with, 0, "identified {with} of {tests} frames of a square");
    assert!(
        without > 0,
        "without the uniqueness test no frame was identified either: the test proves nothing"
    );
}

#[test]
fn a_twelve_mark_ring_with_free_roll_is_never_identified() {
    let (with, without, tests) = identified("ring12", &ring());
    assert_eq!(with, 0, "identified {with} of {tests} frames of the ring");
    assert!(
        without > 0,
        "without the uniqueness test no frame was identified either: the test proves nothing"
    );
}

#[test]
fn training_refuses_a_layout_whose_ids_cannot_be_known() {
    let tmp = tempfile::tempdir().expect("tmp");
    let dataset = render(tmp.path(), "square4", &square(), 2, 1);
    let options = itertag_pipeline::train::TrainOptions::new(1);
    let err = itertag_pipeline::train::train_bundle(&dataset, &options, &|_| {})
        .expect_err("a square with free roll cannot be trained");
    let text = err.to_string();
    assert!(
        matches!(err, itertag_pipeline::PipelineError::Symmetric { .. })
            && text.contains("square4")
            && text.contains("90 degree"),
        "{text}"
    );
}
