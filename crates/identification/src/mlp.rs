//! A one-hidden-layer perceptron: `tanh` hidden units, softmax output,
//! mean cross-entropy loss (MATLAB's `patternnet`, which the paper used).
//!
//! Parameters live in one flat vector so that the optimiser sees a plain
//! function of a vector: `W1` (hidden x inputs, row-major), `b1`, `W2`
//! (outputs x hidden, row-major), `b2`.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use itertag_core::Rng;

/// The network's shape and weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    /// Number of inputs.
    pub inputs: usize,
    /// Number of hidden units.
    pub hidden: usize,
    /// Number of outputs (classes).
    pub outputs: usize,
    /// Flat parameter vector (see the module docs for the layout).
    pub params: Vec<f64>,
}

impl Mlp {
    /// Number of parameters of a network of this shape.
    pub fn parameter_count(inputs: usize, hidden: usize, outputs: usize) -> usize {
        hidden * inputs + hidden + outputs * hidden + outputs
    }

    /// A network with Glorot-uniform weights and zero biases, from a seed.
    pub fn new_random(inputs: usize, hidden: usize, outputs: usize, rng: &mut Rng) -> Self {
        let mut params = vec![0.0; Self::parameter_count(inputs, hidden, outputs)];
        let a1 = (6.0 / (inputs + hidden) as f64).sqrt();
        for p in &mut params[..hidden * inputs] {
            *p = rng.range(-a1, a1);
        }
        let start = hidden * inputs + hidden;
        let a2 = (6.0 / (hidden + outputs) as f64).sqrt();
        for p in &mut params[start..start + outputs * hidden] {
            *p = rng.range(-a2, a2);
        }
        Mlp {
            inputs,
            hidden,
            outputs,
            params,
        }
    }

    /// Class probabilities for each row of `x` (rows x inputs).
    pub fn probabilities(&self, x: &DMatrix<f64>) -> DMatrix<f64> {
        let (_, p) = forward(&self.params, self.inputs, self.hidden, self.outputs, x);
        p
    }
}

/// Views of the flat parameters as matrices.
fn unpack(
    params: &[f64],
    inputs: usize,
    hidden: usize,
    outputs: usize,
) -> (DMatrix<f64>, DVector<f64>, DMatrix<f64>, DVector<f64>) {
    let mut at = 0;
    let mut take = |n: usize| {
        let s = &params[at..at + n];
        at += n;
        s
    };
    let w1 = DMatrix::from_row_slice(hidden, inputs, take(hidden * inputs));
    let b1 = DVector::from_column_slice(take(hidden));
    let w2 = DMatrix::from_row_slice(outputs, hidden, take(outputs * hidden));
    let b2 = DVector::from_column_slice(take(outputs));
    (w1, b1, w2, b2)
}

/// Hidden activations and softmax probabilities for the rows of `x`.
fn forward(
    params: &[f64],
    inputs: usize,
    hidden: usize,
    outputs: usize,
    x: &DMatrix<f64>,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let (w1, b1, w2, b2) = unpack(params, inputs, hidden, outputs);
    let mut h = x * w1.transpose();
    for mut row in h.row_iter_mut() {
        for (v, b) in row.iter_mut().zip(b1.iter()) {
            *v = (*v + b).tanh();
        }
    }
    let mut z = &h * w2.transpose();
    for mut row in z.row_iter_mut() {
        let mut max = f64::NEG_INFINITY;
        for (v, b) in row.iter_mut().zip(b2.iter()) {
            *v += b;
            max = max.max(*v);
        }
        let mut sum = 0.0;
        for v in row.iter_mut() {
            *v = (*v - max).exp();
            sum += *v;
        }
        for v in row.iter_mut() {
            *v /= sum;
        }
    }
    (h, z)
}

/// Summed (not averaged) cross-entropy of rows `x` with class labels `y`,
/// and optionally its gradient (summed over rows) with respect to the flat
/// parameters.
pub fn loss_and_gradient(
    params: &[f64],
    shape: (usize, usize, usize),
    x: &DMatrix<f64>,
    y: &[usize],
    want_gradient: bool,
) -> (f64, Option<Vec<f64>>) {
    let (inputs, hidden, outputs) = shape;
    let (h, mut p) = forward(params, inputs, hidden, outputs, x);
    let mut loss = 0.0;
    for (r, &class) in y.iter().enumerate() {
        loss -= p[(r, class)].max(1e-300).ln();
    }
    if !want_gradient {
        return (loss, None);
    }
    // dL/dz = p - onehot(y)
    for (r, &class) in y.iter().enumerate() {
        p[(r, class)] -= 1.0;
    }
    let dz = p;
    let (_, _, w2, _) = unpack(params, inputs, hidden, outputs);
    let dw2 = dz.transpose() * &h; // outputs x hidden
    let db2 = dz.row_sum();
    let mut dh = &dz * &w2; // rows x hidden
    dh.component_mul_assign(&h.map(|v| 1.0 - v * v));
    let dw1 = dh.transpose() * x; // hidden x inputs
    let db1 = dh.row_sum();
    let mut grad = Vec::with_capacity(params.len());
    for i in 0..hidden {
        grad.extend(dw1.row(i).iter());
    }
    grad.extend(db1.iter());
    for i in 0..outputs {
        grad.extend(dw2.row(i).iter());
    }
    grad.extend(db2.iter());
    (loss, Some(grad))
}

/// Mean cross-entropy and its gradient over all rows, computed on
/// `threads` threads (row blocks summed in a fixed order, so the result does
/// not depend on scheduling).
pub fn mean_loss_and_gradient(
    params: &[f64],
    shape: (usize, usize, usize),
    blocks: &[(DMatrix<f64>, Vec<usize>)],
    want_gradient: bool,
) -> (f64, Vec<f64>) {
    let rows: usize = blocks.iter().map(|(_, y)| y.len()).sum();
    let results: Vec<(f64, Option<Vec<f64>>)> = std::thread::scope(|s| {
        let handles: Vec<_> = blocks
            .iter()
            .map(|(x, y)| s.spawn(move || loss_and_gradient(params, shape, x, y, want_gradient)))
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or((f64::INFINITY, None)))
            .collect()
    });
    let n = rows.max(1) as f64;
    let mut loss = 0.0;
    let mut grad = vec![0.0; if want_gradient { params.len() } else { 0 }];
    for (l, g) in results {
        loss += l;
        if let Some(g) = g {
            for (a, b) in grad.iter_mut().zip(g) {
                *a += b;
            }
        }
    }
    for g in &mut grad {
        *g /= n;
    }
    (loss / n, grad)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_matches_finite_differences() {
        let mut rng = Rng::new(7);
        let (inputs, hidden, outputs) = (6, 5, 4);
        let net = Mlp::new_random(inputs, hidden, outputs, &mut rng);
        let mut params = net.params.clone();
        for p in &mut params {
            *p += rng.range(-0.3, 0.3); // non-zero biases too
        }
        let rows = 9;
        let x = DMatrix::from_fn(rows, inputs, |_, _| rng.normal());
        let y: Vec<usize> = (0..rows).map(|i| i % outputs).collect();
        let shape = (inputs, hidden, outputs);
        let (_, g) = loss_and_gradient(&params, shape, &x, &y, true);
        let g = g.expect("gradient requested");
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for k in 0..params.len() {
            let mut plus = params.clone();
            plus[k] += h;
            let mut minus = params.clone();
            minus[k] -= h;
            let (lp, _) = loss_and_gradient(&plus, shape, &x, &y, false);
            let (lm, _) = loss_and_gradient(&minus, shape, &x, &y, false);
            let numeric = (lp - lm) / (2.0 * h);
            let err = (numeric - g[k]).abs() / (1.0 + numeric.abs());
            worst = worst.max(err);
        }
        assert!(worst < 1e-6, "worst relative gradient error {worst}");
    }

    #[test]
    fn threaded_mean_equals_single_block() {
        let mut rng = Rng::new(3);
        let net = Mlp::new_random(4, 3, 3, &mut rng);
        let x = DMatrix::from_fn(10, 4, |_, _| rng.normal());
        let y: Vec<usize> = (0..10).map(|i| i % 3).collect();
        let whole = mean_loss_and_gradient(&net.params, (4, 3, 3), &[(x.clone(), y.clone())], true);
        let split = mean_loss_and_gradient(
            &net.params,
            (4, 3, 3),
            &[
                (x.rows(0, 4).into_owned(), y[..4].to_vec()),
                (x.rows(4, 6).into_owned(), y[4..].to_vec()),
            ],
            true,
        );
        assert!((whole.0 - split.0).abs() < 1e-12);
        for (a, b) in whole.1.iter().zip(&split.1) {
            assert!((a - b).abs() < 1e-12);
        }
    }
}
