//! `itertag detect` and the commands around it fail loudly and early: an
//! empty folder, an unwritable output, colliding annotated copies, each
//! failing file named, sub-folders searched, a mismatched bundle blamed on
//! the bundle. One small bundle is trained (with `itertag train`) and shared.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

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

/// A rendered bridging-link dataset and a bundle trained on it, made once
/// per test run (under Cargo's scratch folder for integration tests).
struct Fixture {
    dataset: PathBuf,
    model: PathBuf,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("detect-conventions");
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).expect("mkdir");
        let dataset = root.join("ds");
        run(itertag()
            .args(["synth", "--config"])
            .arg(repo().join("configs/bridging_link.json"))
            .arg("--out")
            .arg(&dataset)
            .args(["--images", "20", "--train", "12", "--seed", "4"]));
        let model = root.join("model");
        run(itertag()
            .args(["train", "--dataset"])
            .arg(&dataset)
            .arg("--out")
            .arg(&model));
        Fixture { dataset, model }
    })
}

fn image(n: usize) -> PathBuf {
    fixture().dataset.join(format!("images/{n:06}.png"))
}

/// A valid greyscale PNG of the given size (not the camera's).
fn small_png(path: &Path, width: u32, height: u32) {
    let mut raw = Vec::new();
    for _ in 0..height {
        raw.push(0u8);
        raw.extend(std::iter::repeat_n(128u8, width as usize));
    }
    // Stored (uncompressed) deflate blocks inside a zlib stream.
    let mut z = vec![0x78, 0x01];
    let chunks: Vec<&[u8]> = raw.chunks(65535).collect();
    for (i, c) in chunks.iter().enumerate() {
        z.push(u8::from(i + 1 == chunks.len()));
        let len = c.len() as u16;
        z.extend(len.to_le_bytes());
        z.extend((!len).to_le_bytes());
        z.extend(*c);
    }
    let (mut a, mut b) = (1u32, 0u32);
    for &x in &raw {
        a = (a + u32::from(x)) % 65521;
        b = (b + a) % 65521;
    }
    z.extend(((b << 16) | a).to_be_bytes());
    let crc = |data: &[u8]| {
        let mut c = 0xffff_ffffu32;
        for &x in data {
            c ^= u32::from(x);
            for _ in 0..8 {
                c = if c & 1 == 1 {
                    0xedb8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    };
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8], data: &[u8]| {
        png.extend((data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend(data);
        png.extend(&body);
        png.extend(crc(&body).to_be_bytes());
    };
    let mut ihdr = Vec::new();
    ihdr.extend(width.to_be_bytes());
    ihdr.extend(height.to_be_bytes());
    ihdr.extend([8, 0, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    chunk(b"IDAT", &z);
    chunk(b"IEND", &[]);
    std::fs::write(path, png).expect("write png");
}

#[test]
fn an_empty_folder_is_a_usage_error_naming_it() {
    let tmp = tempfile::tempdir().expect("tmp");
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).expect("mkdir");
    std::fs::write(empty.join("notes.txt"), "not an image").expect("write");
    let out = itertag()
        .args(["detect", "--model"])
        .arg(&fixture().model)
        .arg(&empty)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("{}: no images", empty.display())),
        "{err}"
    );
    assert!(out.stdout.is_empty());
}

#[test]
fn sub_folders_are_searched() {
    let tmp = tempfile::tempdir().expect("tmp");
    let dir = tmp.path().join("in");
    std::fs::create_dir_all(dir.join("sub")).expect("mkdir");
    std::fs::copy(image(13), dir.join("top.png")).expect("copy");
    std::fs::copy(image(14), dir.join("sub/deep.png")).expect("copy");
    let out = run(itertag()
        .args(["detect", "--model"])
        .arg(&fixture().model)
        .arg(&dir));
    let files: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("json");
            v["file"].as_str().expect("file").to_string()
        })
        .collect();
    let expected: Vec<String> = ["sub/deep.png", "top.png"]
        .iter()
        .map(|f| dir.join(f).display().to_string())
        .collect();
    assert_eq!(files, expected);
}

#[test]
fn an_unwritable_out_fails_before_any_image_is_processed() {
    let tmp = tempfile::tempdir().expect("tmp");
    // A regular file where --out needs a folder (refused even for root).
    let blocker = tmp.path().join("blocker");
    std::fs::write(&blocker, "x").expect("write");
    let results = blocker.join("results.jsonl");
    let annotated = tmp.path().join("annotated");
    let out = itertag()
        .args(["detect", "--model"])
        .arg(&fixture().model)
        .arg(fixture().dataset.join("images"))
        .arg("--out")
        .arg(&results)
        .arg("--annotate")
        .arg(&annotated)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("{}: cannot write (--out)", results.display())),
        "{err}"
    );
    assert!(!err.contains("images:"), "the batch ran: {err}");
    // No image was processed: not one annotated copy.
    let written = std::fs::read_dir(&annotated).map_or(0, |d| d.count());
    assert_eq!(written, 0, "annotated copies written before the failure");

    // A folder given where --out is a file.
    let out = itertag()
        .args(["detect", "--model"])
        .arg(&fixture().model)
        .arg(image(13))
        .arg("--out")
        .arg(tmp.path())
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("is a folder"), "{}", stderr(&out));
}

#[test]
fn every_failing_file_is_named_on_stderr() {
    let tmp = tempfile::tempdir().expect("tmp");
    let broken = tmp.path().join("broken.png");
    std::fs::write(&broken, b"\x89PNG broken").expect("write");
    let small = tmp.path().join("small.png");
    small_png(&small, 64, 48);
    let missing = tmp.path().join("missing.png");
    let results = tmp.path().join("results.jsonl");
    let out = itertag()
        .args(["detect", "--model"])
        .arg(&fixture().model)
        .arg(&broken)
        .arg(image(13))
        .arg(&small)
        .arg(&missing)
        .arg("--out")
        .arg(&results)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    for bad in [&broken, &small, &missing] {
        let line = format!("error: {}:", bad.display());
        assert_eq!(err.matches(&line).count(), 1, "{line} once in: {err}");
    }
    // The wrong-size error names the file and both sizes.
    assert!(
        err.contains(&format!("error: {}: image is 64x48", small.display())),
        "{err}"
    );
    // Each OS error once.
    assert_eq!(err.matches("(os error 2)").count(), 1, "{err}");
    let lines = std::fs::read_to_string(&results).expect("results");
    assert_eq!(lines.lines().count(), 4, "the batch went on");
}

#[test]
fn colliding_annotated_copies_are_refused_before_the_work() {
    let tmp = tempfile::tempdir().expect("tmp");
    for d in ["x", "y"] {
        std::fs::create_dir(tmp.path().join(d)).expect("mkdir");
        std::fs::copy(image(13), tmp.path().join(d).join("a.png")).expect("copy");
    }
    let annotated = tmp.path().join("annotated");
    let out = itertag()
        .args(["detect", "--model"])
        .arg(&fixture().model)
        .arg(tmp.path().join("x/a.png"))
        .arg(tmp.path().join("y/a.png"))
        .arg("--annotate")
        .arg(&annotated)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("x/a.png") && err.contains("y/a.png"), "{err}");
    assert!(!annotated.exists());

    // Folders keep their layout in the annotate folder: no collision.
    let out = run(itertag()
        .args(["detect", "--model"])
        .arg(&fixture().model)
        .arg(tmp.path())
        .arg("--annotate")
        .arg(&annotated));
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 2);
    for f in ["x/a.png", "y/a.png"] {
        assert!(annotated.join(f).is_file(), "{f} not annotated");
    }
}

#[test]
fn a_bundle_with_mismatched_parts_is_blamed_and_retrained_with_train() {
    let tmp = tempfile::tempdir().expect("tmp");
    let model = tmp.path().join("model");
    std::fs::create_dir(&model).expect("mkdir");
    for f in std::fs::read_dir(&fixture().model).expect("ls") {
        let f = f.expect("entry").path();
        std::fs::copy(&f, model.join(f.file_name().expect("name"))).expect("copy");
    }
    // Another layout in the bundle's constellation.json.
    let path = model.join("constellation.json");
    let mut c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("read")).expect("json");
    let x = c["markers"][0]["position_mm"][0].as_f64().expect("x");
    c["markers"][0]["position_mm"][0] = serde_json::json!(x + 5.0);
    std::fs::write(&path, c.to_string()).expect("write");
    let out = itertag()
        .args(["detect", "--model"])
        .arg(&model)
        .arg(image(13))
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("{}: the bundle's parts", model.display())),
        "{err}"
    );
    assert!(err.contains("`itertag train "), "{err}");
    assert!(!err.contains("train-identifier"), "{err}");

    // An identifier file given as --model is named as such.
    let out = itertag()
        .args(["detect", "--model"])
        .arg(fixture().model.join("identifier.json"))
        .arg(image(13))
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("not a model bundle"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn identification_report_takes_a_bundle_as_model() {
    let out = run(itertag()
        .args(["identification-report", "--config"])
        .arg(repo().join("configs/bridging_link.json"))
        .args(["--views", "20", "--model"])
        .arg(&fixture().model));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("| model (") && text.contains("all present"),
        "{text}"
    );
}

#[test]
fn candidates_annotates_every_image_into_a_folder() {
    let tmp = tempfile::tempdir().expect("tmp");
    let annotated = tmp.path().join("annotated");
    let out = run(itertag()
        .args(["candidates", "--config"])
        .arg(repo().join("configs/bridging_link.json"))
        .arg(image(13))
        .arg(image(14))
        .arg("--annotate")
        .arg(&annotated));
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 2);
    for n in [13, 14] {
        assert!(annotated.join(format!("{n:06}.png")).is_file());
    }
    // A file name for --annotate is refused.
    let out = itertag()
        .args(["candidates", "--config"])
        .arg(repo().join("configs/bridging_link.json"))
        .arg(image(13))
        .arg("--annotate")
        .arg(tmp.path().join("first.png"))
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
}

/// A tiny rendered knuckle dataset (2 images) in a fresh folder.
fn tiny_dataset(name: &str) -> (PathBuf, Output) {
    let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).expect("mkdir");
    let ds = root.join("ds");
    let out = run(itertag()
        .args(["synth", "--config"])
        .arg(repo().join("configs/knuckle.json"))
        .arg("--out")
        .arg(&ds)
        .args(["--images", "2"]));
    (ds, out)
}

#[test]
fn evaluate_never_deletes_its_dataset_model_or_a_folder_of_other_files() {
    let (ds, synth) = tiny_dataset("evaluate-out-safety");
    // Two images give no train split: synth says so.
    assert!(
        stderr(&synth).contains("warning: 0 train images"),
        "{}",
        stderr(&synth)
    );
    let evaluate = |out: &Path, force: bool| {
        let mut cmd = itertag();
        cmd.args(["evaluate", "--model"])
            .arg(ds.join("no-model"))
            .arg("--dataset")
            .arg(&ds)
            .arg("--out")
            .arg(out);
        if force {
            cmd.arg("--force");
        }
        cmd.output().expect("run")
    };
    // --out is the dataset, or a folder holding it: refused, even forced.
    for (out, force) in [
        (ds.clone(), false),
        (ds.clone(), true),
        (ds.join(".."), true),
    ] {
        let o = evaluate(&out, force);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.contains("is an input of this run") || e.contains("would be deleted"),
            "{e}"
        );
        assert!(ds.join("labels.json").is_file(), "the dataset survived");
    }
    // A folder of other files: refused, even with --force.
    let notes = ds.join("../notes");
    std::fs::create_dir_all(&notes).expect("mkdir");
    std::fs::write(notes.join("mine.txt"), "keep").expect("write");
    for force in [false, true] {
        let o = evaluate(&notes, force);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains("never replaced"), "{}", stderr(&o));
        assert!(notes.join("mine.txt").is_file());
    }
}

#[test]
fn a_bad_synth_value_exits_2_and_annotating_into_the_input_folder_is_refused() {
    let o = itertag()
        .args(["synth", "--config"])
        .arg(repo().join("configs/knuckle.json"))
        .arg("--out")
        .arg(Path::new(env!("CARGO_TARGET_TMPDIR")).join("never-written"))
        .args(["--images", "4", "--occlusion", "1.5"])
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--occlusion"), "{}", stderr(&o));

    let f = fixture();
    let images = f.dataset.join("images");
    let o = itertag()
        .args(["detect", "--model"])
        .arg(&f.model)
        .arg(&images)
        .arg("--annotate")
        .arg(&images)
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("input folder"), "{}", stderr(&o));
}

#[test]
fn a_frame_out_of_its_time_budget_is_rejected_never_identified() {
    let f = fixture();
    let images = f.dataset.join("images");
    let detect = |budget: Option<&str>| -> Vec<serde_json::Value> {
        let mut cmd = itertag();
        cmd.args(["detect", "--model"]).arg(&f.model).arg(&images);
        if let Some(b) = budget {
            cmd.args(["--budget-ms", b]);
        }
        let out = run(&mut cmd);
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|l| serde_json::from_str(l).expect("json line"))
            .collect()
    };
    let strip = |mut v: serde_json::Value| {
        v.as_object_mut().expect("object").remove("timing_ms");
        v
    };
    // A microsecond: no frame can finish; each is rejected for time.
    let starved = detect(Some("0.001"));
    assert!(!starved.is_empty());
    for r in &starved {
        assert_eq!(r["status"], "rejected", "{r}");
        assert_eq!(r["reason"], "time budget", "{r}");
        assert!(r["markers"].as_array().is_some_and(Vec::is_empty), "{r}");
        assert!(r["pose"].is_null(), "{r}");
    }
    // A minute: the same results as without a budget.
    let free: Vec<_> = detect(None).into_iter().map(strip).collect();
    let ample: Vec<_> = detect(Some("60000")).into_iter().map(strip).collect();
    assert_eq!(free, ample);
    assert!(free.iter().any(|r| r["status"] == "identified"));
    // A bad value is a usage error naming the flag.
    let o = itertag()
        .args(["detect", "--model"])
        .arg(&f.model)
        .arg(&images)
        .args(["--budget-ms", "0"])
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--budget-ms"), "{}", stderr(&o));
}
