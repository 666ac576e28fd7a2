//! `itertag track` through the binary: a rendered sequence (`synth
//! --trajectory`) is tracked at least as well as it is detected frame by
//! frame, never wrongly; the same frames as a video file (written with
//! OpenCV's videoio) are read; a bad frame mid-sequence gets an `error`
//! line and tracking goes on; an unreadable video is a clear error;
//! `--null-priors` tries every frame from its priors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use opencv::core::{Mat, Size};
use opencv::prelude::*;
use opencv::{imgcodecs, videoio};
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

/// A knuckle model trained on ordinary renders, and a 40-frame rendered
/// sequence of another seed.
struct Fixture {
    root: PathBuf,
    model: PathBuf,
    sequence: PathBuf,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("track");
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).expect("mkdir");
        let config = repo().join("configs/knuckle.json");
        let train = root.join("train");
        run(itertag()
            .args(["synth", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(&train)
            .args(["--images", "16", "--train", "16", "--seed", "11"]));
        let model = root.join("model");
        run(itertag()
            .args(["train", "--dataset"])
            .arg(&train)
            .arg("--out")
            .arg(&model));
        let sequence = root.join("sequence");
        run(itertag()
            .args(["synth", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(&sequence)
            .args([
                "--images",
                "40",
                "--train",
                "0",
                "--seed",
                "12",
                "--trajectory",
            ]));
        Fixture {
            root,
            model,
            sequence,
        }
    })
}

fn lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .expect("output")
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect()
}

/// Identified frames right by the labels (every marker within 2 px of its
/// own id's visible label, at least 4); panics on a wrong one.
fn right_frames(results: &[Value], labels: &Value) -> usize {
    let images = labels["images"].as_array().expect("images");
    let mut right = 0;
    for (k, r) in results.iter().enumerate() {
        assert_eq!(r["frame"].as_u64(), Some(k as u64), "frame index");
        if r["status"] != "identified" {
            continue;
        }
        let truth = &images[k]["markers"];
        let markers = r["markers"].as_array().expect("markers");
        for m in markers {
            let t = truth
                .as_array()
                .expect("labels")
                .iter()
                .find(|t| t["id"] == m["id"])
                .expect("labelled id");
            let (tx, ty) = (
                t["x"].as_f64().unwrap_or(f64::NAN),
                t["y"].as_f64().unwrap_or(f64::NAN),
            );
            let d = (m["x"].as_f64().expect("x") - tx).hypot(m["y"].as_f64().expect("y") - ty);
            assert!(
                t["visible"] == true && d <= 2.0,
                "frame {k}: id {} reported {d:.1} px from its label (method {})",
                m["id"],
                r["method"]
            );
        }
        right += usize::from(markers.len() >= 4);
    }
    right
}

fn labels() -> Value {
    let text = std::fs::read_to_string(fixture().sequence.join("labels.json")).expect("labels");
    serde_json::from_str(&text).expect("labels JSON")
}

#[test]
fn a_rendered_sequence_is_tracked_at_least_as_well_as_detected() {
    let f = fixture();
    let tracked_out = f.root.join("tracked.jsonl");
    let full_out = f.root.join("full.jsonl");
    let out = run(itertag()
        .args(["track", "--model"])
        .arg(&f.model)
        .arg(f.sequence.join("images"))
        .arg("--out")
        .arg(&tracked_out));
    assert!(stderr(&out).contains("40 frames"), "{}", stderr(&out));
    run(itertag()
        .args(["track", "--full", "--model"])
        .arg(&f.model)
        .arg(f.sequence.join("images"))
        .arg("--out")
        .arg(&full_out));
    let (tracked, full) = (lines(&tracked_out), lines(&full_out));
    assert_eq!((tracked.len(), full.len()), (40, 40));
    let labels = labels();
    let (t_right, f_right) = (
        right_frames(&tracked, &labels),
        right_frames(&full, &labels),
    );
    let n_tracked = tracked.iter().filter(|r| r["method"] == "tracked").count();
    assert!(
        full.iter().all(|r| r["method"] != "tracked"),
        "--full tracks nothing"
    );
    assert!(
        t_right >= f_right,
        "tracking {t_right} right, full detection {f_right}"
    );
    assert!(
        f_right >= 30,
        "{f_right} of 40 frames right by full detection"
    );
    assert!(
        n_tracked >= t_right / 2,
        "{n_tracked} of {t_right} right frames tracked"
    );
    // The same from the dataset folder (its images in labels order), to
    // standard output (a line per frame as it is done).
    let out = run(itertag()
        .args(["track", "--model"])
        .arg(&f.model)
        .arg(&f.sequence));
    let from_dataset = f.root.join("dataset.jsonl");
    std::fs::write(&from_dataset, &out.stdout).expect("write");
    assert_eq!(strip_names(&lines(&from_dataset)), strip_names(&tracked));
}

/// The results without the fields that name the input or time it.
fn strip_names(v: &[Value]) -> Vec<Value> {
    v.iter()
        .map(|r| {
            let mut r = r.clone();
            let o = r.as_object_mut().expect("object");
            o.remove("timing_ms");
            o.remove("file");
            r
        })
        .collect()
}

/// `itertag degrade --dataset DATASET --out OUT --chain none --video CODEC`
/// and any `extra` arguments.
fn degrade_video(dataset: &Path, out: &Path, codec: &str, extra: &[&str]) -> Output {
    itertag()
        .arg("degrade")
        .arg("--dataset")
        .arg(dataset)
        .arg("--out")
        .arg(out)
        .args(["--chain", "none", "--video", codec])
        .args(extra)
        .output()
        .expect("run")
}

/// Asserts that `out` is a usage error (exit code 2) saying `expected`,
/// with nothing written at `copy`.
fn refused_before_work(out: &Output, expected: &str, copy: &Path) {
    assert_eq!(out.status.code(), Some(2), "{}", stderr(out));
    assert!(stderr(out).contains(expected), "{}", stderr(out));
    assert!(!copy.exists(), "nothing written");
}

#[test]
fn a_recorded_video_tracks_as_its_decoded_frames_do() {
    let f = fixture();
    for (codec, video) in [("mjpg:35", "video.avi"), ("mp4v", "video.mp4")] {
        let copy = f.root.join(format!("recorded_{}", &codec[..4]));
        let out = degrade_video(&f.sequence, &copy, codec, &["--force"]);
        assert!(out.status.success(), "{codec}: {}", stderr(&out));
        assert!(stderr(&out).contains(video), "{}", stderr(&out));
        assert_eq!(
            std::fs::read(copy.join("labels.json")).expect("labels"),
            std::fs::read(f.sequence.join("labels.json")).expect("labels"),
        );
        // The frames are the video's: compressed, so not the renders.
        let frame = "images/000007.png";
        assert_ne!(
            std::fs::read(copy.join(frame)).expect("frame"),
            std::fs::read(f.sequence.join(frame)).expect("frame"),
            "{codec}: the copy holds the video's frames"
        );
        let from_video = f.root.join(format!("recorded_{}.jsonl", &codec[..4]));
        run(itertag()
            .args(["track", "--model"])
            .arg(&f.model)
            .arg(copy.join(video))
            .arg("--out")
            .arg(&from_video));
        let from_frames = f
            .root
            .join(format!("recorded_{}_frames.jsonl", &codec[..4]));
        run(itertag()
            .args(["track", "--model"])
            .arg(&f.model)
            .arg(&copy)
            .arg("--out")
            .arg(&from_frames));
        let (video_lines, frame_lines) = (lines(&from_video), lines(&from_frames));
        assert_eq!(video_lines.len(), 40, "{codec}");
        assert_eq!(
            strip_names(&video_lines),
            strip_names(&frame_lines),
            "{codec}: the video and its decoded frames give the same results"
        );
        let right = right_frames(&video_lines, &labels());
        assert!(right >= 30, "{codec}: {right} of 40 video frames right");
        // Degraded again, the copy leaves the old video out (it holds the
        // frames as they were), naming it; with --video it records anew.
        let again = f.root.join(format!("again_{}", &codec[..4]));
        let out = itertag()
            .args(["degrade", "--dataset"])
            .arg(&copy)
            .arg("--out")
            .arg(&again)
            .args(["--chain", "noise=2", "--force"])
            .output()
            .expect("run");
        assert!(out.status.success(), "{codec}: {}", stderr(&out));
        assert!(
            !again.join(video).exists(),
            "{codec}: the old video is left out"
        );
        let note = format!("note: {}: left out", copy.join(video).display());
        assert!(stderr(&out).contains(&note), "{codec}: {}", stderr(&out));
        assert!(
            stderr(&out).contains("--video CODEC records"),
            "{}",
            stderr(&out)
        );
        let out = degrade_video(&copy, &again, codec, &["--force"]);
        assert!(out.status.success(), "{codec}: {}", stderr(&out));
        assert!(stderr(&out).contains(&note), "{codec}: {}", stderr(&out));
        assert!(
            !stderr(&out).contains("--video CODEC records"),
            "{}",
            stderr(&out)
        );
        // Recorded from the copy's frames (compressed twice), not the old
        // video copied over.
        assert_ne!(
            std::fs::read(again.join(video)).expect("video"),
            std::fs::read(copy.join(video)).expect("video"),
            "{codec}: recorded anew"
        );
    }
    // Bad requests are refused before any work, naming what is expected.
    let copy = f.root.join("recorded_bad");
    for (codec, expected) in [
        ("mjpg", "mjpg:Q"),
        ("mjpg:0", "quality 1-100"),
        ("h264", "unknown video codec"),
    ] {
        let out = degrade_video(&f.sequence, &copy, codec, &[]);
        assert_eq!(out.status.code(), Some(2), "{codec}: {}", stderr(&out));
        assert!(stderr(&out).contains(expected), "{codec}: {}", stderr(&out));
        assert!(!copy.exists(), "{codec}: nothing written");
    }
    // A file listed twice (a video holds each frame once): refused before
    // any work, naming both entries.
    let twice = f.root.join("listed_twice");
    let _ = std::fs::remove_dir_all(&twice);
    std::fs::create_dir_all(&twice).expect("mkdir");
    std::fs::create_dir_all(twice.join("images")).expect("mkdir");
    let mut labels = labels();
    let images = labels["images"].as_array_mut().expect("images");
    let first = images[0].clone();
    images.push(first);
    for k in 1..=40 {
        let name = format!("images/{k:06}.png");
        std::fs::copy(f.sequence.join(&name), twice.join(&name)).expect("copy");
    }
    std::fs::copy(
        f.sequence.join("constellation.json"),
        twice.join("constellation.json"),
    )
    .expect("copy");
    std::fs::write(twice.join("labels.json"), labels.to_string()).expect("write");
    refused_before_work(
        &degrade_video(&twice, &copy, "mjpg:35", &[]),
        "images 1 and 41 are both",
        &copy,
    );
    // A folder where the video would go: refused before any work (a file
    // there, an earlier video, is left out instead).
    std::fs::write(twice.join("labels.json"), self::labels().to_string()).expect("write");
    std::fs::create_dir_all(twice.join("video.avi")).expect("mkdir");
    refused_before_work(
        &degrade_video(&twice, &copy, "mjpg:35", &[]),
        "it is not a file",
        &copy,
    );
}

#[test]
fn a_video_file_is_read_frame_by_frame() {
    let f = fixture();
    let video = f.root.join("sequence.avi");
    let frames: Vec<Mat> = (1..=20)
        .map(|k| {
            let p = f.sequence.join(format!("images/{k:06}.png"));
            imgcodecs::imread(p.to_str().expect("utf-8"), imgcodecs::IMREAD_GRAYSCALE)
                .expect("frame")
        })
        .collect();
    let size = Size::new(frames[0].cols(), frames[0].rows());
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').expect("fourcc");
    let mut writer =
        videoio::VideoWriter::new(video.to_str().expect("utf-8"), fourcc, 25.0, size, false)
            .expect("writer");
    assert!(
        writer.is_opened().expect("opened"),
        "OpenCV can write MJPG AVI"
    );
    for frame in &frames {
        writer.write(frame).expect("write");
    }
    writer.release().expect("release");
    let out_path = f.root.join("video.jsonl");
    let annotated = f.root.join("video_annotated");
    run(itertag()
        .args(["track", "--model"])
        .arg(&f.model)
        .arg(&video)
        .arg("--out")
        .arg(&out_path)
        .arg("--annotate")
        .arg(&annotated));
    let results = lines(&out_path);
    assert_eq!(results.len(), 20);
    for (k, r) in results.iter().enumerate() {
        assert_eq!(
            r["file"].as_str(),
            Some(format!("{}#{k}", video.display()).as_str())
        );
    }
    // JPEG-compressed frames: still found, never wrongly.
    let right = right_frames(&results, &labels());
    assert!(right >= 14, "{right} of 20 video frames right");
    assert!(results.iter().any(|r| r["method"] == "tracked"));
    assert!(annotated.join("frame_000019.png").is_file());
    // The same video cut at 60%: the frames before the cut are tracked,
    // then one error line says where it ends against the frame count its
    // container gives; exit code 1.
    let bytes = std::fs::read(&video).expect("video");
    let cut = f.root.join("cut.avi");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).expect("write");
    let cut_out = f.root.join("cut.jsonl");
    let out = itertag()
        .args(["track", "--model"])
        .arg(&f.model)
        .arg(&cut)
        .arg("--out")
        .arg(&cut_out)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let results = lines(&cut_out);
    let first_error = results
        .iter()
        .position(|r| r["status"] == "error")
        .expect("the cut is an error");
    assert!(first_error >= 8, "only {first_error} frames before the cut");
    assert_eq!(results.len(), first_error + 1, "one error line for the cut");
    assert!(
        results[first_error]["error"]
            .as_str()
            .is_some_and(|e| e.contains("cut.avi") && e.contains("lists 20 frames")),
        "{}",
        results[first_error]
    );
    assert!(
        results[..first_error]
            .iter()
            .any(|r| r["method"] == "tracked")
    );
}

#[test]
fn a_bad_frame_gets_an_error_line_and_tracking_goes_on() {
    let f = fixture();
    let dir = f.root.join("with_bad_frame");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("mkdir");
    for k in 1..=12 {
        let name = format!("{k:06}.png");
        let from = f.sequence.join("images").join(&name);
        if k == 6 {
            std::fs::write(dir.join(&name), b"not a png").expect("write");
        } else {
            std::fs::copy(from, dir.join(&name)).expect("copy");
        }
    }
    let out_path = f.root.join("bad.jsonl");
    let out = itertag()
        .args(["track", "--model"])
        .arg(&f.model)
        .arg(&dir)
        .arg("--out")
        .arg(&out_path)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains("000006.png"), "{}", stderr(&out));
    let results = lines(&out_path);
    assert_eq!(results.len(), 12);
    assert_eq!(results[5]["status"], "error");
    assert_eq!(results[5]["frame"], 5);
    // Tracking goes on past it (the gap spanned).
    assert!(
        results[6..].iter().any(|r| r["method"] == "tracked"),
        "no frame tracked after the bad one"
    );
}

#[test]
fn bad_inputs_are_clear_errors() {
    let f = fixture();
    let not_video = f.root.join("not_a_video.avi");
    std::fs::write(&not_video, "plain text").expect("write");
    let out = itertag()
        .args(["track", "--model"])
        .arg(&f.model)
        .arg(&not_video)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("not_a_video.avi") && stderr(&out).contains("not a readable video"),
        "{}",
        stderr(&out)
    );
    let out = itertag()
        .args(["track", "--model"])
        .arg(&f.model)
        .arg(f.root.join("missing"))
        .output()
        .expect("run");
    // A missing input fails the work, as a missing image in `detect`.
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains("missing"));
}

#[test]
fn null_priors_try_every_frame_from_each_prior() {
    let f = fixture();
    let out_path = f.root.join("null.jsonl");
    run(itertag()
        .args(["track", "--model"])
        .arg(&f.model)
        .arg(&f.sequence)
        .args(["--null-priors", "2", "--out"])
        .arg(&out_path));
    let results = lines(&out_path);
    // The labelled pose and two random ones, per frame.
    assert_eq!(results.len(), 40 * 3);
    for (k, r) in results.iter().enumerate() {
        assert_eq!(r["frame"].as_u64(), Some((k / 3) as u64));
        let kind = if k % 3 == 0 { "labelled" } else { "random" };
        assert_eq!(r["prior"], kind);
    }
    // From the labelled pose the windows are on the marks: most found.
    let found = results
        .iter()
        .step_by(3)
        .filter(|r| r["method"] == "tracked")
        .count();
    assert!(
        found >= 20,
        "{found} of 40 frames found from their labelled pose"
    );
}
