//! `report.md`: an evaluation as Markdown, the paper's tables beside
//! ours, and the one-line summary.

use crate::evaluate::Evaluation;
use crate::occlusion::OcclusionTable;
use crate::paper;

/// A rate as a percentage with one decimal, `n/a` when undefined.
pub fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".into(), |v| format!("{:.1}%", 100.0 * v))
}

/// A figure with two decimals, `n/a` when undefined.
pub fn num(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".into(), |v| format!("{v:.2}"))
}

fn table3_md(use_case: &str, ours: &OcclusionTable, alone: &OcclusionTable) -> String {
    let mut s = String::from(
        "| case | paper | ours: verified pipeline | wrong | too few | ours: identifier alone | wrong | indistinguishable |\n|---|---|---|---|---|---|---|---|\n",
    );
    let mut row =
        |name: String, p: Option<f64>, a: &crate::occlusion::Cell, b: &crate::occlusion::Cell| {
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

/// The evaluation's `report.md` without its examples section: its header
/// (`model` is how the model is named there), Table II with the scoring
/// notes, Table III, Tables IV and V, and the timing.
pub fn report_markdown(e: &Evaluation, model: &str) -> String {
    let mut s = md_header(&e.report, model);
    s.push_str(&md_table2(&e.report));
    s.push_str(&md_table3(e));
    s.push_str(&md_tables45(e));
    s.push_str(&md_timing(&e.report));
    s
}

/// The title and what was evaluated on what.
fn md_header(r: &crate::report::Report, model: &str) -> String {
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
fn md_table2(r: &crate::report::Report) -> String {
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
        let none = crate::report::MeanMax::default();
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
fn md_timing(r: &crate::report::Report) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "## Timing\n\nPer image, decoding included: median {} ms, 95th percentile {} ms (linear interpolation; one thread per image, {} threads).\n",
        num(r.timing_ms.median_total),
        num(r.timing_ms.p95_total),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    ));
    s
}

/// Table III of several identifiers on the same views (`itertag
/// identification-report`), Markdown: rows all-present and each mark
/// missing; per model (`tables`: its label and table) the rate, the rate
/// over distinguishable views and the wrong answers, the paper's value
/// beside; `source` says what the `views` views are.
pub fn table3_comparison(
    use_case: &str,
    source: &str,
    tables: &[(String, crate::occlusion::OcclusionTable)],
    views: usize,
) -> String {
    let mut s = format!(
        "## Table III — {use_case}: true correspondence rate with one mark missing\n\n\
         Ours: {source} ({views} views). Paper: real images (synthetic for the bridging link).\n\
         `dist.` = rate over the views that are not geometrically indistinguishable; `indist.` = failures (of the first model) that are geometrically indistinguishable.\n\n"
    );
    s.push_str("| case | paper |");
    for (label, _) in tables {
        s.push_str(&format!(" {label} | dist. | wrong |"));
    }
    s.push_str(" indist. |\n|---|---|");
    for _ in tables {
        s.push_str("---|---|---|");
    }
    s.push_str("---|\n");
    let Some((_, first)) = tables.first() else {
        return s;
    };
    let mut row =
        |name: String,
         paper: Option<f64>,
         pick: &dyn Fn(&crate::occlusion::OcclusionTable) -> crate::occlusion::Cell| {
            s.push_str(&format!("| {name} | {} |", pct(paper)));
            for (_, t) in tables {
                let c = pick(t);
                s.push_str(&format!(
                    " {} | {} | {} |",
                    pct(c.rate()),
                    pct(c.rate_distinguishable()),
                    c.wrong
                ));
            }
            let c = pick(first);
            s.push_str(&format!(" {} of {} |\n", c.indistinguishable, c.views));
        };
    row(
        "all present".into(),
        paper::table2_identification(use_case),
        &|t| t.all_present,
    );
    for (k, (id, _)) in first.missing.iter().enumerate() {
        row(
            format!("#{id} missing"),
            paper::table3(use_case, *id),
            &move |t| t.missing[k].1,
        );
    }
    s
}

/// The one-line summary `itertag evaluate` prints: the main rates, the
/// worst Table III case, the mean translation error and the median time,
/// and where the report is (`out`).
pub fn summary_line(
    c: &itertag_core::Constellation,
    e: &Evaluation,
    out: &std::path::Path,
) -> String {
    let r = &e.report;
    format!(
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
    )
}
