//! Messages that say what happened (issue 31, "messages that mislead"):
//! an oversized image refused from its header, before decoding; no
//! OpenCV, GStreamer or libpng lines on stderr; the --annotate folder
//! named when it holds the images; a dangling symbolic link reported; a
//! skipped train image a warning naming it once; a missing input exit
//! code 1 in `detect` and `track` alike; numeric flags that take negative
//! values and say what they expect. Every test checks the exit code, that
//! the message names the file or flag and the rule, and that the inputs
//! are byte-identical afterwards.

mod common;

use common::{itertag, repo, run, snapshot, stderr};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Copies a folder and its sub-folders.
fn copy_folder(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for entry in std::fs::read_dir(from).expect("list") {
        let path = entry.expect("entry").path();
        let target = to.join(path.file_name().expect("name"));
        if path.is_dir() {
            copy_folder(&path, &target);
        } else {
            std::fs::copy(&path, &target).expect("copy");
        }
    }
}

/// No line of OpenCV's, GStreamer's, FFmpeg's, libpng's or libjpeg's own.
fn assert_no_library_noise(err: &str) {
    for noise in [
        "libpng",
        "GStreamer",
        "gstreamer",
        "[ WARN",
        "[ERROR",
        "OpenCV(",
        "cv::",
        "CV_IO_MAX_IMAGE_PIXELS",
        "m.total()",
        "Assertion failed",
        "Premature end",
        "Corrupt JPEG",
        "@ 0x",
        "Unexpected element",
    ] {
        assert!(
            !err.contains(noise),
            "library noise `{noise}` on stderr:\n{err}"
        );
    }
}

/// One PNG chunk, with its CRC.
fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let crc = |bytes: &[u8]| {
        let mut c = 0xffff_ffffu32;
        for &x in bytes {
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
    let mut out = (data.len() as u32).to_be_bytes().to_vec();
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc(&body).to_be_bytes());
    out
}

/// A PNG whose IHDR says `width x height` 8-bit greyscale, with a tiny
/// IDAT (an empty zlib stream: far fewer pixels than the header says).
fn png_claiming(width: u32, height: u32) -> Vec<u8> {
    let mut ihdr = width.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(chunk(b"IHDR", &ihdr));
    png.extend(chunk(
        b"IDAT",
        &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    ));
    png.extend(chunk(b"IEND", b""));
    png
}

/// A rendered bridging-link dataset and a bundle trained on it, made once
/// per test run.
struct Fixture {
    root: PathBuf,
    dataset: PathBuf,
    model: PathBuf,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("messages");
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).expect("mkdir");
        let dataset = root.join("ds");
        run(itertag()
            .args(["synth", "--config"])
            .arg(repo().join("configs/bridging_link.json"))
            .arg("--out")
            .arg(&dataset)
            .args(["--images", "12", "--train", "8", "--seed", "5"]));
        let model = root.join("model");
        run(itertag()
            .args(["train", "--dataset"])
            .arg(&dataset)
            .arg("--out")
            .arg(&model));
        Fixture {
            root,
            dataset,
            model,
        }
    })
}

/// A fresh folder under the fixture's root.
fn scratch(name: &str) -> PathBuf {
    let dir = fixture().root.join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("mkdir");
    dir
}

fn image(n: usize) -> PathBuf {
    fixture().dataset.join(format!("images/{n:06}.png"))
}

#[test]
fn an_oversized_png_is_refused_from_its_header_before_decoding() {
    let dir = scratch("oversized");
    let huge = dir.join("huge.png");
    std::fs::write(&huge, png_claiming(30_000, 30_000)).expect("write");
    let before = snapshot(&dir);
    for command in ["candidates", "detect"] {
        let mut cmd = itertag();
        match command {
            "candidates" => cmd
                .args(["candidates", "--config"])
                .arg(repo().join("configs/bridging_link.json")),
            _ => cmd.args(["detect", "--model"]).arg(&fixture().model),
        };
        let started = Instant::now();
        let out = cmd.arg(&huge).output().expect("run");
        let took = started.elapsed();
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{command}: {err}");
        assert!(
            err.contains(&format!("{}: cannot read", huge.display()))
                && err.contains("30000x30000")
                && err.contains("at most 268435456 pixels")
                && err.contains("refused before decoding"),
            "{command}: {err}"
        );
        assert_no_library_noise(&err);
        // Decoding it took 4.8 s and 1.8 GB; the header alone is instant
        // (the bound leaves room for a loaded machine and a debug build).
        assert!(took < Duration::from_secs(3), "{command} took {took:?}");
    }
    assert_eq!(snapshot(&dir), before);
}

#[test]
fn a_truncated_or_corrupt_image_is_named_without_libpng_or_libjpeg_lines() {
    let dir = scratch("corrupt");
    let png = std::fs::read(image(9)).expect("read");
    std::fs::write(dir.join("cut.png"), &png[..png.len() / 2]).expect("write");
    let mut flipped = png.clone();
    let middle = png.len() / 2;
    flipped[middle] ^= 0x40;
    std::fs::write(dir.join("flipped.png"), &flipped).expect("write");
    // A real JPEG of the frame, cut inside its scan (libjpeg would pad it
    // with grey and print "Premature end of JPEG file").
    let jpeg = {
        use opencv::core::Vector;
        use opencv::imgcodecs;
        use opencv::prelude::*;
        let mat = imgcodecs::imread(
            image(9).to_str().expect("utf-8"),
            imgcodecs::IMREAD_GRAYSCALE,
        )
        .expect("read");
        let mut buf = Vector::<u8>::new();
        imgcodecs::imencode_def(".jpg", &mat, &mut buf).expect("encode");
        buf.to_vec()
    };
    std::fs::write(dir.join("cut.jpg"), &jpeg[..jpeg.len() * 2 / 3]).expect("write");
    std::fs::write(dir.join("whole.jpg"), &jpeg).expect("write");
    let before = snapshot(&dir);
    let out = itertag()
        .args(["detect", "--model"])
        .arg(&fixture().model)
        .arg(&dir)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    // The whole JPEG is read; the three others are errors.
    assert!(
        err.contains("4 images:") && err.contains("3 errors"),
        "{err}"
    );
    assert!(!err.contains("whole.jpg"), "{err}");
    for (file, why) in [
        ("cut.png", "truncated or corrupt PNG"),
        ("flipped.png", "fails its CRC check"),
        ("cut.jpg", "truncated or corrupt JPEG"),
    ] {
        let path = dir.join(file).display().to_string();
        let line = err
            .lines()
            .find(|l| l.contains(&path))
            .unwrap_or_else(|| panic!("{file} not named: {err}"));
        assert!(line.starts_with("error: ") && line.contains(why), "{line}");
        assert_eq!(line.matches(&path).count(), 1, "{line}");
    }
    assert_no_library_noise(&err);
    assert_eq!(snapshot(&dir), before);
}

#[test]
fn a_text_file_given_to_track_is_one_clear_error() {
    let dir = scratch("text_video");
    let notes = dir.join("notes.txt");
    std::fs::write(&notes, "these are notes, not a video\n").expect("write");
    let before = snapshot(&dir);
    let out = itertag()
        .args(["track", "--model"])
        .arg(&fixture().model)
        .arg(&notes)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("{}: not a readable video", notes.display()))
            && err.contains("text file"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "one line, the error:\n{err}");
    assert_no_library_noise(&err);

    // An image given as a video is told to be one.
    let frame = dir.join("frame.png");
    std::fs::copy(image(9), &frame).expect("copy");
    let out = itertag()
        .args(["track", "--model"])
        .arg(&fixture().model)
        .arg(&frame)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("it is a PNG image") && err.contains("folder of frames"),
        "{err}"
    );
    assert_no_library_noise(&err);
    std::fs::remove_file(&frame).expect("rm");
    assert_eq!(snapshot(&dir), before);
}

#[test]
fn a_damaged_or_cut_video_gives_our_lines_only() {
    use opencv::core::Size;
    use opencv::imgcodecs;
    use opencv::prelude::*;
    use opencv::videoio;
    let dir = scratch("video_noise");
    let video = dir.join("run.avi");
    let frames: Vec<Mat> = (1..=6)
        .map(|n| {
            imgcodecs::imread(
                image(n).to_str().expect("utf-8"),
                imgcodecs::IMREAD_GRAYSCALE,
            )
            .expect("frame")
        })
        .collect();
    let size = Size::new(frames[0].cols(), frames[0].rows());
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').expect("fourcc");
    let mut writer =
        videoio::VideoWriter::new(video.to_str().expect("utf-8"), fourcc, 25.0, size, false)
            .expect("writer");
    for frame in &frames {
        writer.write(frame).expect("write");
    }
    writer.release().expect("release");
    let bytes = std::fs::read(&video).expect("read");
    // Bits flipped inside the frames' JPEG data (FFmpeg's decoder printed
    // `[mjpeg @ 0x...] error dc` lines), and a copy cut inside its header.
    let mut damaged = bytes.clone();
    for k in 0..200 {
        let at = bytes.len() / 4 + k * (bytes.len() / 2 / 200);
        damaged[at] ^= 0x5A;
    }
    std::fs::write(dir.join("damaged.avi"), &damaged).expect("write");
    std::fs::write(dir.join("cut.avi"), &bytes[..3000]).expect("write");
    let before = snapshot(&dir);
    let out = itertag()
        .args(["track", "--model"])
        .arg(&fixture().model)
        .arg(dir.join("damaged.avi"))
        .output()
        .expect("run");
    let err = stderr(&out);
    assert!(matches!(out.status.code(), Some(0 | 1)), "{err}");
    assert!(
        err.lines()
            .all(|l| l.starts_with("error: ") || l.contains(" frames: ")),
        "{err}"
    );
    assert_no_library_noise(&err);
    let cut = dir.join("cut.avi");
    let out = itertag()
        .args(["track", "--model"])
        .arg(&fixture().model)
        .arg(&cut)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.starts_with(&format!("error: {}: not a readable video", cut.display())),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    assert_no_library_noise(&err);
    assert_eq!(snapshot(&dir), before);
}

#[test]
fn images_inside_the_annotate_folder_are_named_as_the_cause() {
    let f = fixture();
    let before = snapshot(&f.dataset);
    let annotate = f.dataset.join("images");
    let out = itertag()
        .args(["detect", "--model"])
        .arg(&f.model)
        .arg(&f.dataset)
        .arg("--annotate")
        .arg(&annotate)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!(
            "{}: no images (PNG, JPEG or TIFF) outside the --annotate folder {}, which holds 12 images",
            f.dataset.display(),
            annotate.display()
        )),
        "{err}"
    );
    assert!(out.stdout.is_empty());
    assert_eq!(snapshot(&f.dataset), before);
}

#[test]
fn a_dangling_symlink_among_the_images_is_reported_as_unreadable() {
    let dir = scratch("dangling");
    std::fs::copy(image(9), dir.join("a.png")).expect("copy");
    let link = dir.join("b.png");
    std::os::unix::fs::symlink(dir.join("gone.png"), &link).expect("symlink");
    let before = snapshot(&dir);
    let out = itertag()
        .args(["detect", "--model"])
        .arg(&fixture().model)
        .arg(&dir)
        .output()
        .expect("run");
    let err = stderr(&out);
    // As any unreadable image: its `error` line, named on stderr, exit 1.
    assert_eq!(out.status.code(), Some(1), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.contains("b.png")).collect();
    assert_eq!(lines.len(), 1, "named once: {err}");
    assert!(
        lines[0].starts_with(&format!("error: {}: cannot read", link.display()))
            && lines[0].contains("symbolic link")
            && lines[0].contains("gone.png"),
        "{err}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().count(), 2, "{stdout}");
    assert!(
        err.contains("2 images:") && err.contains("1 errors"),
        "{err}"
    );
    assert_eq!(snapshot(&dir), before);
}

#[test]
fn a_skipped_train_image_is_a_warning_naming_it_once() {
    let f = fixture();
    let dir = scratch("skip_train");
    let dataset = dir.join("ds");
    copy_folder(&f.dataset, &dataset);
    // The first train image, cut short.
    let labels: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dataset.join("labels.json")).expect("read"))
            .expect("json");
    let first = labels["images"]
        .as_array()
        .expect("images")
        .iter()
        .find(|i| i["split"] == "train")
        .expect("a train image")["file"]
        .as_str()
        .expect("file")
        .to_string();
    let cut = dataset.join(&first);
    let bytes = std::fs::read(&cut).expect("read");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
    let before = snapshot(&dataset);
    for command in ["train", "train-filter"] {
        let out_path = match command {
            "train" => dir.join("model"),
            _ => dir.join("filter.json"),
        };
        let out = itertag()
            .args([command, "--dataset"])
            .arg(&dataset)
            .arg("--out")
            .arg(&out_path)
            .output()
            .expect("run");
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(0), "{command}: {err}");
        let path = cut.display().to_string();
        let lines: Vec<&str> = err.lines().filter(|l| l.contains(&path)).collect();
        assert_eq!(lines.len(), 1, "{command}: {err}");
        assert!(
            lines[0].starts_with(&format!(
                "warning: {path}: not a readable image (truncated or corrupt PNG"
            )) && lines[0].ends_with("; skipped"),
            "{command}: {}",
            lines[0]
        );
        assert_eq!(lines[0].matches(&path).count(), 1, "{}", lines[0]);
        assert!(!err.contains("error:"), "{command}: {err}");
        let summary = err.lines().last().unwrap_or("");
        assert!(summary.contains("1 unreadable"), "{command}: {summary}");
        assert_no_library_noise(&err);
    }
    assert_eq!(snapshot(&dataset), before);
}

#[test]
fn a_missing_input_exits_1_in_detect_and_track_alike() {
    let f = fixture();
    let dir = scratch("missing");
    let before = snapshot(&f.dataset);
    for (command, name) in [
        ("detect", "frame.png"),
        ("track", "run.avi"),
        ("track", "frames"),
    ] {
        let missing = dir.join(name);
        let out = itertag()
            .args([command, "--model"])
            .arg(&f.model)
            .arg(&missing)
            .output()
            .expect("run");
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{command} {name}: {err}");
        assert!(
            err.contains(&missing.display().to_string()),
            "{command}: {err}"
        );
        assert!(
            err.contains("No such file") || err.contains("no such file"),
            "{command}: {err}"
        );
    }
    assert_eq!(snapshot(&f.dataset), before);
}

#[test]
fn numeric_flags_take_negative_values_and_say_what_they_expect() {
    let f = fixture();
    let before = snapshot(&f.dataset);
    let config = repo().join("configs/bridging_link.json");
    let config = config.to_str().expect("utf-8");
    let model = f.model.to_str().expect("utf-8");
    let dataset = f.dataset.to_str().expect("utf-8");
    let out_dir = f.root.join("never");
    let out_dir = out_dir.to_str().expect("utf-8");
    let cases: Vec<(Vec<&str>, &str, &str)> = vec![
        (
            vec!["lint", "--config", config, "--views", "-5"],
            "--views",
            "expected a whole number of views from 1 to 10000, got `-5`",
        ),
        (
            vec![
                "synth", "--config", config, "--out", out_dir, "--images", "-5",
            ],
            "--images",
            "expected a whole number, 0 or more, got `-5`",
        ),
        (
            vec![
                "synth",
                "--config",
                config,
                "--out",
                out_dir,
                "--occlusion",
                "-inf",
            ],
            "--occlusion",
            "expected a finite number, 0 or more, got `-inf`",
        ),
        (
            vec!["detect", "--model", model, dataset, "--budget-ms", "-5"],
            "--budget-ms",
            "expected a number of milliseconds",
        ),
        (
            vec!["track", "--model", model, dataset, "--null-priors", "-2"],
            "--null-priors",
            "expected a whole number, 0 or more, got `-2`",
        ),
        (
            vec![
                "evaluate",
                "--model",
                model,
                "--dataset",
                dataset,
                "--out",
                out_dir,
                "--examples",
                "-1",
            ],
            "--examples",
            "expected a whole number, 0 or more, got `-1`",
        ),
    ];
    for (args, flag, expected) in cases {
        let out = itertag().args(&args).output().expect("run");
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(flag) && err.contains(expected),
            "{args:?}: {err}"
        );
        assert!(
            !err.contains("-- -"),
            "clap's tip that does not work: {err}"
        );
    }
    assert!(!Path::new(out_dir).exists());
    assert_eq!(snapshot(&f.dataset), before);
}

#[test]
fn a_tolerance_must_be_finite_and_positive() {
    let f = fixture();
    let before = snapshot(&f.dataset);
    let report = f.root.join("report");
    for bad in ["-1", "0", "NaN", "inf", "wide"] {
        let out = itertag()
            .args(["evaluate", "--model"])
            .arg(&f.model)
            .arg("--dataset")
            .arg(&f.dataset)
            .arg("--out")
            .arg(&report)
            .args(["--tolerance", bad])
            .output()
            .expect("run");
        let err = stderr(&out);
        assert_eq!(
            out.status.code(),
            Some(2),
            "evaluate --tolerance {bad}: {err}"
        );
        assert!(
            err.contains("--tolerance")
                && err.contains(&format!(
                    "expected a finite number of pixels greater than 0, got `{bad}`"
                )),
            "{err}"
        );
        let out = itertag()
            .args(["candidate-report", "--dataset"])
            .arg(&f.dataset)
            .args(["--tolerance", bad])
            .output()
            .expect("run");
        let err = stderr(&out);
        assert_eq!(
            out.status.code(),
            Some(2),
            "candidate-report --tolerance {bad}: {err}"
        );
        assert!(
            err.contains("--tolerance") && err.contains("greater than 0"),
            "{err}"
        );
    }
    assert!(!report.exists());
    assert_eq!(snapshot(&f.dataset), before);
}

#[test]
fn train_augment_records_its_draws_and_names_a_bad_draws_file_and_field() {
    let f = fixture();
    let dir = scratch("augment");
    let cases: [(&str, &str, &[&str]); 3] = [
        (
            "not_json.json",
            "{gain",
            &["not_json.json: --augment-draws: not an augmentation"],
        ),
        (
            "unknown.json",
            r#"{"gains": [0.5, 1.0]}"#,
            &["unknown.json: --augment-draws", "unknown field `gains`"],
        ),
        (
            "reversed.json",
            r#"{"gain": [2.0, 1.0]}"#,
            &["reversed.json: --augment-draws", "gain", "lo <= hi"],
        ),
    ];
    for (name, text, expected) in cases {
        let draws = dir.join(name);
        std::fs::write(&draws, text).expect("write");
        let out = itertag()
            .args(["train", "--augment", "--dataset"])
            .arg(&f.dataset)
            .arg("--out")
            .arg(dir.join("refused"))
            .arg("--augment-draws")
            .arg(&draws)
            .output()
            .expect("run");
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{name}: {err}");
        for e in expected {
            assert!(err.contains(e), "{name}: expected `{e}` in: {err}");
        }
        assert!(!dir.join("refused").exists(), "{name}: nothing written");
        assert_no_library_noise(&err);
    }
    let out = itertag()
        .args(["train", "--augment-copies", "3", "--dataset"])
        .arg(&f.dataset)
        .arg("--out")
        .arg(dir.join("refused"))
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--augment"), "{}", stderr(&out));

    let draws = dir.join("draws.json");
    std::fs::write(&draws, r#"{"gain": [0.4, 1.0], "jpeg_probability": 1.0}"#).expect("write");
    let out = itertag()
        .args(["train", "--augment", "--augment-copies", "1", "--dataset"])
        .arg(&f.dataset)
        .arg("--out")
        .arg(dir.join("model"))
        .arg("--augment-draws")
        .arg(&draws)
        .output()
        .expect("run");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(err.contains("and 8 degraded copies"), "{err}");
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("model/model.json")).expect("index"))
            .expect("json");
    assert_eq!(index["augment"]["copies"], 1, "{index}");
    assert_eq!(
        index["augment"]["draws"]["gain"],
        serde_json::json!([0.4, 1.0])
    );
    assert_eq!(index["augment"]["draws"]["jpeg_probability"], 1.0);
    assert_eq!(
        index["augment"]["draws"]["defocus_px"],
        serde_json::json!([0.0, 2.0])
    );
}
