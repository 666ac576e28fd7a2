//! `itertag synth --trajectory` end to end: the help, a real render (same
//! arguments, same bytes, whatever the threads), and the refusal of
//! `--repeats` above 1.

use std::path::{Path, PathBuf};
use std::process::Command;

fn itertag() -> Command {
    Command::new(env!("CARGO_BIN_EXE_itertag"))
}

fn knuckle() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/knuckle.json")
}

fn synth(out: &Path, extra: &[&str]) -> std::process::Output {
    itertag()
        .args(["synth", "--trajectory", "--images", "6", "--train", "0"])
        .arg("--config")
        .arg(knuckle())
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("run")
}

#[test]
fn help_explains_the_trajectory_option() {
    let out = itertag().args(["synth", "--help"]).output().expect("run");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("--trajectory"), "{text}");
    for phrase in [
        "consecutive frames",
        "16 px",
        "pose_group",
        "--repeats above 1",
    ] {
        assert!(text.contains(phrase), "--help lacks {phrase:?}");
    }
}

#[test]
fn a_trajectory_render_is_byte_identical_whatever_the_threads() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (one, two) = (dir.path().join("one"), dir.path().join("two"));
    for (out, threads) in [(&one, "1"), (&two, "2")] {
        let run = synth(
            out,
            &["--seed", "5", "--occlusion", "0.5", "--threads", threads],
        );
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        assert!(String::from_utf8_lossy(&run.stderr).contains("frames of one sequence"));
    }
    let labels = std::fs::read(one.join("labels.json")).expect("labels");
    assert_eq!(
        labels,
        std::fs::read(two.join("labels.json")).expect("labels")
    );
    let doc: serde_json::Value = serde_json::from_slice(&labels).expect("json");
    let images = doc["images"].as_array().expect("images");
    assert_eq!(images.len(), 6);
    for (k, image) in images.iter().enumerate() {
        let file = format!("images/{:06}.png", k + 1);
        assert_eq!(image["file"], file.as_str());
        assert_eq!(image["pose_group"], k);
        assert_eq!(image["split"], "test");
        let bytes = std::fs::read(one.join(&file)).expect("frame");
        assert!(
            bytes == std::fs::read(two.join(&file)).expect("frame"),
            "{file}"
        );
    }
    // Consecutive frames: the part moved, but not far.
    let centre = |k: usize, m: usize| {
        let mark = &images[k]["markers"][m];
        (
            mark["x"].as_f64().expect("x"),
            mark["y"].as_f64().expect("y"),
        )
    };
    for k in 1..images.len() {
        let (a, b) = (centre(k - 1, 0), centre(k, 0));
        let step = (a.0 - b.0).hypot(a.1 - b.1);
        assert!(
            step > 0.0 && step <= 16.05,
            "frame {k}: mark 1 moved {step} px"
        );
    }
}

#[test]
fn trajectory_with_repeats_is_refused_with_exit_code_2() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("seq");
    let run = synth(&out, &["--repeats", "2"]);
    assert_eq!(run.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("--repeats") && stderr.contains("--trajectory"),
        "{stderr}"
    );
    assert!(!out.exists());
}
