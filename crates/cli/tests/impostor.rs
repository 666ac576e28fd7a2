//! Impostor scenes (`itertag synth --impostor`) and the operating point
//! (`--max-false-alarms` on detect, track and evaluate), through the
//! binary.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use serde_json::Value;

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

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("impostor")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.parent().expect("parent")).expect("mkdir");
    dir
}

fn labels(dataset: &Path) -> Value {
    let text = std::fs::read_to_string(dataset.join("labels.json")).expect("labels.json");
    serde_json::from_str(&text).expect("JSON")
}

fn synth(config: &str, out: &Path, extra: &[&str]) -> Output {
    itertag()
        .args(["synth", "--config"])
        .arg(repo().join(config))
        .arg("--out")
        .arg(out)
        .args(["--train", "0", "--seed", "5"])
        .args(extra)
        .output()
        .expect("run")
}

#[test]
fn decoys_and_spot_fields_are_null_sets_for_the_part() {
    for (kind, extra) in [
        ("decoys", vec!["--impostor", "decoys"]),
        ("spots", vec!["--impostor", "spots", "--spots", "30"]),
    ] {
        let out = scratch(kind);
        let mut args = vec!["--images", "6"];
        args.extend(extra);
        let o = synth("configs/knuckle.json", &out, &args);
        assert!(o.status.success(), "{}", stderr(&o));
        let l = labels(&out);
        let images = l["images"].as_array().expect("images");
        assert_eq!(images.len(), 6);
        for image in images {
            assert!(image["pose"].is_null(), "{kind}: no part, no pose");
            let markers = image["markers"].as_array().expect("markers");
            assert_eq!(markers.len(), 5, "one label per knuckle marker");
            assert!(
                markers
                    .iter()
                    .all(|m| m["visible"] == false && m["x"].is_null())
            );
        }
        // The dataset is the part's: its constellation copy is the config.
        let copy = std::fs::read(out.join("constellation.json")).expect("copy");
        assert_eq!(
            copy,
            std::fs::read(repo().join("configs/knuckle.json")).expect("config")
        );
    }
}

#[test]
fn near_misses_hide_the_moved_marks_at_their_true_place() {
    let out = scratch("near");
    let o = synth(
        "configs/pipe_flange.json",
        &out,
        &["--images", "8", "--impostor", "near-misses"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let l = labels(&out);
    for image in l["images"].as_array().expect("images") {
        assert!(image["pose"].is_object(), "the part is there: its pose");
        let markers = image["markers"].as_array().expect("markers");
        let hidden = markers.iter().filter(|m| m["visible"] == false).count();
        assert!(hidden >= 1, "a moved mark is labelled hidden");
        // Every label, moved or not, has the part's projected centre.
        assert!(markers.iter().all(|m| m["x"].is_number()));
    }
}

#[test]
fn impostor_options_that_make_no_sense_are_refused() {
    let out = scratch("bad");
    for (args, says) in [
        (vec!["--impostor", "decoys", "--trajectory"], "--trajectory"),
        (vec!["--impostor", "decoys", "--no-marks"], "--no-marks"),
        (vec!["--impostor", "spots", "--spots", "0"], "--spots"),
    ] {
        let mut all = vec!["--images", "2"];
        all.extend(args);
        let o = synth("configs/knuckle.json", &out, &all);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains(says), "{}", stderr(&o));
        assert!(!out.exists());
    }
    let o = synth(
        "configs/knuckle.json",
        &out,
        &["--images", "2", "--impostor", "lookalike"],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("decoys"), "{}", stderr(&o));
}

/// A small bridging-link dataset and bundle, made once.
fn fixture() -> &'static (PathBuf, PathBuf) {
    static FIXTURE: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let root = scratch("fixture");
        std::fs::create_dir_all(&root).expect("mkdir");
        let dataset = root.join("ds");
        run(itertag()
            .args(["synth", "--config"])
            .arg(repo().join("configs/bridging_link.json"))
            .arg("--out")
            .arg(&dataset)
            .args(["--images", "24", "--train", "16", "--seed", "4"]));
        let model = root.join("model");
        run(itertag()
            .args(["train", "--dataset"])
            .arg(&dataset)
            .arg("--out")
            .arg(&model));
        (dataset, model)
    })
}

fn detect(threshold: Option<&str>) -> Vec<Value> {
    let (dataset, model) = fixture();
    let mut cmd = itertag();
    cmd.args(["detect", "--model"])
        .arg(model)
        .arg(dataset.join("images"));
    if let Some(t) = threshold {
        cmd.args(["--max-false-alarms", t]);
    }
    let out = run(&mut cmd);
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect()
}

#[test]
fn the_operating_point_is_chosen_at_detection_time() {
    let default = detect(None);
    let bound = |r: &Value| r["false_alarm_bound"].as_f64();
    let identified: Vec<f64> = default.iter().filter_map(bound).collect();
    assert!(identified.len() >= 12, "{} identified", identified.len());
    assert!(identified.iter().all(|&b| b < 1e-3));
    // The default is 1e-3: asking for it changes nothing but the times.
    let same = detect(Some("1e-3"));
    for (a, b) in default.iter().zip(&same) {
        assert_eq!(a["status"], b["status"]);
        assert_eq!(a["markers"], b["markers"]);
    }
    // A threshold between the frames' bounds: every frame identified at
    // the stricter point has a bound below it (the search may go on to
    // another hypothesis of a frame whose first answer no longer passes),
    // and fewer frames pass.
    let mut sorted = identified.clone();
    sorted.sort_by(f64::total_cmp);
    let t = sorted[sorted.len() / 2] * 1.000_001;
    let strict = detect(Some(&format!("{t:e}")));
    let kept: Vec<f64> = strict.iter().filter_map(bound).collect();
    assert!(kept.iter().all(|&b| b < t), "{kept:?} against {t:e}");
    assert!(
        kept.len() < identified.len() && !kept.is_empty(),
        "{} of {} kept at {t:e}",
        kept.len(),
        identified.len()
    );
}

#[test]
fn a_bad_operating_point_is_a_usage_error() {
    let (dataset, model) = fixture();
    for bad in ["0", "1", "-1e-3", "nan", "inf", "often"] {
        for command in ["detect", "track"] {
            let out = itertag()
                .args([command, "--model"])
                .arg(model)
                .arg(dataset.join("images"))
                .args(["--max-false-alarms", bad])
                .output()
                .expect("run");
            assert_eq!(out.status.code(), Some(2), "{command} {bad}");
            assert!(
                stderr(&out).contains("--max-false-alarms") && stderr(&out).contains("(0, 1)"),
                "{}",
                stderr(&out)
            );
        }
    }
}

#[test]
fn evaluate_and_track_use_the_operating_point() {
    let (dataset, model) = fixture();
    let report = scratch("report");
    run(itertag()
        .args(["evaluate", "--model"])
        .arg(model)
        .arg("--dataset")
        .arg(dataset)
        .arg("--out")
        .arg(&report)
        .args(["--skip-table3", "--max-false-alarms", "1e-300"]));
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("report.json")).expect("report"))
            .expect("JSON");
    assert_eq!(
        r["full_pipeline_detection_rate"], 0.0,
        "nothing passes 1e-300"
    );
    let out = run(itertag()
        .args(["track", "--model"])
        .arg(model)
        .arg(dataset)
        .args(["--max-false-alarms", "1e-300"]));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert_eq!(text.lines().count(), 24);
    assert!(!text.contains("\"identified\""));
}
