//! Dataset labels: load, validate, save, and the contract's match tolerance.

use std::path::Path;

use itertag_core::{Dataset, ImageLabel, MarkerLabel, Split};
use nalgebra::Point2;
use serde_json::{Value, json};

fn write_dataset(dir: &Path, labels: &Value) {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/knuckle.json");
    std::fs::copy(config, dir.join("constellation.json")).expect("copy");
    std::fs::write(dir.join("labels.json"), labels.to_string()).expect("write");
}

fn good_labels() -> Value {
    json!({
        "format": "itertag-dataset/1",
        "constellation": "constellation.json",
        "images": [{
            "file": "images/000001.png",
            "split": "train",
            "pose": { "rvec": [3.1, 0.0, 0.0], "tvec": [0.0, 0.0, 700.0] },
            "pose_group": 4,
            "markers": (1..=5).map(|id| json!({"id": id, "x": 100.0 + f64::from(id), "y": 50.0, "visible": id != 3})).collect::<Vec<_>>()
        }, {
            "file": "images/000002.png",
            "pose": null,
            "markers": (1..=5).map(|id| json!({"id": id, "x": null, "y": null, "visible": false})).collect::<Vec<_>>()
        }]
    })
}

#[test]
fn loads_saves_and_reloads() {
    let dir = tempfile::tempdir().expect("tmp");
    write_dataset(dir.path(), &good_labels());
    let ds = Dataset::load(dir.path()).expect("valid dataset");
    assert_eq!(ds.images.len(), 2);
    assert_eq!(ds.images[0].split, Split::Train);
    assert_eq!(ds.images[1].split, Split::Test, "split defaults to test");
    assert_eq!(ds.images[0].pose_group, Some(4));
    assert!(ds.images[1].object_to_camera.is_none());
    assert!(!ds.images[0].marker(3).expect("m3").visible);
    ds.save().expect("save");
    let again = Dataset::load(dir.path().join("labels.json")).expect("reload");
    assert_eq!(again.images, ds.images);
}

#[test]
fn difficult_is_optional_read_and_written_only_when_true() {
    let dir = tempfile::tempdir().expect("tmp");
    let mut v = good_labels();
    v["images"][0]["markers"][0]["difficult"] = json!(true);
    v["images"][0]["markers"][1]["difficult"] = json!(false);
    // On a hidden mark the flag means nothing and is dropped.
    v["images"][0]["markers"][2]["difficult"] = json!(true);
    write_dataset(dir.path(), &v);
    let ds = Dataset::load(dir.path()).expect("valid");
    let flags: Vec<bool> = ds.images[0].markers.iter().map(|m| m.difficult).collect();
    assert_eq!(flags, [true, false, false, false, false]);
    assert!(!ds.images[0].markers[0].required() && ds.images[0].markers[1].required());
    ds.save().expect("save");
    let on_disk: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("labels.json")).expect("read"),
    )
    .expect("json");
    let markers = on_disk["images"][0]["markers"].as_array().expect("markers");
    assert_eq!(markers[0]["difficult"], true);
    assert!(markers[1..].iter().all(|m| m.get("difficult").is_none()));
    assert_eq!(Dataset::load(dir.path()).expect("reload").images, ds.images);

    let mut v = good_labels();
    v["images"][0]["markers"][0]["difficult"] = json!("yes");
    assert!(load_error(&v).contains("`images[0].markers[0].difficult`"));
}

#[test]
fn match_tolerance_follows_the_contract() {
    let dir = tempfile::tempdir().expect("tmp");
    write_dataset(dir.path(), &good_labels());
    let ds = Dataset::load(dir.path()).expect("valid");
    let c = &ds.constellation;
    // Marker 1 at z = 700 mm: d = 1150 * 8 / 700 = 13.14 px, tolerance d / 2.
    let tol = ds.images[0].match_tolerance_px(c, 1);
    assert!((tol - 0.5 * 1150.0 * 8.0 / 700.0).abs() < 0.05, "{tol}");
    // Unknown pose: 3 px.
    assert_eq!(ds.images[1].match_tolerance_px(c, 1), 3.0);
    // Far away the floor of 2 px applies.
    let far = ImageLabel {
        file: "x".into(),
        split: Split::Test,
        object_to_camera: Some(itertag_core::pose::object_to_camera_from_rvec_tvec(
            [std::f64::consts::PI, 0.0, 0.0],
            [0.0, 0.0, 5000.0],
        )),
        pose_group: None,
        markers: vec![MarkerLabel {
            id: 1,
            centre_px: Some(Point2::new(0.0, 0.0)),
            visible: true,
            difficult: false,
        }],
        labelled: true,
    };
    assert_eq!(far.match_tolerance_px(c, 1), 2.0);
}

fn load_error(labels: &Value) -> String {
    let dir = tempfile::tempdir().expect("tmp");
    write_dataset(dir.path(), labels);
    let msg = Dataset::load(dir.path())
        .expect_err("dataset should be rejected")
        .to_string();
    assert!(
        msg.contains("labels.json: field `") || msg.contains("constellation"),
        "{msg}"
    );
    msg
}

#[test]
fn bad_labels_are_rejected_with_their_field() {
    let mut v = good_labels();
    v["images"][0]["markers"].as_array_mut().expect("m").pop();
    assert!(
        load_error(&v).contains("`images[0].markers`: expected one entry per constellation marker")
    );

    let mut v = good_labels();
    v["images"][0]["markers"][0]["id"] = json!(9);
    assert!(load_error(&v).contains("id 9 is not in it"));

    let mut v = good_labels();
    v["images"][1]["split"] = json!("validation");
    assert!(load_error(&v).contains("`images[1].split`: expected \"train\" or \"test\""));

    let mut v = good_labels();
    v["images"][0]["pose"]["tvec"] = json!([1.0, 2.0]);
    assert!(load_error(&v).contains("`images[0].pose.tvec`"));

    let mut v = good_labels();
    v["images"][0]["markers"][1]["y"] = Value::Null;
    assert!(load_error(&v).contains("both x and y"));

    let mut v = good_labels();
    v["images"][0]["markers"][1]
        .as_object_mut()
        .expect("m")
        .remove("visible");
    assert!(load_error(&v).contains("`images[0].markers[1].visible`"));

    let mut v = good_labels();
    v["format"] = json!("something-else");
    assert!(load_error(&v).contains("`format`"));

    let mut v = good_labels();
    v["constellation"] = json!("missing.json");
    assert!(load_error(&v).contains("missing.json"));
}

#[test]
fn the_optional_seed_is_read_kept_and_checked() {
    let dir = tempfile::tempdir().expect("tmp");
    write_dataset(dir.path(), &good_labels());
    assert_eq!(Dataset::load(dir.path()).expect("valid").seed, None);
    let mut labels = good_labels();
    labels["seed"] = json!(7001);
    write_dataset(dir.path(), &labels);
    let ds = Dataset::load(dir.path()).expect("valid");
    assert_eq!(ds.seed, Some(7001));
    ds.save().expect("save");
    assert_eq!(Dataset::load(dir.path()).expect("reload").seed, Some(7001));
    labels["seed"] = json!(-3);
    write_dataset(dir.path(), &labels);
    let e = Dataset::load(dir.path()).expect_err("a negative seed is refused");
    let text = e.to_string();
    assert!(
        text.contains("labels.json")
            && text.contains("seed")
            && text.contains("non-negative integer"),
        "{text}"
    );
}
