//! Every way a constellation config can break the contract gets one clear
//! error naming the file, the field and the expectation.

use std::path::{Path, PathBuf};

use itertag_core::{Constellation, CoreError};
use serde_json::{Value, json};

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(format!("{name}.json"))
}

fn knuckle_value() -> Value {
    let text = std::fs::read_to_string(shipped("knuckle")).expect("shipped config");
    serde_json::from_str(&text).expect("json")
}

/// Validates `value` as if read from `bad.json` and returns the error text.
fn error_of(value: &Value) -> String {
    let err = Constellation::from_json_value(value, Path::new("configs/bad.json"))
        .expect_err("config should be rejected");
    let text = err.to_string();
    assert!(
        text.starts_with("configs/bad.json: "),
        "names the file: {text}"
    );
    text
}

#[test]
fn shipped_configs_are_valid_and_asymmetric_enough_to_render() {
    for name in ["knuckle", "pipe_flange", "bridging_link"] {
        let c = Constellation::load(shipped(name)).expect(name);
        assert_eq!(c.name, name);
        assert!(c.markers.len() >= 4);
        assert_eq!(c.camera.width, 720);
    }
}

/// Smallest difference between two of a layout's pairwise mark distances
/// that we accept in a shipped config, mm: with all distances distinct, no
/// rotation or reflection can map the layout onto itself (it would have to
/// map every pair to a pair of the same length, hence to itself).
const MIN_DISTANCE_GAP_MM: f64 = 1.5;

#[test]
fn shipped_layouts_have_no_symmetry() {
    for name in ["knuckle", "pipe_flange", "bridging_link"] {
        let c = Constellation::load(shipped(name)).expect(name);
        let mut d: Vec<f64> = Vec::new();
        for (i, a) in c.markers.iter().enumerate() {
            for b in &c.markers[i + 1..] {
                d.push((a.position_mm - b.position_mm).norm());
            }
        }
        d.sort_by(f64::total_cmp);
        let gap = d
            .windows(2)
            .map(|w| w[1] - w[0])
            .fold(f64::INFINITY, f64::min);
        assert!(
            gap >= MIN_DISTANCE_GAP_MM,
            "{name}: two mark pairs differ by {gap:.2} mm only"
        );
    }
}

#[test]
fn missing_field_names_its_path() {
    let mut v = knuckle_value();
    v["camera"].as_object_mut().expect("camera").remove("fx");
    let e = error_of(&v);
    assert!(e.contains("`camera.fx`") && e.contains("missing"), "{e}");

    let mut v = knuckle_value();
    v["markers"][2]
        .as_object_mut()
        .expect("m")
        .remove("position_mm");
    let e = error_of(&v);
    assert!(e.contains("`markers[2].position_mm`"), "{e}");

    let mut v = knuckle_value();
    v.as_object_mut().expect("root").remove("working_range");
    assert!(error_of(&v).contains("`working_range`"));
}

#[test]
fn fewer_than_four_markers() {
    let mut v = knuckle_value();
    v["markers"].as_array_mut().expect("markers").truncate(3);
    let e = error_of(&v);
    assert!(e.contains("`markers`") && e.contains("at least 4"), "{e}");
}

#[test]
fn duplicate_ids() {
    let mut v = knuckle_value();
    v["markers"][3]["id"] = json!(1);
    let e = error_of(&v);
    assert!(
        e.contains("`markers[3].id`") && e.contains("used twice"),
        "{e}"
    );
}

#[test]
fn ids_must_be_positive_integers() {
    for bad in [json!(0), json!(-2), json!(1.5), json!("1")] {
        let mut v = knuckle_value();
        v["markers"][0]["id"] = bad;
        assert!(error_of(&v).contains("`markers[0].id`: expected a positive integer"));
    }
}

#[test]
fn non_finite_numbers() {
    // JSON has no NaN or infinity: such text fails to parse, with a position.
    let text = std::fs::read_to_string(shipped("knuckle"))
        .expect("config")
        .replace("\"fx\": 1150.0", "\"fx\": NaN");
    let err = Constellation::from_json_str(&text, Path::new("configs/bad.json")).unwrap_err();
    assert!(matches!(err, CoreError::Json { .. }));
    let msg = err.to_string();
    assert!(
        msg.starts_with("configs/bad.json: not valid JSON") && msg.contains("line"),
        "{msg}"
    );
    // A literal too large for f64 is rejected as well, never read as infinity.
    let text = std::fs::read_to_string(shipped("knuckle"))
        .expect("config")
        .replace("\"fy\": 1150.0", "\"fy\": 1e999");
    assert!(Constellation::from_json_str(&text, Path::new("configs/bad.json")).is_err());
    // Strings where numbers belong.
    let mut v = knuckle_value();
    v["camera"]["cx"] = json!("359.5");
    assert!(error_of(&v).contains("`camera.cx`: expected a finite number"));
}

#[test]
fn non_positive_focal_length_or_diameter() {
    for (path, bad) in [("fx", json!(0.0)), ("fy", json!(-1150.0))] {
        let mut v = knuckle_value();
        v["camera"][path] = bad;
        let e = error_of(&v);
        assert!(
            e.contains(&format!(
                "`camera.{path}`: expected a finite number greater than 0"
            )),
            "{e}"
        );
    }
    let mut v = knuckle_value();
    v["marker"]["diameter_mm"] = json!(0);
    assert!(error_of(&v).contains("`marker.diameter_mm`: expected a finite number greater than 0"));
    let mut v = knuckle_value();
    v["camera"]["width"] = json!(0);
    assert!(error_of(&v).contains("`camera.width`"));
}

#[test]
fn inverted_ranges() {
    let mut v = knuckle_value();
    v["working_range"]["distance_mm"] = json!([900.0, 450.0]);
    let e = error_of(&v);
    assert!(
        e.contains("`working_range.distance_mm`") && e.contains("inverted"),
        "{e}"
    );
    let mut v = knuckle_value();
    v["working_range"]["roll_deg"] = json!([30.0, -30.0]);
    assert!(error_of(&v).contains("`working_range.roll_deg`"));
    let mut v = knuckle_value();
    v["working_range"]["distance_mm"] = json!([-10.0, 450.0]);
    assert!(error_of(&v).contains("positive distances"));
    let mut v = knuckle_value();
    v["working_range"]["max_tilt_deg"] = json!(95.0);
    assert!(error_of(&v).contains("`working_range.max_tilt_deg`: expected a number from 0 to 89"));
}

#[test]
fn other_contract_violations() {
    let mut v = knuckle_value();
    v["format"] = json!("itertag-constellation/2");
    assert!(error_of(&v).contains("`format`: expected \"itertag-constellation/1\""));
    let mut v = knuckle_value();
    v["marker"]["appearance"] = json!("shiny");
    assert!(error_of(&v).contains("`marker.appearance`: expected \"bright\" or \"dark\""));
    let mut v = knuckle_value();
    v["markers"][1]["normal"] = json!([0.0, 0.0, 0.0]);
    assert!(error_of(&v).contains("`markers[1].normal`: expected a non-zero vector"));
    let mut v = knuckle_value();
    v["camera"]["distortion"] = json!([0.1, 0.0]);
    assert!(error_of(&v).contains("`camera.distortion`: expected an array of 5 finite numbers"));
    let mut v = knuckle_value();
    v["markers"][1]["position_mm"] = v["markers"][0]["position_mm"].clone();
    assert!(error_of(&v).contains("overlap"));
    assert!(error_of(&json!([1, 2])).contains("`(root)`: expected an object"));
}

#[test]
fn optional_fields_default_and_unknown_fields_are_ignored() {
    let mut v = knuckle_value();
    v["markers"][0].as_object_mut().expect("m").remove("normal");
    v["camera"].as_object_mut().expect("c").remove("distortion");
    v["future_field"] = json!({"anything": 1});
    let c = Constellation::from_json_value(&v, Path::new("ok.json")).expect("valid");
    assert_eq!(c.markers[0].normal.into_inner(), nalgebra::Vector3::z());
    assert_eq!(c.camera.distortion, [0.0; 5]);
}

#[test]
fn unreadable_files() {
    let err = Constellation::load("/nonexistent/knuckle.json").unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("/nonexistent/knuckle.json") && msg.contains("cannot read"),
        "{msg}"
    );
    let dir = tempfile::tempdir().expect("tmp");
    assert!(Constellation::load(dir.path()).is_err());
    let truncated = dir.path().join("t.json");
    std::fs::write(&truncated, "{\"format\": \"itertag-const").expect("write");
    let msg = Constellation::load(&truncated).unwrap_err().to_string();
    assert!(msg.contains("t.json: not valid JSON"), "{msg}");
}

#[test]
fn round_trip_through_json_keeps_everything() {
    for name in ["knuckle", "pipe_flange", "bridging_link"] {
        let c = Constellation::load(shipped(name)).expect(name);
        let back = Constellation::from_json_value(&c.to_json_value(), Path::new("x.json"))
            .expect("round trip");
        assert_eq!(c, back);
        assert_eq!(c.fingerprint(), back.fingerprint());
    }
    let a = Constellation::load(shipped("knuckle")).expect("k");
    let mut b = a.clone();
    b.markers[0].position_mm.x += 0.5;
    assert_ne!(a.fingerprint(), b.fingerprint());
}

/// `Camera::check` (what camera calibration files are read with) accepts
/// exactly the cameras a config's `camera` may hold, so a camera read from
/// a calibration file can always be written into a config and read back.
#[test]
fn camera_check_agrees_with_the_config_reader() {
    let good = Constellation::from_json_value(&knuckle_value(), Path::new("k.json"))
        .expect("knuckle")
        .camera;
    let mut cameras = vec![good.clone()];
    let mut vary = |f: &dyn Fn(&mut itertag_core::Camera)| {
        let mut c = good.clone();
        f(&mut c);
        cameras.push(c);
    };
    vary(&|c| c.width = 0);
    vary(&|c| c.height = 0);
    vary(&|c| c.width = 32768);
    vary(&|c| c.height = 32769);
    vary(&|c| c.fx = 0.0);
    vary(&|c| c.fy = -1.0);
    vary(&|c| c.fx = f64::NAN);
    vary(&|c| c.fy = f64::INFINITY);
    vary(&|c| c.cx = f64::NAN);
    vary(&|c| c.cy = -20.0);
    vary(&|c| c.distortion[4] = f64::NAN);
    vary(&|c| c.distortion = [0.3, -0.1, 0.001, 0.002, 0.05]);
    let mut accepted = 0;
    for camera in cameras {
        let mut v = knuckle_value();
        v["camera"] = camera.to_json_value();
        let read = Constellation::from_json_value(&v, Path::new("k.json"));
        assert_eq!(
            camera.check().is_ok(),
            read.is_ok(),
            "{camera:?}: check {:?}, config {:?}",
            camera.check(),
            read.as_ref().err().map(ToString::to_string)
        );
        if let Ok(c) = read {
            assert_eq!(c.camera, camera, "round trip");
            accepted += 1;
        }
    }
    assert_eq!(accepted, 4, "the valid variants");
}
