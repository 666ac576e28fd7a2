//! A probability-calibrated random forest built from smartcore's decision
//! trees: bootstrap samples, a random feature subset per tree, and the
//! average of the trees' leaf probabilities as the score. (smartcore 0.7's
//! own `RandomForestClassifier` only returns majority votes.)

use itertag_core::Rng;
use serde::{Deserialize, Serialize};
use smartcore::linalg::basic::arrays::Array;
use smartcore::linalg::basic::matrix::DenseMatrix;
use smartcore::tree::decision_tree_classifier::{
    DecisionTreeClassifier, DecisionTreeClassifierParameters,
};

use crate::error::{FilterError, Result};

type Tree = DecisionTreeClassifier<f64, u32, DenseMatrix<f64>, Vec<u32>>;

/// Default number of trees.
pub const DEFAULT_TREES: usize = 60;
/// Default maximum depth of a tree.
pub const DEFAULT_MAX_DEPTH: u16 = 14;
/// Default fraction of the features each tree sees.
pub const DEFAULT_FEATURE_FRACTION: f64 = 0.7;
/// Default smallest leaf, samples.
pub const DEFAULT_MIN_SAMPLES_LEAF: usize = 2;

/// Forest hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ForestParams {
    /// Number of trees. Default [`DEFAULT_TREES`].
    pub trees: usize,
    /// Maximum depth. Default [`DEFAULT_MAX_DEPTH`].
    pub max_depth: u16,
    /// Fraction of features per tree. Default [`DEFAULT_FEATURE_FRACTION`].
    pub feature_fraction: f64,
    /// Smallest leaf. Default [`DEFAULT_MIN_SAMPLES_LEAF`].
    pub min_samples_leaf: usize,
    /// Seed of the bootstrap and feature draws.
    pub seed: u64,
}

impl Default for ForestParams {
    fn default() -> Self {
        ForestParams {
            trees: DEFAULT_TREES,
            max_depth: DEFAULT_MAX_DEPTH,
            feature_fraction: DEFAULT_FEATURE_FRACTION,
            min_samples_leaf: DEFAULT_MIN_SAMPLES_LEAF,
            seed: 1,
        }
    }
}

/// One tree and the feature columns it was trained on.
#[derive(Debug, Serialize, Deserialize)]
struct Member {
    columns: Vec<usize>,
    tree: Tree,
}

/// The forest.
#[derive(Debug, Serialize, Deserialize)]
pub struct RandomForest {
    members: Vec<Member>,
    n_features: usize,
}

/// What training measured on the out-of-bag samples.
#[derive(Debug, Clone)]
pub struct OutOfBag {
    /// Per training sample, the mean probability over trees that did not see
    /// it (`None` if every tree saw it).
    pub probabilities: Vec<Option<f64>>,
}

fn select(rows: &[Vec<f64>], idx: &[usize], columns: &[usize]) -> Result<DenseMatrix<f64>> {
    let data: Vec<Vec<f64>> = idx
        .iter()
        .map(|&i| columns.iter().map(|&c| rows[i][c]).collect())
        .collect();
    DenseMatrix::from_2d_vec(&data).map_err(|e| FilterError::Forest(e.to_string()))
}

impl RandomForest {
    /// Trains on `rows` (feature vectors) and binary `labels` (true = mark).
    ///
    /// With `groups` (one id per row: the image it came from), each tree's
    /// bootstrap draws whole groups, so a row is out of bag only for trees
    /// that saw nothing of its image: the marks of one image share pose,
    /// blur and lighting, and a tree that saw some of them scores the
    /// others as if they were training data (with 10 training images the
    /// per-row estimate set the threshold at 0.33 and the test split kept
    /// 92% of its marks). Without, rows are drawn one by one, stratified by
    /// class.
    pub fn fit(
        rows: &[Vec<f64>],
        labels: &[bool],
        groups: Option<&[usize]>,
        params: &ForestParams,
    ) -> Result<(Self, OutOfBag)> {
        let n = rows.len();
        let n_features = rows.first().map_or(0, Vec::len);
        let mut rng = Rng::new(params.seed);
        let k =
            ((n_features as f64 * params.feature_fraction).ceil() as usize).clamp(1, n_features);
        let mut members = Vec::with_capacity(params.trees);
        let (mut oob_sum, mut oob_count) = (vec![0.0; n], vec![0usize; n]);
        let y_all: Vec<u32> = labels.iter().map(|&l| u32::from(l)).collect();
        let pos: Vec<usize> = (0..n).filter(|&i| labels[i]).collect();
        let neg: Vec<usize> = (0..n).filter(|&i| !labels[i]).collect();
        let members_of = rows_by_group(groups, n);
        for t in 0..params.trees {
            let sample = bootstrap(&mut rng, &members_of, labels, (&pos, &neg));
            let mut in_bag = vec![false; n];
            for &i in &sample {
                in_bag[i] = true;
            }
            let columns = random_columns(&mut rng, n_features, k);
            let x = select(rows, &sample, &columns)?;
            let y: Vec<u32> = sample.iter().map(|&i| y_all[i]).collect();
            let tree_params = DecisionTreeClassifierParameters::default()
                .with_max_depth(params.max_depth)
                .with_min_samples_leaf(params.min_samples_leaf);
            let tree_params = DecisionTreeClassifierParameters {
                seed: Some(params.seed.wrapping_add(t as u64)),
                ..tree_params
            };
            let tree =
                Tree::fit(&x, &y, tree_params).map_err(|e| FilterError::Forest(e.to_string()))?;
            let member = Member { columns, tree };
            let out_idx: Vec<usize> = (0..n).filter(|&i| !in_bag[i]).collect();
            if !out_idx.is_empty() {
                let p = member.positive_probabilities(rows, &out_idx)?;
                for (&i, p) in out_idx.iter().zip(p) {
                    oob_sum[i] += p;
                    oob_count[i] += 1;
                }
            }
            members.push(member);
        }
        let probabilities = oob_sum
            .iter()
            .zip(&oob_count)
            .map(|(&s, &c)| (c > 0).then(|| s / c as f64))
            .collect();
        Ok((
            RandomForest {
                members,
                n_features,
            },
            OutOfBag { probabilities },
        ))
    }

    /// Checks a loaded forest: every tree's feature columns exist, and
    /// every tree evaluates probe rows without failing (smartcore's tree
    /// internals are private, so a corrupt node can only be caught by
    /// running it; fuzzing found a column past the last feature panicking
    /// at scoring time).
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.members.is_empty() || self.n_features == 0 {
            return Err("no trees or no features".into());
        }
        for (t, m) in self.members.iter().enumerate() {
            let ordered = m.columns.windows(2).all(|w| w[0] < w[1]);
            if m.columns.is_empty() || !ordered || m.columns.iter().any(|&c| c >= self.n_features) {
                return Err(format!(
                    "tree {t}: feature columns {:?} are not distinct columns below {}",
                    m.columns, self.n_features
                ));
            }
        }
        let probes: Vec<Vec<f64>> = [-1e9, 0.0, 0.5, 1.0, 1e9]
            .iter()
            .map(|&v| vec![v; self.n_features])
            .collect();
        let p = self.probabilities(&probes).map_err(|e| e.to_string())?;
        if p.iter().any(|v| !(0.0..=1.0).contains(v)) {
            return Err("a tree gives probabilities outside [0, 1]".into());
        }
        Ok(())
    }

    /// Checks the trees of a forest's JSON (`{"members": [{"columns": [..],
    /// "tree": {..}}], ..}`) before it is deserialised: smartcore walks its
    /// nodes with unchecked `unwrap`s and indexing, so a hand-edited or
    /// corrupt file could panic or loop at scoring time. Every node must be
    /// a leaf (no children) or have both children after itself (so every
    /// walk ends at a leaf), split on one of the tree's columns, and give
    /// an output class the tree knows.
    pub fn check_json(forest: &serde_json::Value) -> std::result::Result<(), String> {
        use serde_json::Value;
        let members = forest
            .get("members")
            .and_then(Value::as_array)
            .ok_or("`members`: expected an array")?;
        for (t, m) in members.iter().enumerate() {
            let columns = m
                .get("columns")
                .and_then(Value::as_array)
                .map_or(0, Vec::len);
            let tree = m
                .get("tree")
                .ok_or(format!("`members[{t}].tree`: missing"))?;
            let classes = tree
                .get("classes")
                .and_then(Value::as_array)
                .map_or(0, Vec::len);
            let nodes = tree
                .get("nodes")
                .and_then(Value::as_array)
                .ok_or(format!("`members[{t}].tree.nodes`: expected an array"))?;
            let bad = |k: usize, what: &str| format!("`members[{t}].tree.nodes[{k}]`: {what}");
            if nodes.is_empty() || classes == 0 {
                return Err(format!("`members[{t}].tree`: no nodes or no classes"));
            }
            if tree.get("num_features").and_then(Value::as_u64) != Some(columns as u64) {
                return Err(format!(
                    "`members[{t}].tree.num_features`: expected {columns} (its columns)"
                ));
            }
            for (k, node) in nodes.iter().enumerate() {
                let child = |name: &str| node.get(name).and_then(Value::as_u64);
                match (child("true_child"), child("false_child")) {
                    (None, None) => {}
                    (Some(a), Some(b)) => {
                        let ok = |c: u64| c as usize > k && (c as usize) < nodes.len();
                        if !ok(a) || !ok(b) {
                            return Err(bad(k, "children must be later nodes of the tree"));
                        }
                        let feature = node.get("split_feature").and_then(Value::as_u64);
                        if feature.is_none_or(|f| (f as usize) >= columns) {
                            return Err(bad(k, "split_feature must be one of the tree's columns"));
                        }
                    }
                    _ => return Err(bad(k, "a split needs both children")),
                }
                let output = node.get("output").and_then(Value::as_u64);
                if output.is_none_or(|o| (o as usize) >= classes) {
                    return Err(bad(k, "output must be one of the tree's classes"));
                }
            }
        }
        Ok(())
    }

    /// Number of features a row must have.
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// Probability of "mark" for each row: the mean over the trees.
    pub fn probabilities(&self, rows: &[Vec<f64>]) -> Result<Vec<f64>> {
        if rows.is_empty() || self.members.is_empty() {
            return Ok(vec![0.0; rows.len()]);
        }
        let idx: Vec<usize> = (0..rows.len()).collect();
        let mut sum = vec![0.0; rows.len()];
        for m in &self.members {
            for (s, p) in sum.iter_mut().zip(m.positive_probabilities(rows, &idx)?) {
                *s += p;
            }
        }
        let n = self.members.len() as f64;
        Ok(sum.into_iter().map(|s| s / n).collect())
    }
}

impl Member {
    fn positive_probabilities(&self, rows: &[Vec<f64>], idx: &[usize]) -> Result<Vec<f64>> {
        if self
            .columns
            .iter()
            .any(|&c| rows.iter().any(|r| c >= r.len()))
        {
            return Err(FilterError::Forest(format!(
                "a tree reads feature column {:?}, beyond the row",
                self.columns.iter().max()
            )));
        }
        let x = select(rows, idx, &self.columns)?;
        // A corrupt tree from a hand-edited file may index out of its node
        // list inside smartcore: report it instead of crashing.
        let proba =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.tree.predict_proba(&x)))
                .map_err(|_| FilterError::Forest("a tree of the model is corrupt".into()))?
                .map_err(|e| FilterError::Forest(e.to_string()))?;
        // Column order follows the sorted class labels seen in training: [0, 1].
        let (_, cols) = proba.shape();
        Ok((0..idx.len())
            .map(|r| if cols > 1 { *proba.get((r, 1)) } else { 0.0 })
            .collect())
    }
}

/// The rows of each group (groups in the order of their ids); none when
/// `groups` is absent or not one id per row.
fn rows_by_group(groups: Option<&[usize]>, n: usize) -> Vec<Vec<usize>> {
    match groups {
        Some(g) if g.len() == n => {
            let mut ids: Vec<usize> = g.to_vec();
            ids.sort_unstable();
            ids.dedup();
            let mut out = vec![Vec::new(); ids.len()];
            for (i, id) in g.iter().enumerate() {
                if let Ok(k) = ids.binary_search(id) {
                    out[k].push(i);
                }
            }
            out
        }
        _ => Vec::new(),
    }
}

/// One tree's bootstrap sample (row indices): whole groups with
/// replacement, redrawn (a few times) until both classes are in; failing
/// that, or without groups, rows one by one, stratified over the
/// `(positive, negative)` rows so the tree sees both classes.
fn bootstrap(
    rng: &mut Rng,
    members_of: &[Vec<usize>],
    labels: &[bool],
    (pos, neg): (&[usize], &[usize]),
) -> Vec<usize> {
    let mut sample = Vec::with_capacity(labels.len());
    if members_of.len() >= 2 {
        for _ in 0..8 {
            sample.clear();
            for _ in 0..members_of.len() {
                sample.extend_from_slice(&members_of[rng.below(members_of.len())]);
            }
            let marks = sample.iter().filter(|&&i| labels[i]).count();
            if marks > 0 && marks < sample.len() {
                break;
            }
        }
    }
    let classes = sample.iter().filter(|&&i| labels[i]).count();
    if classes == 0 || classes == sample.len() {
        sample.clear();
        for group in [pos, neg] {
            for _ in 0..group.len() {
                sample.push(group[rng.below(group.len())]);
            }
        }
    }
    sample
}

/// `k` of the `n_features` columns drawn at random (a Fisher-Yates
/// shuffle's first `k`), in increasing order.
fn random_columns(rng: &mut Rng, n_features: usize, k: usize) -> Vec<usize> {
    let mut columns: Vec<usize> = (0..n_features).collect();
    for i in (1..columns.len()).rev() {
        columns.swap(i, rng.below(i + 1));
    }
    columns.truncate(k);
    columns.sort_unstable();
    columns
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Mean out-of-bag score of the marks.
    fn mean_oob_of_marks(oob: &OutOfBag, labels: &[bool]) -> f64 {
        let s: Vec<f64> = oob
            .probabilities
            .iter()
            .zip(labels)
            .filter(|(_, l)| **l)
            .filter_map(|(p, _)| *p)
            .collect();
        s.iter().sum::<f64>() / s.len() as f64
    }

    #[test]
    fn grouped_out_of_bag_scores_come_from_unseen_groups() {
        // Twelve images; the marks of an image share a look of their own
        // (near-identical rows), clutter is the same everywhere. Per row,
        // a mark's out-of-bag score comes from trees that saw its twins;
        // per image it does not, and marks look less sure.
        let mut rng = Rng::new(9);
        let (mut rows, mut labels, mut groups) = (Vec::new(), Vec::new(), Vec::new());
        for g in 0..12 {
            let look = [rng.range(-3.0, 3.0), rng.range(-3.0, 3.0)];
            for k in 0..30 {
                let mark = k < 5;
                let row = if mark {
                    vec![
                        look[0] + rng.range(-0.01, 0.01),
                        look[1] + rng.range(-0.01, 0.01),
                    ]
                } else {
                    vec![rng.range(-3.0, 3.0), rng.range(-3.0, 3.0)]
                };
                rows.push(row);
                labels.push(mark);
                groups.push(g);
            }
        }
        let params = ForestParams {
            trees: 40,
            ..ForestParams::default()
        };
        let (_, per_row) = RandomForest::fit(&rows, &labels, None, &params).expect("fit");
        let (_, per_image) =
            RandomForest::fit(&rows, &labels, Some(&groups), &params).expect("fit");
        let (a, b) = (
            mean_oob_of_marks(&per_row, &labels),
            mean_oob_of_marks(&per_image, &labels),
        );
        assert!(a > 0.8, "per row {a}");
        assert!(b < a - 0.3, "per image {b} vs per row {a}");
    }
}
