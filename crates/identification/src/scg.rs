//! Scaled conjugate gradient (Møller 1993, "A scaled conjugate gradient
//! algorithm for fast supervised learning", Neural Networks 6:525-533), as
//! MATLAB's `trainscg` that the paper trained with: conjugate directions
//! with a Levenberg-Marquardt-style scale `lambda` instead of a line search;
//! the curvature along the direction is estimated from one extra gradient.

/// What the caller wants after an accepted step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    /// Keep going.
    Continue,
    /// Stop now (e.g. validation error stopped improving).
    Stop,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn axpy(w: &[f64], alpha: f64, p: &[f64]) -> Vec<f64> {
    w.iter().zip(p).map(|(a, b)| a + alpha * b).collect()
}

/// Minimises `f` (returning value and gradient) from `w`, for at most
/// `max_iterations` iterations. `on_step(iteration, weights, value)` is
/// called after every accepted step. Returns the last weights.
pub fn minimise(
    mut w: Vec<f64>,
    mut f: impl FnMut(&[f64], bool) -> (f64, Vec<f64>),
    max_iterations: usize,
    mut on_step: impl FnMut(usize, &[f64], f64) -> Control,
) -> Vec<f64> {
    const SIGMA: f64 = 5e-5;
    let n = w.len();
    let mut lambda = 5e-7;
    let mut lambda_bar = 0.0;
    let (mut e, g) = f(&w, true);
    let mut r: Vec<f64> = g.iter().map(|v| -v).collect();
    let mut p = r.clone();
    let mut success = true;
    let mut delta = 0.0;
    for k in 1..=max_iterations {
        let p2 = dot(&p, &p);
        if p2 <= f64::EPSILON * f64::EPSILON {
            break;
        }
        if success {
            let sigma = SIGMA / p2.sqrt();
            let (_, g_probe) = f(&axpy(&w, sigma, &p), true);
            // s = (E'(w + sigma p) - E'(w)) / sigma, with E'(w) = -r.
            // delta = p . s
            delta = g_probe
                .iter()
                .zip(&r)
                .zip(&p)
                .map(|((gp, rr), pp)| pp * (gp + rr) / sigma)
                .sum();
        }
        // Scale the curvature estimate.
        delta += (lambda - lambda_bar) * p2;
        if delta <= 0.0 {
            lambda_bar = 2.0 * (lambda - delta / p2);
            delta = -delta + lambda * p2;
            lambda = lambda_bar;
        }
        let mu = dot(&p, &r);
        let alpha = mu / delta;
        let w_new = axpy(&w, alpha, &p);
        let (e_new, g_new) = f(&w_new, true);
        let comparison = 2.0 * delta * (e - e_new) / (mu * mu);
        if comparison >= 0.0 && e_new.is_finite() {
            w = w_new;
            e = e_new;
            let r_new: Vec<f64> = g_new.iter().map(|v| -v).collect();
            lambda_bar = 0.0;
            success = true;
            if k % n == 0 {
                p = r_new.clone();
            } else {
                let beta = (dot(&r_new, &r_new) - dot(&r_new, &r)) / mu;
                p = r_new.iter().zip(&p).map(|(a, b)| a + beta * b).collect();
            }
            r = r_new;
            if comparison >= 0.75 {
                lambda *= 0.25;
            }
            if on_step(k, &w, e) == Control::Stop {
                break;
            }
        } else {
            lambda_bar = lambda;
            success = false;
        }
        if comparison < 0.25 {
            lambda += delta * (1.0 - comparison) / p2;
        }
        if !lambda.is_finite() || lambda > 1e100 {
            break;
        }
        if dot(&r, &r) == 0.0 {
            break;
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimises_the_rosenbrock_function() {
        let f = |w: &[f64], _: bool| {
            let (x, y) = (w[0], w[1]);
            let v = (1.0 - x).powi(2) + 100.0 * (y - x * x).powi(2);
            let g = vec![
                -2.0 * (1.0 - x) - 400.0 * x * (y - x * x),
                200.0 * (y - x * x),
            ];
            (v, g)
        };
        let w = minimise(vec![-1.2, 1.0], f, 5000, |_, _, _| Control::Continue);
        assert!(
            (w[0] - 1.0).abs() < 1e-4 && (w[1] - 1.0).abs() < 1e-4,
            "{w:?}"
        );
    }

    #[test]
    fn minimises_a_quadratic() {
        // Conjugate directions: an n-dimensional quadratic in about n steps.
        let a = [4.0, 1.0, 9.0, 2.5];
        let f = |w: &[f64], _: bool| {
            let v: f64 = w
                .iter()
                .zip(&a)
                .map(|(x, k)| 0.5 * k * (x - 1.0) * (x - 1.0))
                .sum();
            let g = w.iter().zip(&a).map(|(x, k)| k * (x - 1.0)).collect();
            (v, g)
        };
        let mut steps = 0;
        let w = minimise(vec![0.0; 4], f, 40, |k, _, _| {
            steps = k;
            Control::Continue
        });
        for x in w {
            assert!((x - 1.0).abs() < 1e-6);
        }
    }
}
