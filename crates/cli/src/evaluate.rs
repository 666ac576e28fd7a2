//! `itertag evaluate`: the paper's Tables II-V for a model on a dataset.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use itertag_core::Dataset;
use itertag_eval::evaluate::{Evaluation, EvaluationOptions, evaluate};
use itertag_eval::folder::write_report_folder;
use itertag_eval::markdown::summary_line;
use itertag_pipeline::Status;

use crate::output::{FileKind, FolderKind, Plan};
use crate::progress::bar;

/// Evaluate a model bundle on a dataset's test split: the paper's Tables II-V.
///
/// Writes DIR/report.md (the tables in the paper's layout, the paper's
/// figures beside ours), DIR/report.json (the data contract's keys), plots
/// (per-mark occlusion rates, pose-error distributions) and annotated
/// examples (identified, rejected, and every wrong identification, up to a
/// few each) under DIR/examples. The folder is built beside DIR and renamed
/// into place when complete; --out and --detections are checked before the
/// work starts. Scoring follows the data contract's Scoring section
/// (formats.md). Exit code 1 when any test image is missing or cannot be
/// decoded (status "error": counted in every rate's denominator, named in
/// report.md, report.json's `error_images` and on stderr), after the report
/// is written.
#[derive(Args)]
#[command(
    after_help = "Example setup: make the model first, from the repository root, with\n`itertag train --dataset tests/fixtures/four_dots_video --out models/four_dots`\n(16 labelled frames of a real 4-dot video, committed).\n\nExample:\n  itertag evaluate --model models/four_dots --dataset tests/fixtures/four_dots_video \\\n      --out reports/four_dots\n\nThe model is a bundle from `itertag train`; the dataset is labelled (from\n`itertag synth` or `itertag label`), and its test split is scored."
)]
pub(crate) struct EvaluateArgs {
    /// Model bundle folder (from `itertag train`).
    #[arg(long, value_name = "DIR")]
    model: PathBuf,
    /// Dataset folder (itertag-dataset/1); its test split is evaluated.
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// The report folder to write: a new or empty folder, or an earlier
    /// report (a folder with report.json), which is replaced. Never a
    /// folder of other files, nor the model or the dataset (or a folder
    /// holding them).
    #[arg(long, value_name = "DIR", alias = "report")]
    out: PathBuf,
    /// Accepted for older scripts; not needed: an earlier report is
    /// replaced without it, and nothing else is replaced with it.
    #[arg(long, hide = true)]
    #[allow(dead_code, reason = "parsed so that older scripts keep working")]
    force: bool,
    /// Override the match tolerance, pixels (finite, greater than 0).
    #[arg(long, value_name = "PX", allow_hyphen_values = true, value_parser = crate::numeric::positive_px)]
    tolerance: Option<f64>,
    /// Annotated examples per kind (identified, rejected, wrong).
    #[arg(long, default_value_t = 3)]
    examples: usize,
    /// Skip Table III (the costliest part: N + 1 more pipeline runs per
    /// complete test image); its figures are then null in report.json.
    #[arg(long)]
    skip_table3: bool,
    /// Also write the pipeline's result for every test image here, one
    /// JSON object per line in test-split order (the data contract's
    /// detection result, as `itertag detect --out` writes; `file` as in
    /// labels.json), for scorers of one's own (scripts/score.py).
    #[arg(long, value_name = "FILE.jsonl")]
    detections: Option<PathBuf>,
    /// The operating point (as `itertag detect --max-false-alarms`): the threshold on the
    /// false-alarm bound every test image, and Table III, is detected with. Default: the
    /// model's own (1e-3 unless trained otherwise). The report records the value used.
    #[arg(long, value_name = "T", allow_hyphen_values = true, value_parser = crate::bundle::false_alarm_level)]
    max_false_alarms: Option<f64>,
    /// Camera calibration file: must be the model's camera (as for
    /// `itertag detect --camera`), and replaces the dataset config's camera
    /// for scoring, as `itertag train --camera` did for the model.
    #[arg(long, value_name = "FILE")]
    camera: Option<PathBuf>,
}

pub(crate) fn run(args: &EvaluateArgs) -> Result<()> {
    let mut plan = Plan::new();
    plan.input(&args.model)
        .input(&args.dataset)
        .inputs(&args.camera);
    plan.folder(&args.out, "--out", FolderKind::Report, true);
    if let Some(path) = &args.detections {
        plan.file(path, "--detections", FileKind::DetectionLines);
    }
    crate::output::check(&plan)?;
    let bundle = crate::bundle::load(&args.model)?;
    let mut dataset = Dataset::load(&args.dataset)?;
    crate::camera::apply_to_evaluation(args.camera.as_deref(), &bundle, &args.model, &mut dataset)?;
    bundle.check_constellation(
        &dataset.constellation,
        "dataset's",
        &dataset.labels_path(),
        &args.model,
    )?;
    let pipeline = crate::bundle::pipeline(bundle, args.max_false_alarms)?;
    let n_test = dataset
        .images
        .iter()
        .filter(|i| i.split == itertag_core::Split::Test && i.labelled)
        .count();
    // Images, then up to (N + 1) Table III cases per image.
    let per_image = if args.skip_table3 {
        1
    } else {
        2 + pipeline.bundle().constellation.markers.len()
    };
    let progress = bar(n_test * per_image, "evaluating");
    let options = EvaluationOptions {
        tolerance_override_px: args.tolerance,
        table3: !args.skip_table3,
        ..EvaluationOptions::default()
    };
    let e = evaluate(
        &pipeline,
        &dataset,
        &args.dataset.display().to_string(),
        &options,
        &|| progress.inc(1),
    );
    progress.finish_and_clear();

    let tmp = itertag_core::io::temporary_sibling(&args.out);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    let written = write_report_folder(
        &tmp,
        &pipeline,
        &dataset,
        &e,
        &args.model.display().to_string(),
        args.examples,
    )?;
    for w in &written.warnings {
        eprintln!("warning: {w}");
    }
    if let Some(path) = &args.detections {
        let mut text = String::new();
        for rec in &e.images {
            text.push_str(&rec.result.to_json_line());
            text.push('\n');
        }
        itertag_core::io::write_atomic(path, text.as_bytes())?;
    }
    itertag_core::outputs::publish_folder(&tmp, &args.out, FolderKind::Report, true)?;
    println!(
        "{}",
        summary_line(&pipeline.bundle().constellation, &e, &args.out)
    );
    fail_on_unreadable(&e)
}

/// An error naming every test image that could not be read (they are in
/// the report, counted in every rate).
fn fail_on_unreadable(e: &Evaluation) -> Result<()> {
    let unreadable: Vec<&itertag_pipeline::DetectionResult> = e
        .images
        .iter()
        .map(|rec| &rec.result)
        .filter(|r| r.status == Status::Error)
        .collect();
    if !unreadable.is_empty() {
        for r in &unreadable {
            eprintln!(
                "{}",
                itertag_pipeline::tally::failure_line(&r.file, r.error.as_deref())
            );
        }
        anyhow::bail!(
            "{} of {} test images are missing or cannot be read (status \"error\", counted in every rate; the report names them)",
            unreadable.len(),
            e.images.len()
        );
    }
    Ok(())
}
