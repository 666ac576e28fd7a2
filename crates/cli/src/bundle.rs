//! Loading a `--model` bundle, with errors that say what to do from the
//! command line.

use std::path::Path;

use anyhow::Result;
use itertag_filtering::FilterError;
use itertag_identification::IdentificationError;
use itertag_pipeline::{ModelBundle, Pipeline, PipelineError};

/// Loads the model bundle given with `--model` (a folder from `itertag
/// train`). Parts of a bundle that belong to different constellations are
/// reported as the bundle's fault, with `itertag train` as the remedy; an
/// identifier or filter file given instead of a bundle is named as such.
pub(crate) fn load(path: &Path) -> Result<ModelBundle> {
    ModelBundle::load(path).map_err(|e| explain(path, e))
}

/// A pipeline of `bundle` at the operating point `max_false_alarms`
/// (`--max-false-alarms`; `None`: the bundle's own).
pub(crate) fn pipeline(bundle: ModelBundle, max_false_alarms: Option<f64>) -> Result<Pipeline> {
    let pipeline = Pipeline::new(bundle);
    match max_false_alarms {
        Some(t) => pipeline
            .with_max_false_alarms(t)
            .map_err(|e| anyhow::anyhow!("--max-false-alarms: {e}")),
        None => Ok(pipeline),
    }
}

/// `--max-false-alarms`: a number in (0, 1).
pub(crate) fn false_alarm_level(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v < 1.0 => Ok(v),
        _ => Err(format!(
            "expected a number in (0, 1), an expected number of false identifications per frame such as 1e-3 or 1e-6, got `{s}`"
        )),
    }
}

fn retrain(path: &Path) -> String {
    format!(
        "train the bundle again: `itertag train --dataset DIR --out {} --force`",
        path.display()
    )
}

/// The error of loading the bundle `path`, reworded where the library's
/// words would send a command-line user the wrong way.
pub(crate) fn explain(path: &Path, e: PipelineError) -> anyhow::Error {
    match &e {
        PipelineError::Identification(IdentificationError::WrongConstellation {
            model_name,
            config_name,
            ..
        }) => {
            let config = if model_name == config_name {
                format!("is `{config_name}` with other marks or another camera")
            } else {
                format!("is `{config_name}`")
            };
            anyhow::anyhow!(
                "{}: the bundle's parts do not belong together: its identifier.json was trained for constellation `{model_name}`, but its constellation.json {config}; {}",
                path.display(),
                retrain(path)
            )
        }
        PipelineError::Filter(FilterError::Model { message, .. })
            if message.starts_with("field `appearance`") =>
        {
            anyhow::anyhow!(
                "{}: the bundle's parts do not belong together: its filter.json does not fit its constellation.json ({message}); {}",
                path.display(),
                retrain(path)
            )
        }
        _ => match format_of(path).as_deref() {
            Some(itertag_identification::MODEL_FORMAT) => anyhow::anyhow!(
                "{}: an identifier (from `itertag train-identifier`), not a model bundle: --model is a bundle folder from `itertag train` in every command (identification-report takes an identifier file as --identifier)",
                path.display()
            ),
            Some(itertag_filtering::FILTER_FORMAT) => anyhow::anyhow!(
                "{}: a candidate filter (from `itertag train-filter`), not a model bundle: --model is a bundle folder from `itertag train` in every command (a filter file is given as --filter)",
                path.display()
            ),
            _ => e.into(),
        },
    }
}

/// The `format` field of a JSON file, when `path` is one.
fn format_of(path: &Path) -> Option<String> {
    if !path.is_file() {
        return None;
    }
    let text = std::fs::read_to_string(path).ok()?;
    let value: serde_json::Value = serde_json::from_str(&text).ok()?;
    value.get("format")?.as_str().map(str::to_string)
}
