//! `itertag detect`.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use itertag_pipeline::tally::Tally;
use itertag_pipeline::{DetectOptions, NoObserver};

use crate::output::{FileKind, Plan};
use crate::progress::{bar, parallel_map};

/// Detect and identify the marks, and estimate the pose, in images.
///
/// Prints (or writes with --out) one JSON object per image (JSON Lines, the
/// data contract's detection result): status `identified` (verified
/// identification and pose), `rejected` (marks found, nothing verified:
/// nothing is reported as known), `not_found` (fewer than 3 candidates
/// kept: no pose can be formed) or `error` (unreadable file, or not the model camera's size; the
/// batch goes on, and each such file is named on stderr). Folders are
/// searched with their sub-folders for PNG, JPEG and TIFF files (sorted by
/// their path in the folder; names starting with '.' are left out); a
/// folder without any is refused (exit code 2). --out and --annotate are
/// checked before the first image. Uses all cores. Exit code 1 when any
/// image had status `error`.
#[derive(Args)]
#[command(
    after_help = "Example setup: make the model first, from the repository root, with\n`itertag train --dataset tests/fixtures/four_dots_video --out models/four_dots`\n(16 labelled frames of a real 4-dot video, committed).\n\nExample:\n  itertag detect --model models/four_dots tests/fixtures/four_dots_video/frames \\\n      --out results.jsonl --annotate annotated\n\nThe model is a bundle from `itertag train`."
)]
pub(crate) struct DetectArgs {
    /// Model bundle folder (from `itertag train`).
    #[arg(long, value_name = "DIR")]
    model: PathBuf,
    /// Images, or folders of images (searched with their sub-folders).
    #[arg(required = true, value_name = "IMAGE_OR_DIR")]
    inputs: Vec<PathBuf>,
    /// Write the JSON Lines to this file (atomically) instead of standard
    /// output.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Write annotated copies of the images (PNG) into this folder, named
    /// by their path in the folder argument they came from (a file
    /// argument: its name); inputs whose copies would share a name are
    /// refused before the work starts.
    #[arg(long, value_name = "DIR")]
    annotate: Option<PathBuf>,
    /// The most a frame may take, ms (decoding excluded): a frame still
    /// searching when it runs out ends as `rejected` with reason "time
    /// budget" (never identified on a search cut short). Frames run in
    /// parallel, one thread each, so a frame's time is its own. Such
    /// results depend on the machine's speed.
    #[arg(long, value_name = "MS", allow_hyphen_values = true, value_parser = crate::numeric::positive_ms)]
    budget_ms: Option<f64>,
    /// The operating point: accept an identification only when its false-alarm bound (an
    /// expected number of false identifications per frame of clutter) is below T, e.g. 1e-6
    /// for fewer lies at the cost of more rejected frames. Default: the model's own (1e-3
    /// unless trained otherwise). A number in (0, 1).
    #[arg(long, value_name = "T", allow_hyphen_values = true, value_parser = crate::bundle::false_alarm_level)]
    max_false_alarms: Option<f64>,
    /// Camera calibration file to check the model against: a model is
    /// made for one camera (its identifier, filter and f), so a file whose
    /// camera differs from the model's in any value or in image size is
    /// refused (exit code 1), saying what differs; for another camera,
    /// train a model with `itertag train --camera FILE`.
    #[arg(long, value_name = "FILE")]
    camera: Option<PathBuf>,
}

pub(crate) fn run_detect(args: &DetectArgs) -> Result<()> {
    let (files, annotated) =
        crate::inputs::with_annotations(&args.inputs, args.annotate.as_deref())?;
    let mut plan = Plan::new();
    plan.inputs(&args.inputs)
        .input(&args.model)
        .inputs(&args.camera);
    if let Some(out) = &args.out {
        plan.file(out, "--out", FileKind::DetectionLines);
    }
    if let (Some(dir), Some(targets)) = (&args.annotate, &annotated) {
        plan.into_folder(dir, "--annotate", targets);
    }
    crate::output::check(&plan)?;
    let bundle = crate::bundle::load(&args.model)?;
    crate::camera::check_model_camera(args.camera.as_deref(), &bundle, &args.model)?;
    let pipeline = crate::bundle::pipeline(bundle, args.max_false_alarms)?;
    let progress = bar(files.len(), "detecting");
    let indices: Vec<usize> = (0..files.len()).collect();
    let results = parallel_map(&indices, |&i| {
        let path = &files[i].path;
        let name = path.display().to_string();
        let out = annotated.as_ref().map(|a| a[i].as_path());
        // The frames fill the cores: each detection on one thread.
        let options = DetectOptions {
            threads: 1,
            budget: args
                .budget_ms
                .map(|ms| std::time::Duration::from_secs_f64(ms / 1000.0)),
        };
        let r = match out {
            Some(out) => {
                let (r, written) = itertag_eval::annotate::detect_file_annotated(
                    &pipeline, path, &name, out, &options,
                );
                if let Err(e) = written {
                    eprintln!("warning: {e}");
                }
                r
            }
            None => pipeline.detect_file_with(path, &name, &options, &mut NoObserver),
        };
        progress.inc(1);
        r
    });
    progress.finish_and_clear();
    let mut text = String::new();
    for r in &results {
        text.push_str(&r.to_json_line());
        text.push('\n');
    }
    match &args.out {
        Some(out) => itertag_core::io::write_atomic(out, text.as_bytes())?,
        None => std::io::stdout().write_all(text.as_bytes())?,
    }
    let mut tally = Tally::default();
    for r in &results {
        tally.add(r);
    }
    crate::output::report_tally(&tally, "images")
}
