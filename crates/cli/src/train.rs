//! `itertag train`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use itertag_chain::Augmentation;
use itertag_core::Dataset;
use itertag_identification::TrainingOptions;
use itertag_pipeline::PipelineError;
use itertag_pipeline::tally::{skipped_line, skipped_note};
use itertag_pipeline::train::{Augment, TrainEvent, TrainOptions, train_bundle};

use crate::identify::VariantArg;
use crate::output::{FolderKind, Plan};
use crate::progress::bar;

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
