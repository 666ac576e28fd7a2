//! `itertag evaluate` scored twice: its report against the independent
//! scorer `scripts/score.py` (written from the data contract alone) on a
//! small rendered set with occluders (difficult and hidden marks), and an
//! evaluation with a missing and a broken test image: both counted in
//! every denominator, named in the report and on stderr, exit code 1.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

/// Rates computed by two implementations agree to this (float sums in a
/// different order).
const AGREEMENT: f64 = 1e-9;

fn itertag() -> Command {
    Command::new(env!("CARGO_BIN_EXE_itertag"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn run(cmd: &mut Command) -> std::process::Output {
    let out = cmd.output().expect("run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json")
}

fn python_score(ds: &Path, detections: &Path) -> Value {
    let out = run(Command::new("/usr/bin/python3")
        .arg(repo().join("scripts/score.py"))
        .arg("--dataset")
        .arg(ds)
        .arg("--detections")
        .arg(detections));
    serde_json::from_slice(&out.stdout).expect("score.py prints JSON")
}

fn assert_agree(report: &Value, python: &Value) {
    for key in [
        "test_images",
        "identifiable_images",
        "identified_right",
        "identified_wrong",
        "identified_with_too_few_marks",
        "error_images",
    ] {
        assert_eq!(report[key], python[key], "{key}");
    }
    for key in [
        "full_pipeline_detection_rate",
        "wrong_identification_rate",
        "rejection_rate",
        "full_pipeline_detection_rate_identifiable",
    ] {
        match (report[key].as_f64(), python[key].as_f64()) {
            (Some(a), Some(b)) => assert!((a - b).abs() < AGREEMENT, "{key}: {a} vs {b}"),
            (a, b) => assert_eq!(a, b, "{key}"),
        }
    }
    for k in ["right", "excused", "wrong"] {
        assert_eq!(
            report["reported_markers"][k], python["reported_markers"][k],
            "reported_markers.{k}"
        );
    }
    for k in ["mean", "max"] {
        match (
            report["centre_error_px"][k].as_f64(),
            python["centre_error_px"][k].as_f64(),
        ) {
            (Some(a), Some(b)) => assert!((a - b).abs() < AGREEMENT, "centre_error_px.{k}"),
            (a, b) => assert_eq!(a, b, "centre_error_px.{k}"),
        }
    }
}

#[test]
fn evaluate_agrees_with_the_independent_scorer_and_counts_unreadable_images() {
    let tmp = tempfile::tempdir().expect("tmp");
    let ds = tmp.path().join("ds");
    run(itertag()
        .args(["synth", "--config"])
        .arg(repo().join("configs/knuckle.json"))
        .arg("--out")
        .arg(&ds)
        .args([
            "--images",
            "30",
            "--train",
            "12",
            "--seed",
            "6",
            "--occlusion",
            "0.6",
        ]));
    let model = tmp.path().join("model");
    run(itertag()
        .args(["train", "--dataset"])
        .arg(&ds)
        .arg("--out")
        .arg(&model));

    let evaluate = |report: &Path, detections: &Path| {
        itertag()
            .args(["evaluate", "--skip-table3", "--examples", "0", "--model"])
            .arg(&model)
            .arg("--dataset")
            .arg(&ds)
            .arg("--out")
            .arg(report)
            .arg("--detections")
            .arg(detections)
            .output()
            .expect("run")
    };
    let (report, detections) = (tmp.path().join("r1"), tmp.path().join("d1.jsonl"));
    let out = evaluate(&report, &detections);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = read_json(&report.join("report.json"));
    assert_eq!(r["test_images"], 18);
    let lines = std::fs::read_to_string(&detections).expect("detections");
    assert_eq!(lines.lines().count(), 18, "one result per test image");
    assert_agree(&r, &python_score(&ds, &detections));
    for key in [
        "kept_per_frame",
        "hypotheses_per_frame",
        "candidate_centre_error_px",
    ] {
        assert!(r[key].is_object(), "report lacks {key}");
    }
    assert!(r["kept_per_frame"]["median"].is_number());
    assert!(r["error_images"].as_array().is_some_and(Vec::is_empty));

    // Hand-edited labels that make every verdict occur, judged by both.
    let results: Vec<Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).expect("json line"))
        .collect();
    let identified: Vec<&Value> = results
        .iter()
        .filter(|r| r["status"] == "identified")
        .collect();
    assert!(identified.len() >= 3, "{} identified", identified.len());
    let mut labels = read_json(&ds.join("labels.json"));
    let mut edit = |file: &Value, id: &Value, change: &dyn Fn(&mut Value)| {
        let image = labels["images"]
            .as_array_mut()
            .expect("images")
            .iter_mut()
            .find(|i| i["file"] == *file)
            .expect("labelled image");
        let mark = image["markers"]
            .as_array_mut()
            .expect("markers")
            .iter_mut()
            .find(|m| m["id"] == *id)
            .expect("marker");
        change(mark);
    };
    let shift = |m: &mut Value| m["x"] = (m["x"].as_f64().expect("x") + 50.0).into();
    // A: all but 3 reported marks hidden where they are: excused, too few.
    let a = identified[0];
    let a_marks = a["markers"].as_array().expect("markers");
    for m in &a_marks[3..] {
        edit(&a["file"], &m["id"], &|m| m["visible"] = false.into());
    }
    // B: one reported mark hidden elsewhere: wrong.
    let b = identified[1];
    edit(&b["file"], &b["markers"][0]["id"], &|m| {
        m["visible"] = false.into();
        shift(m);
    });
    // C: one reported mark difficult, its label elsewhere: excused.
    let c = identified[2];
    edit(&c["file"], &c["markers"][0]["id"], &|m| {
        m["difficult"] = true.into();
        shift(m);
    });
    std::fs::write(ds.join("labels.json"), labels.to_string()).expect("write");
    let (report, detections) = (tmp.path().join("r3"), tmp.path().join("d3.jsonl"));
    let out = evaluate(&report, &detections);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r3 = read_json(&report.join("report.json"));
    assert_agree(&r3, &python_score(&ds, &detections));
    assert_eq!(
        r3["identified_with_too_few_marks"],
        serde_json::json!([a["file"]])
    );
    assert_eq!(
        r3["identified_wrong"].as_u64(),
        r["identified_wrong"].as_u64().map(|w| w + 1)
    );
    let excused = r3["reported_markers"]["excused"].as_u64().expect("excused");
    assert_eq!(excused as usize, a_marks.len() - 3 + 1);

    // One test image deleted, one overwritten with junk: status error,
    // still in every denominator, named; exit 1 after the report is written.
    let labels = read_json(&ds.join("labels.json"));
    let test_files: Vec<String> = labels["images"]
        .as_array()
        .expect("images")
        .iter()
        .filter(|i| i["split"] == "test")
        .filter_map(|i| i["file"].as_str().map(str::to_string))
        .collect();
    let (missing, broken) = (&test_files[0], &test_files[1]);
    std::fs::remove_file(ds.join(missing)).expect("remove");
    std::fs::write(ds.join(broken), b"\x89PNG broken").expect("write");
    let (report, detections) = (tmp.path().join("r2"), tmp.path().join("d2.jsonl"));
    let out = evaluate(&report, &detections);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(missing.as_str()) && stderr.contains(broken.as_str()),
        "{stderr}"
    );
    let r2 = read_json(&report.join("report.json"));
    assert_eq!(r2["test_images"], 18);
    assert_eq!(
        r2["error_images"],
        serde_json::json!([missing, broken]),
        "error_images"
    );
    let md = std::fs::read_to_string(report.join("report.md")).expect("md");
    assert!(md.contains(missing.as_str()) && md.contains(broken.as_str()));
    // The rates' denominators still hold all 12 test images.
    let rate = |r: &Value, key: &str| r[key].as_f64().expect(key);
    let right2 = r2["identified_right"].as_u64().expect("right") as f64;
    assert!((rate(&r2, "full_pipeline_detection_rate") - right2 / 18.0).abs() < AGREEMENT);
    assert!(right2 <= r3["identified_right"].as_f64().expect("right"));
    assert_agree(&r2, &python_score(&ds, &detections));
    // A detections file without the broken images' lines: the scorer
    // counts them as errors all the same.
    let kept: String = std::fs::read_to_string(&detections)
        .expect("read")
        .lines()
        .filter(|l| !l.contains("\"error\""))
        .map(|l| format!("{l}\n"))
        .collect();
    let partial = tmp.path().join("partial.jsonl");
    std::fs::write(&partial, kept).expect("write");
    assert_agree(&r2, &python_score(&ds, &partial));
}
