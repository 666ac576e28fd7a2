//! `itertag-filtering`: the second stage. Says which candidates are marks.
//!
//! Input: [`Candidate`]s (with their features) from the candidate stage.
//! Output: [`ScoredCandidate`]s with a probability and a kept/rejected
//! verdict. Method (paper section III-B): a random forest on region
//! features, trained from labelled images; ours returns a real probability
//! (the mean of the trees' leaf probabilities, see [`forest`]) so that later
//! stages can recover a mark the filter doubted.
//!
//! Threshold: chosen on the training data's out-of-bag probabilities (each
//! training candidate scored only by trees that did not see it, so the
//! estimate is honest; with [`FilterModel::train_grouped`], as `itertag
//! train` does, only by trees that saw nothing of its image, since the
//! marks of one image look alike): a quarter ([`THRESHOLD_MARGIN`]) of the
//! highest threshold that still keeps [`TARGET_RECALL`] of the training
//! marks. The model records the
//! out-of-bag true and false positive rates at that threshold.
//!
//! Not here: finding candidates, reading images.

mod error;
pub mod forest;

use std::path::Path;

pub use error::{FilterError, Result};
pub use forest::ForestParams;
use forest::RandomForest;
use itertag_core::{Appearance, Candidate, FeatureSet, ScoredCandidate};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The `format` string of a filter model file.
pub const FILTER_FORMAT: &str = "itertag-filter/1";

/// Share of training marks the threshold must keep (out of bag). The
/// filter is judged by its recall on unseen images (per-candidate true
/// positive rate >= 99.5%): keeping 99.5% out of bag left 99.1-99.3% on
/// the bridging-link and pipe-flange test splits of development seed 1;
/// 99.8% (with 80 training images: all but at most one training mark)
/// gives 99.7-100% there, at 1.1-1.6x the kept candidates per frame.
pub const TARGET_RECALL: f64 = 0.998;

/// The threshold is this share of the lowest out-of-bag score that keeps
/// [`TARGET_RECALL`]. With a few hundred training marks that score is the
/// lowest mark's, and the lowest of a few hundred overstates the low tail
/// of marks on new images; out of bag it is also a vote of about a third
/// of the trees, so it moves in steps of several hundredths (1/22 where 22
/// trees scored the mark). On development seed 2 the knuckle's threshold
/// fell on one such step (0.045): test marks at 0.033 were dropped, and at
/// half of it (0.023) marks on its bevel at 0.017 still were (2 frames of
/// 320 lost); a quarter (0.011) loses none there, and the real video's
/// development half keeps all 218 frames (217 at half).
pub const THRESHOLD_MARGIN: f64 = 0.25;

/// Fewest marks and non-marks training accepts.
pub const MIN_SAMPLES_PER_CLASS: usize = 5;

/// Anything that turns a feature vector into a probability of "mark".
pub trait Classifier {
    /// Probabilities for each row.
    fn probabilities(&self, rows: &[Vec<f64>]) -> Result<Vec<f64>>;
}

impl Classifier for RandomForest {
    fn probabilities(&self, rows: &[Vec<f64>]) -> Result<Vec<f64>> {
        RandomForest::probabilities(self, rows)
    }
}

/// Training statistics stored with the model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainingSummary {
    /// Marker candidates used.
    pub positives: usize,
    /// Non-marker candidates used.
    pub negatives: usize,
    /// Out-of-bag share of marks kept at the threshold.
    pub oob_true_positive_rate: f64,
    /// Out-of-bag share of kept candidates that are not marks.
    pub oob_false_positive_rate: f64,
}

/// A trained candidate filter.
#[derive(Debug, Serialize, Deserialize)]
pub struct FilterModel {
    feature_set: FeatureSet,
    appearance: String,
    threshold: f64,
    /// The threshold [`THRESHOLD_MARGIN`] was applied to (absent from
    /// models trained before it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    decision_threshold: Option<f64>,
    training: TrainingSummary,
    params: ForestParams,
    forest: RandomForest,
}

/// The threshold chosen on out-of-bag scores and the rates there.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Chosen {
    /// The highest threshold keeping [`TARGET_RECALL`] of the marks.
    decision: f64,
    /// [`THRESHOLD_MARGIN`] times `decision`: the candidates kept.
    keep: f64,
    /// Out-of-bag share of marks kept.
    tpr: f64,
    /// Out-of-bag share of kept candidates that are not marks.
    fpr: f64,
}

/// Picks the threshold on out-of-bag scores: [`THRESHOLD_MARGIN`] times the
/// highest keeping [`TARGET_RECALL`] of the marks, and the OOB TPR / FPR
/// there.
fn choose_threshold(oob: &[Option<f64>], labels: &[bool]) -> Chosen {
    let mut pos: Vec<f64> = oob
        .iter()
        .zip(labels)
        .filter(|(_, l)| **l)
        .filter_map(|(p, _)| *p)
        .collect();
    pos.sort_by(f64::total_cmp);
    let drop = ((1.0 - TARGET_RECALL) * pos.len() as f64).floor() as usize;
    let decision = pos.get(drop).copied().unwrap_or(1.0).clamp(1e-6, 1.0);
    let threshold = (THRESHOLD_MARGIN * decision).clamp(1e-6, 1.0);
    let (mut tp, mut p, mut fp, mut kept) = (0usize, 0usize, 0usize, 0usize);
    for (score, &label) in oob.iter().zip(labels) {
        let Some(s) = score else { continue };
        let keep = *s >= threshold;
        if label {
            p += 1;
            tp += usize::from(keep);
        }
        if keep {
            kept += 1;
            fp += usize::from(!label);
        }
    }
    let tpr = if p > 0 { tp as f64 / p as f64 } else { 0.0 };
    let fpr = if kept > 0 {
        fp as f64 / kept as f64
    } else {
        0.0
    };
    Chosen {
        decision,
        keep: threshold,
        tpr,
        fpr,
    }
}

fn appearance_name(a: Appearance) -> &'static str {
    a.as_str()
}

impl FilterModel {
    /// Trains from candidates and whether each matches a labelled mark
    /// (out-of-bag estimates per candidate: see [`FilterModel::train_grouped`]
    /// for candidates from images).
    pub fn train(
        candidates: &[(Candidate, bool)],
        feature_set: FeatureSet,
        appearance: Appearance,
        params: &ForestParams,
    ) -> Result<Self> {
        Self::train_with(candidates, None, feature_set, appearance, params)
    }

    /// As [`FilterModel::train`], with the image each candidate came from
    /// (`images[i]` for `candidates[i]`): the forest's bootstrap draws whole
    /// images, so the out-of-bag scores that set the threshold come from
    /// images a tree never saw ([`forest::RandomForest::fit`]).
    pub fn train_grouped(
        candidates: &[(Candidate, bool)],
        images: &[usize],
        feature_set: FeatureSet,
        appearance: Appearance,
        params: &ForestParams,
    ) -> Result<Self> {
        if images.len() != candidates.len() {
            return Err(FilterError::Forest(format!(
                "{} image ids for {} candidates",
                images.len(),
                candidates.len()
            )));
        }
        Self::train_with(candidates, Some(images), feature_set, appearance, params)
    }

    fn train_with(
        candidates: &[(Candidate, bool)],
        images: Option<&[usize]>,
        feature_set: FeatureSet,
        appearance: Appearance,
        params: &ForestParams,
    ) -> Result<Self> {
        let positives = candidates.iter().filter(|(_, l)| *l).count();
        let negatives = candidates.len() - positives;
        if positives < MIN_SAMPLES_PER_CLASS || negatives < MIN_SAMPLES_PER_CLASS {
            return Err(FilterError::TooFewSamples {
                positives,
                negatives,
                min: MIN_SAMPLES_PER_CLASS,
            });
        }
        let rows: Vec<Vec<f64>> = candidates
            .iter()
            .map(|(c, _)| feature_set.vector(&c.features))
            .collect();
        let labels: Vec<bool> = candidates.iter().map(|(_, l)| *l).collect();
        let (forest, oob) = RandomForest::fit(&rows, &labels, images, params)?;
        let chosen = choose_threshold(&oob.probabilities, &labels);
        Ok(FilterModel {
            feature_set,
            appearance: appearance_name(appearance).to_string(),
            threshold: chosen.keep,
            decision_threshold: Some(chosen.decision),
            training: TrainingSummary {
                positives,
                negatives,
                oob_true_positive_rate: chosen.tpr,
                oob_false_positive_rate: chosen.fpr,
            },
            params: *params,
            forest,
        })
    }

    /// The score threshold: candidates scoring at least this are kept.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// The threshold the kept one is [`THRESHOLD_MARGIN`] of: the highest
    /// keeping [`TARGET_RECALL`] of the training marks out of bag. A kept
    /// candidate below it is one the filter doubts. `None` for a model
    /// trained before the margin.
    pub fn decision_threshold(&self) -> Option<f64> {
        self.decision_threshold
    }

    /// The feature set.
    pub fn feature_set(&self) -> FeatureSet {
        self.feature_set
    }

    /// What training measured.
    pub fn training(&self) -> &TrainingSummary {
        &self.training
    }

    /// Scores candidates; `kept` is `score >= threshold`.
    pub fn score(&self, candidates: Vec<Candidate>) -> Result<Vec<ScoredCandidate>> {
        let rows: Vec<Vec<f64>> = candidates
            .iter()
            .map(|c| self.feature_set.vector(&c.features))
            .collect();
        let p = self.forest.probabilities(&rows)?;
        Ok(candidates
            .into_iter()
            .zip(p)
            .map(|(candidate, score)| ScoredCandidate {
                candidate,
                score,
                kept: score >= self.threshold,
            })
            .collect())
    }

    /// Checks the model fits a constellation of this appearance.
    pub fn check_appearance(&self, appearance: Appearance, path: &Path) -> Result<()> {
        if self.appearance != appearance_name(appearance) {
            return Err(FilterError::Model {
                path: path.to_path_buf(),
                message: format!(
                    "field `appearance`: the model was trained on {} marks, but the config's marks are {}",
                    self.appearance,
                    appearance_name(appearance)
                ),
            });
        }
        Ok(())
    }

    /// Saves as JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut value = serde_json::to_value(self).map_err(|e| FilterError::Model {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        if let Value::Object(o) = &mut value {
            o.insert("format".into(), Value::from(FILTER_FORMAT));
            o.insert(
                "features".into(),
                Value::from(self.feature_set.names().to_vec()),
            );
        }
        itertag_core::io::write_atomic(
            path,
            serde_json::to_string(&value)
                .map_err(|e| FilterError::Model {
                    path: path.to_path_buf(),
                    message: e.to_string(),
                })?
                .as_bytes(),
        )?;
        Ok(())
    }

    /// Loads a model, refusing other formats and other feature lists.
    pub fn load(path: &Path) -> Result<Self> {
        let err = |message: String| FilterError::Model {
            path: path.to_path_buf(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|source| {
            FilterError::Core(itertag_core::CoreError::Io {
                path: path.to_path_buf(),
                action: "cannot read",
                source,
            })
        })?;
        let value: Value =
            serde_json::from_str(&text).map_err(|e| err(format!("not valid JSON: {e}")))?;
        match value.get("format").and_then(Value::as_str) {
            Some(FILTER_FORMAT) => {}
            other => {
                return Err(err(format!(
                    "field `format`: expected \"{FILTER_FORMAT}\", found {other:?}"
                )));
            }
        }
        if let Some(forest) = value.get("forest") {
            RandomForest::check_json(forest).map_err(|m| err(format!("field `forest`: {m}")))?;
        }
        let model: FilterModel = serde_json::from_value(value.clone())
            .map_err(|e| err(format!("not a filter model: {e}")))?;
        let names: Vec<String> = value
            .get("features")
            .and_then(Value::as_array)
            .map(|a| {
                a.iter()
                    .filter_map(|v| v.as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_default();
        let expected: Vec<String> = model
            .feature_set
            .names()
            .iter()
            .map(|s| s.to_string())
            .collect();
        if names != expected || model.forest.n_features() != expected.len() {
            return Err(err(format!(
                "field `features`: the model was trained on features {names:?}, but this build computes {expected:?}; retrain the filter"
            )));
        }
        if !model.threshold.is_finite() {
            return Err(err(format!(
                "field `threshold`: expected a number, found {}",
                model.threshold
            )));
        }
        model
            .forest
            .check()
            .map_err(|m| err(format!("field `forest`: {m}")))?;
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threshold_keeps_the_target_recall() {
        let oob: Vec<Option<f64>> = (0..1000).map(|i| Some(i as f64 / 1000.0)).collect();
        let labels: Vec<bool> = (0..1000).map(|i| i >= 500).collect();
        let Chosen {
            decision,
            keep: t,
            tpr,
            fpr,
        } = choose_threshold(&oob, &labels);
        assert!(tpr >= TARGET_RECALL, "{tpr}");
        // 500 marks scored 0.500, 0.501, ...: the lowest floor((1 - recall)
        // 500) of them may be let go, the next score is the highest
        // threshold keeping the rest, and the threshold [`THRESHOLD_MARGIN`] of it.
        let dropped = ((1.0 - TARGET_RECALL) * 500.0).floor();
        let highest = 0.5 + dropped / 1000.0;
        assert!((decision - highest).abs() < 1e-9, "{decision}");
        assert!((t - THRESHOLD_MARGIN * highest).abs() < 1e-9, "{t}");
        assert_eq!(tpr, 1.0);
        // Every non-mark from there up is kept too.
        let negatives_kept = 500.0 - (THRESHOLD_MARGIN * highest * 1000.0).ceil();
        assert!(
            (fpr - negatives_kept / (negatives_kept + 500.0)).abs() < 1e-9,
            "{fpr}"
        );
    }
}
