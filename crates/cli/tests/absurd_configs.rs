//! Absurd configs fail fast, and `synth` never panics or hangs (issue 31):
//! configs that no camera can see are refused by every command with the
//! file, the field and the rule; a property-style sweep of absurd but
//! parseable configs renders or refuses each within a time limit; near-miss
//! keys are warned once; candidate settings are range-checked in
//! `model.json` and `--params`; the default train split of a small set is
//! large enough.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

fn itertag() -> Command {
    Command::new(env!("CARGO_BIN_EXE_itertag"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn knuckle() -> Value {
    let text = std::fs::read_to_string(repo().join("configs/knuckle.json")).expect("config");
    serde_json::from_str(&text).expect("json")
}

/// Writes `value` as `dir/name` and returns the path and its bytes.
fn write_config(dir: &Path, name: &str, value: &Value) -> (PathBuf, Vec<u8>) {
    let path = dir.join(name);
    let bytes = serde_json::to_vec_pretty(value).expect("json");
    std::fs::write(&path, &bytes).expect("write config");
    (path, bytes)
}

/// Longest a case may run before it counts as hung: a refused config exits
/// at once, an accepted one renders a single image (well under a second for
/// the shipped cameras). A hang guard, not a speed test: on a machine
/// shared with a full `reproduce`, refusals took 4-5 s and a 200-mark
/// trajectory case over 20 s.
const CASE_LIMIT: Duration = Duration::from_secs(120);

/// Runs `cmd` with [`CASE_LIMIT`]; `None` when it had to be killed.
fn run_limited(cmd: &mut Command) -> Option<(ExitStatus, String)> {
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let mut err = child.stderr.take().expect("stderr");
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = std::io::Read::read_to_string(&mut err, &mut text);
        text
    });
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            return Some((status, reader.join().expect("stderr")));
        }
        if started.elapsed() > CASE_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The configs of issue 31 that crashed or hung `synth` and passed
/// `lint`, with the field each must be refused at.
fn issue_configs() -> Vec<(&'static str, Value, &'static str, &'static str)> {
    let mut out = Vec::new();
    for (name, x) in [("mark_1e30", 1e30), ("mark_1e9", 1e9), ("mark_1e6", 1e6)] {
        let mut v = knuckle();
        v["markers"][3]["position_mm"] = json!([x, 0.0, 0.0]);
        out.push((
            name,
            v,
            "field `markers[3].position_mm`",
            "within 1000 diameters",
        ));
    }
    let mut v = knuckle();
    v["working_range"]["distance_mm"] = json!([1, 2]);
    out.push((
        "distance_1_2",
        v,
        "field `working_range.distance_mm`",
        "beyond most of the part",
    ));
    let mut v = knuckle();
    v["camera"]["fx"] = json!(1e9);
    v["camera"]["fy"] = json!(1e9);
    out.push((
        "focal_1e9",
        v,
        "field `working_range.distance_mm`",
        "fits the view",
    ));
    out
}

#[test]
fn configs_no_camera_can_see_are_refused_by_synth_and_lint_naming_the_field() {
    let tmp = tempfile::tempdir().expect("tmp");
    for (name, value, field, rule) in issue_configs() {
        let file = format!("{name}.json");
        let (config, bytes) = write_config(tmp.path(), &file, &value);
        let out_dir = tmp.path().join(format!("{name}_ds"));
        let runs = [
            itertag()
                .args(["synth", "--images", "2", "--train", "0", "--config"])
                .arg(&config)
                .arg("--out")
                .arg(&out_dir)
                .output()
                .expect("run"),
            itertag()
                .args(["lint", "--views", "5", "--config"])
                .arg(&config)
                .output()
                .expect("run"),
        ];
        for out in runs {
            let err = stderr(&out);
            assert_eq!(out.status.code(), Some(1), "{name}: {err}");
            assert!(
                err.starts_with("error: ") && err.contains(&file),
                "{name}: names the file: {err}"
            );
            assert!(
                err.contains(&format!("{field}: expected")) && err.contains(rule),
                "{name}: {err}"
            );
            assert!(!err.contains("panicked"), "{name}: {err}");
        }
        assert!(!out_dir.exists(), "{name}: nothing written");
        assert_eq!(
            std::fs::read(&config).expect("read"),
            bytes,
            "{name}: input unchanged"
        );
    }
}

/// A small deterministic generator (SplitMix64) for the sweep.
struct Gen(u64);

impl Gen {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn pick<T: Clone>(&mut self, items: &[T]) -> T {
        items[(self.next() % items.len() as u64) as usize].clone()
    }

    fn chance(&mut self, percent: u64) -> bool {
        self.next() % 100 < percent
    }
}

/// An absurd but parseable config: the knuckle with some of its numbers
/// replaced by extremes (huge, tiny, negative; edge-on angles, a single
/// pose, 1x1 and 32768-pixel images, huge or tiny normals, wild
/// distortion), and a description of what was changed.
fn absurd_config(g: &mut Gen) -> (Value, Vec<String>) {
    let mut v = knuckle();
    let mut changed = Vec::new();
    let scales = [
        1e-300, 1e-9, 1e-3, 0.5, 1.0, 10.0, 1e3, 1e6, 1e9, 1e30, 1e300,
    ];
    if g.chance(40) {
        let s: f64 = g.pick(&scales);
        let sign = if g.chance(20) { -1.0 } else { 1.0 };
        for m in v["markers"].as_array_mut().expect("markers") {
            for k in 0..3 {
                let x = m["position_mm"][k].as_f64().expect("x");
                m["position_mm"][k] = json!(x * s * sign);
            }
        }
        changed.push(format!("positions x {:e}", s * sign));
    }
    if g.chance(30) {
        let i = (g.next() % 5) as usize;
        let x: f64 = g.pick(&[-1e300, -1e9, 1e5, 7000.0, 1e30, 1e300]);
        v["markers"][i]["position_mm"] = json!([x, g.pick(&[0.0, x]), g.pick(&[0.0, -x])]);
        changed.push(format!("markers[{i}] at {x:e}"));
    }
    if g.chance(30) {
        let d: f64 = g.pick(&[1e-300, 1e-6, 0.01, 1.0, 30.0, 1e3, 1e6, 1e300]);
        v["marker"]["diameter_mm"] = json!(d);
        changed.push(format!("diameter {d:e}"));
    }
    if g.chance(40) {
        let r: [f64; 2] = g.pick(&[
            [1e-300, 1e-300],
            [1.0, 2.0],
            [13.0, 26.0],
            [100.0, 100.0],
            [80.0, 200.0],
            [500.0, 500.0],
            [1e6, 2e6],
            [0.5, 1e300],
            [1e300, 1e300],
        ]);
        v["working_range"]["distance_mm"] = json!(r);
        changed.push(format!("distance [{:e}, {:e}]", r[0], r[1]));
    }
    if g.chance(30) {
        let f: f64 = g.pick(&[1e-300, 1e-3, 1.0, 50.0, 1e5, 1e9, 1e300]);
        v["camera"]["fx"] = json!(f);
        v["camera"]["fy"] = json!(if g.chance(50) { f } else { 1150.0 });
        changed.push(format!("focal {f:e}"));
    }
    if g.chance(35) {
        let (w, h): (u64, u64) = g.pick(&[
            (1, 1),
            (2, 1),
            (3, 7),
            (64, 48),
            (32768, 1),
            (1, 32768),
            (4097, 4096),
            (32768, 32768),
        ]);
        v["camera"]["width"] = json!(w);
        v["camera"]["height"] = json!(h);
        if g.chance(50) {
            v["camera"]["cx"] = json!(w as f64 / 2.0);
            v["camera"]["cy"] = json!(h as f64 / 2.0);
        }
        changed.push(format!("image {w}x{h}"));
    }
    if g.chance(15) {
        let c: f64 = g.pick(&[-1e300, -1e6, 1e6, 1e300]);
        v["camera"]["cx"] = json!(c);
        changed.push(format!("cx {c:e}"));
    }
    if g.chance(15) {
        let k: f64 = g.pick(&[-1e300, -1e3, -5.0, 5.0, 1e3, 1e300]);
        v["camera"]["distortion"] = json!([k, -k, k / 10.0, -k / 10.0, k]);
        changed.push(format!("distortion {k:e}"));
    }
    if g.chance(30) {
        let n: [f64; 3] = g.pick(&[
            [1e300, 1e300, 0.0],
            [1e-8, 0.0, 0.0],
            [0.0, 0.0, -1.0],
            [1.0, 0.0, 0.0],
            [0.0, 1e-300, 1e300],
        ]);
        let all = g.chance(50);
        for (i, m) in v["markers"]
            .as_array_mut()
            .expect("markers")
            .iter_mut()
            .enumerate()
        {
            if all || i == 0 {
                m["normal"] = json!(n);
            }
        }
        changed.push(format!(
            "normal [{:e}, {:e}, {:e}] (all: {all})",
            n[0], n[1], n[2]
        ));
    }
    if g.chance(25) {
        let a: f64 = g.pick(&[0.0, 89.0]);
        v["working_range"]["max_tilt_deg"] = json!(a);
        v["working_range"]["max_off_axis_deg"] = json!(g.pick(&[0.0, a]));
        v["working_range"]["roll_deg"] = json!(g.pick(&[[0.0, 0.0], [-360.0, 360.0]]));
        changed.push(format!("angles {a}"));
    }
    if g.chance(15) {
        // Many marks on many planes, spread on a grid.
        let n = g.pick(&[40usize, 200]);
        let marks: Vec<Value> = (0..n)
            .map(|i| {
                let (x, y) = ((i % 20) as f64 * 12.0 - 114.0, (i / 20) as f64 * 12.0 - 60.0);
                let tilt = (i % 7) as f64 * 0.1;
                json!({"id": i + 1, "position_mm": [x, y, (i % 3) as f64], "normal": [tilt, 0.0, 1.0]})
            })
            .collect();
        v["markers"] = json!(marks);
        changed.push(format!("{n} marks"));
    }
    if g.chance(50) {
        v["marker"]["appearance"] = json!("dark");
    }
    (v, changed)
}

/// The part of a sweep's output a failure report shows.
fn describe(case: usize, changed: &[String], variant: &[&str]) -> String {
    format!("case {case} ({}) with {variant:?}", changed.join(", "))
}

#[test]
fn absurd_but_parseable_configs_render_or_fail_cleanly_within_a_time_limit() {
    let tmp = tempfile::tempdir().expect("tmp");
    let mut g = Gen(31);
    let variants: [&[&str]; 4] = [
        &[],
        &["--trajectory", "--occlusion", "0.5"],
        &["--impostor", "decoys"],
        &["--occlusion", "1"],
    ];
    let (mut rendered, mut refused) = (0, 0);
    for case in 0..60 {
        let (value, changed) = absurd_config(&mut g);
        let file = format!("case{case}.json");
        let (config, bytes) = write_config(tmp.path(), &file, &value);
        let variant = variants[case % variants.len()];
        let out_dir = tmp.path().join(format!("ds{case}"));
        let what = describe(case, &changed, variant);
        let started = Instant::now();
        let Some((status, err)) = run_limited(
            itertag()
                .args(["synth", "--images", "2", "--train", "0", "--threads", "1"])
                .args(variant)
                .arg("--config")
                .arg(&config)
                .arg("--out")
                .arg(&out_dir),
        ) else {
            panic!("{what}: still running after {CASE_LIMIT:?}");
        };
        let code = status.code();
        assert!(
            matches!(code, Some(0..=2)),
            "{what}: exit {status} (a signal, a panic or an abort): {err}"
        );
        assert!(!err.contains("panicked"), "{what}: {err}");
        if code == Some(0) {
            rendered += 1;
            assert!(out_dir.join("images/000002.png").is_file(), "{what}: {err}");
        } else {
            refused += 1;
            assert!(err.starts_with("error: "), "{what}: {err}");
            assert!(err.contains(&file), "{what}: names the config: {err}");
            assert!(
                err.contains("expected"),
                "{what}: says what is expected: {err}"
            );
            assert!(!out_dir.exists(), "{what}: nothing written");
        }
        assert_eq!(
            std::fs::read(&config).expect("read"),
            bytes,
            "{what}: input unchanged"
        );
        eprintln!(
            "{what}: exit {code:?} in {:.1} s",
            started.elapsed().as_secs_f64()
        );
    }
    // The sweep exercises both sides.
    assert!(
        rendered >= 10 && refused >= 10,
        "{rendered} rendered, {refused} refused"
    );
}

#[test]
fn a_part_far_from_its_camera_of_huge_images_is_refused_by_synth_before_any_work() {
    let tmp = tempfile::tempdir().expect("tmp");
    let mut v = knuckle();
    v["camera"]["width"] = json!(32768);
    v["camera"]["height"] = json!(32768);
    let (config, bytes) = write_config(tmp.path(), "huge.json", &v);
    let out_dir = tmp.path().join("ds");
    let started = Instant::now();
    let out = itertag()
        .args(["synth", "--images", "1", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("huge.json: field `camera.width` x `camera.height`: expected an image of at most 16777216 pixels to render")
            && err.contains("found 32768 x 32768"),
        "{err}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(30),
        "refused at once (not after rendering: a hang guard, generous for a loaded machine)"
    );
    assert!(!out_dir.exists());
    assert_eq!(std::fs::read(&config).expect("read"), bytes);
}

#[test]
fn a_sequence_of_a_single_pose_ends_instead_of_hanging() {
    let tmp = tempfile::tempdir().expect("tmp");
    let mut v = knuckle();
    v["working_range"] = json!({
        "distance_mm": [700.0, 700.0], "max_tilt_deg": 0.0,
        "roll_deg": [0.0, 0.0], "max_off_axis_deg": 0.0
    });
    let (config, _) = write_config(tmp.path(), "still.json", &v);
    let out_dir = tmp.path().join("ds");
    let Some((status, err)) = run_limited(
        itertag()
            .args([
                "synth",
                "--trajectory",
                "--images",
                "3",
                "--train",
                "0",
                "--config",
            ])
            .arg(&config)
            .arg("--out")
            .arg(&out_dir),
    ) else {
        panic!("a one-pose sequence hangs");
    };
    assert!(status.success(), "{err}");
    let ds = itertag_core::Dataset::load(&out_dir).expect("dataset");
    assert_eq!(ds.images.len(), 3);
}

#[test]
fn near_miss_keys_are_warned_once_naming_the_file_the_key_and_what_was_meant() {
    let tmp = tempfile::tempdir().expect("tmp");
    let mut v = knuckle();
    v["camera"]["distortion_coefficients"] = json!([-0.2, 0.1, 0.0, 0.0, 0.0]);
    v["comment"] = json!("unknown keys stay allowed, and silent");
    let (config, bytes) = write_config(tmp.path(), "opencv_names.json", &v);
    let warning = "key `camera.distortion_coefficients` is not part of itertag-constellation/1 and is ignored: did you mean `camera.distortion` (OpenCV's name for it)?";
    let out_dir = tmp.path().join("ds");
    let out = itertag()
        .args(["synth", "--images", "2", "--train", "1", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert!(out.status.success(), "a warning, not an error: {err}");
    assert_eq!(err.matches(warning).count(), 1, "warned once: {err}");
    assert!(
        err.contains(&format!("warning: {}: {warning}", config.display())),
        "{err}"
    );
    assert!(!err.contains("comment"), "{err}");
    // Every command reads configs the same way: lint, and a command
    // reading the dataset's copy of it.
    let out = itertag()
        .args(["lint", "--views", "3", "--config"])
        .arg(&config)
        .output()
        .expect("run");
    assert_eq!(stderr(&out).matches(warning).count(), 1, "{}", stderr(&out));
    let out = itertag()
        .args(["candidate-report", "--dataset"])
        .arg(&out_dir)
        .args(["--split", "all"])
        .output()
        .expect("run");
    assert_eq!(stderr(&out).matches(warning).count(), 1, "{}", stderr(&out));
    assert_eq!(
        std::fs::read(&config).expect("read"),
        bytes,
        "input unchanged"
    );

    // A misspelt required key: the error, and the warning that explains it.
    let mut v = knuckle();
    let d = v["marker"]["diameter_mm"].take();
    v["marker"]
        .as_object_mut()
        .expect("marker")
        .remove("diameter_mm");
    v["marker"]["diameter"] = d;
    let (config, bytes) = write_config(tmp.path(), "no_unit.json", &v);
    let out = itertag()
        .args(["lint", "--views", "3", "--config"])
        .arg(&config)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("no_unit.json: key `marker.diameter` is not part of itertag-constellation/1 and is ignored: did you mean `marker.diameter_mm`"),
        "{err}"
    );
    assert!(
        err.contains(
            "no_unit.json: field `marker.diameter_mm`: expected a value, but the field is missing"
        ),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&config).expect("read"),
        bytes,
        "input unchanged"
    );
}

/// A folder that passes for a bundle up to its candidate settings, which
/// `model.json` sets to `value` at `field` (the other files are never
/// read: the index is checked first).
fn bundle_with(dir: &Path, field: &str, value: Value) -> (PathBuf, Vec<u8>) {
    std::fs::create_dir_all(dir).expect("mkdir");
    let mut candidates =
        serde_json::to_value(itertag_candidates::CandidateParams::default()).expect("json");
    candidates[field] = value;
    let index = json!({
        "format": "itertag-model/2",
        "constellation": "constellation.json",
        "filter": "filter.json",
        "identifier": "identifier.json",
        "candidates": candidates,
        "verification": {},
    });
    write_config(dir, "model.json", &index)
}

#[test]
fn candidate_settings_out_of_range_are_refused_in_model_json_and_params() {
    let tmp = tempfile::tempdir().expect("tmp");
    let ds = tmp.path().join("ds");
    let out = itertag()
        .args(["synth", "--images", "2", "--train", "1", "--config"])
        .arg(repo().join("configs/knuckle.json"))
        .arg("--out")
        .arg(&ds)
        .output()
        .expect("run");
    assert!(out.status.success(), "{}", stderr(&out));
    let image = ds.join("images/000001.png");
    for (field, value, expected) in [
        (
            "mser_delta",
            json!(-2),
            "field `candidates.mser_delta`: expected a whole number of grey levels from 1 to 255, found -2",
        ),
        (
            "mser_bands",
            json!(0),
            "field `candidates.mser_bands`: expected a whole number of bands from 1 to 256, found 0",
        ),
        (
            "max_area_factor",
            json!(-1),
            "field `candidates.max_area_factor`: expected a number greater than 0",
        ),
    ] {
        let model = tmp.path().join(format!("model_{field}"));
        let (index, bytes) = bundle_with(&model, field, value.clone());
        let out = itertag()
            .args(["detect", "--model"])
            .arg(&model)
            .arg(&image)
            .output()
            .expect("run");
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{field}: {err}");
        assert!(
            err.contains(&format!("{}: ", index.display())),
            "{field}: names the file: {err}"
        );
        assert!(err.contains(expected), "{field}: {err}");
        assert_eq!(
            std::fs::read(&index).expect("read"),
            bytes,
            "input unchanged"
        );

        // The same rule for the settings given on the command line.
        let params = json!({ field: value }).to_string();
        for command in ["candidate-report", "train-filter"] {
            let mut cmd = itertag();
            cmd.args([command, "--dataset"])
                .arg(&ds)
                .args(["--params", &params]);
            if command == "train-filter" {
                cmd.arg("--out").arg(tmp.path().join("filter.json"));
            }
            let out = cmd.output().expect("run");
            let err = stderr(&out);
            assert_eq!(out.status.code(), Some(1), "{command} {field}: {err}");
            let rule = expected.replace("candidates.", "");
            assert!(
                err.contains("--params") && err.contains(&rule),
                "{command} {field}: {err}"
            );
        }
        assert!(!tmp.path().join("filter.json").exists());
    }
}

#[test]
fn the_default_train_split_of_a_40_image_set_is_20_images_without_a_warning() {
    let tmp = tempfile::tempdir().expect("tmp");
    let mut v = knuckle();
    // A small camera keeps the 40 renders quick; the split does not care.
    v["camera"] = json!({"width": 240, "height": 192, "fx": 383.0, "fy": 383.0,
                         "cx": 119.5, "cy": 95.5});
    let (config, _) = write_config(tmp.path(), "small.json", &v);
    let ds = tmp.path().join("ds");
    let out = itertag()
        .args(["synth", "--images", "40", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&ds)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("(20 train, 20 test)"), "{err}");
    assert!(!err.contains("warning"), "{err}");
    let help = itertag().args(["synth", "--help"]).output().expect("run");
    let text = String::from_utf8_lossy(&help.stdout);
    assert!(text.contains("at least 20"), "{text}");
}
