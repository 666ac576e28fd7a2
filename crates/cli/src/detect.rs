//! `itertag train` and `itertag detect`.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use itertag_chain::Augmentation;
use itertag_core::Dataset;
use itertag_identification::TrainingOptions;
use itertag_pipeline::tally::{Tally, skipped_line, skipped_note};
use itertag_pipeline::train::{Augment, TrainEvent, TrainOptions, train_bundle};
use itertag_pipeline::{DetectOptions, NoObserver, PipelineError};

use crate::identify::VariantArg;
use crate::output::{FileKind, FolderKind, Plan};
use crate::progress::{bar, parallel_map};

/// Train a model bundle (filter + identifier) from a labelled dataset.
///
/// The candidate filter (random forest, our extended features) is trained
/// on the dataset's `train` split; the identifier from the dataset's
/// constellation config alone (random views of its working range). Writes
/// a bundle folder: model.json, constellation.json, filter.json,
/// identifier.json (written to a hidden folder, renamed when complete).
/// A train image that cannot be read is skipped with a warning naming it,
/// and the filter is trained on the others: the exit code is then still 0
/// (the bundle is complete), and the last line counts the skipped images.
#[derive(Args)]
#[command(
    after_help = "Example:\n  itertag train --dataset tests/fixtures/four_dots_video --out models/four_dots\n\nThat dataset is committed (16 labelled frames of a real 4-dot video); any from\n`itertag synth` or `itertag label` will do. The bundle is what `itertag detect --model`,\n`itertag track --model` and `itertag evaluate --model` take."
)]
pub(crate) struct TrainArgs {
    /// Dataset folder (itertag-dataset/1) with a train split.
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// The model bundle folder to create. An earlier bundle there is
    /// replaced only with --force; a folder of other files (or one holding
    /// the dataset) never.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Identifier variant: the paper's settings or ours (as in `itertag
    /// train-identifier --variant`).
    #[arg(long, value_enum, default_value = "improved", alias = "identifier")]
    variant: VariantArg,
    /// Filter features: the paper's seven, ours ("extended", the default),
    /// or ours with both areas measured against the working range
    /// ("ranged"; see `itertag train-filter --help`).
    #[arg(long, default_value = "extended", value_parser = ["paper", "extended", "ranged"])]
    features: String,
    /// Seed of the forest and the identifier's training views.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Replace an earlier bundle (a folder with model.json) at --out.
    #[arg(long)]
    force: bool,
    /// Camera calibration file (OpenCV FileStorage YAML/XML/JSON or ROS
    /// camera_info YAML; see `itertag camera show --help`) whose camera
    /// replaces the dataset config's: the bundle is made for it and
    /// records the file. It must be for the train images' size.
    #[arg(long, value_name = "FILE")]
    camera: Option<PathBuf>,
    /// Also train the filter on degraded copies of every train image
    /// (--augment-copies of each), each through a camera chain drawn at
    /// random: gain and offset, read noise, hot pixels, radiation
    /// speckles, defocus, interlace, JPEG compression (the ranges in
    /// docs/camera-chain.md, or --augment-draws). A model so trained keeps
    /// finding the marks when the light, focus or compression changes.
    /// The candidates take (copies + 1) times as long to gather; the bundle
    /// records what was drawn.
    #[arg(long)]
    augment: bool,
    /// Degraded copies per train image with --augment (1-64). The default,
    /// 24, is where the gain levelled off on the real 4-dot video's
    /// development half under all the camera-chain effects at once
    /// (docs/camera-chain.md); fewer copies train faster.
    #[arg(long, value_name = "N", default_value_t = 24, requires = "augment",
        value_parser = clap::value_parser!(u32).range(1..=64))]
    augment_copies: u32,
    /// JSON file of the distributions --augment draws from (fields of
    /// docs/camera-chain.md's table, each optional: e.g. {"gain": [0.3,
    /// 1.0], "jpeg_probability": 1.0}). Needs --augment.
    #[arg(long, value_name = "FILE", requires = "augment")]
    augment_draws: Option<PathBuf>,
}

/// The augmentation `--augment` and `--augment-draws` ask for.
fn augment_option(args: &TrainArgs) -> Result<Option<Augment>> {
    if !args.augment {
        return Ok(None);
    }
    let copies = args.augment_copies;
    let draws = match &args.augment_draws {
        None => Augmentation::default(),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("{}: cannot read --augment-draws", path.display()))?;
            let draws: Augmentation = serde_json::from_str(&text).with_context(|| {
                format!(
                    "{}: --augment-draws: not an augmentation (JSON object of the fields in docs/camera-chain.md)",
                    path.display()
                )
            })?;
            draws
                .validate()
                .with_context(|| format!("{}: --augment-draws", path.display()))?;
            draws
        }
    };
    Ok(Some(Augment {
        copies: copies as usize,
        draws,
    }))
}

pub(crate) fn run_train(args: &TrainArgs) -> Result<()> {
    let mut plan = Plan::new();
    plan.input(&args.dataset)
        .inputs(&args.camera)
        .inputs(&args.augment_draws);
    plan.folder(&args.out, "--out", FolderKind::Bundle, args.force);
    crate::output::check(&plan)?;
    let mut dataset = Dataset::load(&args.dataset)?;
    if let Some(camera) = &args.camera {
        crate::camera::apply_to_training(camera, &mut dataset)?;
    }
    let mut options = TrainOptions::new(args.seed);
    options.augment = augment_option(args)?;
    options.features = crate::candidates::feature_set(&args.features);
    if let VariantArg::Paper = args.variant {
        options.identifier = TrainingOptions {
            seed: args.seed,
            ..TrainingOptions::default()
        };
    }
    let started = std::time::Instant::now();
    let images = bar(0, "candidates");
    let skipped = std::sync::atomic::AtomicUsize::new(0);
    let iterations = bar(options.identifier.max_iterations, "training identifier");
    iterations.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    let report = |event: TrainEvent| match event {
        TrainEvent::Unlabelled { skipped, of } => eprintln!(
            "note: {skipped} of {of} train images are not labelled yet (\"labelled\": false) and are skipped"
        ),
        TrainEvent::ImageDone { total } => {
            images.set_length(total as u64);
            images.inc(1);
        }
        TrainEvent::ImageSkipped { file, error } => {
            images.suspend(|| eprintln!("{}", skipped_line(&file, &error)));
        }
        TrainEvent::Filter {
            images: n,
            unreadable,
            copies,
            threshold,
            oob_rates: (tpr, fpr),
        } => {
            images.finish_and_clear();
            skipped.store(unreadable, std::sync::atomic::Ordering::Relaxed);
            for line in filter_lines(n, unreadable, copies, threshold, (tpr, fpr)) {
                eprintln!("{line}");
            }
            iterations.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        }
        TrainEvent::IdentifierIteration { done, .. } => iterations.set_position(done as u64),
        TrainEvent::Identifier {
            encoding,
            validation,
        } => {
            iterations.finish_and_clear();
            if let Some((rows, views)) = validation {
                eprintln!(
                    "identifier: {encoding} encoding, validation rows {:.2}%, validation views {:.2}%",
                    100.0 * rows,
                    100.0 * views
                );
            }
        }
        TrainEvent::NullRate(f) => eprintln!(
            "verification: {f:.4} admissible poses per random hypothesis (f of the acceptance test)"
        ),
    };
    let mut bundle = match train_bundle(&dataset, &options, &report) {
        Err(PipelineError::Symmetric { symmetry, .. }) => anyhow::bail!(
            "{}: constellation `{}`: the ids cannot be known: {}",
            args.dataset.display(),
            dataset.constellation.name,
            itertag_pose::verdict::SymmetryVerdict(&symmetry, false)
        ),
        other => other?,
    };
    bundle.camera_file = args.camera.as_ref().map(|p| p.display().to_string());
    bundle.save(&args.out, args.force)?;
    eprintln!(
        "wrote {} in {:.1} s",
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    if let Some(note) = skipped_note(skipped.into_inner()) {
        eprintln!("{note}");
    }
    Ok(())
}

/// What `train` says once the filter is trained: its summary line, and a
/// warning when too few train images could be used.
fn filter_lines(
    n: usize,
    unreadable: usize,
    copies: usize,
    threshold: f64,
    (tpr, fpr): (f64, f64),
) -> Vec<String> {
    let augmented = if copies > 0 {
        format!(" and {copies} degraded copies")
    } else {
        String::new()
    };
    let threshold = if threshold < 1e-3 {
        format!("{threshold:.1e}")
    } else {
        format!("{threshold:.3}")
    };
    let mut lines = vec![format!(
        "filter: {n} train images ({unreadable} unreadable){augmented}, threshold {threshold}, out-of-bag TPR {tpr:.4} FPR {fpr:.4}"
    )];
    if n - unreadable < crate::synth::MIN_TRAIN_ADVISED {
        lines.push(format!(
            "warning: only {} usable train images: the filter's out-of-bag rates say little, and it may miss marks on harder frames; label or render more (at least {})",
            n - unreadable,
            crate::synth::MIN_TRAIN_ADVISED
        ));
    }
    lines
}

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
    #[arg(long, value_name = "MS", allow_hyphen_values = true, value_parser = positive_ms)]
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

/// Longest budget accepted, ms (a day: longer is no budget at all).
const MAX_BUDGET_MS: f64 = 86_400_000.0;

/// A positive number of milliseconds, at most [`MAX_BUDGET_MS`].
pub(crate) fn positive_ms(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= MAX_BUDGET_MS => Ok(v),
        _ => Err(format!(
            "expected a number of milliseconds in (0, {MAX_BUDGET_MS:.0}], got `{s}`"
        )),
    }
}

pub(crate) fn run_detect(args: &DetectArgs) -> Result<()> {
    if let Some(dir) = &args.annotate {
        crate::inputs::check_annotate_folder(dir, &args.inputs)?;
    }
    let files = crate::inputs::expand(&args.inputs, args.annotate.as_deref())?;
    let annotated: Option<Vec<PathBuf>> = args
        .annotate
        .as_ref()
        .map(|dir| files.iter().map(|f| f.annotated_path(dir)).collect());
    if let Some(dir) = &args.annotate {
        crate::inputs::check_annotated_names(&files, dir)?;
    }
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
    for line in &tally.errors {
        eprintln!("{line}");
    }
    eprintln!("{}", tally.summary("images"));
    match tally.failure("images") {
        Some(failure) => anyhow::bail!(failure),
        None => Ok(()),
    }
}
