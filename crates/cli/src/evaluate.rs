//! `itertag evaluate`: the paper's Tables II-V for a model on a dataset.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use itertag_core::Dataset;
use itertag_core::metrics::Judgement;
use itertag_eval::evaluate::{Evaluation, EvaluationOptions, evaluate};
use itertag_eval::occlusion::OcclusionTable;
use itertag_eval::{paper, plot};
use itertag_pipeline::{DetectOptions, Status};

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

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".into(), |v| format!("{:.1}%", 100.0 * v))
}

fn num(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".into(), |v| format!("{v:.2}"))
}

fn table3_md(use_case: &str, ours: &OcclusionTable, alone: &OcclusionTable) -> String {
    let mut s = String::from(
        "| case | paper | ours: verified pipeline | wrong | too few | ours: identifier alone | wrong | indistinguishable |\n|---|---|---|---|---|---|---|---|\n",
    );
    let mut row = |name: String,
                   p: Option<f64>,
                   a: &itertag_eval::occlusion::Cell,
                   b: &itertag_eval::occlusion::Cell| {
        s.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} | {} | {} of {} |\n",
            pct(p),
            pct(a.rate()),
            a.wrong,
            a.too_few,
            pct(b.rate()),
            b.wrong,
            a.indistinguishable,
            a.views
        ));
    };
    row(
        "all present".into(),
        paper::table2_identification(use_case),
        &ours.all_present,
        &alone.all_present,
    );
    for ((id, a), (_, b)) in ours.missing.iter().zip(&alone.missing) {
        row(format!("#{id} missing"), paper::table3(use_case, *id), a, b);
    }
    s
}

/// The evaluation's `report.md`: its header, Table II with the scoring
/// notes, Table III, Tables IV and V, and the timing.
fn markdown(e: &Evaluation, model: &str) -> String {
    let mut s = md_header(&e.report, model);
    s.push_str(&md_table2(&e.report));
    s.push_str(&md_table3(e));
    s.push_str(&md_tables45(e));
    s.push_str(&md_timing(&e.report));
    s
}

/// The title and what was evaluated on what.
fn md_header(r: &itertag_eval::report::Report, model: &str) -> String {
    let uc = r.use_case.as_str();
    format!(
        "# itertag evaluation: {uc}\n\nModel `{model}`, dataset `{}` ({}): {} images, {} in the test split, \
         detected at the operating point {:e} (the threshold on the false-alarm bound). \
         The paper's figures are from real images (synthetic for the bridging link); ours from the dataset named here.\n\n",
        r.dataset,
        r.seed.map_or_else(
            || "no seed recorded".to_string(),
            |s| format!("rendered from seed {s}")
        ),
        r.images,
        r.test_images,
        r.max_false_alarms
    )
}

/// Table II beside the paper's, the verification rows, and the notes on
/// scoring, unreadable images, the filter and identification.
fn md_table2(r: &itertag_eval::report::Report) -> String {
    let p2 = paper::table2(r.use_case.as_str());
    let pp = |i: usize| p2.map_or_else(|| "n/a".to_string(), |p| format!("{:.0}%", 100.0 * p[i]));
    let mut s = String::new();
    s.push_str("## Table II: robustness at consecutive pipeline stages\n\n| stage | measure | paper | ours |\n|---|---|---|---|\n");
    let rows = [
        (
            "Candidate generation",
            "detection rate",
            0,
            r.candidate_detection_rate,
        ),
        ("", "false candidate rate", 1, r.false_candidate_rate),
        (
            "Filtering",
            "true positive rate",
            2,
            r.filter_true_positive_rate,
        ),
        ("", "false positive rate", 3, r.filter_false_positive_rate),
        (
            "Identification",
            "true identification rate",
            4,
            r.identification_rate,
        ),
        (
            "Full pipeline",
            "detection rate",
            5,
            r.full_pipeline_detection_rate,
        ),
    ];
    for (stage, what, i, ours) in rows {
        s.push_str(&format!(
            "| {stage} | {what} | {} | {} |\n",
            pp(i),
            pct(ours)
        ));
    }
    s.push_str(&format!(
        "| After verification | marks reported right / marks detected | not reported | {} |\n| | marks reported wrong / marks reported | not reported | {} |\n",
        pct(r.verified_mark_true_positive_rate),
        pct(r.verified_mark_false_positive_rate)
    ));
    s.push_str(&format!(
        "| | wrong identification rate | not reported | {} |\n| | rejection rate (rejected or not found) | not reported | {} |\n| | detection rate over identifiable images | not reported | {} |\n\n",
        pct(r.wrong_identification_rate),
        pct(r.rejection_rate),
        pct(r.full_pipeline_detection_rate_identifiable)
    ));
    let list =
        |files: &[String]| -> Vec<String> { files.iter().map(|f| format!("`{f}`")).collect() };
    s.push_str(&format!(
        "Scoring (formats.md, Scoring): an image is identified right with at least 4 right markers and no wrong one; \
         a reported marker of a difficult mark, or of a hidden mark found where it truly is, is excused (neither counted nor penalised). \
         {} identified right, {} identified wrong, {} identified with too few right markers (in neither rate){}. \
         Reported markers: {} right, {} excused, {} wrong. {} of {} test images are identifiable (at least 4 visible, non-difficult marks).\n\n",
        r.identified_right,
        r.identified_wrong,
        r.identified_with_too_few_marks.len(),
        {
            let l = list(&r.identified_with_too_few_marks);
            if l.is_empty() { String::new() } else { format!(": {}", l.join(", ")) }
        },
        r.reported_markers.right,
        r.reported_markers.excused,
        r.reported_markers.wrong,
        r.identifiable_images,
        r.test_images
    ));
    let errors = list(&r.error_images);
    if !errors.is_empty() {
        s.push_str(&format!(
            "**{} test image(s) could not be read** (status `error`, counted in every denominator): {}.\n\n",
            errors.len(),
            errors.join(", ")
        ));
    }
    s.push_str(&format!(
        "Filter: kept candidates per frame median {}, 95th percentile {}; hypotheses verified per frame median {}, 95th percentile {}.\n\n",
        num(r.kept_per_frame.median),
        num(r.kept_per_frame.p95),
        num(r.hypotheses_per_frame.median),
        num(r.hypotheses_per_frame.p95)
    ));
    s.push_str(&format!(
        "Identification rate over {} test images with every mark visible, non-difficult, detected and kept. Centre error of right reported markers: mean {} px, max {} px; of the nearest candidate to each visible mark: mean {} px, max {} px.\n\n",
        r.identification_images,
        num(r.centre_error_px.mean),
        num(r.centre_error_px.max),
        num(r.candidate_centre_error_px.mean),
        num(r.candidate_centre_error_px.max)
    ));
    s
}

/// Table III (one mark missing), with the occlusion plot.
fn md_table3(e: &Evaluation) -> String {
    let r = &e.report;
    let uc = r.use_case.as_str();
    let mut s = String::new();
    s.push_str(&format!(
        "## Table III: true correspondence rate with one mark missing\n\nOver {} test images with every mark visible, non-difficult and matched by a candidate; every candidate within the match tolerance of mark k's label is removed, the rest identified and verified, and the answer judged by the image rule over the whole frame (an extra id on clutter fails). \
         A failure is indistinguishable when another assignment with a pose in the working range explains the remaining points within 1 px (computed from the geometry, for the failures only).\n\n",
        r.occlusion_views
    ));
    s.push_str(&table3_md(
        uc,
        &e.occlusion_pipeline,
        &e.occlusion_identifier,
    ));
    s.push_str("\n![per-mark occlusion rates](occlusion.png)\n\n");
    s
}

/// Tables IV and V (pose accuracy and precision) beside the paper's, with
/// the error plots.
fn md_tables45(e: &Evaluation) -> String {
    let r = &e.report;
    let uc = r.use_case.as_str();
    let mut s = String::new();
    let names = [
        "e_t (mm)",
        "e_x (mm)",
        "e_y (mm)",
        "e_z (mm)",
        "e_R (deg)",
        "e_a (deg)",
        "e_b (deg)",
        "e_c (deg)",
    ];
    let keys = ["e_t", "e_x", "e_y", "e_z", "e_R", "e_a", "e_b", "e_c"];
    let p45 = paper::tables45(uc);
    s.push_str(&format!(
        "## Tables IV and V: pose accuracy and precision\n\nAccuracy over {} right identifications with a known pose (Euler errors: absolute Euler angles of R_gt^T R_est, R = Rz(c) Ry(b) Rx(a)); precision (sample standard deviation, n - 1, of repeated estimates about their mean) over {} pose groups.\n\n\
         | error | paper acc. mean | paper acc. max | ours acc. mean | ours acc. max | paper prec. mean | paper prec. max | ours prec. mean | ours prec. max |\n|---|---|---|---|---|---|---|---|---|\n",
        e.accuracy.len(),
        r.pose_groups
    ));
    for (k, (name, key)) in names.iter().zip(keys).enumerate() {
        let pv = |j: usize| p45.map_or_else(|| "n/a".to_string(), |p| format!("{:.2}", p[k][j]));
        let none = itertag_eval::report::MeanMax::default();
        let a = r.pose.accuracy.get(key).unwrap_or(&none);
        let pr = r.pose.precision.get(key).unwrap_or(&none);
        s.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            pv(0),
            pv(1),
            num(a.mean),
            num(a.max),
            pv(2),
            pv(3),
            num(pr.mean),
            num(pr.max)
        ));
    }
    s.push_str("\n![translation error](pose_e_t.png)\n![rotation error](pose_e_R.png)\n\n");
    s
}

/// Per-image time.
fn md_timing(r: &itertag_eval::report::Report) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "## Timing\n\nPer image, decoding included: median {} ms, 95th percentile {} ms (linear interpolation; one thread per image, {} threads).\n",
        num(r.timing_ms.median_total),
        num(r.timing_ms.p95_total),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    ));
    s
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
    same_constellation(&dataset, &bundle, &args.model)?;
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
    std::fs::create_dir_all(tmp.join("examples"))
        .with_context(|| format!("{}: cannot create", tmp.display()))?;
    let c = &pipeline.bundle().constellation;
    draw_plots(&tmp, c, &e)?;
    let examples = write_examples(&tmp, &pipeline, &dataset, &e, args.examples);
    let mut md = markdown(&e, &args.model.display().to_string());
    md.push_str(&examples);
    itertag_core::io::write_atomic(&tmp.join("report.md"), md.as_bytes())?;
    itertag_core::io::write_json_atomic(&tmp.join("report.json"), &e.report.to_json())?;
    if let Some(path) = &args.detections {
        let mut text = String::new();
        for rec in &e.images {
            text.push_str(&rec.result.to_json_line());
            text.push('\n');
        }
        itertag_core::io::write_atomic(path, text.as_bytes())?;
    }
    itertag_core::outputs::publish_folder(&tmp, &args.out, FolderKind::Report, true)?;
    print_summary(c, &e, &args.out);
    fail_on_unreadable(&e)
}

/// Refuses a dataset whose constellation is not the model's, naming what
/// differs.
fn same_constellation(
    dataset: &Dataset,
    bundle: &itertag_pipeline::ModelBundle,
    model: &std::path::Path,
) -> Result<()> {
    if dataset.constellation.fingerprint() != bundle.constellation.fingerprint() {
        let (a, b) = (&dataset.constellation, &bundle.constellation);
        let differs: Vec<&str> = [
            (a.markers != b.markers, "markers"),
            (a.marker != b.marker, "marker"),
            (a.camera != b.camera, "camera"),
            (a.working_range != b.working_range, "working_range"),
        ]
        .iter()
        .filter(|(d, _)| *d)
        .map(|(_, f)| *f)
        .collect();
        anyhow::bail!(
            "{}: the dataset's constellation `{}` is not the model's (`{}` in {}): they differ in {}; evaluate with a model trained for it",
            dataset.labels_path().display(),
            a.name,
            b.name,
            model.display(),
            if differs.is_empty() {
                "their geometry".to_string()
            } else {
                differs.join(", ")
            }
        );
    }
    Ok(())
}

/// The report's plots: Table III's per-mark rates and the pose errors.
fn draw_plots(
    tmp: &std::path::Path,
    c: &itertag_core::Constellation,
    e: &Evaluation,
) -> Result<()> {
    let labels: Vec<String> = c.markers.iter().map(|m| format!("#{}", m.id)).collect();
    let ours: Vec<Option<f64>> = e
        .occlusion_pipeline
        .missing
        .iter()
        .map(|(_, cell)| cell.rate())
        .collect();
    let alone: Vec<Option<f64>> = e
        .occlusion_identifier
        .missing
        .iter()
        .map(|(_, cell)| cell.rate())
        .collect();
    let theirs: Vec<Option<f64>> = c
        .markers
        .iter()
        .map(|m| paper::table3(&c.name, m.id))
        .collect();
    let plots = [
        plot::bar_chart(
            &tmp.join("occlusion.png"),
            &format!("{}: true correspondence rate with mark k missing", c.name),
            &labels,
            &[
                ("ours: verified pipeline".into(), ours),
                ("ours: identifier alone".into(), alone),
                ("paper".into(), theirs),
            ],
        ),
        plot::histogram(
            &tmp.join("pose_e_t.png"),
            &format!("{}: translation error e_t", c.name),
            "mm",
            &e.accuracy.iter().map(|a| a.e_t).collect::<Vec<_>>(),
        ),
        plot::histogram(
            &tmp.join("pose_e_R.png"),
            &format!("{}: rotation error e_R", c.name),
            "deg",
            &e.accuracy.iter().map(|a| a.e_r).collect::<Vec<_>>(),
        ),
    ];
    for p in plots {
        p.map_err(|m| anyhow::anyhow!("cannot draw a plot: {m}"))?;
    }
    Ok(())
}

/// Annotated examples (up to `per_kind` wrong, rejected and identified
/// images) under `tmp/examples`, and the report's section listing them.
fn write_examples(
    tmp: &std::path::Path,
    pipeline: &itertag_pipeline::Pipeline,
    dataset: &Dataset,
    e: &Evaluation,
    per_kind: usize,
) -> String {
    // Examples: a few of each kind, every wrong one up to the limit.
    let mut examples = String::from("\n## Examples\n\n");
    for (kind, pick) in [
        (
            "wrong",
            &(|j: Judgement, _s: Status| j == Judgement::Wrong)
                as &dyn Fn(Judgement, Status) -> bool,
        ),
        ("rejected", &|j, s| {
            j == Judgement::NotIdentified && s != Status::Error
        }),
        ("identified", &|j, _| j == Judgement::Right),
    ] {
        for rec in e
            .images
            .iter()
            .filter(|r| pick(r.judgement, r.result.status))
            .take(per_kind)
        {
            let label = &dataset.images[rec.index];
            let name = format!(
                "{kind}_{}.png",
                std::path::Path::new(&label.file)
                    .file_stem()
                    .map_or_else(|| "image".into(), |s| s.to_string_lossy())
            );
            let (_, written) = itertag_eval::annotate::detect_file_annotated(
                pipeline,
                &dataset.image_path(label),
                &label.file,
                &tmp.join("examples").join(&name),
                &DetectOptions::default(),
            );
            if let Err(e) = written {
                eprintln!("warning: {e}");
            }
            examples.push_str(&format!(
                "- {kind}: `{}` ({}{}) ![](examples/{name})\n",
                label.file,
                rec.result.status.as_str(),
                rec.result
                    .reason
                    .as_ref()
                    .map_or_else(String::new, |r| format!(": {r}"))
            ));
        }
    }
    examples
}

/// The one-line summary on standard output.
fn print_summary(c: &itertag_core::Constellation, e: &Evaluation, out: &std::path::Path) {
    let r = &e.report;
    println!(
        "{}: full pipeline {} | wrong {} | rejected {} | identification {} | Table III min {} | e_t mean {} mm | median {} ms -> {}",
        c.name,
        pct(r.full_pipeline_detection_rate),
        pct(r.wrong_identification_rate),
        pct(r.rejection_rate),
        pct(r.identification_rate),
        pct(e
            .occlusion_pipeline
            .missing
            .iter()
            .filter_map(|(_, c)| c.rate())
            .reduce(f64::min)),
        num(r.pose.accuracy.get("e_t").and_then(|m| m.mean)),
        num(r.timing_ms.median_total),
        out.display()
    );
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
                crate::detect::failure_line(&r.file, r.error.as_deref())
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
