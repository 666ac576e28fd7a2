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
        .args(["--views", "60", "--model"])
        .arg(&model)
        .arg("--json")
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
        .args(["--views", "5", "--model"])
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
    // itself, so it is ambiguous even with every mark seen.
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
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("WARNING: ambiguous with every mark seen in 100.0%"),
        "{text}"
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
