//! `itertag lint` on bigger layouts, with no usable view and with bad flag
//! values (issue 31): a 20-mark layout is checked in full, a layout too
//! large to check in reasonable time and a working range in which no view
//! sees every mark are refused (exit 1), and bad numbers are refused
//! (exit 2), each naming the config or the flag and the rule.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn itertag() -> Command {
    Command::new(env!("CARGO_BIN_EXE_itertag"))
}

/// A config like `configs/knuckle.json` with `marks` (position, normal)
/// and the given working distance.
fn config_text(marks: &[([f64; 3], [f64; 3])], distance_mm: [f64; 2]) -> String {
    let markers: Vec<serde_json::Value> = marks
        .iter()
        .enumerate()
        .map(|(i, (p, n))| serde_json::json!({ "id": i + 1, "position_mm": p, "normal": n }))
        .collect();
    serde_json::json!({
        "format": "itertag-constellation/1",
        "name": "test_part",
        "marker": { "appearance": "bright", "diameter_mm": 6.0 },
        "markers": markers,
        "camera": {
            "width": 720, "height": 576,
            "fx": 1150.0, "fy": 1150.0, "cx": 359.5, "cy": 287.5,
            "distortion": [-0.09, 0.06, 0.0, 0.0, 0.0]
        },
        "working_range": {
            "distance_mm": distance_mm,
            "max_tilt_deg": 30.0,
            "roll_deg": [-45.0, 45.0],
            "max_off_axis_deg": 5.0
        }
    })
    .to_string()
}

const UP: [f64; 3] = [0.0, 0.0, 1.0];

/// `n` marks on a sunflower spiral (irregular: no symmetry, no two
/// distances alike), about 150 mm across, all facing +z.
fn spiral(n: usize) -> Vec<([f64; 3], [f64; 3])> {
    (0..n)
        .map(|i| {
            let i = i as f64;
            let angle = i * 2.399_963_229_728_653;
            let radius = 12.0 + 3.3 * i;
            ([radius * angle.cos(), radius * angle.sin(), 0.0], UP)
        })
        .collect()
}

/// `n` marks on a grid of 10 mm, 11 to a row.
fn grid(n: usize) -> Vec<([f64; 3], [f64; 3])> {
    (0..n)
        .map(|i| ([(i % 11) as f64 * 10.0, (i / 11) as f64 * 10.0, 0.0], UP))
        .collect()
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write config");
    path
}

/// Runs `lint --config PATH ARGS`, checking the config is left byte-identical.
fn lint(path: &Path, args: &[&str]) -> Output {
    let before = std::fs::read(path).expect("read config");
    let out = itertag()
        .arg("lint")
        .arg("--config")
        .arg(path)
        .args(args)
        .output()
        .expect("run itertag");
    assert_eq!(
        std::fs::read(path).expect("read config"),
        before,
        "lint changed its input"
    );
    out
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Twenty marks over twelve views: 211 sets of missing marks per view. The
/// set-by-set search (OpenCV P3P against 6840 ordered triples per set and
/// view) took over 20 CPU minutes for this; the shared search takes
/// seconds in a release build.
#[test]
fn a_twenty_mark_layout_is_linted_in_full() {
    let tmp = tempfile::tempdir().expect("tmp");
    let path = write(
        tmp.path(),
        "twenty.json",
        &config_text(&spiral(20), [600.0, 900.0]),
    );
    let out = lint(&path, &["--views", "12"]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(0), "{}\n{text}", stderr(&out));
    assert!(
        text.contains("test_part: 20 marks; 12 sampled views seeing every mark"),
        "{text}"
    );
    // One row per set: none, 20 single marks, 190 pairs.
    let rows = text
        .lines()
        .filter(|l| l.starts_with("| #") || l.starts_with("| none"))
        .count();
    assert_eq!(rows, 1 + 20 + 190, "{text}");
    assert!(text.contains("| #20 | 12 | 0 (0.0%)"), "{text}");
    assert!(text.contains("| #19 + #20 | 12 | 0 (0.0%)"), "{text}");
    for verdict in [
        "every mark seen: unambiguous",
        "survives any one missing mark",
        "survives any two missing marks",
        "no exact symmetry",
    ] {
        assert!(text.contains(verdict), "{verdict}: {text}");
    }
    // No progress bar when stderr is not a terminal.
    assert!(stderr(&out).is_empty(), "{}", stderr(&out));
}

#[test]
fn zero_or_negative_views_are_refused() {
    let tmp = tempfile::tempdir().expect("tmp");
    let path = write(
        tmp.path(),
        "five.json",
        &config_text(&spiral(5), [600.0, 900.0]),
    );
    for views in ["0", "-5", "10001", "many"] {
        let out = lint(&path, &["--views", views]);
        assert_eq!(out.status.code(), Some(2), "--views {views}");
        let err = stderr(&out);
        assert!(
            err.contains("--views")
                && err.contains("expected a whole number of views from 1 to 10000")
                && err.contains(&format!("`{views}`")),
            "--views {views}: {err}"
        );
        assert!(!err.contains("'-- "), "no tip to use `--`: {err}");
        assert!(stdout(&out).is_empty(), "no report for --views {views}");
    }
}

#[test]
fn bad_tolerances_and_seeds_are_refused() {
    let tmp = tempfile::tempdir().expect("tmp");
    let path = write(
        tmp.path(),
        "five.json",
        &config_text(&spiral(5), [600.0, 900.0]),
    );
    for (flag, value) in [
        ("--ambiguity-tolerance", "-1"),
        ("--ambiguity-tolerance", "0"),
        ("--ambiguity-tolerance", "NaN"),
        ("--ambiguity-tolerance", "inf"),
        ("--ambiguity-tolerance", "-inf"),
        ("--ambiguity-tolerance", "1e300"),
        ("--ambiguity-tolerance", "11"),
        ("--tolerance", "-1"),
    ] {
        let out = lint(&path, &[flag, value]);
        assert_eq!(out.status.code(), Some(2), "{flag} {value}");
        let err = stderr(&out);
        assert!(
            err.contains("--ambiguity-tolerance")
                && err.contains("expected a finite positive number of pixels, at most 10")
                && err.contains(&format!("`{value}`")),
            "{flag} {value}: {err}"
        );
        assert!(stdout(&out).is_empty(), "no report for {flag} {value}");
    }
    for seed in ["-1", "1.5", "18446744073709551616"] {
        let out = lint(&path, &["--seed", seed]);
        assert_eq!(out.status.code(), Some(2), "--seed {seed}");
        let err = stderr(&out);
        assert!(
            err.contains("--seed") && err.contains("expected a whole number from 0 to"),
            "--seed {seed}: {err}"
        );
    }
    // The bounds themselves are accepted.
    let out = lint(
        &path,
        &["--ambiguity-tolerance", "10", "--views", "1", "--seed", "0"],
    );
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
}

/// Every normal facing away from the camera, and a working distance at
/// which the part does not fit the image: no view to check.
#[test]
fn a_config_no_view_can_check_is_refused() {
    let tmp = tempfile::tempdir().expect("tmp");
    let away: Vec<([f64; 3], [f64; 3])> = spiral(6)
        .into_iter()
        .map(|(p, _)| (p, [0.0, 0.0, -1.0]))
        .collect();
    let too_close = config_text(&spiral(6), [1.0, 2.0]);
    for (name, text) in [
        ("away.json", config_text(&away, [600.0, 900.0])),
        ("too_close.json", too_close),
    ] {
        let path = write(tmp.path(), name, &text);
        let out = lint(&path, &["--views", "20"]);
        assert_eq!(out.status.code(), Some(1), "{name}: {}", stdout(&out));
        let err = stderr(&out);
        // The config check refuses a camera inside the part before lint
        // samples a view; either way no verdict is given.
        let refused_at_load = err.contains("field `working_range.distance_mm`");
        assert!(
            err.contains(&path.display().to_string()) && refused_at_load
                || err.contains(&path.display().to_string())
                    && err.contains("no usable view")
                    && err.contains(
                        "none of the 1000 poses drawn from the working range sees all 6 marks"
                    )
                    && err.contains("0 of them see at least 4 marks"),
            "{name}: {err}"
        );
        let text = stdout(&out);
        assert!(
            !text.contains("unambiguous") && !text.contains("survives"),
            "{name}: no verdict without a view: {text}"
        );
    }
}

#[test]
fn layouts_too_large_to_lint_are_refused() {
    let tmp = tempfile::tempdir().expect("tmp");
    // A thousand marks: refused before any view is drawn.
    let path = write(
        tmp.path(),
        "thousand.json",
        &config_text(&grid(1000), [3000.0, 4000.0]),
    );
    let out = lint(&path, &[]);
    assert_eq!(out.status.code(), Some(1), "{}", stdout(&out));
    let err = stderr(&out);
    assert!(
        err.contains(&path.display().to_string())
            && err.contains("too many marks to lint: 1000 marks")
            && err.contains("lint takes layouts of at most 100 marks"),
        "{err}"
    );
    // Sixty marks over the default 100 views: too many P3P solves, and
    // the message says how many views fit.
    let path = write(
        tmp.path(),
        "sixty.json",
        &config_text(&grid(60), [600.0, 900.0]),
    );
    let out = lint(&path, &[]);
    assert_eq!(out.status.code(), Some(1), "{}", stdout(&out));
    let err = stderr(&out);
    assert!(
        err.contains(&path.display().to_string())
            && err.contains("too large to lint in reasonable time: 60 marks over 100 views")
            && err.contains("above the limit of 60000000")
            && err.contains("sample at most"),
        "{err}"
    );
    assert!(stdout(&out).is_empty(), "{}", stdout(&out));
}
