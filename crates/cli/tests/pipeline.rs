//! `itertag train`, `detect` and `evaluate` end to end on a small rendered
//! dataset: JSON Lines per the contract, a bad file gets status "error"
//! and the batch goes on, the report folder has every contract key.

use std::path::{Path, PathBuf};
use std::process::Command;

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

#[test]
fn train_detect_evaluate() {
    let tmp = tempfile::tempdir().expect("tmp");
    let ds = tmp.path().join("ds");
    run(itertag()
        .args(["synth", "--config"])
        .arg(repo().join("configs/bridging_link.json"))
        .arg("--out")
        .arg(&ds)
        .args(["--images", "30", "--train", "15", "--seed", "4"]));
    let model = tmp.path().join("model");
    run(itertag()
        .args(["train", "--dataset"])
        .arg(&ds)
        .arg("--out")
        .arg(&model));
    for f in [
        "model.json",
        "constellation.json",
        "filter.json",
        "identifier.json",
    ] {
        assert!(model.join(f).is_file(), "bundle lacks {f}");
    }

    // A batch with a bad file: status error for it, the rest go on, exit 1.
    let bad = tmp.path().join("bad.png");
    std::fs::write(&bad, b"\x89PNG broken").expect("write");
    let results = tmp.path().join("results.jsonl");
    let out = itertag()
        .args(["detect", "--model"])
        .arg(&model)
        .arg(ds.join("images/000020.png"))
        .arg(&bad)
        .arg(ds.join("images/000021.png"))
        .arg("--out")
        .arg(&results)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1));
    let text = std::fs::read_to_string(&results).expect("results");
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("json line"))
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[1]["status"], "error");
    assert!(
        lines[1]["error"]
            .as_str()
            .is_some_and(|e| e.contains("bad.png"))
    );
    for r in [&lines[0], &lines[2]] {
        let status = r["status"].as_str().expect("status");
        assert!(
            ["identified", "rejected", "not_found"].contains(&status),
            "{status}"
        );
        assert!(r["file"].is_string(), "file: {}", r["file"]);
        assert!(r["markers"].is_array(), "markers: {}", r["markers"]);
        assert!(r["candidates"].is_u64() && r["kept"].is_u64(), "{r}");
        assert!(
            r["kept"].as_u64() <= r["candidates"].as_u64(),
            "more kept than candidates: {r}"
        );
        assert!(r["timing_ms"].is_object(), "timing_ms: {}", r["timing_ms"]);
        for key in [
            "decode",
            "candidates",
            "filter",
            "identify",
            "pose",
            "total",
        ] {
            assert!(r["timing_ms"][key].is_number(), "timing lacks {key}");
        }
        assert_eq!(r["pose"].is_object(), status == "identified", "{r}");
        if status == "identified" {
            assert!(r["markers"].as_array().expect("markers").len() >= 4);
            assert!(r["pose"]["rvec"].as_array().is_some_and(|v| v.len() == 3));
        }
    }

    // Evaluate: the folder appears with every file; report.json has the keys.
    let report = tmp.path().join("report");
    run(itertag()
        .args(["evaluate", "--model"])
        .arg(&model)
        .arg("--dataset")
        .arg(&ds)
        .arg("--out")
        .arg(&report));
    for f in [
        "report.md",
        "report.json",
        "occlusion.png",
        "pose_e_t.png",
        "pose_e_R.png",
    ] {
        assert!(report.join(f).is_file(), "report lacks {f}");
    }
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("report.json")).expect("read"))
            .expect("json");
    assert_eq!(r["use_case"], "bridging_link");
    assert_eq!(r["test_images"], 15);
    assert_eq!(r["wrong_identification_rate"].as_f64(), Some(0.0));
    let md = std::fs::read_to_string(report.join("report.md")).expect("md");
    assert!(md.contains("Table II") && md.contains("Table III") && md.contains("Tables IV and V"));

    // A dataset of another constellation is refused.
    let other = tmp.path().join("other");
    run(itertag()
        .args(["synth", "--config"])
        .arg(repo().join("configs/knuckle.json"))
        .arg("--out")
        .arg(&other)
        .args(["--images", "2", "--train", "0"]));
    let out = itertag()
        .args(["evaluate", "--model"])
        .arg(&model)
        .arg("--dataset")
        .arg(&other)
        .arg("--out")
        .arg(tmp.path().join("r2"))
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1));
    assert!(
        !tmp.path().join("r2").exists(),
        "no report for a refused evaluation"
    );
}

/// `itertag evaluate`'s identified-right and identified-wrong counts of
/// `model` on the committed real video frames' test split.
fn video_right_wrong(model: &Path, out: &Path) -> (u64, u64) {
    run(itertag()
        .args(["evaluate", "--model"])
        .arg(model)
        .arg("--dataset")
        .arg(repo().join("tests/fixtures/four_dots_video"))
        .arg("--out")
        .arg(out)
        .args(["--skip-table3", "--examples", "0", "--force"]));
    let text = std::fs::read_to_string(out.join("report.json")).expect("report");
    let r: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    (
        r["identified_right"].as_u64().expect("right"),
        r["identified_wrong"].as_u64().expect("wrong"),
    )
}

#[test]
fn the_identifiers_training_seed_does_not_decide_the_real_video() {
    // The real 4-dot video's near-rectangle (140 x 120 mm, tilted hard)
    // is hard for the network: trained with seed 4 its best assignment,
    // and the two runners-up tried before, were wrong on every committed
    // test frame, which the P3P search then found only with bounds over
    // the threshold (0 of 8; seeds 1-6 gave 8, 6, 1, 0, 1, 8). `T` counts
    // every assignment of ids anyway, so every one of the 24 is tried:
    // the frames no longer depend on how the network happened to train.
    let tmp = tempfile::tempdir().expect("tmp");
    let model = tmp.path().join("model");
    run(itertag()
        .args(["train", "--seed", "4", "--dataset"])
        .arg(repo().join("tests/fixtures/four_dots_video"))
        .arg("--out")
        .arg(&model));
    let bundle = std::fs::read_to_string(model.join("model.json")).expect("bundle");
    assert!(
        bundle.contains("\"assignments_per_subset\": 24"),
        "{bundle}"
    );
    let (right, wrong) = video_right_wrong(&model, &tmp.path().join("every"));
    assert_eq!(wrong, 0);
    assert!(
        right >= 7,
        "{right} of 8 frames with every assignment tried"
    );
    // The premise: with 3 assignments this network loses the frames.
    let three = tmp.path().join("three");
    std::fs::create_dir(&three).expect("mkdir");
    for entry in std::fs::read_dir(&model).expect("bundle") {
        let path = entry.expect("entry").path();
        std::fs::copy(&path, three.join(path.file_name().expect("name"))).expect("copy");
    }
    std::fs::write(
        three.join("model.json"),
        bundle.replace(
            "\"assignments_per_subset\": 24",
            "\"assignments_per_subset\": 3",
        ),
    )
    .expect("write");
    let (few, wrong) = video_right_wrong(&three, &tmp.path().join("few"));
    assert_eq!(wrong, 0);
    assert!(
        few + 4 <= right,
        "seed 4's network with 3 assignments: {few} of 8 (the premise of this test)"
    );
}
