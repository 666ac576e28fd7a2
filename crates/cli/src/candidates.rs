//! `itertag candidates` and `itertag candidate-report`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use itertag_candidates::{CandidateDetector, CandidateParams, read_image, write_annotated};
use itertag_core::metrics::CandidateCounts;
use itertag_core::{Constellation, Dataset, ScoredCandidate, Split};
use serde_json::json;

use crate::progress::{bar, parallel_map};

/// Detect marker candidates (OpenCV MSER) in images and print them as JSON.
///
/// Prints one JSON object per image: the file, the MSER area limits used
/// and every candidate with its sub-pixel centre, area and features.
#[derive(Args)]
pub(crate) struct CandidatesArgs {
    /// Constellation config: sets polarity (bright/dark) and expected mark size.
    #[arg(long, value_name = "CONFIG.json")]
    config: PathBuf,
    /// Images to examine.
    #[arg(required = true, value_name = "IMAGE")]
    images: Vec<PathBuf>,
    /// Write the (first) image with its candidates circled to this PNG.
    #[arg(long, value_name = "OUT.png")]
    annotate: Option<PathBuf>,
}

pub(crate) fn run(args: &CandidatesArgs) -> Result<()> {
    let constellation = Constellation::load(&args.config)?;
    let detector = CandidateDetector::new(&constellation, CandidateParams::default());
    let mut failed = 0;
    for (i, path) in args.images.iter().enumerate() {
        let result = read_image(path).and_then(|img| {
            let c = detector.detect(&img)?;
            Ok((img, c))
        });
        match result {
            Ok((img, candidates)) => {
                println!(
                    "{}",
                    json!({
                        "file": path.display().to_string(),
                        "area_limits_px": detector.area_limits_px(),
                        "candidates": candidates,
                    })
                );
                if let (0, Some(out)) = (i, &args.annotate) {
                    let scored: Vec<ScoredCandidate> = candidates
                        .into_iter()
                        .map(|candidate| ScoredCandidate {
                            candidate,
                            score: 1.0,
                            kept: true,
                        })
                        .collect();
                    write_annotated(out, &img, &scored, false)?;
                }
            }
            Err(e) => {
                failed += 1;
                println!(
                    "{}",
                    json!({ "file": path.display().to_string(), "error": e.to_string() })
                );
                eprintln!("error: {e}");
            }
        }
    }
    if failed > 0 {
        anyhow::bail!("{failed} of {} images could not be read", args.images.len());
    }
    Ok(())
}

/// Measure the candidate rows of the paper's Table II on a dataset's test split.
///
/// candidate detection rate = visible marks matched by at least one candidate
/// / visible marks; false candidate rate = candidates matching no visible
/// mark / candidates (matching: the data contract's tolerance). Also the
/// sub-pixel centre error of the detected marks.
#[derive(Args)]
pub(crate) struct CandidateReportArgs {
    /// Dataset folder (itertag-dataset/1).
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// Which split to measure.
    #[arg(long, default_value = "test", value_parser = ["train", "test", "all"])]
    split: String,
    /// Override the match tolerance, pixels.
    #[arg(long, value_name = "PX")]
    tolerance: Option<f64>,
    /// Candidate settings as JSON (fields of CandidateParams; missing ones take defaults).
    #[arg(long, value_name = "JSON")]
    params: Option<String>,
}

pub(crate) fn run_report(args: &CandidateReportArgs) -> Result<()> {
    let dataset = Dataset::load(&args.dataset)?;
    let c = &dataset.constellation;
    let params: CandidateParams = match &args.params {
        Some(text) => {
            serde_json::from_str(text).context("--params: expected CandidateParams JSON")?
        }
        None => CandidateParams::default(),
    };
    let detector = CandidateDetector::new(c, params);
    let images: Vec<_> = dataset
        .images
        .iter()
        .filter(|i| match args.split.as_str() {
            "train" => i.split == Split::Train,
            "test" => i.split == Split::Test,
            _ => true,
        })
        .collect();
    let progress = bar(images.len(), "candidates");
    let results = parallel_map(&images, |label| {
        let path = dataset.image_path(label);
        let r = read_image(&path)
            .and_then(|img| detector.detect(&img))
            .with_context(|| format!("{}", path.display()));
        progress.inc(1);
        r
    });
    progress.finish_and_clear();
    let mut counts = CandidateCounts::default();
    let mut errors = 0;
    for (label, result) in images.iter().zip(results) {
        match result {
            Ok(candidates) => {
                let scored: Vec<ScoredCandidate> = candidates
                    .into_iter()
                    .map(|candidate| ScoredCandidate {
                        candidate,
                        score: 1.0,
                        kept: true,
                    })
                    .collect();
                counts.add_image(c, label, &scored, args.tolerance);
            }
            Err(e) => {
                errors += 1;
                eprintln!("error: {e:#}");
            }
        }
    }
    let rates = counts.rates();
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
        }))?
    );
    Ok(())
}
