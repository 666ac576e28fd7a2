//! `itertag track`: a part followed through the frames of a video.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Result;
use clap::Args;
use itertag_candidates::VideoReader;
use itertag_pipeline::frames::{Frame, Frames};
use itertag_pipeline::tally::Tally;
use itertag_pipeline::track::random_prior;
use itertag_pipeline::{DetectOptions, DetectionResult, Keep, Pipeline, Prior, Tracker};

use crate::output::{FileKind, Plan};
use crate::progress::bar;

/// Follow a part through a video, each frame searched first where the last poses put its marks.
///
/// INPUT is a folder of frames (PNG, JPEG, TIFF, taken in the order of
/// their paths in the folder, sub-folders included), a dataset folder
/// (itertag-dataset/1: its images in the order labels.json lists them),
/// or a video file read
/// with OpenCV's videoio (e.g. AVI, MP4, MKV as Debian's OpenCV reads
/// them). Prints (or writes with --out) one JSON object per frame (JSON
/// Lines, the data contract's detection result) with its 0-based `frame`
/// index; a video frame's `file` is `VIDEO#INDEX`, a dataset's frame its
/// `file` in labels.json (as `itertag evaluate --detections` writes it, for
/// scripts/score.py).
///
/// After a frame is identified, a constant-velocity model predicts where
/// each mark will be in the next one; the candidate stage runs only in
/// windows around those places, and the normal identification runs on
/// what it finds there, with every verification step and the uniqueness
/// test computed on this frame's candidates in the windows: `"method":
/// "tracked"`. The prediction never gives ids (a wrong one makes the
/// windows miss, or puts them on other marks that must verify on their
/// own). When the windows give nothing verified, or the answer's marks
/// (or those of the alternatives it was weighed against) are not all
/// inside them, the frame gets a full
/// detection (method `identifier` or `p3p_search`), which also starts a
/// new track. A frame that cannot be decoded gets an `error` line and
/// tracking goes on; a frame of another size than the model's camera is
/// an `error` too. Exit code 1 when any frame had status `error`, or when
/// INPUT does not exist (as a missing image in `itertag detect`).
#[derive(Args)]
#[command(
    after_help = "Example setup: make the model first, from the repository root, with\n`itertag train --dataset tests/fixtures/four_dots_video --out models/four_dots`\n(16 labelled frames of a real 4-dot video, committed).\n\nExample:\n  itertag track --model models/four_dots tests/fixtures/four_dots_video/frames \\\n      --out track.jsonl --annotate annotated\n  itertag track --model models/four_dots tests/fixtures/four_dots_video/frames \\\n      --full --out full.jsonl   # the baseline\n\nThose frames are sampled from the video; `itertag synth --trajectory` renders a\nwhole sequence. A video file is given the same way, as any file OpenCV's videoio\nopens: `itertag track --model models/four_dots VIDEO --out track.jsonl`.\nThe model is a bundle from `itertag train`."
)]
pub(crate) struct TrackArgs {
    /// Model bundle folder (from `itertag train`).
    #[arg(long, value_name = "DIR")]
    model: PathBuf,
    /// A folder of frames, or a video file.
    #[arg(value_name = "FOLDER_OR_VIDEO")]
    input: PathBuf,
    /// Write the JSON Lines to this file (atomically, once every frame is
    /// done) instead of standard output (where each line comes as its
    /// frame is done).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Write an annotated copy of every frame (PNG) into this folder:
    /// named by the frame's path in the input folder, or
    /// frame_NNNNNN.png for a video.
    #[arg(long, value_name = "DIR")]
    annotate: Option<PathBuf>,
    /// Detect every frame from scratch (no tracking): the baseline to
    /// compare tracking with, in the same output format.
    #[arg(long)]
    full: bool,
    /// The most a frame may take, ms (decoding excluded), the tracked
    /// attempt and any full detection after it together: a frame still
    /// searching ends as `rejected` with reason "time budget".
    #[arg(long, value_name = "MS", allow_hyphen_values = true, value_parser = crate::numeric::positive_ms)]
    budget_ms: Option<f64>,
    /// The operating point: accept an identification only when its false-alarm bound (an
    /// expected number of false identifications per frame of clutter) is below T, e.g. 1e-6
    /// for fewer lies at the cost of more rejected frames. Default: the model's own (1e-3
    /// unless trained otherwise). A number in (0, 1).
    #[arg(long, value_name = "T", allow_hyphen_values = true, value_parser = crate::bundle::false_alarm_level)]
    max_false_alarms: Option<f64>,
    /// Camera calibration file to check the model against (as `itertag
    /// detect --camera`).
    #[arg(long, value_name = "FILE")]
    camera: Option<PathBuf>,
    /// Checks the tracked attempt on null data (frames without the
    /// target, where any identification is a false one): every frame is
    /// tried from K priors at poses drawn at random from the working range
    /// (each moving up to 4 mm and 1.5 degrees a frame, so the windows
    /// have motion-sized margins), plus its labelled pose when INPUT is a dataset folder (so the
    /// windows fall where the marks were, e.g. on frames with the marks
    /// erased), and only the windows' attempt runs (no full detection, no
    /// track carried). One line per attempt, with `"prior": "labelled"` or
    /// `"random"`; `best_false_alarm_bound` is what scripts/calibration.py
    /// compares with its promise.
    #[arg(long, value_name = "K", conflicts_with_all = ["full", "annotate"])]
    null_priors: Option<usize>,
    /// Seed of --null-priors' random poses.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// The frames of `input`: a dataset folder (its images in labels.json
/// order), a folder of images, or a video file.
fn open_frames(input: &Path, annotate: Option<&Path>) -> Result<Frames> {
    if input.join(itertag_core::dataset::LABELS_FILE).is_file() {
        return Ok(Frames::from_dataset(&itertag_core::Dataset::load(input)?));
    }
    if input.is_dir() {
        let files = crate::inputs::expand(&[input.to_path_buf()], annotate)?;
        return Ok(Frames::from_inputs(files));
    }
    if !input.exists() {
        // A missing input fails the work (exit code 1), as a missing
        // image does in `detect`.
        let link = std::fs::read_link(input).map_or_else(
            |_| String::new(),
            |target| {
                format!(
                    " (a symbolic link to {}, which does not exist)",
                    target.display()
                )
            },
        );
        anyhow::bail!("{}: no such file or folder{link}", input.display());
    }
    Ok(Frames::Video(VideoReader::open(input)?))
}

pub(crate) fn run(args: &TrackArgs) -> Result<()> {
    if let Some(dir) = &args.annotate {
        crate::inputs::check_annotate_folder(dir, std::slice::from_ref(&args.input))?;
    }
    let mut frames = open_frames(&args.input, args.annotate.as_deref())?;
    let mut plan = Plan::new();
    plan.input(&args.input)
        .input(&args.model)
        .inputs(&args.camera);
    if let Some(out) = &args.out {
        plan.file(out, "--out", FileKind::DetectionLines);
    }
    if let Some(dir) = &args.annotate {
        // A video's frames get names only as they are read: the folder
        // must then be new, empty or an earlier annotation folder.
        let targets: Vec<PathBuf> = match &frames {
            Frames::Files(f) => f.iter().map(|f| dir.join(&f.annotated)).collect(),
            Frames::Video(_) => Vec::new(),
        };
        check_targets(&frames, &targets)?;
        plan.into_folder(dir, "--annotate", &targets);
    }
    crate::output::check(&plan)?;
    let bundle = crate::bundle::load(&args.model)?;
    crate::camera::check_model_camera(args.camera.as_deref(), &bundle, &args.model)?;
    let pipeline = crate::bundle::pipeline(bundle, args.max_false_alarms)?;
    let options = DetectOptions {
        threads: 0,
        budget: args
            .budget_ms
            .map(|ms| Duration::from_secs_f64(ms / 1000.0)),
    };
    let mut tracker = Tracker::new(&pipeline, options);
    let progress = bar(frames.count().unwrap_or(0), "tracking");
    // To standard output, each line as its frame is done; to a file, all
    // at once when every frame is (atomically).
    let mut buffered: Option<String> = args.out.as_ref().map(|_| String::new());
    let mut emit = |line: String| -> Result<()> {
        match &mut buffered {
            Some(text) => {
                text.push_str(&line);
                text.push('\n');
            }
            None => {
                let mut out = std::io::stdout().lock();
                out.write_all(line.as_bytes())?;
                out.write_all(b"\n")?;
                out.flush()?;
            }
        }
        Ok(())
    };
    let mut tally = Tally::tracking();
    let mut index = 0u64;
    while let Some(frame) = frames.next(index) {
        if let Some(k) = args.null_priors {
            for (kind, prior) in null_priors(&pipeline, frame.pose, k, args.seed, index) {
                let mut r = match &frame.decoded {
                    Ok(image) => tracker.try_prior(image.view(), &frame.name, &prior),
                    Err(e) => DetectionResult::error(&frame.name, e.clone(), Default::default()),
                };
                r.frame = Some(index);
                emit(with_prior(&r, kind))?;
                tally.add(&r);
            }
        } else {
            let annotated = args.annotate.as_ref().map(|dir| dir.join(&frame.annotated));
            let result = track_one(
                &mut tracker,
                &pipeline,
                frame,
                annotated.as_deref(),
                args.full,
            );
            emit(result.to_json_line())?;
            tally.add(&result);
        }
        progress.inc(1);
        index += 1;
    }
    progress.finish_and_clear();
    if let (Some(out), Some(text)) = (&args.out, &buffered) {
        itertag_core::io::write_atomic(out, text.as_bytes())?;
    }
    crate::output::report_tally(&tally, "frames")
}

/// Refuses (exit code 2) annotated copies that would leave the --annotate
/// folder (a dataset's `file` with `..` or an absolute path) or overwrite
/// one another (`a.png` and `a.jpg`), before any work.
fn check_targets(frames: &Frames, targets: &[PathBuf]) -> Result<()> {
    let Frames::Files(files) = frames else {
        return Ok(());
    };
    let mut seen = std::collections::HashMap::new();
    for (f, target) in files.iter().zip(targets) {
        let escapes = f.annotated.components().any(|c| {
            !matches!(
                c,
                std::path::Component::Normal(_) | std::path::Component::CurDir
            )
        });
        if escapes {
            crate::usage_error!(
                "--annotate: frame {} would be written outside the folder (its path has `..` or is absolute)",
                f.name
            );
        }
        if let Some(other) = seen.insert(target.clone(), &f.name) {
            crate::usage_error!(
                "--annotate: frames {other} and {} would both be written to {}",
                f.name,
                target.display()
            );
        }
    }
    Ok(())
}

/// The priors of a frame under `--null-priors`: its labelled pose, when
/// known (without motion), then `k` poses drawn from the working range,
/// each moving a little (seeded by `seed` and the frame's index).
fn null_priors(
    pipeline: &Pipeline,
    labelled: Option<nalgebra::Isometry3<f64>>,
    k: usize,
    seed: u64,
    frame: u64,
) -> Vec<(&'static str, Prior)> {
    let range = &pipeline.bundle().constellation.working_range;
    let mut rng = itertag_core::rng::Rng::for_stream(seed, frame);
    let mut priors: Vec<(&'static str, Prior)> = labelled
        .map(|p| ("labelled", Prior::at(p)))
        .into_iter()
        .collect();
    for _ in 0..k {
        priors.push(("random", random_prior(range, &mut rng)));
    }
    priors
}

/// The result's JSON line with the `prior` it was tried from.
fn with_prior(r: &DetectionResult, kind: &str) -> String {
    let mut value =
        serde_json::to_value(itertag_pipeline::wire::DetectionJson::from(r)).unwrap_or_default();
    if let Some(map) = value.as_object_mut() {
        map.insert("prior".into(), kind.into());
    }
    value.to_string()
}

/// One frame: tracked (or fully detected with `full`), annotated when
/// asked.
fn track_one(
    tracker: &mut Tracker<'_>,
    pipeline: &Pipeline,
    frame: Frame,
    annotated: Option<&Path>,
    full: bool,
) -> DetectionResult {
    let (name, decode_ms) = (frame.name.as_str(), frame.decode.as_secs_f64() * 1000.0);
    let image = match frame.decoded {
        Ok(image) => image,
        Err(e) => return tracker.skip(name, e, decode_ms),
    };
    if full {
        tracker.set_prior(None);
    }
    let mut keep = Keep::default();
    let mut result = tracker.track_with(image.view(), name, &mut keep);
    result.timing_ms.decode = decode_ms;
    result.timing_ms.total += decode_ms;
    if let Some(out) = annotated {
        let marks: Vec<(f64, f64, bool)> = keep
            .scored
            .iter()
            .map(|s| (s.candidate.centre_px.x, s.candidate.centre_px.y, s.kept))
            .collect();
        let c = &pipeline.bundle().constellation;
        if let Err(e) = itertag_eval::annotate::write_detection(out, &image, c, &result, &marks) {
            eprintln!(
                "warning: {}: cannot write annotated image: {e}",
                out.display()
            );
        }
    }
    result
}
