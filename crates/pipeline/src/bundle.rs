//! The model bundle: one folder holding everything detection needs.
//!
//! ```text
//! MODEL/
//!   model.json          {"format": "itertag-model/2", "constellation": "constellation.json",
//!                        "filter": "filter.json", "identifier": "identifier.json",
//!                        "candidates": {...CandidateParams},
//!                        "verification": {"search": {...SearchBudget}, "gates": {...AcceptanceGates}},
//!                        "camera_file": "calib/cam0.yaml"   (only when trained with --camera),
//!                        "augment": {"copies": 2, "draws": {...Augmentation}}   (only with --augment)}
//!   constellation.json  the use case's config (itertag-constellation/1)
//!   filter.json         the candidate filter (itertag-filter/1)
//!   identifier.json     the identifier (itertag-identifier/1)
//! ```
//!
//! **Formats.** `itertag train` writes `itertag-model/2`, every setting
//! spelled out (a missing or unknown field is an error). Bundles of the
//! earlier `itertag-model/1` (flat `verification` settings, fields added
//! over time optional) are read by that format's own reader, which says
//! what it assumed for what such a bundle lacks:
//! - no `candidates.nest_choice`: `smallest` (its filter was trained on
//!   the smallest region of each nest);
//! - no `verification.shape_evidence`: off; no `null_part_sized` (its `f`
//!   was measured on points spread over the whole image, understating
//!   chance): `f` is measured again on part-sized clutter.
//!
//! [`ModelBundle::format`] tells which format a bundle was read from.
//!
//! `camera_file` (optional; absent unless the bundle was trained with
//! `itertag train --camera`) records the calibration file whose camera
//! replaced the dataset config's; the camera itself is in
//! `constellation.json`, the only place it is read from. `augment`
//! (optional likewise) records the camera-chain copies the filter was
//! trained on ([`crate::train::Augment`]).
//!
//! Loading checks every part against the others: the filter must be for
//! the config's mark appearance and the identifier for the config's exact
//! geometry (fingerprint). A bundle is written into a hidden sibling folder
//! and renamed into place when complete, so a half-written bundle never
//! looks like a model.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use itertag_candidates::CandidateParams;
use itertag_core::Constellation;
use itertag_filtering::FilterModel;
use itertag_identification::Identifier;

use crate::error::{PipelineError, Result};
use crate::legacy;
use crate::train::Augment;
use crate::verify::{VerifyParams, null_admissible_rate};

/// Format tag of the `model.json` that [`ModelBundle::save`] writes.
pub const BUNDLE_FORMAT: &str = "itertag-model/2";

/// Format tag of the earlier bundles, still read (see the module docs).
pub const BUNDLE_FORMAT_V1: &str = "itertag-model/1";
/// Name of the index file inside a bundle folder.
pub const INDEX_FILE: &str = "model.json";

/// Random hypotheses `itertag train` draws to measure `f` of the acceptance
/// test ([`null_admissible_rate`]), seed 1 unless told.
pub const NULL_TRIALS: usize = 20_000;

/// Everything the pipeline needs for one use case.
#[derive(Debug)]
pub struct ModelBundle {
    /// The constellation config.
    pub constellation: Constellation,
    /// Candidate detection settings.
    pub candidates: CandidateParams,
    /// The candidate filter.
    pub filter: FilterModel,
    /// The mark identifier.
    pub identifier: Identifier,
    /// Verification settings.
    pub verification: VerifyParams,
    /// The format the bundle was read from ([`BUNDLE_FORMAT`] for a bundle
    /// built in memory).
    pub format: &'static str,
    /// What the reader of an earlier format assumed for settings such a
    /// bundle lacks (empty for the current format).
    pub assumed: Vec<String>,
    /// The camera calibration file the bundle was trained with (the path
    /// as given to `itertag train --camera`), for the record; `None` when
    /// the camera is the dataset config's. The camera is
    /// `constellation.camera` either way.
    pub camera_file: Option<String>,
    /// The camera-chain augmentation the filter was trained with
    /// (`itertag train --augment`), for the record; `None` without.
    pub augment: Option<Augment>,
}

/// `model.json` of an `itertag-model/2` bundle: every field required.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Index {
    format: String,
    constellation: String,
    filter: String,
    identifier: String,
    candidates: CandidateParams,
    verification: VerifyParams,
    /// Written only when set, so bundles trained without a calibration
    /// file stay byte for byte as before.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    camera_file: Option<String>,
    /// Written only when set, as `camera_file`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    augment: Option<Augment>,
}

/// `model.json` of an `itertag-model/1` bundle, as that format defined it.
#[derive(Deserialize)]
struct IndexV1 {
    constellation: String,
    filter: String,
    identifier: String,
    #[serde(default)]
    candidates: Option<Value>,
    #[serde(default)]
    verification: Option<Value>,
}

/// The parts of a bundle index, whatever its format.
struct Parts {
    constellation: String,
    filter: String,
    identifier: String,
    candidates: CandidateParams,
    verification: VerifyParams,
    /// `null_admissible_rate` must be measured again on part-sized clutter.
    remeasure_f: bool,
    format: &'static str,
    assumed: Vec<String>,
    camera_file: Option<String>,
    augment: Option<Augment>,
}

/// Reads the `candidates` of an index and checks every setting's range
/// (`field `candidates.mser_delta`: expected ...`).
fn checked_candidates(value: Value) -> std::result::Result<CandidateParams, String> {
    let params = CandidateParams::deserialize_unchecked(value)
        .map_err(|e| format!("field `candidates`: {e}"))?;
    params.check().map_err(|f| {
        format!(
            "field `candidates.{}`: expected {}, found {}",
            f.field, f.expected, f.found
        )
    })?;
    Ok(params)
}

/// Reads an `itertag-model/1` index (see the module docs).
fn read_v1(value: Value) -> std::result::Result<Parts, String> {
    let index: IndexV1 =
        serde_json::from_value(value).map_err(|e| format!("not a model bundle index: {e}"))?;
    let mut assumed = Vec::new();
    let mut candidates = match index.candidates {
        Some(Value::Object(c)) => c,
        Some(_) => return Err("field `candidates`: expected an object".into()),
        None => Default::default(),
    };
    if !candidates.contains_key("nest_choice") {
        candidates.insert("nest_choice".into(), Value::from("smallest"));
        assumed.push("candidates.nest_choice = \"smallest\"".into());
    }
    let candidates = checked_candidates(Value::Object(candidates))?;
    let v1 = legacy::read_verification(index.verification.as_ref())?;
    let remeasure_f = v1.params.gates.null_admissible_rate.is_some() && !v1.null_part_sized;
    if remeasure_f {
        assumed.push("verification f measured again on part-sized clutter".into());
    }
    if !v1.params.gates.shape_evidence && !v1.shape_evidence_given {
        assumed.push("verification.shape_evidence off".into());
    }
    Ok(Parts {
        constellation: index.constellation,
        filter: index.filter,
        identifier: index.identifier,
        candidates,
        verification: v1.params,
        remeasure_f,
        format: BUNDLE_FORMAT_V1,
        assumed,
        camera_file: None,
        augment: None,
    })
}

/// Reads an `itertag-model/2` index. Every candidate setting must be
/// there, and no other (`CandidateParams` itself fills in defaults).
fn read_v2(value: Value) -> std::result::Result<Parts, String> {
    let expected = serde_json::to_value(CandidateParams::default()).unwrap_or(Value::Null);
    if let (Some(given), Some(expected)) = (
        value.get("candidates").and_then(Value::as_object),
        expected.as_object(),
    ) {
        if let Some(k) = expected.keys().find(|k| !given.contains_key(*k)) {
            return Err(format!(
                "field `candidates.{k}`: missing (every setting is required in {BUNDLE_FORMAT})"
            ));
        }
        if let Some(k) = given.keys().find(|k| !expected.contains_key(*k)) {
            return Err(format!("field `candidates.{k}`: unknown"));
        }
    }
    if let Some(candidates) = value.get("candidates") {
        checked_candidates(candidates.clone())?;
    }
    let index: Index =
        serde_json::from_value(value).map_err(|e| format!("not a model bundle index: {e}"))?;
    Ok(Parts {
        constellation: index.constellation,
        filter: index.filter,
        identifier: index.identifier,
        candidates: index.candidates,
        verification: index.verification,
        remeasure_f: false,
        format: BUNDLE_FORMAT,
        assumed: Vec::new(),
        camera_file: index.camera_file,
        augment: index.augment,
    })
}

fn io(path: &Path, action: &'static str) -> impl FnOnce(std::io::Error) -> PipelineError {
    let path = path.to_path_buf();
    move |source| PipelineError::Io {
        path,
        action,
        source,
    }
}

impl ModelBundle {
    /// Refuses images of another constellation than the model's: `Ok` when
    /// `c` has the model's geometry, else an error naming `source` (where
    /// `c` came from; `what` says whose it is, e.g. "dataset's"), the model
    /// folder and the fields that differ. Every consumer of a model and a
    /// dataset (evaluate, identification reports, the label tool) checks
    /// with this.
    pub fn check_constellation(
        &self,
        c: &Constellation,
        what: &'static str,
        source: &Path,
        model: &Path,
    ) -> Result<()> {
        match c.geometry_difference(&self.constellation) {
            None => Ok(()),
            Some(differs) => Err(PipelineError::OtherConstellation(format!(
                "{}: the {what} constellation `{}` is not the model's (`{}` in {}): they differ in {differs}; use a model trained for it",
                source.display(),
                c.name,
                self.constellation.name,
                model.display()
            ))),
        }
    }

    /// Loads a bundle folder (or its `model.json`).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let index_path = if path.is_dir() {
            path.join(INDEX_FILE)
        } else {
            path.to_path_buf()
        };
        let dir = index_path
            .parent()
            .map_or_else(PathBuf::new, Path::to_path_buf);
        let text =
            std::fs::read_to_string(&index_path).map_err(io(&index_path, "cannot read model"))?;
        let bad = |message: String| PipelineError::BadBundle {
            path: index_path.clone(),
            message,
        };
        let value: Value =
            serde_json::from_str(&text).map_err(|e| bad(format!("not valid JSON: {e}")))?;
        let parts = match value.get("format").and_then(Value::as_str) {
            Some(BUNDLE_FORMAT) => read_v2(value),
            Some(BUNDLE_FORMAT_V1) => read_v1(value),
            other => {
                return Err(bad(format!(
                    "field `format`: expected \"{BUNDLE_FORMAT}\" (or the earlier \"{BUNDLE_FORMAT_V1}\"), found {}",
                    other.map_or("nothing".to_string(), |s| format!("\"{s}\""))
                )));
            }
        }
        .map_err(bad)?;
        let constellation = Constellation::load(dir.join(&parts.constellation))?;
        let filter_path = dir.join(&parts.filter);
        let filter = FilterModel::load(&filter_path)?;
        filter.check_appearance(constellation.marker.appearance, &filter_path)?;
        let identifier = Identifier::load(dir.join(&parts.identifier), &constellation)?;
        parts
            .verification
            .check()
            .map_err(|m| bad(format!("field `verification.{m}")))?;
        let mut verification = parts.verification;
        if parts.remeasure_f {
            verification.gates.null_admissible_rate =
                Some(null_admissible_rate(&constellation, NULL_TRIALS, 1));
        }
        Ok(ModelBundle {
            constellation,
            candidates: parts.candidates,
            filter,
            identifier,
            verification,
            format: parts.format,
            assumed: parts.assumed,
            camera_file: parts.camera_file,
            augment: parts.augment,
        })
    }

    /// Writes the bundle as a folder at `dir`, atomically: all files go
    /// into a hidden sibling folder that is moved into place at the end.
    /// An empty folder or none is taken; an earlier bundle (a folder with
    /// model.json) is replaced only when `force`; a folder of other files
    /// never, even one that appeared while the bundle was written (see
    /// [`itertag_core::outputs::publish_folder`]).
    pub fn save(&self, dir: impl AsRef<Path>, force: bool) -> Result<()> {
        use itertag_core::outputs::FolderKind;
        let dir = dir.as_ref();
        if dir.is_dir() && std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_some()) {
            let rule = if !FolderKind::Bundle.holds(dir) {
                "is a folder of other files (no model.json), not an earlier bundle; it is never replaced: choose a new or empty folder"
            } else if !force {
                "holds an earlier bundle; pass --force to replace it"
            } else {
                ""
            };
            if !rule.is_empty() {
                return Err(PipelineError::BadBundle {
                    path: dir.to_path_buf(),
                    message: rule.into(),
                });
            }
        }
        let tmp = itertag_core::io::temporary_sibling(dir);
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io(&tmp, "cannot remove stale folder"))?;
        }
        std::fs::create_dir_all(&tmp).map_err(io(&tmp, "cannot create folder"))?;
        let written = (|| -> Result<()> {
            itertag_core::io::write_json_atomic(
                &tmp.join("constellation.json"),
                &self.constellation.to_json_value(),
            )?;
            self.filter.save(&tmp.join("filter.json"))?;
            self.identifier.save(tmp.join("identifier.json"))?;
            let index = Index {
                format: BUNDLE_FORMAT.into(),
                constellation: "constellation.json".into(),
                filter: "filter.json".into(),
                identifier: "identifier.json".into(),
                candidates: self.candidates,
                verification: self.verification.clone(),
                camera_file: self.camera_file.clone(),
                augment: self.augment.clone(),
            };
            let value = serde_json::to_value(&index).unwrap_or(Value::Null);
            itertag_core::io::write_json_atomic(&tmp.join(INDEX_FILE), &value)?;
            Ok(())
        })();
        if let Err(e) = written {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
        itertag_core::outputs::publish_folder(&tmp, dir, FolderKind::Bundle, force)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An index whose candidate settings are the defaults with `field` set to `value`.
    fn index_with(format: &str, field: &str, value: Value) -> Value {
        let mut candidates = serde_json::to_value(CandidateParams::default()).expect("json");
        candidates[field] = value;
        serde_json::json!({
            "format": format,
            "constellation": "constellation.json",
            "filter": "filter.json",
            "identifier": "identifier.json",
            "candidates": candidates,
        })
    }

    #[test]
    fn candidate_settings_out_of_range_are_refused_naming_the_field_and_range() {
        for (field, value, expected) in [
            (
                "mser_delta",
                serde_json::json!(-2),
                "field `candidates.mser_delta`: expected a whole number of grey levels from 1 to 255, found -2",
            ),
            (
                "mser_bands",
                serde_json::json!(0),
                "field `candidates.mser_bands`: expected a whole number of bands from 1 to 256, found 0",
            ),
            (
                "max_area_factor",
                serde_json::json!(-1.0),
                "field `candidates.max_area_factor`: expected a number greater than 0 (a multiple of the largest mark's area), found -1",
            ),
        ] {
            for (format, read) in [
                (
                    BUNDLE_FORMAT,
                    read_v2 as fn(Value) -> std::result::Result<Parts, String>,
                ),
                (BUNDLE_FORMAT_V1, read_v1),
            ] {
                let e = read(index_with(format, field, value.clone()))
                    .err()
                    .unwrap_or_else(|| panic!("{format}: {field} accepted"));
                assert_eq!(e, expected, "{format}");
            }
        }
        // A setting of the wrong type is still named.
        let e = read_v1(index_with(
            BUNDLE_FORMAT_V1,
            "mser_bands",
            serde_json::json!("two"),
        ))
        .err()
        .expect("refused");
        assert!(e.starts_with("field `candidates`: "), "{e}");
    }
}
