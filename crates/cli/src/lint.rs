//! `itertag lint`.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use itertag_core::Constellation;
use itertag_pose::verdict::{margin_table, verdict};

use crate::progress::bar;

/// Check a constellation layout: which missing marks leave it ambiguous, and its symmetries.
///
/// Finds every rotation of the part that maps its marks (positions and
/// normals) onto each other: where the working range admits the twin pose,
/// those ids cannot be known from any image, and lint exits 1 (`itertag
/// train` refuses the layout). Then samples poses over the config's working range and, with all marks seen
/// and with each single mark and each pair missing (while 4 remain),
/// searches every other assignment of ids for a physical pose that puts the
/// marks on the same image points (P3P on the widest triple against every
/// ordered marker triple, then Levenberg-Marquardt on all points). The
/// margin of a view is the largest reprojection distance of the best such
/// alternative; a view is ambiguous when it is below `--ambiguity-tolerance`. Prints
/// a table and a verdict; exits 0 unless the config cannot be read or the
/// layout is symmetric within its working range.
///
/// Exits 1, before any search, when no pose drawn from the working range
/// sees every mark (the message says how many were drawn and how many saw
/// at least 4 marks), and when the layout is too large to lint in
/// reasonable time (more than 100 marks, or more than 60 million P3P
/// solves: it says how many views would fit). Exits 2 for a bad flag value.
/// Shows progress on a terminal.
#[derive(Args)]
#[command(
    after_help = "Example:\n  itertag lint --config configs/knuckle.json\n\nRun it on a new part's config before rendering or labelling anything."
)]
pub(crate) struct LintArgs {
    /// Constellation config to check (as every other command takes it).
    #[arg(
        long = "config",
        value_name = "FILE",
        required_unless_present = "config_positional",
        conflicts_with = "config_positional"
    )]
    config_flag: Option<PathBuf>,
    /// The config, given without `--config` (the older form).
    #[arg(value_name = "FILE", hide = true)]
    config_positional: Option<PathBuf>,
    /// Poses to sample (only those seeing every mark count; up to 50 times
    /// as many are drawn to find them), 1 to 10000.
    #[arg(long, default_value_t = 100, allow_hyphen_values = true, value_parser = lint_views)]
    views: usize,
    /// Margin below which a view is ambiguous, pixels (as in
    /// identification-report), a finite number in (0, 10].
    #[arg(
        long,
        default_value_t = 1.0,
        alias = "tolerance",
        value_name = "PX",
        allow_hyphen_values = true,
        value_parser = lint_tolerance_px
    )]
    ambiguity_tolerance: f64,
    /// Seed of the sampled poses (a whole number, 0 or more).
    #[arg(long, default_value_t = 1, allow_hyphen_values = true, value_parser = lint_seed)]
    seed: u64,
    /// Count alternatives with any physical pose, not only poses within the
    /// working range (widened by its slack).
    #[arg(long)]
    any_pose: bool,
    /// Print the report as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// The most views `lint --views` takes (each is searched in full).
const MAX_LINT_VIEWS: usize = 10_000;

/// The largest `lint --ambiguity-tolerance`, pixels: the margin is held
/// against detection noise (a pixel or two), and every alternative within
/// 8 times the tolerance is refined, so a lax one only costs time.
const MAX_LINT_TOLERANCE_PX: f64 = 10.0;

/// `lint --views`: a whole number from 1 to [`MAX_LINT_VIEWS`].
fn lint_views(s: &str) -> std::result::Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(v) if (1..=MAX_LINT_VIEWS).contains(&v) => Ok(v),
        _ => Err(format!(
            "expected a whole number of views from 1 to {MAX_LINT_VIEWS}, got `{s}` (lint needs at least one view to check)"
        )),
    }
}

/// `lint --ambiguity-tolerance`: a finite number of pixels in (0, [`MAX_LINT_TOLERANCE_PX`]].
fn lint_tolerance_px(s: &str) -> std::result::Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= MAX_LINT_TOLERANCE_PX => Ok(v),
        _ => Err(format!(
            "expected a finite positive number of pixels, at most {MAX_LINT_TOLERANCE_PX:.0} (detection noise is a pixel or two), got `{s}`"
        )),
    }
}

/// `lint --seed`: a whole number from 0 to 2^64 - 1.
fn lint_seed(s: &str) -> std::result::Result<u64, String> {
    s.trim()
        .parse::<u64>()
        .map_err(|_| format!("expected a whole number from 0 to {}, got `{s}`", u64::MAX))
}

pub(crate) fn run_lint(args: &LintArgs) -> Result<()> {
    let config = args
        .config_flag
        .as_ref()
        .or(args.config_positional.as_ref())
        .ok_or_else(|| anyhow::anyhow!("lint: --config CONFIG.json is required"))?;
    let c = Constellation::load(config)?;
    let options = itertag_pose::ambiguity::LintOptions {
        views: args.views,
        tolerance_px: args.ambiguity_tolerance,
        within_working_range: !args.any_pose,
        seed: args.seed,
    };
    let plan = itertag_pose::ambiguity::LintPlan::new(&c, &options)
        .map_err(|e| anyhow::anyhow!("{}: constellation `{}`: {e}", config.display(), c.name))?;
    let progress = bar(plan.searches(), "lint: searching other id assignments");
    let report = plan.run(&|| progress.inc(1));
    progress.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "{}: {} marks; {} sampled views seeing every mark; a view is ambiguous when another id assignment, with a pose {}, explains its points within {} px.\n",
        c.name,
        c.markers.len(),
        report.sampled_views,
        if args.any_pose {
            "anywhere in front of the camera"
        } else {
            "within the working range (widened by its slack)"
        },
        args.ambiguity_tolerance
    );
    print!("{}", margin_table(&report));
    println!("\nverdict:");
    for line in verdict(&report) {
        println!("- {line}");
    }
    if report.symmetries.iter().any(|s| s.admitted_fraction > 0.0) {
        anyhow::bail!(
            "{}: the layout is symmetric within its working range (see the ERROR above); `itertag train` refuses it",
            config.display()
        );
    }
    Ok(())
}
