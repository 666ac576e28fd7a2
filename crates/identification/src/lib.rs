//! `itertag-identification`: which detected mark is which constellation
//! marker, from geometry alone (paper section III-C).
//!
//! - [`features`]: the network's input rows (sorted offsets to the other
//!   detected marks, in normalised camera coordinates, unknown pairs filled
//!   with the row mean), z-scored with statistics stored in the model;
//! - [`mlp`]: one hidden layer (30 `tanh` units in the paper), softmax over
//!   the constellation's ids, cross-entropy, trained with scaled conjugate
//!   gradient ([`scg`]) on views drawn from the config alone ([`training`]);
//! - [`assign`]: the paper's rule (distinct ids maximising the summed
//!   probability) solved exactly with the Hungarian algorithm.
//!
//! [`Identifier`] bundles them; it is saved as JSON (`itertag-identifier/1`)
//! with the constellation's fingerprint, and refuses another constellation.

pub mod assign;
pub mod error;
pub mod features;
pub mod mlp;
pub mod scg;
pub mod training;

use std::path::Path;

use nalgebra::{DMatrix, Point2};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use itertag_core::Constellation;

pub use error::{IdentificationError, Result};
pub use features::Encoding;
pub use training::{TrainingOptions, TrainingSummary, View, synthetic_views, train};

/// Format tag of identifier model files.
pub const MODEL_FORMAT: &str = "itertag-identifier/1";

/// Per-column z-score normalisation of the input rows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Standardiser {
    /// Column means.
    pub mean: Vec<f64>,
    /// Column standard deviations (1 where a column is constant).
    pub std: Vec<f64>,
}

impl Standardiser {
    /// Column statistics of `x`.
    pub fn fit(x: &DMatrix<f64>) -> Self {
        let n = x.nrows().max(1) as f64;
        let mean: Vec<f64> = x.column_iter().map(|c| c.sum() / n).collect();
        let std = x
            .column_iter()
            .zip(&mean)
            .map(|(c, m)| {
                let s = (c.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n).sqrt();
                if s > 1e-12 { s } else { 1.0 }
            })
            .collect();
        Standardiser { mean, std }
    }

    /// `(x - mean) / std`, column by column.
    pub fn apply(&self, x: &DMatrix<f64>) -> DMatrix<f64> {
        let mut out = x.clone();
        for (j, mut col) in out.column_iter_mut().enumerate() {
            for v in col.iter_mut() {
                *v = (*v - self.mean[j]) / self.std[j];
            }
        }
        out
    }
}

/// The identification of one set of points.
#[derive(Clone, Debug, PartialEq)]
pub struct Identification {
    /// The id given to each point (distinct), in the order of the points.
    pub ids: Vec<u32>,
    /// The network's probability of the id given to each point.
    pub scores: Vec<f64>,
    /// Summed probability of the assignment (what the assignment maximises).
    pub total: f64,
    /// The network's output: one row per point, one column per id (in the
    /// order of [`Identifier::ids`]).
    pub probabilities: DMatrix<f64>,
}

/// A trained identifier for one constellation.
#[derive(Clone, Debug)]
pub struct Identifier {
    constellation: Constellation,
    encoding: Encoding,
    standardiser: Standardiser,
    net: mlp::Mlp,
    /// How it was trained (absent for hand-built models).
    pub training: Option<TrainingSummary>,
}

#[derive(Serialize, Deserialize)]
struct ModelFile {
    format: String,
    constellation_name: String,
    constellation_fingerprint: String,
    ids: Vec<u32>,
    encoding: Encoding,
    standardiser: Standardiser,
    network: mlp::Mlp,
    #[serde(default)]
    training: Option<TrainingSummary>,
}

impl Identifier {
    /// Assembles an identifier from its parts.
    pub fn from_parts(
        constellation: Constellation,
        encoding: Encoding,
        standardiser: Standardiser,
        net: mlp::Mlp,
        training: Option<TrainingSummary>,
    ) -> Self {
        Identifier {
            constellation,
            encoding,
            standardiser,
            net,
            training,
        }
    }

    /// The constellation this identifier is for.
    pub fn constellation(&self) -> &Constellation {
        &self.constellation
    }

    /// The ids, in the order of the network's outputs (config order).
    pub fn ids(&self) -> Vec<u32> {
        self.constellation.markers.iter().map(|m| m.id).collect()
    }

    /// The input encoding.
    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    /// Number of hidden units.
    pub fn hidden_units(&self) -> usize {
        self.net.hidden
    }

    /// The network's class probabilities for each point (pixels, as
    /// detected: distortion is removed here). Errors on fewer than 2
    /// points, more points than ids, non-finite or coincident points.
    pub fn probabilities(&self, pixels: &[Point2<f64>]) -> Result<DMatrix<f64>> {
        let n = self.constellation.markers.len();
        features::check_points(pixels, n)?;
        let q = features::normalise(&self.constellation.camera, pixels);
        let x = self
            .standardiser
            .apply(&features::rows(&q, n, self.encoding));
        Ok(self.net.probabilities(&x))
    }

    /// The `k` best identifications of the points by summed probability,
    /// best first (the first is [`Identifier::identify`]'s answer): when
    /// the best does not verify, the runner-up often does (the network
    /// confusing two marks).
    pub fn identify_ranked(&self, pixels: &[Point2<f64>], k: usize) -> Result<Vec<Identification>> {
        let probabilities = self.probabilities(pixels)?;
        let finite = probabilities.map(|p| if p.is_finite() { p } else { 0.0 });
        Ok(assign::k_best_assignments(&finite, k)
            .into_iter()
            .map(|(cols, total)| self.answer(&cols, total, probabilities.clone()))
            .collect())
    }

    /// The identification giving row `r` the id of column `cols[r]`.
    fn answer(&self, cols: &[usize], total: f64, probabilities: DMatrix<f64>) -> Identification {
        Identification {
            ids: cols
                .iter()
                .map(|&c| self.constellation.markers[c].id)
                .collect(),
            scores: cols
                .iter()
                .enumerate()
                .map(|(r, &c)| probabilities[(r, c)])
                .collect(),
            total,
            probabilities,
        }
    }

    /// Identifies the points: distinct ids maximising the summed
    /// probability (the paper's rule, solved exactly).
    pub fn identify(&self, pixels: &[Point2<f64>]) -> Result<Identification> {
        let probabilities = self.probabilities(pixels)?;
        let (cols, total) = assign::max_score_assignment(&probabilities);
        Ok(self.answer(&cols, total, probabilities))
    }

    /// The model as JSON (`itertag-identifier/1`).
    pub fn to_json_value(&self) -> Value {
        let file = ModelFile {
            format: MODEL_FORMAT.to_string(),
            constellation_name: self.constellation.name.clone(),
            constellation_fingerprint: self.constellation.fingerprint(),
            ids: self.ids(),
            encoding: self.encoding,
            standardiser: self.standardiser.clone(),
            network: self.net.clone(),
            training: self.training.clone(),
        };
        serde_json::to_value(file).unwrap_or(Value::Null)
    }

    /// Writes the model atomically.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let text = serde_json::to_string_pretty(&self.to_json_value()).unwrap_or_default();
        itertag_core::io::write_atomic(path, text.as_bytes()).map_err(|e| match e {
            itertag_core::CoreError::Io { source, .. } => IdentificationError::Io {
                path: path.to_path_buf(),
                action: "cannot write",
                source,
            },
            other => IdentificationError::BadModel {
                path: path.to_path_buf(),
                message: other.to_string(),
            },
        })
    }

    /// Reads a model and checks it belongs to `constellation`.
    pub fn load(path: impl AsRef<Path>, constellation: &Constellation) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| IdentificationError::Io {
            path: path.to_path_buf(),
            action: "cannot read",
            source,
        })?;
        let value: Value =
            serde_json::from_str(&text).map_err(|e| IdentificationError::BadModel {
                path: path.to_path_buf(),
                message: format!("not valid JSON: {e}"),
            })?;
        Self::from_json_value(&value, path, constellation)
    }

    /// Builds a model from its JSON (as written by [`Identifier::save`]);
    /// `path` names the source in errors.
    pub fn from_json_value(
        value: &Value,
        path: &Path,
        constellation: &Constellation,
    ) -> Result<Self> {
        let bad = |message: String| IdentificationError::BadModel {
            path: path.to_path_buf(),
            message,
        };
        match value.get("format").and_then(Value::as_str) {
            Some(MODEL_FORMAT) => {}
            Some(other) => {
                return Err(bad(format!(
                    "field `format`: expected \"{MODEL_FORMAT}\", found \"{other}\""
                )));
            }
            None => return Err(bad(format!("field `format`: expected \"{MODEL_FORMAT}\""))),
        }
        let file: ModelFile = serde_json::from_value(value.clone())
            .map_err(|e| bad(format!("not an identifier model: {e}")))?;
        let fingerprint = constellation.fingerprint();
        if file.constellation_fingerprint != fingerprint {
            return Err(IdentificationError::WrongConstellation {
                path: path.to_path_buf(),
                model_name: file.constellation_name,
                model_fingerprint: file.constellation_fingerprint,
                config_name: constellation.name.clone(),
                config_fingerprint: fingerprint,
            });
        }
        let n = constellation.markers.len();
        let ids: Vec<u32> = constellation.markers.iter().map(|m| m.id).collect();
        if file.ids != ids {
            return Err(bad(format!(
                "field `ids`: expected the constellation's ids {ids:?}, found {:?}",
                file.ids
            )));
        }
        let net = &file.network;
        let inputs = 2 * (n - 1);
        if net.inputs != inputs || net.outputs != n || net.hidden == 0 {
            return Err(bad(format!(
                "field `network`: expected {inputs} inputs, {n} outputs and >= 1 hidden unit, found {} / {} / {}",
                net.inputs, net.outputs, net.hidden
            )));
        }
        if net.params.len() != mlp::Mlp::parameter_count(inputs, net.hidden, n) {
            return Err(bad(format!(
                "field `network.params`: expected {} values, found {}",
                mlp::Mlp::parameter_count(inputs, net.hidden, n),
                net.params.len()
            )));
        }
        let st = &file.standardiser;
        if st.mean.len() != inputs || st.std.len() != inputs {
            return Err(bad(format!(
                "field `standardiser`: expected {inputs} means and deviations"
            )));
        }
        let finite = net.params.iter().chain(&st.mean).all(|v| v.is_finite())
            && st.std.iter().all(|v| v.is_finite() && *v > 0.0);
        if !finite {
            return Err(bad(
                "fields `network.params` / `standardiser`: expected finite values and positive deviations".into(),
            ));
        }
        Ok(Identifier {
            constellation: constellation.clone(),
            encoding: file.encoding,
            standardiser: file.standardiser,
            net: file.network,
            training: file.training,
        })
    }
}
