//! The model bundle: one folder holding everything detection needs.
//!
//! ```text
//! MODEL/
//!   model.json          {"format": "itertag-model/1", "constellation": "constellation.json",
//!                        "filter": "filter.json", "identifier": "identifier.json",
//!                        "candidates": {...CandidateParams}, "verification": {...VerifyParams}}
//!   constellation.json  the use case's config (itertag-constellation/1)
//!   filter.json         the candidate filter (itertag-filter/1)
//!   identifier.json     the identifier (itertag-identifier/1)
//! ```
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
use crate::verify::{VerifyParams, null_admissible_rate};

/// Format tag of a bundle's `model.json`.
pub const BUNDLE_FORMAT: &str = "itertag-model/1";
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
}

#[derive(Serialize, Deserialize)]
struct Index {
    format: String,
    constellation: String,
    filter: String,
    identifier: String,
    #[serde(default)]
    candidates: CandidateParams,
    #[serde(default)]
    verification: VerifyParams,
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
        match value.get("format").and_then(Value::as_str) {
            Some(BUNDLE_FORMAT) => {}
            other => {
                return Err(bad(format!(
                    "field `format`: expected \"{BUNDLE_FORMAT}\", found {}",
                    other.map_or("nothing".to_string(), |s| format!("\"{s}\""))
                )));
            }
        }
        // Bundles written before `candidates.nest_choice` existed had their
        // filters trained on the smallest region of each nest.
        let mut value = value;
        if let Some(index) = value.as_object_mut() {
            let c = index
                .entry("candidates")
                .or_insert_with(|| Value::Object(Default::default()));
            if let Some(c) = c.as_object_mut() {
                c.entry("nest_choice")
                    .or_insert_with(|| Value::from("smallest"));
            }
        }
        let index: Index = serde_json::from_value(value)
            .map_err(|e| bad(format!("not a model bundle index: {e}")))?;
        let constellation = Constellation::load(dir.join(&index.constellation))?;
        let filter_path = dir.join(&index.filter);
        let filter = FilterModel::load(&filter_path)?;
        filter.check_appearance(constellation.marker.appearance, &filter_path)?;
        let identifier = Identifier::load(dir.join(&index.identifier), &constellation)?;
        index
            .verification
            .check()
            .map_err(|m| bad(format!("field `verification.{m}")))?;
        let mut verification = index.verification;
        if verification.null_admissible_rate.is_some() && !verification.null_part_sized {
            // Written before `f` was measured on part-sized clutter: the
            // stored one understates chance (module docs of `verify`).
            verification.null_admissible_rate =
                Some(null_admissible_rate(&constellation, NULL_TRIALS, 1));
            verification.null_part_sized = true;
        }
        Ok(ModelBundle {
            constellation,
            candidates: index.candidates,
            filter,
            identifier,
            verification,
        })
    }

    /// Writes the bundle as a folder at `dir` (replacing an existing bundle
    /// there only when `force`), atomically: all files go into a hidden
    /// sibling folder that is renamed into place at the end.
    pub fn save(&self, dir: impl AsRef<Path>, force: bool) -> Result<()> {
        let dir = dir.as_ref();
        if dir.exists() && !force {
            return Err(PipelineError::BadBundle {
                path: dir.to_path_buf(),
                message: "exists already; pass --force to replace it".into(),
            });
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
            };
            let value = serde_json::to_value(&index).unwrap_or(Value::Null);
            itertag_core::io::write_json_atomic(&tmp.join(INDEX_FILE), &value)?;
            Ok(())
        })();
        if let Err(e) = written {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
        if dir.exists() {
            std::fs::remove_dir_all(dir).map_err(io(dir, "cannot replace"))?;
        }
        std::fs::rename(&tmp, dir).map_err(io(dir, "cannot move into place"))?;
        Ok(())
    }
}
