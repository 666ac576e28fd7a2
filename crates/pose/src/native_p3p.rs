//! Native P3P (Grunert's solution, as reviewed by Haralick et al. 1994,
//! "Review and analysis of solutions of the three point perspective pose
//! estimation problem"), for the hypothesise-and-verify search: it runs
//! thousands of times per hard frame, and OpenCV's `solveP3P` spends most
//! of its ~15 us per call converting arguments.
//!
//! Inputs are unit bearing vectors in the camera frame (distortion already
//! removed) and the three model points. The distance `s1` along the first
//! ray and the ratios `v = s3 / s1`, `u = s2 / s1` follow from a quartic in
//! `v`; the rotation and translation from the orthonormal frames the
//! model and camera-frame triangles span. Every real root gives a
//! candidate; those with a point behind the camera or a poor fit are
//! dropped.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Relative residual (of the three side lengths) above which a root is
/// treated as spurious.
const MAX_SIDE_ERROR: f64 = 1e-6;

/// Iteration cap of the companion matrix's Schur decomposition.
const MAX_SCHUR_ITERATIONS: usize = 200;

/// Real roots of `a4 x^4 + a3 x^3 + a2 x^2 + a1 x + a0` (companion matrix
/// eigenvalues, then Newton polishing). Lower degrees when leading
/// coefficients vanish.
fn quartic_roots(a: [f64; 5]) -> Vec<f64> {
    if a.iter().any(|v| !v.is_finite()) {
        return Vec::new();
    }
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if scale == 0.0 || !scale.is_finite() {
        return Vec::new();
    }
    let c: Vec<f64> = a.iter().map(|v| v / scale).collect();
    // Drop vanishing leading coefficients.
    let first = c.iter().position(|v| v.abs() > 1e-12).unwrap_or(4);
    let c = &c[first..];
    let degree = c.len() - 1;
    if degree == 0 {
        return Vec::new();
    }
    let monic: Vec<f64> = c[1..].iter().map(|v| v / c[0]).collect();
    // Bounded iterations: nalgebra's `complex_eigenvalues` iterates without
    // limit and never ended on a degenerate input (found by the fuzz smoke
    // test). The quartic (the usual case) uses a fixed-size matrix: no heap.
    let entry = |i: usize, j: usize| {
        if i == 0 {
            -monic[j]
        } else if i == j + 1 {
            1.0
        } else {
            0.0
        }
    };
    use nalgebra::linalg::Schur;
    let eig: Option<Vec<nalgebra::Complex<f64>>> = if degree == 4 {
        Schur::try_new(
            nalgebra::Matrix4::from_fn(entry),
            f64::EPSILON,
            MAX_SCHUR_ITERATIONS,
        )
        .map(|s| s.complex_eigenvalues().iter().copied().collect())
    } else {
        let m = nalgebra::DMatrix::from_fn(degree, degree, entry);
        Schur::try_new(m, f64::EPSILON, MAX_SCHUR_ITERATIONS)
            .map(|s| s.complex_eigenvalues().iter().copied().collect())
    };
    let Some(eig) = eig else {
        return Vec::new();
    };
    let poly = |x: f64| c.iter().fold(0.0, |acc, k| acc * x + k);
    let dpoly = |x: f64| {
        c.iter()
            .take(degree)
            .enumerate()
            .fold(0.0, |acc, (i, k)| acc * x + k * (degree - i) as f64)
    };
    let mut out = Vec::new();
    for z in eig.iter() {
        // Near-double roots come back as a complex pair with a small
        // imaginary part: keep them (spurious ones fail the side check).
        if z.im.abs() > 1e-3 * (1.0 + z.re.abs()) {
            continue;
        }
        let mut x = z.re;
        for _ in 0..4 {
            let d = dpoly(x);
            if d.abs() < 1e-300 {
                break;
            }
            let step = poly(x) / d;
            x -= step;
            if step.abs() < 1e-15 * (1.0 + x.abs()) {
                break;
            }
        }
        if x.is_finite() {
            out.push(x);
        }
    }
    out
}

/// Gauss-Newton on the three law-of-cosines equations in the ray
/// distances (the quartic's root and the `u` formula lose digits near
/// double roots and when `cos gamma ~ v cos alpha`).
fn polish(s: [f64; 3], sides2: [f64; 3], cos: [f64; 3]) -> (f64, f64, f64) {
    let [a2, b2, c2] = sides2;
    let [ca, cb, cg] = cos;
    let mut x = Vector3::new(s[0], s[1], s[2]);
    for _ in 0..6 {
        let (s1, s2, s3) = (x[0], x[1], x[2]);
        let f = Vector3::new(
            s2 * s2 + s3 * s3 - 2.0 * s2 * s3 * ca - a2,
            s1 * s1 + s3 * s3 - 2.0 * s1 * s3 * cb - b2,
            s1 * s1 + s2 * s2 - 2.0 * s1 * s2 * cg - c2,
        );
        let j = Matrix3::new(
            0.0,
            2.0 * s2 - 2.0 * s3 * ca,
            2.0 * s3 - 2.0 * s2 * ca,
            2.0 * s1 - 2.0 * s3 * cb,
            0.0,
            2.0 * s3 - 2.0 * s1 * cb,
            2.0 * s1 - 2.0 * s2 * cg,
            2.0 * s2 - 2.0 * s1 * cg,
            0.0,
        );
        let Some(step) = j.lu().solve(&f) else { break };
        if !step.iter().all(|v| v.is_finite()) {
            break;
        }
        x -= step;
        if step.norm() < 1e-12 * x.norm() {
            break;
        }
    }
    (x[0], x[1], x[2])
}

/// The rigid motion taking `model` points onto `camera` points. P3P's
/// camera points reproduce the model's side lengths exactly, so the
/// orthonormal frames the two triangles span give the rotation directly
/// (no SVD); the centroids give the translation.
fn absolute_orientation(
    model: &[Point3<f64>; 3],
    camera: &[Vector3<f64>; 3],
) -> Option<Isometry3<f64>> {
    let frame = |a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>| -> Option<Matrix3<f64>> {
        let e1 = (b - a).try_normalize(1e-12)?;
        let u = c - a;
        let e2 = (u - e1 * u.dot(&e1)).try_normalize(1e-12)?;
        let e3 = e1.cross(&e2);
        Some(Matrix3::from_columns(&[e1, e2, e3]))
    };
    let fm = frame(model[0].coords, model[1].coords, model[2].coords)?;
    let fc = frame(camera[0], camera[1], camera[2])?;
    let r = fc * fm.transpose();
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let pm = (model[0].coords + model[1].coords + model[2].coords) / 3.0;
    let pc = (camera[0] + camera[1] + camera[2]) / 3.0;
    let t = pc - rotation * pm;
    Some(Isometry3::from_parts(Translation3::from(t), rotation))
}

/// The poses (up to 4) putting `model[i]` on the ray `bearing[i]` (unit
/// vectors, camera frame), every point in front of the camera.
pub fn grunert(model: &[Point3<f64>; 3], bearing: &[Vector3<f64>; 3]) -> Vec<Isometry3<f64>> {
    let a2 = (model[1] - model[2]).norm_squared();
    let b2 = (model[0] - model[2]).norm_squared();
    let c2 = (model[0] - model[1]).norm_squared();
    if a2 < 1e-18 || b2 < 1e-18 || c2 < 1e-18 {
        return Vec::new();
    }
    let cos_alpha = bearing[1].dot(&bearing[2]);
    let cos_beta = bearing[0].dot(&bearing[2]);
    let cos_gamma = bearing[0].dot(&bearing[1]);
    let (ca, cb, cg) = (cos_alpha, cos_beta, cos_gamma);
    let amc = (a2 - c2) / b2;
    let apc = (a2 + c2) / b2;
    let bmc = (b2 - c2) / b2;
    let bma = (b2 - a2) / b2;
    let a4 = (amc - 1.0).powi(2) - 4.0 * c2 / b2 * ca * ca;
    let a3 = 4.0 * (amc * (1.0 - amc) * cb - (1.0 - apc) * ca * cg + 2.0 * c2 / b2 * ca * ca * cb);
    let a2c = 2.0
        * (amc * amc - 1.0 + 2.0 * amc * amc * cb * cb + 2.0 * bmc * ca * ca
            - 4.0 * apc * ca * cb * cg
            + 2.0 * bma * cg * cg);
    let a1 = 4.0 * (-amc * (1.0 + amc) * cb + 2.0 * a2 / b2 * cg * cg * cb - (1.0 - apc) * ca * cg);
    let a0 = (1.0 + amc).powi(2) - 4.0 * a2 / b2 * cg * cg;
    let mut out = Vec::new();
    for v in quartic_roots([a4, a3, a2c, a1, a0]) {
        if v <= 0.0 {
            continue;
        }
        let den = 2.0 * (cg - v * ca);
        if den.abs() < 1e-12 {
            continue;
        }
        let u = ((-1.0 + amc) * v * v - 2.0 * amc * cb * v + 1.0 + amc) / den;
        if u <= 0.0 {
            continue;
        }
        let q = 1.0 + v * v - 2.0 * v * cb;
        if q <= 0.0 {
            continue;
        }
        let s1 = (b2 / q).sqrt();
        let (s1, s2, s3) = polish([s1, u * s1, v * s1], [a2, b2, c2], [ca, cb, cg]);
        if s1 <= 0.0 || s2 <= 0.0 || s3 <= 0.0 {
            continue;
        }
        let cam = [bearing[0] * s1, bearing[1] * s2, bearing[2] * s3];
        // Spurious roots (from squaring) do not reproduce the sides.
        let side_err = ((cam[1] - cam[2]).norm_squared() - a2).abs() / a2
            + ((cam[0] - cam[2]).norm_squared() - b2).abs() / b2
            + ((cam[0] - cam[1]).norm_squared() - c2).abs() / c2;
        if side_err.is_nan() || side_err >= MAX_SIDE_ERROR {
            continue;
        }
        let Some(pose) = absolute_orientation(model, &cam) else {
            continue;
        };
        if pose.translation.vector.iter().all(|x| x.is_finite())
            && model.iter().all(|p| (pose * p).z > 0.0)
        {
            out.push(pose);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use itertag_core::Rng;

    #[test]
    fn recovers_random_poses() {
        let mut rng = Rng::new(3);
        let mut worst = 0.0f64;
        for trial in 0..500 {
            let model = [
                Point3::new(
                    rng.range(-80.0, 80.0),
                    rng.range(-80.0, 80.0),
                    rng.range(-20.0, 20.0),
                ),
                Point3::new(
                    rng.range(-80.0, 80.0),
                    rng.range(-80.0, 80.0),
                    rng.range(-20.0, 20.0),
                ),
                Point3::new(
                    rng.range(-80.0, 80.0),
                    rng.range(-80.0, 80.0),
                    rng.range(-20.0, 20.0),
                ),
            ];
            let axis = Vector3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            );
            let truth = Isometry3::from_parts(
                Translation3::new(
                    rng.range(-60.0, 60.0),
                    rng.range(-60.0, 60.0),
                    rng.range(300.0, 1200.0),
                ),
                UnitQuaternion::from_scaled_axis(axis * rng.range(0.0, 3.0)),
            );
            let bearing = [
                (truth * model[0]).coords.normalize(),
                (truth * model[1]).coords.normalize(),
                (truth * model[2]).coords.normalize(),
            ];
            let sols = grunert(&model, &bearing);
            let best = sols
                .iter()
                .map(|p| {
                    (p.translation.vector - truth.translation.vector).norm()
                        + (p.rotation.inverse() * truth.rotation).angle() * 1000.0
                })
                .fold(f64::INFINITY, f64::min);
            // Nearly degenerate triangles (tiny area) are ill-posed: skip.
            let area = (model[1] - model[0]).cross(&(model[2] - model[0])).norm();
            // Error in mm plus mrad.
            if area > 500.0 {
                assert!(
                    best < 1e-6,
                    "trial {trial}: best error {best}, {} solutions",
                    sols.len()
                );
                worst = worst.max(best);
            }
        }
        assert!(worst < 1e-6);
    }

    #[test]
    fn degenerate_input_ends_with_no_roots() {
        assert!(quartic_roots([f64::NAN, 1.0, 0.0, 0.0, 1.0]).is_empty());
        assert!(quartic_roots([1e308, f64::INFINITY, 0.0, 0.0, 1.0]).is_empty());
        assert!(quartic_roots([0.0; 5]).is_empty());
        let nan = Vector3::new(f64::NAN, 0.0, 1.0);
        let p = Point3::new(1.0, 2.0, 3.0);
        let q = Point3::new(-1.0, 0.0, 3.0);
        let r = Point3::new(0.0, -2.0, 3.0);
        assert!(grunert(&[p, q, r], &[nan, nan, nan]).is_empty());
    }

    #[test]
    fn quartic_roots_of_known_polynomial() {
        // (x - 1)(x - 2)(x + 3)(x^2 + 1) is quintic; use (x-1)(x-2)(x+3)(x-0.5).
        let roots = quartic_roots([1.0, -0.5, -7.0, 9.5, -3.0]);
        let mut r = roots.clone();
        r.sort_by(f64::total_cmp);
        let want = [-3.0, 0.5, 1.0, 2.0];
        assert_eq!(r.len(), 4, "{roots:?}");
        for (a, b) in r.iter().zip(want) {
            assert!((a - b).abs() < 1e-9, "{r:?}");
        }
    }
}
