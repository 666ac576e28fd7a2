//! `itertag candidates` and `itertag candidate-report`.

use std::path::PathBuf;

use crate::output::{FileKind, Plan};
use anyhow::{Context, Result};
use clap::Args;
use itertag_candidates::{CandidateDetector, CandidateParams, read_image, write_annotated};
use itertag_core::metrics::CandidateCounts;
use itertag_core::{Constellation, Dataset, FeatureSet, ScoredCandidate, Split};
use itertag_filtering::{FilterModel, ForestParams};
use itertag_pipeline::train::{TrainEvent, TrainOptions};
use serde_json::json;

use crate::progress::{bar, parallel_map};

/// Detect marker candidates (OpenCV MSER) in images and print them as JSON.
///
/// Prints one JSON object per image: the file, the MSER area limits used
/// and every candidate with its sub-pixel centre, area and features.
/// Folders are searched as by `itertag detect`.
#[derive(Args)]
#[command(
    after_help = "Example:\n  itertag candidates --config tests/fixtures/four_dots_video/constellation.json \\\n      tests/fixtures/four_dots_video/frames/image.0001.png --annotate annotated_candidates\n\nThe image is a committed frame of a real 4-dot video; `itertag synth` renders others."
)]
pub(crate) struct CandidatesArgs {
    /// Constellation config: sets polarity (bright/dark) and expected mark size.
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Images, or folders of images (searched with their sub-folders).
    #[arg(required = true, value_name = "IMAGE_OR_DIR")]
    images: Vec<PathBuf>,
    /// Write every image with its candidates circled (PNG) into this
    /// folder, named as by `itertag detect --annotate`.
    #[arg(long, value_name = "DIR")]
    annotate: Option<PathBuf>,
    /// Score the candidates with this filter (adds `score` and `kept`).
    #[arg(long, value_name = "FILE")]
    filter: Option<PathBuf>,
}

pub(crate) fn run(args: &CandidatesArgs) -> Result<()> {
    let (inputs, targets) =
        crate::inputs::with_annotations(&args.images, args.annotate.as_deref())?;
    if let (Some(dir), Some(targets)) = (&args.annotate, &targets) {
        let mut plan = Plan::new();
        plan.inputs(&args.images)
            .input(&args.config)
            .inputs(&args.filter)
            .into_folder(dir, "--annotate", targets);
        crate::output::check(&plan)?;
    }
    let constellation = Constellation::load(&args.config)?;
    let detector = CandidateDetector::new(&constellation, CandidateParams::default());
    let filter = load_filter(&args.filter, &constellation)?;
    let mut failed = 0;
    for input in &inputs {
        let path = &input.path;
        let result = read_image(path).and_then(|img| {
            let c = detector.detect(&img)?;
            Ok((img, c))
        });
        match result {
            Ok((img, candidates)) => {
                let scored = score_all(&filter, candidates)?;
                println!(
                    "{}",
                    json!({
                        "file": path.display().to_string(),
                        "area_limits_px": detector.area_limits_px(),
                        "smoothing_sigma_px": detector.smoothing_sigma_px(&img),
                        "candidates": scored,
                    })
                );
                if let Some(dir) = &args.annotate {
                    write_annotated(&input.annotated_path(dir), &img, &scored, filter.is_some())?;
                }
            }
            Err(e) => {
                failed += 1;
                println!(
                    "{}",
                    json!({ "file": path.display().to_string(), "error": e.to_string() })
                );
                eprintln!(
                    "{}",
                    itertag_pipeline::tally::failure_line(
                        &path.display().to_string(),
                        Some(&e.to_string())
                    )
                );
            }
        }
    }
    if failed > 0 {
        anyhow::bail!("{failed} of {} images could not be read", inputs.len());
    }
    Ok(())
}

/// Loads a filter model and checks it suits the config.
fn load_filter(path: &Option<PathBuf>, c: &Constellation) -> Result<Option<FilterModel>> {
    Ok(match path {
        Some(path) => {
            let model = FilterModel::load(path)?;
            model.check_appearance(c.marker.appearance, path)?;
            Some(model)
        }
        None => None,
    })
}

/// Scores candidates with the filter, or keeps them all (score 1) without one.
fn score_all(
    filter: &Option<FilterModel>,
    candidates: Vec<itertag_core::Candidate>,
) -> Result<Vec<ScoredCandidate>> {
    Ok(match filter {
        Some(model) => model.score(candidates)?,
        None => candidates
            .into_iter()
            .map(|candidate| ScoredCandidate {
                candidate,
                score: 1.0,
                kept: true,
            })
            .collect(),
    })
}

/// Measure the candidate rows of the paper's Table II on a dataset's test split.
///
/// candidate detection rate = visible marks matched by at least one candidate
/// / visible marks; false candidate rate = candidates matching no visible
/// mark / candidates (matching: the data contract's tolerance). Also the
/// sub-pixel centre error of the detected marks.
#[derive(Args)]
#[command(
    after_help = "Example setup: train a filter first, from the repository root, with\n`itertag train-filter --dataset tests/fixtures/four_dots_video\n--out reports/four_dots_filter.json`.\n\nExample:\n  itertag candidate-report --dataset tests/fixtures/four_dots_video \\\n      --filter reports/four_dots_filter.json\n\nThe filter comes from `itertag train-filter` (without --filter: the candidate rows only)."
)]
pub(crate) struct CandidateReportArgs {
    /// Dataset folder (itertag-dataset/1).
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// Which split to measure.
    #[arg(long, default_value = "test", value_parser = ["train", "test", "all"])]
    split: String,
    /// Override the match tolerance, pixels (finite, greater than 0).
    #[arg(long, value_name = "PX", allow_hyphen_values = true, value_parser = crate::numeric::positive_px)]
    tolerance: Option<f64>,
    /// Candidate settings as JSON (fields of CandidateParams; missing ones take defaults).
    #[arg(long, value_name = "JSON")]
    params: Option<String>,
    /// A candidate filter (from `itertag train-filter`): adds the filter rows.
    #[arg(long, value_name = "FILE")]
    filter: Option<PathBuf>,
}

fn parse_params(text: &Option<String>) -> Result<CandidateParams> {
    Ok(match text {
        Some(text) => {
            serde_json::from_str(text).context("--params: expected CandidateParams JSON")?
        }
        None => CandidateParams::default(),
    })
}

/// Detects the candidates of `images` on all cores, with a progress bar.
fn detect_all(
    dataset: &Dataset,
    images: &[&itertag_core::ImageLabel],
    detector: &CandidateDetector,
    what: &str,
) -> Vec<Result<Vec<itertag_core::Candidate>>> {
    let progress = bar(images.len(), what);
    let results = parallel_map(images, |label| {
        let path = dataset.image_path(label);
        let r = read_image(&path)
            .and_then(|img| detector.detect(&img))
            .with_context(|| format!("{}", path.display()));
        progress.inc(1);
        r
    });
    progress.finish_and_clear();
    results
}

pub(crate) fn run_report(args: &CandidateReportArgs) -> Result<()> {
    let dataset = Dataset::load(&args.dataset)?;
    let c = &dataset.constellation;
    let detector = CandidateDetector::new(c, parse_params(&args.params)?);
    let filter = load_filter(&args.filter, c)?;
    let images: Vec<_> = dataset
        .images
        .iter()
        .filter(|i| i.labelled)
        .filter(|i| Split::parse(&args.split).is_none_or(|s| i.split == s))
        .collect();
    let results = detect_all(&dataset, &images, &detector, "candidates");
    let mut counts = CandidateCounts::default();
    let mut errors = 0;
    for (label, result) in images.iter().zip(results) {
        match result {
            Ok(candidates) => {
                let scored = score_all(&filter, candidates)?;
                counts.add_image(c, label, &scored, args.tolerance);
            }
            Err(e) => {
                errors += 1;
                eprintln!("error: {}", crate::render_error(&e));
            }
        }
    }
    let mut rates = counts.rates();
    if filter.is_none() {
        rates.filter_true_positive_rate = None;
        rates.filter_false_positive_rate = None;
        rates.score_calibration = [None; 10];
    }
    println!(
        "{}",
        serde_json::to_string_pretty(&json!({
            "use_case": c.name,
            "dataset": args.dataset.display().to_string(),
            "split": args.split,
            "images": images.len(),
            "unreadable_images": errors,
            "area_limits_px": detector.area_limits_px(),
            "counts": counts,
            "rates": rates,
            "filter": args.filter.as_ref().map(|p| p.display().to_string()),
            "filter_threshold": filter.as_ref().map(FilterModel::threshold),
        }))?
    );
    Ok(())
}

/// Train the candidate filter (random forest) from a dataset's train split.
///
/// Every candidate of every `train` image is labelled automatically: for
/// each visible labelled mark, the nearest candidate within the data
/// contract's match tolerance is a marker; candidates matching no visible
/// mark are non-markers; further candidates beside a mark are left out. The threshold is chosen on out-of-bag
/// scores to keep 99.8% of the training marks. A train image that cannot
/// be read is skipped with a warning naming it (exit code 0 when the filter
/// is written; the summary counts them).
#[derive(Args)]
#[command(
    after_help = "Example:\n  itertag train-filter --dataset tests/fixtures/four_dots_video \\\n      --out reports/four_dots_filter.json\n\n`itertag train` trains a filter too, inside the model bundle; this one is for\nthe Table II rows (`itertag candidate-report --filter`) and `itertag label --filter`."
)]
pub(crate) struct TrainFilterArgs {
    /// Dataset folder (itertag-dataset/1) with a train split.
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// The filter file to write (JSON, itertag-filter/1; replaced if it
    /// exists).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Features: the paper's seven; ours ("extended", the default: the
    /// paper's plus contrast, shape, texture and the grey-level profile);
    /// or ours with both areas measured against the working range
    /// ("ranged": marks nearer or farther than any training mark still look
    /// like marks, but sizes inside the range tell nothing).
    #[arg(long, default_value = "extended", value_parser = ["paper", "extended", "ranged"])]
    features: String,
    /// Candidate settings as JSON (fields of CandidateParams).
    #[arg(long, value_name = "JSON")]
    params: Option<String>,
    /// Seed of the forest.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Number of trees.
    #[arg(long, default_value_t = itertag_filtering::forest::DEFAULT_TREES)]
    trees: usize,
    /// Maximum tree depth.
    #[arg(long, default_value_t = itertag_filtering::forest::DEFAULT_MAX_DEPTH)]
    max_depth: u16,
    /// Smallest leaf, samples.
    #[arg(long, default_value_t = itertag_filtering::forest::DEFAULT_MIN_SAMPLES_LEAF)]
    min_leaf: usize,
}

/// The feature set a `--features` value names (clap has checked it).
pub(crate) fn feature_set(name: &str) -> FeatureSet {
    match name {
        "paper" => FeatureSet::Paper,
        "extended" => FeatureSet::Extended,
        _ => FeatureSet::Ranged,
    }
}

pub(crate) fn run_train_filter(args: &TrainFilterArgs) -> Result<()> {
    let mut plan = Plan::new();
    plan.input(&args.dataset).file(
        &args.out,
        "--out",
        FileKind::Format(itertag_filtering::FILTER_FORMAT),
    );
    crate::output::check(&plan)?;
    let dataset = Dataset::load(&args.dataset)?;
    let c = &dataset.constellation;
    let detector = CandidateDetector::new(c, parse_params(&args.params)?);
    let report = |event: TrainEvent| match event {
        TrainEvent::Unlabelled { skipped, of } => eprintln!(
            "note: {skipped} of {of} train images are not labelled yet (\"labelled\": false) and are skipped"
        ),
        TrainEvent::ImageSkipped { file, error } => {
            eprintln!("{}", itertag_pipeline::tally::skipped_line(&file, &error));
        }
        _ => {}
    };
    let images = itertag_pipeline::train::train_images(&dataset, &report)?;
    let started = std::time::Instant::now();
    let mut options = TrainOptions::new(args.seed);
    options.features = feature_set(&args.features);
    options.forest = ForestParams {
        seed: args.seed,
        trees: args.trees,
        max_depth: args.max_depth,
        min_samples_leaf: args.min_leaf,
        ..ForestParams::default()
    };
    let progress = bar(images.len(), "candidates");
    let report = |event: TrainEvent| match event {
        TrainEvent::ImageDone { .. } => progress.inc(1),
        other => report(other),
    };
    let (model, errors) =
        itertag_pipeline::train::train_filter(&dataset, &images, &detector, &options, &report)?;
    progress.finish_and_clear();
    model.save(&args.out)?;
    let t = model.training();
    eprintln!(
        "trained on {} images ({} unreadable): {} marker and {} other candidates; threshold {:.3}; out-of-bag TPR {:.4}, FPR {:.4}; {:.1} s; wrote {}",
        images.len() - errors,
        errors,
        t.positives,
        t.negatives,
        model.threshold(),
        t.oob_true_positive_rate,
        t.oob_false_positive_rate,
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}
