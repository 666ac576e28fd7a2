//! An evaluation's report folder: `report.md`, `report.json`, the plots
//! and the annotated examples.

use std::path::Path;

use itertag_core::metrics::Judgement;
use itertag_core::{Constellation, Dataset};
use itertag_pipeline::{DetectOptions, Pipeline, Status};

use crate::error::EvalError;
use crate::evaluate::Evaluation;
use crate::{markdown, paper, plot};

/// What [`write_report_folder`] reports beside the files it wrote.
#[derive(Debug, Default)]
pub struct Written {
    /// Annotated examples that could not be drawn (each names its file).
    pub warnings: Vec<String>,
}

/// Writes the report of `e` into the folder `dir` (created when missing):
/// `report.md` (the tables, naming the model as `model`), `report.json`,
/// the plots `occlusion.png`, `pose_e_t.png` and `pose_e_R.png`, and up to
/// `examples_per_kind` annotated examples of each kind under `examples/`.
/// The caller builds `dir` beside the final folder and publishes it when
/// this returns.
pub fn write_report_folder(
    dir: &Path,
    pipeline: &Pipeline,
    dataset: &Dataset,
    e: &Evaluation,
    model: &str,
    examples_per_kind: usize,
) -> Result<Written, EvalError> {
    let examples_dir = dir.join("examples");
    std::fs::create_dir_all(&examples_dir).map_err(|source| EvalError::CreateFolder {
        path: examples_dir.clone(),
        source,
    })?;
    draw_plots(dir, &pipeline.bundle().constellation, e)?;
    let mut written = Written::default();
    let examples = write_examples(
        dir,
        pipeline,
        dataset,
        e,
        examples_per_kind,
        &mut written.warnings,
    );
    let mut md = markdown::report_markdown(e, model);
    md.push_str(&examples);
    itertag_core::io::write_atomic(&dir.join("report.md"), md.as_bytes())?;
    itertag_core::io::write_json_atomic(&dir.join("report.json"), &e.report.to_json())?;
    Ok(written)
}

/// A Table III table's rate with each mark missing, in mark order.
fn missing_rates(t: &crate::occlusion::OcclusionTable) -> Vec<Option<f64>> {
    t.missing.iter().map(|(_, cell)| cell.rate()).collect()
}

/// The report's plots: Table III's per-mark rates and the pose errors.
fn draw_plots(tmp: &Path, c: &Constellation, e: &Evaluation) -> Result<(), EvalError> {
    let labels: Vec<String> = c.markers.iter().map(|m| format!("#{}", m.id)).collect();
    let ours = missing_rates(&e.occlusion_pipeline);
    let alone = missing_rates(&e.occlusion_identifier);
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
        p.map_err(EvalError::Plot)?;
    }
    Ok(())
}

/// Annotated examples (up to `per_kind` wrong, rejected and identified
/// images) under `tmp/examples`, and the report's section listing them;
/// an example that could not be drawn is named in `warnings`.
fn write_examples(
    tmp: &Path,
    pipeline: &Pipeline,
    dataset: &Dataset,
    e: &Evaluation,
    per_kind: usize,
    warnings: &mut Vec<String>,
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
            let (_, written) = crate::annotate::detect_file_annotated(
                pipeline,
                &dataset.image_path(label),
                &label.file,
                &tmp.join("examples").join(&name),
                &DetectOptions::default(),
            );
            if let Err(e) = written {
                warnings.push(e);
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
