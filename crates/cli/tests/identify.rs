//! `itertag train-identifier`, `identification-report` and `lint` end to end.

use std::path::{Path, PathBuf};
use std::process::Command;

fn itertag() -> Command {
    Command::new(env!("CARGO_BIN_EXE_itertag"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn trains_an_identifier_and_reports_table_three() {
    let tmp = tempfile::tempdir().expect("tmp");
    let model = tmp.path().join("id.json");
    let config = repo().join("configs/knuckle.json");
    let out = itertag()
        .args(["train-identifier", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&model)
        .args([
            "--variant",
            "improved",
            "--views",
            "1500",
            "--max-iterations",
            "150",
        ])
        .output()
        .expect("run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("validation views"), "{text}");

    let json = tmp.path().join("t3.json");
    let out = itertag()
        .args(["identification-report", "--config"])
        .arg(&config)
        .args(["--views", "60", "--identifier"])
        .arg(&model)
        .arg("--out")
        .arg(&json)
        .output()
        .expect("run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("#5 missing") && text.contains("all present"),
        "{text}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("valid");
    let table = &v["models"][0]["table"];
    let all = &table["all_present"];
    assert_eq!(all["views"], 60);
    // A trained identifier gets nearly every complete view right.
    assert!(all["right"].as_u64().expect("count") >= 57, "{all}");
    assert_eq!(table["missing"].as_array().expect("rows").len(), 5);

    // The model refuses another constellation.
    let out = itertag()
        .args(["identification-report", "--config"])
        .arg(repo().join("configs/bridging_link.json"))
        .args(["--views", "5", "--identifier"])
        .arg(&model)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("id.json") && err.contains("knuckle"), "{err}");
}

#[test]
fn lint_names_the_ambiguous_cases_of_symmetric_layouts() {
    let tmp = tempfile::tempdir().expect("tmp");
    // A rectangle plus a fifth mark on its axis: with the fifth mark
    // missing, a half turn maps the rectangle onto itself.
    let text = std::fs::read_to_string(repo().join("configs/pipe_flange.json")).expect("config");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["markers"] = serde_json::json!([
        { "id": 1, "position_mm": [-60.0, -30.0, 0.0] },
        { "id": 2, "position_mm": [60.0, -30.0, 0.0] },
        { "id": 3, "position_mm": [60.0, 30.0, 0.0] },
        { "id": 4, "position_mm": [-60.0, 30.0, 0.0] },
        { "id": 5, "position_mm": [0.0, 45.0, 0.0] }
    ]);
    let path = tmp.path().join("symmetric.json");
    std::fs::write(&path, v.to_string()).expect("write");
    let out = itertag()
        .arg("lint")
        .arg(&path)
        .args(["--views", "10"])
        .output()
        .expect("run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    // All five seen: a mirror image is not a pose, so unambiguous.
    assert!(text.contains("every mark seen: unambiguous"), "{text}");
    assert!(
        text.contains("mark 5 missing: ambiguous in 100.0% of views"),
        "{text}"
    );

    // A square with a mark at its centre: a quarter turn maps it onto
    // itself, so it is ambiguous even with every mark seen, and lint
    // names the symmetry and fails (the flange's roll range admits it).
    v["markers"] = serde_json::json!([
        { "id": 1, "position_mm": [-50.0, -50.0, 0.0] },
        { "id": 2, "position_mm": [50.0, -50.0, 0.0] },
        { "id": 3, "position_mm": [50.0, 50.0, 0.0] },
        { "id": 4, "position_mm": [-50.0, 50.0, 0.0] },
        { "id": 5, "position_mm": [0.0, 0.0, 0.0] }
    ]);
    std::fs::write(&path, v.to_string()).expect("write");
    let out = itertag()
        .arg("lint")
        .arg(&path)
        .args(["--views", "10"])
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1), "a symmetric layout fails lint");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("WARNING: ambiguous with every mark seen in 100.0%"),
        "{text}"
    );
    assert!(
        text.contains("ERROR: symmetric: a 90 degree rotation")
            && text.contains("ids 1->2->3->4->1 interchangeable"),
        "{text}"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("symmetric.json") && err.contains("refuses it"),
        "{err}"
    );

    // The shipped bridging link survives any one missing mark.
    let out = itertag()
        .arg("lint")
        .arg(repo().join("configs/bridging_link.json"))
        .args(["--views", "8"])
        .output()
        .expect("run");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("survives any one missing mark"), "{text}");
}

#[test]
fn train_refuses_a_layout_whose_ids_cannot_be_known() {
    let tmp = tempfile::tempdir().expect("tmp");
    // A square with roll free: a quarter turn gives the same image with
    // the ids moved round.
    let text = std::fs::read_to_string(repo().join("configs/knuckle.json")).expect("config");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["markers"] = serde_json::json!([
        { "id": 1, "position_mm": [-40.0, -40.0, 0.0] },
        { "id": 2, "position_mm": [40.0, -40.0, 0.0] },
        { "id": 3, "position_mm": [40.0, 40.0, 0.0] },
        { "id": 4, "position_mm": [-40.0, 40.0, 0.0] }
    ]);
    v["working_range"]["roll_deg"] = serde_json::json!([-180.0, 180.0]);
    let config = tmp.path().join("square.json");
    std::fs::write(&config, v.to_string()).expect("write");
    let data = tmp.path().join("ds");
    let out = itertag()
        .args(["synth", "--images", "4", "--train", "2", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&data)
        .output()
        .expect("run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let model = tmp.path().join("model");
    let out = itertag()
        .args(["train", "--dataset"])
        .arg(&data)
        .arg("--out")
        .arg(&model)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("ids cannot be known")
            && err.contains("90 degree rotation")
            && err.contains("roll_deg"),
        "{err}"
    );
    assert!(!model.exists(), "nothing written for a refused layout");
    // The same square with roll limited to +-20 degrees trains.
    v["working_range"]["roll_deg"] = serde_json::json!([-20.0, 20.0]);
    std::fs::write(&config, v.to_string()).expect("write");
    let out = itertag()
        .arg("lint")
        .arg("--config")
        .arg(&config)
        .args(["--views", "5"])
        .output()
        .expect("run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("symmetric, but outside the working range"),
        "lint still names the symmetry"
    );
}
