//! `itertag train` and `itertag detect`.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use itertag_candidates::{CandidateDetector, CandidateParams};
use itertag_core::Dataset;
use itertag_filtering::ForestParams;
use itertag_identification::{TrainingOptions, train};
use itertag_pipeline::verify::VerifyParams;
use itertag_pipeline::{DetectOptions, ModelBundle, NoObserver, Pipeline, Status};

use crate::identify::VariantArg;
use crate::progress::{bar, parallel_map};

/// Train a model bundle (filter + identifier) from a labelled dataset.
///
/// The candidate filter (random forest, our extended features) is trained
/// on the dataset's `train` split; the identifier from the dataset's
/// constellation config alone (random views of its working range). Writes
/// a bundle folder: model.json, constellation.json, filter.json,
/// identifier.json (written to a hidden folder, renamed when complete).
#[derive(Args)]
pub(crate) struct TrainArgs {
    /// Dataset folder (itertag-dataset/1) with a train split.
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// Where to write the model bundle (a folder).
    #[arg(long, value_name = "MODEL")]
    out: PathBuf,
    /// Identifier variant: the paper's encoding or ours.
    #[arg(long, value_enum, default_value = "improved")]
    identifier: VariantArg,
    /// Filter features: the paper's seven, ours ("extended", the default),
    /// or ours with both areas measured against the working range
    /// ("ranged"; see `itertag train-filter --help`).
    #[arg(long, default_value = "extended", value_parser = ["paper", "extended", "ranged"])]
    features: String,
    /// Seed of the forest and the identifier's training views.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Replace an existing bundle at --out.
    #[arg(long)]
    force: bool,
}

pub(crate) fn run_train(args: &TrainArgs) -> Result<()> {
    let dataset = Dataset::load(&args.dataset)?;
    let c = dataset.constellation.clone();
    if args.out.exists() && !args.force {
        anyhow::bail!(
            "{}: exists already; pass --force to replace it",
            args.out.display()
        );
    }
    // A layout whose ids no image can reveal is refused before any work.
    let symmetries =
        itertag_pose::symmetry::symmetries(&c, itertag_pose::ambiguity::SYMMETRY_VIEWS, args.seed);
    if let Some(s) = symmetries.iter().find(|s| s.admitted_fraction > 0.0) {
        anyhow::bail!(
            "{}: constellation `{}`: the ids cannot be known: {}",
            args.dataset.display(),
            c.name,
            crate::identify::SymmetryVerdict(s, false)
        );
    }
    let params = CandidateParams::default();
    let detector = CandidateDetector::new(&c, params);
    let images = crate::candidates::train_images(&dataset)?;
    let started = std::time::Instant::now();
    let features = crate::candidates::feature_set(&args.features);
    let forest = ForestParams {
        seed: args.seed,
        ..ForestParams::default()
    };
    let (filter, errors) =
        crate::candidates::train_filter(&dataset, &images, &detector, features, &forest)?;
    eprintln!(
        "filter: {} train images ({errors} unreadable), threshold {:.3}, out-of-bag TPR {:.4} FPR {:.4}",
        images.len(),
        filter.threshold(),
        filter.training().oob_true_positive_rate,
        filter.training().oob_false_positive_rate
    );
    let mut options = match args.identifier {
        VariantArg::Paper => TrainingOptions::default(),
        VariantArg::Improved => TrainingOptions::improved(),
    };
    options.seed = args.seed;
    let progress = bar(options.max_iterations, "training identifier");
    let identifier = train(&c, &options, |k, _| progress.set_position(k as u64))?;
    progress.finish_and_clear();
    if let Some(t) = &identifier.training {
        eprintln!(
            "identifier: {} encoding, validation rows {:.2}%, validation views {:.2}%",
            options.encoding.as_str(),
            100.0 * t.validation_row_accuracy,
            100.0 * t.validation_view_accuracy
        );
    }
    let null_rate = itertag_pipeline::verify::null_admissible_rate(
        &c,
        itertag_pipeline::bundle::NULL_TRIALS,
        args.seed,
    );
    eprintln!(
        "verification: {null_rate:.4} admissible poses per random hypothesis (f of the acceptance test)"
    );
    let bundle = ModelBundle {
        constellation: c,
        candidates: params,
        filter,
        identifier,
        verification: {
            let mut p = VerifyParams::default();
            p.gates.null_admissible_rate = Some(null_rate);
            p
        },
        format: itertag_pipeline::bundle::BUNDLE_FORMAT,
        assumed: Vec::new(),
    };
    bundle.save(&args.out, args.force)?;
    eprintln!(
        "wrote {} in {:.1} s",
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Detect and identify the marks, and estimate the pose, in images.
///
/// Prints (or writes with --out) one JSON object per image (JSON Lines, the
/// data contract's detection result): status `identified` (verified
/// identification and pose), `rejected` (marks found, nothing verified:
/// nothing is reported as known), `not_found` (fewer than 4 candidates
/// kept) or `error` (unreadable file; the batch goes on). Directories are
/// searched for PNG, JPEG and TIFF files (sorted by name). Uses all cores.
/// Exit code 1 when any image had status `error`.
#[derive(Args)]
pub(crate) struct DetectArgs {
    /// Model bundle (from `itertag train`).
    #[arg(long, value_name = "MODEL")]
    model: PathBuf,
    /// Images, or folders of images.
    #[arg(required = true, value_name = "IMAGE_OR_DIR")]
    inputs: Vec<PathBuf>,
    /// Write the JSON Lines here (atomically) instead of standard output.
    #[arg(long, value_name = "results.jsonl")]
    out: Option<PathBuf>,
    /// Write annotated copies of the images into this folder.
    #[arg(long, value_name = "DIR")]
    annotate: Option<PathBuf>,
}

fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .is_some_and(|e| matches!(e.as_str(), "png" | "jpg" | "jpeg" | "tif" | "tiff"))
}

/// Expands folders into their image files (sorted); files are kept as given.
pub(crate) fn expand_inputs(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(input)
                .with_context(|| format!("{}: cannot list folder", input.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file() && is_image(p))
                .collect();
            files.sort();
            out.extend(files);
        } else {
            out.push(input.clone());
        }
    }
    Ok(out)
}

pub(crate) fn run_detect(args: &DetectArgs) -> Result<()> {
    let bundle = ModelBundle::load(&args.model)?;
    let pipeline = Pipeline::new(bundle);
    let files = expand_inputs(&args.inputs)?;
    if let Some(dir) = &args.annotate {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
    }
    let progress = bar(files.len(), "detecting");
    let results = parallel_map(&files, |path| {
        let name = path.display().to_string();
        let out = args.annotate.as_ref().map(|dir| {
            dir.join(format!(
                "{}.png",
                path.file_stem()
                    .map_or_else(|| "image".into(), |s| s.to_string_lossy())
            ))
        });
        // The frames fill the cores: each detection on one thread.
        let options = DetectOptions { threads: 1 };
        let r = match &out {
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
        text.push_str(&serde_json::to_string(r)?);
        text.push('\n');
    }
    match &args.out {
        Some(out) => itertag_core::io::write_atomic(out, text.as_bytes())?,
        None => std::io::stdout().write_all(text.as_bytes())?,
    }
    let count = |s: Status| results.iter().filter(|r| r.status == s).count();
    eprintln!(
        "{} images: {} identified, {} rejected, {} not found, {} errors",
        results.len(),
        count(Status::Identified),
        count(Status::Rejected),
        count(Status::NotFound),
        count(Status::Error)
    );
    if count(Status::Error) > 0 {
        anyhow::bail!(
            "{} of {} images could not be processed (status \"error\")",
            count(Status::Error),
            results.len()
        );
    }
    Ok(())
}
