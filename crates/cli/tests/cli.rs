//! The `itertag` binary end to end: help, a real render, and bad input.

use std::path::{Path, PathBuf};
use std::process::Command;

fn itertag() -> Command {
    Command::new(env!("CARGO_BIN_EXE_itertag"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn help_explains_every_synth_flag() {
    let out = itertag().args(["synth", "--help"]).output().expect("run");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for flag in [
        "--config",
        "--out",
        "--images",
        "--train",
        "--seed",
        "--occlusion",
        "--repeats",
        "--threads",
        "--force",
    ] {
        assert!(text.contains(flag), "--help lacks {flag}");
    }
    assert!(text.contains("pose_group") && text.contains("byte-identical"));
}

#[test]
fn synth_writes_a_valid_dataset() {
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("ds");
    let status = itertag()
        .args(["synth", "--config"])
        .arg(repo().join("configs/bridging_link.json"))
        .arg("--out")
        .arg(&out)
        .args([
            "--images",
            "6",
            "--train",
            "2",
            "--seed",
            "9",
            "--occlusion",
            "0.3",
        ])
        .args(["--repeats", "2"])
        .status()
        .expect("run");
    assert!(status.success());
    let ds = itertag_core::Dataset::load(&out).expect("valid dataset");
    assert_eq!(ds.images.len(), 6);
    for image in &ds.images {
        let bytes = std::fs::read(ds.image_path(image)).expect("image exists");
        assert_eq!(&bytes[1..4], b"PNG");
    }
}

#[test]
fn every_bad_config_is_rejected_naming_file_and_field() {
    let fixtures = repo().join("tests/fixtures/bad_configs");
    let expectations = [
        ("missing_fx", "field `camera.fx`"),
        ("three_markers", "field `markers`: expected at least 4"),
        ("duplicate_id", "field `markers[3].id`"),
        (
            "zero_focal_length",
            "field `camera.fy`: expected a finite number greater than 0",
        ),
        ("negative_diameter", "field `marker.diameter_mm`"),
        ("inverted_distance", "field `working_range.distance_mm`"),
        ("nan_value", "not valid JSON"),
        ("truncated", "not valid JSON"),
    ];
    for (name, expected) in expectations {
        let tmp = tempfile::tempdir().expect("tmp");
        let config = fixtures.join(format!("{name}.json"));
        let out = itertag()
            .args(["synth", "--images", "2", "--train", "0", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(tmp.path().join("ds"))
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{name}: {stderr}");
        assert!(
            stderr.contains(&format!("{name}.json")),
            "{name}: names the file: {stderr}"
        );
        assert!(stderr.contains(expected), "{name}: {stderr}");
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        assert_eq!(
            std::fs::read_dir(tmp.path()).expect("ls").count(),
            0,
            "{name}: output left"
        );
    }
}

#[test]
fn unreadable_config_and_bad_numbers_fail_cleanly() {
    let tmp = tempfile::tempdir().expect("tmp");
    let out = itertag()
        .args(["synth", "--config", "/nonexistent/config.json", "--out"])
        .arg(tmp.path().join("ds"))
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/config.json: cannot read"));
    let out = itertag()
        .args(["synth", "--images", "10", "--train", "20", "--config"])
        .arg(repo().join("configs/knuckle.json"))
        .arg("--out")
        .arg(tmp.path().join("ds"))
        .output()
        .expect("run");
    // A bad value on the command line: exit 2, as for clap's own checks.
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--train"));
    let out = itertag()
        .args(["synth", "--images", "many"])
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2), "usage errors exit with 2");
}

#[test]
fn help_groups_the_commands_and_every_command_has_an_example() {
    let out = itertag().arg("--help").output().expect("run");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let main = text.find("Main workflow").expect("main workflow group");
    let tables = text.find("Paper tables").expect("paper tables group");
    assert!(main < tables, "{text}");
    let listed = |name: &str| {
        text.find(&format!("\n  {name} "))
            .unwrap_or_else(|| panic!("{name} not listed: {text}"))
    };
    let mut last = main;
    for name in ["lint", "synth", "label", "train", "detect", "evaluate"] {
        let at = listed(name);
        assert!(last < at && at < tables, "{name} out of place: {text}");
        last = at;
    }
    for name in [
        "candidates",
        "candidate-report",
        "train-filter",
        "train-identifier",
        "identification-report",
    ] {
        assert!(listed(name) > tables, "{name} out of place: {text}");
        let out = itertag().args([name, "--help"]).output().expect("run");
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(
            help.contains(&format!("Example:\n  itertag {name} ")),
            "{name}: {help}"
        );
    }
    for name in ["lint", "synth", "label", "train", "detect", "evaluate"] {
        let out = itertag().args([name, "--help"]).output().expect("run");
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(
            help.contains(&format!("Example:\n  itertag {name} ")),
            "{name}: {help}"
        );
    }
    // The conventions: one meaning per flag, stated once.
    for line in [
        "--model DIR",
        "--annotate DIR",
        "--identifier FILE",
        "--out",
    ] {
        assert!(text.contains(&format!("\n  {line}")), "{line}: {text}");
    }
}

#[test]
fn one_meaning_per_flag_in_every_command_help() {
    let help = |name: &str| {
        let out = itertag().args([name, "--help"]).output().expect("run");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    for name in ["detect", "evaluate", "label", "identification-report"] {
        let text = help(name);
        assert!(text.contains("--model <DIR>"), "{name}: {text}");
    }
    for name in ["detect", "candidates"] {
        let text = help(name);
        assert!(text.contains("--annotate <DIR>"), "{name}: {text}");
    }
    for (name, kind) in [
        ("synth", "DIR"),
        ("train", "DIR"),
        ("evaluate", "DIR"),
        ("detect", "FILE"),
        ("train-filter", "FILE"),
        ("train-identifier", "FILE"),
        ("identification-report", "FILE"),
    ] {
        let text = help(name);
        assert!(text.contains(&format!("--out <{kind}>")), "{name}: {text}");
    }
}

#[test]
fn an_os_error_is_printed_once() {
    let tmp = tempfile::tempdir().expect("tmp");
    let out = itertag()
        .args(["synth", "--config", "/nonexistent/config.json", "--out"])
        .arg(tmp.path().join("ds"))
        .output()
        .expect("run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(err.matches("(os error 2)").count(), 1, "{err}");
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
}

#[test]
fn synth_needs_no_train_count_for_a_small_set() {
    let tmp = tempfile::tempdir().expect("tmp");
    for (images, train) in [(2, 0), (10, 2)] {
        let ds = tmp.path().join(format!("ds{images}"));
        let out = itertag()
            .args(["synth", "--config"])
            .arg(repo().join("configs/bridging_link.json"))
            .arg("--out")
            .arg(&ds)
            .args(["--images", &images.to_string()])
            .output()
            .expect("run");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let ds = itertag_core::Dataset::load(&ds).expect("valid dataset");
        assert_eq!(ds.images.len(), images);
        let n = ds
            .images
            .iter()
            .filter(|i| i.split == itertag_core::Split::Train)
            .count();
        assert_eq!(n, train, "a fifth of {images} images");
    }
}

#[test]
fn outputs_of_the_training_commands_are_checked_before_the_work() {
    let tmp = tempfile::tempdir().expect("tmp");
    let blocker = tmp.path().join("blocker");
    std::fs::write(&blocker, "x").expect("write");
    // No dataset exists: a check after loading it would name the dataset.
    let missing = tmp.path().join("no_dataset");
    for args in [
        vec!["train", "--out"],
        vec!["train-filter", "--out"],
        vec!["evaluate", "--model", "m", "--out"],
    ] {
        let out = itertag()
            .args(&args)
            .arg(blocker.join("x"))
            .arg("--dataset")
            .arg(&missing)
            .output()
            .expect("run");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains("cannot write (--out)"), "{args:?}: {err}");
    }
}
