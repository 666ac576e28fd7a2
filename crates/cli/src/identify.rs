//! `itertag train-identifier` and `itertag identification-report`.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, ValueEnum};
use itertag_core::Constellation;
use itertag_identification::{Encoding, TrainingOptions, train};

use crate::progress::bar;

/// The identifier's input encoding, on the command line.
#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum EncodingArg {
    /// The paper's: offsets in normalised camera coordinates (K^-1 x).
    Paper,
    /// Offsets divided by the detected points' RMS radius (distance-free).
    Scaled,
    /// Scaled, and each row rotated to point at the centroid (roll-free).
    Canonical,
}

impl From<EncodingArg> for Encoding {
    fn from(e: EncodingArg) -> Self {
        match e {
            EncodingArg::Paper => Encoding::Paper,
            EncodingArg::Scaled => Encoding::Scaled,
            EncodingArg::Canonical => Encoding::Canonical,
        }
    }
}

/// Train the mark identifier (the paper's shallow MLP) from a constellation config alone.
///
/// Draws random views from the config's working range (poses projected
/// through its camera, centre noise, 0 to N-4 dropped marks), trains a
/// one-hidden-layer network with scaled conjugate gradient, stops when the
/// held-out views stop improving, and prints training and validation
/// accuracy. The defaults are the paper's configuration (`--variant paper`);
/// `--variant improved` is ours (see the Table III ablation).
#[derive(Args)]
#[command(
    after_help = "Example:\n  itertag train-identifier --config configs/knuckle.json --variant improved \\\n      --out reports/knuckle_identifier_improved.json\n\n`itertag train` trains an identifier too, inside the model bundle; this one is\nfor Table III (`itertag identification-report --identifier`)."
)]
pub(crate) struct TrainIdentifierArgs {
    /// Constellation config the identifier is for.
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// The identifier file to write (JSON, itertag-identifier/1; replaced
    /// if it exists).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Start from the paper's settings or ours; the flags below override.
    #[arg(long, value_enum, default_value = "paper")]
    variant: VariantArg,
    /// Input encoding (default: the variant's).
    #[arg(long, value_enum)]
    encoding: Option<EncodingArg>,
    /// Hidden units (default: the variant's; the paper uses 30).
    #[arg(long)]
    hidden: Option<usize>,
    /// Random views to draw (training + validation).
    #[arg(long)]
    views: Option<usize>,
    /// Fraction of views given one spurious point (a false candidate).
    #[arg(long)]
    spurious: Option<f64>,
    /// Most training iterations (scaled conjugate gradient).
    #[arg(long)]
    max_iterations: Option<usize>,
    /// Seed of the views and the initial weights.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// A named starting point for the identifier's training options.
#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum VariantArg {
    /// The paper: K^-1 offsets, 30 hidden units, no spurious points.
    Paper,
    /// Ours: the same network (30 hidden units), fed offsets freed of scale
    /// and roll and ordered by angle (docs/method.md; Table III measures it
    /// beside the paper's).
    Improved,
}

impl TrainIdentifierArgs {
    fn options(&self) -> TrainingOptions {
        let mut o = match self.variant {
            VariantArg::Paper => TrainingOptions::default(),
            VariantArg::Improved => TrainingOptions::improved(),
        };
        if let Some(e) = self.encoding {
            o.encoding = e.into();
        }
        if let Some(h) = self.hidden {
            o.hidden_units = h;
        }
        if let Some(v) = self.views {
            o.views = v;
        }
        if let Some(s) = self.spurious {
            o.spurious_fraction = s;
        }
        if let Some(m) = self.max_iterations {
            o.max_iterations = m;
        }
        o.seed = self.seed;
        o
    }
}

pub(crate) fn run_train(args: &TrainIdentifierArgs) -> Result<()> {
    let mut plan = crate::output::Plan::new();
    plan.input(&args.config).file(
        &args.out,
        "--out",
        crate::output::FileKind::Format(itertag_identification::MODEL_FORMAT),
    );
    crate::output::check(&plan)?;
    let constellation = Constellation::load(&args.config)?;
    let options = args.options();
    let progress = bar(options.max_iterations, "training identifier");
    let started = std::time::Instant::now();
    let identifier = train(&constellation, &options, |k, _| {
        progress.set_position(k as u64)
    })?;
    progress.finish_and_clear();
    identifier.save(&args.out)?;
    if let Some(t) = &identifier.training {
        println!(
            "{}: {} marks, encoding {}, {} hidden units, {} training rows, {} iterations (kept {}), {:.1} s",
            constellation.name,
            constellation.markers.len(),
            options.encoding.as_str(),
            options.hidden_units,
            t.training_rows,
            t.iterations,
            t.best_iteration,
            started.elapsed().as_secs_f64()
        );
        println!(
            "accuracy: training rows {:.2}%, validation rows {:.2}%, validation views (every mark right) {:.2}%",
            100.0 * t.training_row_accuracy,
            100.0 * t.validation_row_accuracy,
            100.0 * t.validation_view_accuracy
        );
    }
    println!("wrote {}", args.out.display());
    Ok(())
}

/// Table III: identification with each mark missing, per identifier model.
///
/// Over views where every mark was detected (test images of a dataset:
/// each visible mark matched by a candidate within the match tolerance; or
/// views drawn from the config with `--views`), identifies all marks, then
/// drops each mark in turn and identifies the rest. A view counts when
/// every remaining mark gets its right id. Cases where another assignment
/// with a physical pose explains the same points within
/// `--ambiguity-tolerance` are named indistinguishable (computed, for the failures, from the
/// geometry) and the rate over the distinguishable ones is given too. The
/// paper's figures are printed beside ours. The identifiers compared are
/// the --identifier files, then the identifiers of the --model bundles, in
/// the order given.
#[derive(Args)]
#[command(
    group(clap::ArgGroup::new("compared").args(["identifiers", "models"]).required(true).multiple(true)),
    after_help = "Example setup: train the two identifiers first, from the repository root, with\n`itertag train-identifier --config configs/knuckle.json --variant paper\n--out reports/knuckle_identifier_paper.json` and\n`itertag train-identifier --config configs/knuckle.json --variant improved\n--out reports/knuckle_identifier_improved.json`.\n\nExample:\n  itertag identification-report --config configs/knuckle.json \\\n      --identifier reports/knuckle_identifier_paper.json \\\n      --identifier reports/knuckle_identifier_improved.json\n\nThat compares them on views drawn from the config; `--dataset DIR` instead runs\nthe test images of a dataset (from `itertag synth` or `itertag label`), and\n`--model DIR` adds the identifier inside a bundle from `itertag train`."
)]
pub(crate) struct IdentificationReportArgs {
    /// Dataset folder: its test images are run through candidate detection.
    #[arg(long, value_name = "DIR", required_unless_present = "config")]
    dataset: Option<PathBuf>,
    /// Constellation config, for synthetic views instead of a dataset.
    #[arg(long, value_name = "FILE", conflicts_with = "dataset")]
    config: Option<PathBuf>,
    /// Synthetic views to draw (with --config).
    #[arg(long, default_value_t = 1000)]
    views: usize,
    /// Centre noise of synthetic views, pixels (standard deviation).
    #[arg(long, default_value_t = 0.3)]
    noise: f64,
    /// An identifier to compare (from `itertag train-identifier`); may be
    /// repeated.
    #[arg(long = "identifier", value_name = "FILE")]
    identifiers: Vec<PathBuf>,
    /// A model bundle folder (from `itertag train`) whose identifier to
    /// compare; may be repeated.
    #[arg(long = "model", value_name = "DIR")]
    models: Vec<PathBuf>,
    /// Reprojection margin below which a case is indistinguishable, pixels.
    #[arg(long, default_value_t = 1.0)]
    ambiguity_tolerance: f64,
    /// Also write the tables as JSON to this file (the Markdown tables are
    /// printed either way).
    #[arg(long, value_name = "FILE", alias = "json")]
    out: Option<PathBuf>,
    /// Seed of synthetic views.
    #[arg(long, default_value_t = 7)]
    seed: u64,
}

/// The key by which an earlier identification report's JSON is known (an
/// existing --out without it is not replaced).
const REPORT_KEY: &str = "ambiguity_tolerance_px";

pub(crate) fn run_report(args: &IdentificationReportArgs) -> Result<()> {
    use itertag_eval::occlusion::occlusion_table;

    if let Some(out) = &args.out {
        let mut plan = crate::output::Plan::new();
        plan.inputs(&args.dataset)
            .inputs(&args.config)
            .inputs(&args.identifiers)
            .inputs(&args.models)
            .file(
                out,
                "--out",
                crate::output::FileKind::JsonWithKey(REPORT_KEY),
            );
        crate::output::check(&plan)?;
    }

    let (constellation, views, source, origin) = match (&args.dataset, &args.config) {
        (Some(dir), _) => {
            let dataset = itertag_core::Dataset::load(dir)?;
            let progress = bar(0, "candidates");
            let v = itertag_eval::views::dataset_views(&dataset, &|n| {
                progress.set_length(n as u64);
                progress.inc(1);
            })?;
            progress.finish_and_clear();
            let c = dataset.constellation;
            let source = format!("{}: test images with every mark detected", dir.display());
            (c, v, source, dir.join("labels.json"))
        }
        (None, Some(config)) => {
            let c = Constellation::load(config)?;
            let views =
                itertag_eval::views::noisy_full_views(&c, args.views, args.noise, args.seed);
            let source = format!(
                "{} synthetic views of {} (all marks facing the camera, {} px noise)",
                args.views,
                config.display(),
                args.noise
            );
            (c, views, source, config.clone())
        }
        (None, None) => anyhow::bail!("give --dataset or --config"),
    };
    let identifiers = report_identifiers(args, &constellation, &origin)?;
    let mut tables = Vec::new();
    for (name, identifier) in &identifiers {
        let progress = bar(
            views.len() * (constellation.markers.len() + 1),
            "identifying",
        );
        let table = occlusion_table(
            &constellation,
            &views,
            |_, observed| {
                progress.inc(1);
                let points: Vec<nalgebra::Point2<f64>> = observed.iter().map(|c| c.pixel).collect();
                let id = identifier.identify(&points).ok()?;
                itertag_eval::occlusion::answer_from_ids(&constellation, &id.ids)
            },
            args.ambiguity_tolerance,
            0,
        );
        progress.finish_and_clear();
        let label = format!(
            "{name} ({}, {} hidden)",
            identifier.encoding().as_str(),
            identifier.hidden_units()
        );
        tables.push((label, table));
    }
    print!(
        "{}",
        itertag_eval::markdown::table3_comparison(
            &constellation.name,
            &source,
            &tables,
            views.len()
        )
    );
    if let Some(out) = &args.out {
        let value = serde_json::json!({
            "use_case": constellation.name,
            "source": source,
            "views": views.len(),
            REPORT_KEY: args.ambiguity_tolerance,
            "models": tables.iter().map(|(l, t)| serde_json::json!({"model": l, "table": t})).collect::<Vec<_>>(),
        });
        itertag_core::io::write_json_atomic(out, &value)?;
    }
    Ok(())
}

/// The identifiers `identification-report` compares, named: each
/// `--identifier` file by its stem, each `--model` bundle's by its folder
/// (refused when the bundle is for another constellation than the
/// views', which come from `origin`).
fn report_identifiers(
    args: &IdentificationReportArgs,
    constellation: &Constellation,
    origin: &std::path::Path,
) -> Result<Vec<(String, itertag_identification::Identifier)>> {
    let mut identifiers = Vec::new();
    for path in &args.identifiers {
        let identifier = itertag_identification::Identifier::load(path, constellation)?;
        let name = path
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        identifiers.push((name, identifier));
    }
    for path in &args.models {
        let bundle = crate::bundle::load(path)?;
        bundle.check_constellation(constellation, "views'", origin, path)?;
        let name = path
            .file_name()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        identifiers.push((name, bundle.identifier));
    }
    Ok(identifiers)
}
