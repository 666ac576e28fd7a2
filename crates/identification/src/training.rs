//! Training data drawn from the constellation config alone, and training.
//!
//! A view is a random pose from the config's `working_range`, the marks
//! that face the camera and fall on the image projected through the camera
//! (distortion included), Gaussian centre noise, `0..=N-4` further marks
//! dropped at random (so the network learns occlusion; a pose needs 4), and,
//! optionally, one spurious point near the constellation standing in for a
//! false candidate. No hand-written rule about the layout is involved: a new
//! use case needs only its config.

use nalgebra::{DMatrix, Point2};
use serde::{Deserialize, Serialize};

use itertag_core::dataset::expected_visible_markers;
use itertag_core::{Constellation, Rng};

use crate::error::{IdentificationError, Result};
use crate::features::{Encoding, normalise, rows};
use crate::mlp::{Mlp, mean_loss_and_gradient};
use crate::scg::{Control, minimise};
use crate::{Identifier, Standardiser};

/// How to train an identifier.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingOptions {
    /// Input encoding ([`Encoding::Paper`] is the paper's).
    pub encoding: Encoding,
    /// Hidden units (the paper: 30).
    pub hidden_units: usize,
    /// Number of random views to draw (training and validation together).
    pub views: usize,
    /// Centre noise: each view draws a sigma uniformly in `[0, noise_px]`.
    pub noise_px: f64,
    /// Fraction of views given one spurious point (0 in the paper).
    pub spurious_fraction: f64,
    /// Fraction of views held out for validation (early stopping).
    pub validation_fraction: f64,
    /// Most SCG iterations.
    pub max_iterations: usize,
    /// Stop after this many iterations without a better validation loss
    /// (MATLAB's `max_fail`, 6 by default there).
    pub max_fail: usize,
    /// Seed of every random choice (views, weights).
    pub seed: u64,
}

impl Default for TrainingOptions {
    /// The paper's configuration: its encoding, 30 hidden units, no
    /// spurious points.
    fn default() -> Self {
        TrainingOptions {
            encoding: Encoding::Paper,
            hidden_units: 30,
            views: 5000,
            noise_px: 0.5,
            spurious_fraction: 0.0,
            validation_fraction: 0.15,
            max_iterations: 600,
            max_fail: 25,
            seed: 1,
        }
    }
}

impl TrainingOptions {
    /// Our improved configuration: the same network, fed
    /// [`Encoding::Canonical`] rows (scale- and roll-free, ordered by angle);
    /// the Table III ablation measures it beside the paper's.
    pub fn improved() -> Self {
        TrainingOptions {
            encoding: Encoding::Canonical,
            ..Self::default()
        }
    }

    fn check(&self) -> Result<()> {
        let bad = |m: &str| Err(IdentificationError::BadOptions(m.to_string()));
        if self.hidden_units == 0 {
            return bad("hidden_units must be at least 1");
        }
        if self.views < 10 {
            return bad("views must be at least 10");
        }
        if !(self.noise_px >= 0.0 && self.noise_px.is_finite()) {
            return bad("noise_px must be finite and >= 0");
        }
        if !(0.0..=1.0).contains(&self.spurious_fraction) {
            return bad("spurious_fraction must be in [0, 1]");
        }
        if !(self.validation_fraction > 0.0 && self.validation_fraction < 0.9) {
            return bad("validation_fraction must be in (0, 0.9)");
        }
        Ok(())
    }
}

/// One synthetic view: image points (pixels) and, for each, the index of
/// its constellation marker (config order), `None` for a spurious point.
#[derive(Clone, Debug, PartialEq)]
pub struct View {
    /// Detected centres, in pixels.
    pub points: Vec<Point2<f64>>,
    /// Marker index (config order) of each point; `None` when spurious.
    pub labels: Vec<Option<usize>>,
}

/// Draws `count` random views of the constellation (see the module docs).
/// Views with fewer than 4 marks facing the camera are redrawn.
pub fn synthetic_views(
    constellation: &Constellation,
    count: usize,
    noise_px: f64,
    spurious_fraction: f64,
    rng: &mut Rng,
) -> Vec<View> {
    let n = constellation.markers.len();
    let mut views = Vec::with_capacity(count);
    let mut attempts = 0usize;
    while views.len() < count && attempts < count * 50 {
        attempts += 1;
        let pose = constellation.working_range.sample_object_to_camera(rng);
        let seen: Vec<(usize, Point2<f64>)> = expected_visible_markers(constellation, &pose)
            .into_iter()
            .enumerate()
            .filter_map(|(i, p)| p.map(|p| (i, p)))
            .collect();
        if seen.len() < 4 {
            continue;
        }
        let most_drop = (n - 4).min(seen.len() - 4);
        let drop = rng.below(most_drop + 1);
        let mut kept = seen;
        for _ in 0..drop {
            let k = rng.below(kept.len());
            kept.remove(k);
        }
        let sigma = rng.range(0.0, noise_px);
        let mut points = Vec::with_capacity(kept.len() + 1);
        let mut labels = Vec::with_capacity(kept.len() + 1);
        for (i, p) in kept {
            let (a, b) = rng.normal_pair();
            points.push(Point2::new(p.x + sigma * a, p.y + sigma * b));
            labels.push(Some(i));
        }
        if points.len() < n && rng.chance(spurious_fraction) {
            let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
            for p in &points {
                x0 = x0.min(p.x);
                y0 = y0.min(p.y);
                x1 = x1.max(p.x);
                y1 = y1.max(p.y);
            }
            let (mx, my) = (0.25 * (x1 - x0), 0.25 * (y1 - y0));
            for _ in 0..20 {
                let s = Point2::new(rng.range(x0 - mx, x1 + mx), rng.range(y0 - my, y1 + my));
                if points.iter().all(|p| (p - s).norm() > 4.0) {
                    points.push(s);
                    labels.push(None);
                    break;
                }
            }
        }
        views.push(View { points, labels });
    }
    views
}

/// What training achieved, stored in the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingSummary {
    /// The options used.
    pub options: TrainingOptions,
    /// Training rows (one per labelled point of the training views).
    pub training_rows: usize,
    /// Validation rows.
    pub validation_rows: usize,
    /// SCG iterations run.
    pub iterations: usize,
    /// Iteration whose weights were kept (best validation loss).
    pub best_iteration: usize,
    /// Mean cross-entropy on the training rows, at the kept weights.
    pub training_loss: f64,
    /// Mean cross-entropy on the validation rows, at the kept weights.
    pub validation_loss: f64,
    /// Fraction of training rows whose most probable id is right.
    pub training_row_accuracy: f64,
    /// Fraction of validation rows whose most probable id is right.
    pub validation_row_accuracy: f64,
    /// Fraction of validation views where the assignment gives every
    /// labelled point its right id.
    pub validation_view_accuracy: f64,
}

fn design(
    constellation: &Constellation,
    views: &[View],
    encoding: Encoding,
) -> (DMatrix<f64>, Vec<usize>) {
    let n = constellation.markers.len();
    let mut data: Vec<f64> = Vec::new();
    let mut y = Vec::new();
    let width = 2 * (n - 1);
    for v in views {
        let q = normalise(&constellation.camera, &v.points);
        let r = rows(&q, n, encoding);
        for (i, label) in v.labels.iter().enumerate() {
            if let Some(class) = label {
                data.extend(r.row(i).iter());
                y.push(*class);
            }
        }
    }
    (DMatrix::from_row_slice(y.len(), width, &data), y)
}

fn row_accuracy(net: &Mlp, x: &DMatrix<f64>, y: &[usize]) -> f64 {
    let p = net.probabilities(x);
    let right = y
        .iter()
        .enumerate()
        .filter(|&(r, &c)| {
            p.row(r)
                .iter()
                .enumerate()
                .all(|(k, &v)| k == c || v < p[(r, c)])
        })
        .count();
    right as f64 / y.len().max(1) as f64
}

/// Row blocks the training gradient is summed over, each on its own
/// thread, in a fixed order. Fixed, not the machine's core count: the
/// blocks set the order of the floating-point sums, so a count taken from
/// the machine gave another identifier (other bytes) on another number of
/// cores. 2 is the count the 2-core machines every recorded figure came
/// from used, so their bundles are unchanged.
const GRADIENT_BLOCKS: usize = 2;

/// The design rows `x` and their labels `y` cut into [`GRADIENT_BLOCKS`]
/// consecutive blocks of (nearly) equal size, empty ones left out.
fn gradient_blocks(x: &DMatrix<f64>, y: &[usize]) -> Vec<(DMatrix<f64>, Vec<usize>)> {
    let per = x.nrows().div_ceil(GRADIENT_BLOCKS);
    (0..GRADIENT_BLOCKS)
        .map(|t| {
            let start = (t * per).min(x.nrows());
            let len = per.min(x.nrows() - start);
            (
                x.rows(start, len).into_owned(),
                y[start..start + len].to_vec(),
            )
        })
        .filter(|(_, y)| !y.is_empty())
        .collect()
}

/// Trains an identifier for `constellation`. `progress(iteration, max)` is
/// called as training goes (for a progress bar).
pub fn train(
    constellation: &Constellation,
    options: &TrainingOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<Identifier> {
    options.check()?;
    let n = constellation.markers.len();
    let mut rng = Rng::for_stream(options.seed, 0x1d_e47);
    let views = synthetic_views(
        constellation,
        options.views,
        options.noise_px,
        options.spurious_fraction,
        &mut rng,
    );
    if views.len() < options.views {
        return Err(IdentificationError::BadOptions(format!(
            "the working range rarely shows 4 marks facing the camera: only {} of {} views could be drawn",
            views.len(),
            options.views
        )));
    }
    let n_val = ((views.len() as f64) * options.validation_fraction).round() as usize;
    let (train_views, val_views) = views.split_at(views.len() - n_val.max(1));
    let (x_raw, y) = design(constellation, train_views, options.encoding);
    let standardiser = Standardiser::fit(&x_raw);
    let x = standardiser.apply(&x_raw);
    let (xv_raw, yv) = design(constellation, val_views, options.encoding);
    let xv = standardiser.apply(&xv_raw);

    let inputs = 2 * (n - 1);
    let shape = (inputs, options.hidden_units, n);
    let blocks = gradient_blocks(&x, &y);
    let val_block = [(xv.clone(), yv.clone())];

    let init = Mlp::new_random(inputs, options.hidden_units, n, &mut rng);
    let (init_val, _) = mean_loss_and_gradient(&init.params, shape, &val_block, false);
    let mut best = (init_val, init.params.clone(), 0usize);
    let mut last_iteration = 0;
    let max_iterations = options.max_iterations;
    let _ = minimise(
        init.params.clone(),
        |w, g| mean_loss_and_gradient(w, shape, &blocks, g),
        max_iterations,
        |k, w, _| {
            last_iteration = k;
            progress(k, max_iterations);
            let (val, _) = mean_loss_and_gradient(w, shape, &val_block, false);
            if val < best.0 {
                best = (val, w.to_vec(), k);
            }
            if k - best.2 >= options.max_fail {
                Control::Stop
            } else {
                Control::Continue
            }
        },
    );
    progress(max_iterations, max_iterations);
    let net = Mlp {
        inputs,
        hidden: options.hidden_units,
        outputs: n,
        params: best.1,
    };
    let (training_loss, _) = mean_loss_and_gradient(&net.params, shape, &blocks, false);
    let training_row_accuracy = row_accuracy(&net, &x, &y);
    let validation_row_accuracy = row_accuracy(&net, &xv, &yv);
    let mut identifier = Identifier::from_parts(
        constellation.clone(),
        options.encoding,
        standardiser,
        net,
        None,
    );
    let right_views = val_views
        .iter()
        .filter(|v| {
            identifier
                .identify(&v.points)
                .is_ok_and(|id| view_is_right(constellation, v, &id.ids))
        })
        .count();
    identifier.training = Some(TrainingSummary {
        options: options.clone(),
        training_rows: y.len(),
        validation_rows: yv.len(),
        iterations: last_iteration,
        best_iteration: best.2,
        training_loss,
        validation_loss: best.0,
        training_row_accuracy,
        validation_row_accuracy,
        validation_view_accuracy: right_views as f64 / val_views.len().max(1) as f64,
    });
    Ok(identifier)
}

/// Whether `ids` (one per point of the view) gives every labelled point its
/// right id (spurious points may get any id).
pub fn view_is_right(constellation: &Constellation, view: &View, ids: &[u32]) -> bool {
    view.labels
        .iter()
        .zip(ids)
        .all(|(label, id)| label.is_none_or(|i| constellation.markers[i].id == *id))
}
