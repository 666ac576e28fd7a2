//! Camera calibration files through the real binary: `itertag camera
//! show` for each layout and its refusals, and `--camera` end to end: a
//! dataset rendered with the file's camera (its config's camera pasted from
//! `camera show`), its config then given another camera (a camera typed in
//! by hand), `train --camera` making the bundle for the file's camera,
//! `detect` identifying with it, and `detect`/`evaluate`/`train` refusing a
//! camera that is not the model's or the images'.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use serde_json::{Value, json};

fn itertag() -> Command {
    Command::new(env!("CARGO_BIN_EXE_itertag"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn run(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("run");
    assert!(out.status.success(), "{}", stderr(&out));
    out
}

/// Runs a command that must fail with exit code 1; its stderr.
fn fails(cmd: &mut Command) -> String {
    let out = cmd.output().expect("run");
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    stderr(&out)
}

fn assert_has(text: &str, words: &[&str]) {
    for w in words {
        assert!(text.contains(w), "`{w}` missing from: {text}");
    }
}

/// The camera of the files below.
fn file_camera() -> Value {
    json!({
        "width": 720, "height": 576,
        "fx": 1040.5, "fy": 1038.25, "cx": 361.75, "cy": 288.5,
        "distortion": [-0.08, 0.05, 0.0005, -0.0003, 0.0],
    })
}

/// The camera as `cv::FileStorage` (OpenCV 4.6) writes it in
/// `samples/cpp/calibration.cpp`'s layout: 8 coefficients, k4-k6 zero.
const OPENCV_YAML: &str = r#"%YAML:1.0
---
calibration_time: "Thu 18 Dec 2026 10:12:31 CET"
nframes: 14
image_width: 720
image_height: 576
board_width: 9
board_height: 6
square_size: 25.
flags: 0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1.0405000000000000e+03, 0., 3.6175000000000000e+02, 0.,
       1.0382500000000000e+03, 2.8850000000000000e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 8
   cols: 1
   dt: d
   data: [ -8.0000000000000002e-02, 5.0000000000000003e-02,
       5.0000000000000001e-04, -2.9999999999999997e-04, 0., 0., 0., 0. ]
avg_reprojection_error: 2.1299999999999999e-01
"#;

/// The same, as FileStorage writes XML.
const OPENCV_XML: &str = r#"<?xml version="1.0"?>
<opencv_storage>
<calibration_time>"Thu 18 Dec 2026 10:12:31 CET"</calibration_time>
<nframes>14</nframes>
<image_width>720</image_width>
<image_height>576</image_height>
<flags>0</flags>
<camera_matrix type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    1.0405000000000000e+03 0. 3.6175000000000000e+02 0.
    1.0382500000000000e+03 2.8850000000000000e+02 0. 0. 1.</data></camera_matrix>
<distortion_coefficients type_id="opencv-matrix">
  <rows>8</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    -8.0000000000000002e-02 5.0000000000000003e-02
    5.0000000000000001e-04 -2.9999999999999997e-04 0. 0. 0. 0.</data></distortion_coefficients>
<avg_reprojection_error>2.1299999999999999e-01</avg_reprojection_error>
</opencv_storage>
"#;

/// The same camera as `camera_calibration` writes a ROS camera_info file.
const ROS_YAML: &str = "\
image_width: 720
image_height: 576
camera_name: bridging_link_cam
camera_matrix:
  rows: 3
  cols: 3
  data: [1040.5 ,    0.  ,  361.75,
            0.  , 1038.25,  288.5 ,
            0.  ,    0.  ,    1.  ]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.080000, 0.050000, 0.000500, -0.000300, 0.000000]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1., 0., 0.,
         0., 1., 0.,
         0., 0., 1.]
projection_matrix:
  rows: 3
  cols: 4
  data: [1032.1 ,    0.  ,  361.2 ,    0.  ,
            0.  , 1030.9 ,  288.1 ,    0.  ,
            0.  ,    0.  ,    1.  ,    0.  ]
";

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write");
    p
}

fn show(path: &Path) -> (Value, String) {
    let out = run(itertag().args(["camera", "show"]).arg(path));
    let value: Value = serde_json::from_slice(&out.stdout).expect("stdout is JSON");
    (value, stderr(&out))
}

#[test]
fn camera_show_prints_the_configs_camera_for_each_layout() {
    let tmp = tempfile::tempdir().expect("tmp");
    for (name, text, format) in [
        (
            "out_camera_data.yml",
            OPENCV_YAML,
            "OpenCV FileStorage YAML",
        ),
        ("out_camera_data.xml", OPENCV_XML, "OpenCV FileStorage XML"),
        ("ost.yaml", ROS_YAML, "ROS camera_info YAML"),
        // Named as the other layout: the content decides.
        ("misnamed.xml", ROS_YAML, "ROS camera_info YAML"),
    ] {
        let path = write(tmp.path(), name, text);
        let (camera, summary) = show(&path);
        assert_eq!(camera, file_camera(), "{name}: every value exact");
        assert_has(&summary, &[name, format, "720 x 576", "fx 1040.5"]);
    }
    let (_, summary) = show(&write(tmp.path(), "a.yml", OPENCV_YAML));
    assert_has(&summary, &["8 in the file; the 3 beyond k3 are zero"]);
    let (_, summary) = show(&write(tmp.path(), "b.yaml", ROS_YAML));
    assert_has(&summary, &["camera \"bridging_link_cam\""]);
}

#[test]
fn camera_show_refuses_bad_files_naming_file_and_key() {
    let tmp = tempfile::tempdir().expect("tmp");
    let cases = [
        (
            "no_height.yml",
            OPENCV_YAML.replace("image_height: 576\n", ""),
            vec!["key `image_height`", "missing"],
        ),
        (
            "fx0.yaml",
            ROS_YAML.replace("[1040.5 ,", "[0 ,"),
            vec!["key `camera_matrix.data`", "fx", "greater than 0", "found 0"],
        ),
        (
            "nan.xml",
            OPENCV_XML.replace("-8.0000000000000002e-02", ".nan"),
            vec!["key `distortion_coefficients`", "finite", "NaN"],
        ),
        (
            "rational.yml",
            OPENCV_YAML.replace("0., 0., 0., 0. ]", "0., 1.5e-02, 0., 0. ]"),
            vec![
                "key `distortion_coefficients`",
                "rational",
                "k4",
                "not supported",
                "5-coefficient",
            ],
        ),
        (
            "fisheye.yaml",
            ROS_YAML.replace("plumb_bob", "equidistant"),
            vec!["key `distortion_model`", "equidistant", "not supported"],
        ),
        (
            "k3x2.yaml",
            ROS_YAML.replace(
                "  cols: 3\n  data: [1040.5 ,    0.  ,  361.75,\n            0.  , 1038.25,  288.5 ,\n            0.  ,    0.  ,    1.  ]",
                "  cols: 2\n  data: [1040.5, 0, 0, 1038.25, 0, 0]",
            ),
            vec!["key `camera_matrix`", "3x3", "found 3x2"],
        ),
        (
            "cut.xml",
            OPENCV_XML[..OPENCV_XML.find("type_id=").expect("attr") + 8].to_string(),
            vec!["not valid XML"],
        ),
        (
            "notes.txt",
            "fx is about 1040\n".to_string(),
            vec!["not a camera calibration file"],
        ),
    ];
    for (name, text, words) in cases {
        let path = write(tmp.path(), name, &text);
        let e = fails(itertag().args(["camera", "show"]).arg(&path));
        assert!(
            e.starts_with(&format!("error: {}: ", path.display())),
            "{name}: names the file first: {e}"
        );
        assert_has(&e, &words);
        assert_eq!(e.lines().count(), 1, "{name}: one line: {e}");
    }
    let e = fails(
        itertag()
            .args(["camera", "show"])
            .arg(tmp.path().join("none.yml")),
    );
    assert_has(&e, &["none.yml", "cannot read"]);
    let out = itertag().args(["camera", "show"]).output().expect("run");
    assert_eq!(out.status.code(), Some(2), "no FILE is a usage error");
}

/// A dataset rendered with the file's camera, whose config then holds the
/// shipped config's camera instead, and a bundle trained on it with
/// `--camera`.
struct Fixture {
    root: PathBuf,
    dataset: PathBuf,
    model: PathBuf,
    opencv_yaml: PathBuf,
    ros_yaml: PathBuf,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("camera-files");
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).expect("mkdir");
        let opencv_yaml = write(&root, "out_camera_data.yml", OPENCV_YAML);
        let ros_yaml = write(&root, "ost.yaml", ROS_YAML);
        let shipped = repo().join("configs/bridging_link.json");
        let mut config: Value =
            serde_json::from_str(&std::fs::read_to_string(&shipped).expect("config"))
                .expect("json");
        let typed_in = config["camera"].clone();
        assert_ne!(typed_in, file_camera());
        config["camera"] = show(&ros_yaml).0;
        let config_path = root.join("bridging_link_calibrated.json");
        std::fs::write(&config_path, config.to_string()).expect("write");
        let dataset = root.join("ds");
        run(itertag()
            .args(["synth", "--config"])
            .arg(&config_path)
            .arg("--out")
            .arg(&dataset)
            .args(["--images", "24", "--train", "12", "--seed", "5"]));
        // The dataset's config now says what a user might have typed in.
        let labels: Value = serde_json::from_str(
            &std::fs::read_to_string(dataset.join("labels.json")).expect("labels"),
        )
        .expect("json");
        let copy = dataset.join(labels["constellation"].as_str().expect("constellation"));
        let mut c: Value =
            serde_json::from_str(&std::fs::read_to_string(&copy).expect("copy")).expect("json");
        assert_eq!(
            c["camera"],
            file_camera(),
            "rendered with the file's camera"
        );
        c["camera"] = typed_in;
        std::fs::write(&copy, c.to_string()).expect("write");
        let model = root.join("model");
        let out = run(itertag()
            .args(["train", "--dataset"])
            .arg(&dataset)
            .arg("--camera")
            .arg(&opencv_yaml)
            .arg("--out")
            .arg(&model));
        assert_has(
            &stderr(&out),
            &[
                "replaces the camera of",
                "fx 1040.5 in the file, 1000.0 in the config",
            ],
        );
        Fixture {
            root,
            dataset,
            model,
            opencv_yaml,
            ros_yaml,
        }
    })
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json")
}

fn test_images(f: &Fixture) -> Vec<PathBuf> {
    let labels = read_json(&f.dataset.join("labels.json"));
    labels["images"]
        .as_array()
        .expect("images")
        .iter()
        .filter(|i| i["split"] == "test")
        .map(|i| f.dataset.join(i["file"].as_str().expect("file")))
        .collect()
}

#[test]
fn train_camera_makes_the_bundle_for_the_files_camera_and_records_the_file() {
    let f = fixture();
    let c = read_json(&f.model.join("constellation.json"));
    assert_eq!(
        c["camera"],
        file_camera(),
        "the file's camera, not the config's"
    );
    let index = read_json(&f.model.join("model.json"));
    assert_eq!(
        index["camera_file"].as_str(),
        Some(f.opencv_yaml.display().to_string().as_str())
    );
}

#[test]
fn detect_with_the_models_camera_identifies() {
    let f = fixture();
    let images = test_images(f);
    // The ROS file holds the same camera as the OpenCV file trained with.
    let out = run(itertag()
        .args(["detect", "--model"])
        .arg(&f.model)
        .arg("--camera")
        .arg(&f.ros_yaml)
        .args(&images));
    let identified = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.contains("\"status\":\"identified\""))
        .count();
    assert!(
        2 * identified >= images.len(),
        "{identified} of {} identified",
        images.len()
    );
}

#[test]
fn detect_refuses_a_camera_that_is_not_the_models() {
    let f = fixture();
    let image = test_images(f).remove(0);
    let big = write(
        &f.root,
        "big.yaml",
        &ROS_YAML
            .replace("image_width: 720", "image_width: 1280")
            .replace("image_height: 576", "image_height: 960"),
    );
    let e = fails(
        itertag()
            .args(["detect", "--model"])
            .arg(&f.model)
            .arg("--camera")
            .arg(&big)
            .arg(&image),
    );
    assert_has(
        &e,
        &[
            &big.display().to_string(),
            "image size 1280x960 in the file, 720x576 in the model",
            "not the camera the model at",
            "trained with --camera",
            "itertag train --dataset DIR --camera",
        ],
    );
    let other_fx = write(
        &f.root,
        "other_fx.yml",
        &OPENCV_YAML.replace("1.0405000000000000e+03", "1.0500000000000000e+03"),
    );
    let e = fails(
        itertag()
            .args(["detect", "--model"])
            .arg(&f.model)
            .arg("--camera")
            .arg(&other_fx)
            .arg(&image),
    );
    assert_has(&e, &["fx 1050.0 in the file, 1040.5 in the model"]);
    assert!(!e.contains("image size"), "{e}");
    let bad = write(
        &f.root,
        "bad.yml",
        &OPENCV_YAML.replace("image_width: 720\n", ""),
    );
    let e = fails(
        itertag()
            .args(["detect", "--model"])
            .arg(&f.model)
            .arg("--camera")
            .arg(&bad)
            .arg(&image),
    );
    assert_has(&e, &["bad.yml", "key `image_width`"]);
}

#[test]
fn detect_with_the_models_camera_still_refuses_frames_of_another_size() {
    let f = fixture();
    let image = test_images(f).remove(0);
    let small = f.root.join("small.png");
    // A 640x480 frame, rendered from the model's config at that size.
    let config = read_json(&f.model.join("constellation.json"));
    let mut c = config.clone();
    c["camera"]["width"] = json!(640);
    c["camera"]["height"] = json!(480);
    c["camera"]["cx"] = json!(319.5);
    c["camera"]["cy"] = json!(239.5);
    let small_config = f.root.join("small.json");
    std::fs::write(&small_config, c.to_string()).expect("write");
    let small_ds = f.root.join("small_ds");
    let _ = std::fs::remove_dir_all(&small_ds);
    run(itertag()
        .args(["synth", "--config"])
        .arg(&small_config)
        .arg("--out")
        .arg(&small_ds)
        .args(["--images", "1", "--train", "0", "--seed", "1"]));
    std::fs::copy(small_ds.join("images/000001.png"), &small).expect("copy");
    let out = itertag()
        .args(["detect", "--model"])
        .arg(&f.model)
        .arg("--camera")
        .arg(&f.ros_yaml)
        .arg(&image)
        .arg(&small)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert_has(
        &stderr(&out),
        &[
            "small.png",
            "image is 640x480 but the model's camera is 720x576",
        ],
    );
}

#[test]
fn evaluate_takes_the_camera_file_the_model_was_trained_with() {
    let f = fixture();
    let report = f.root.join("report");
    let e = fails(
        itertag()
            .args(["evaluate", "--model"])
            .arg(&f.model)
            .arg("--dataset")
            .arg(&f.dataset)
            .arg("--out")
            .arg(&report)
            .arg("--skip-table3"),
    );
    assert_has(
        &e,
        &[
            "labels.json",
            "not the one the model at",
            "fx 1040.5 in the model, 1000.0 in the dataset's config",
            "--camera",
        ],
    );
    let out = run(itertag()
        .args(["evaluate", "--model"])
        .arg(&f.model)
        .arg("--dataset")
        .arg(&f.dataset)
        .arg("--camera")
        .arg(&f.opencv_yaml)
        .arg("--out")
        .arg(&report)
        .args(["--skip-table3", "--examples", "0"]));
    assert_has(&stderr(&out), &["replaces the camera of", "for scoring"]);
    let r = read_json(&report.join("report.json"));
    let rate = r["full_pipeline_detection_rate"].as_f64().expect("rate");
    assert!(rate >= 0.5, "full pipeline {rate}");
}

#[test]
fn train_refuses_a_calibration_for_another_image_size() {
    let f = fixture();
    let big = write(
        &f.root,
        "big_train.yml",
        &OPENCV_YAML
            .replace("image_width: 720", "image_width: 1280")
            .replace("image_height: 576", "image_height: 960"),
    );
    let e = fails(
        itertag()
            .args(["train", "--dataset"])
            .arg(&f.dataset)
            .arg("--camera")
            .arg(&big)
            .arg("--out")
            .arg(f.root.join("never")),
    );
    assert_has(
        &e,
        &[
            "big_train.yml",
            "calibrated at 1280x960, but the train images are 720x576",
        ],
    );
    assert!(!f.root.join("never").exists());
}
