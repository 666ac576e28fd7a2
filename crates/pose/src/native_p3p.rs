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

/// Bisection-safeguarded Newton iterations per bracketed root (bisection
/// alone halves a bracket of at most `2 * 10^13` below `1e-15` in ~90).
const MAX_ROOT_ITERATIONS: usize = 120;

/// A local extremum that stops short of zero still counts as a (near-double)
/// root when the complex pair it stands for has an imaginary part below
/// this, relative to `1 + |x|`: the roots of a P3P quartic meet in pairs as
/// the pose passes a critical configuration, and rounding can lift the
/// touching point off the axis (spurious ones fail the side check).
const NEAR_DOUBLE_IM: f64 = 1e-3;

/// Horner evaluation of `c` (highest degree first) and its derivative.
fn eval(c: &[f64], x: f64) -> (f64, f64) {
    let (mut p, mut d) = (0.0, 0.0);
    for &k in c {
        d = d * x + p;
        p = p * x + k;
    }
    (p, d)
}

/// The real root of `c` in `[lo, hi]`, where `c` changes sign:
/// Newton steps, replaced by bisection whenever they leave the bracket.
fn bracketed_root(c: &[f64], mut lo: f64, mut hi: f64, p_lo: f64) -> f64 {
    let lo_negative = p_lo < 0.0;
    let mut x = 0.5 * (lo + hi);
    for _ in 0..MAX_ROOT_ITERATIONS {
        let (p, d) = eval(c, x);
        if p == 0.0 {
            return x;
        }
        if (p < 0.0) == lo_negative {
            lo = x;
        } else {
            hi = x;
        }
        let newton = x - p / d;
        let next = if d != 0.0 && newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        if (next - x).abs() <= 1e-15 * (1.0 + x.abs()) || hi - lo <= 1e-15 * (1.0 + x.abs()) {
            return next;
        }
        x = next;
    }
    x
}

/// At most `N` values held inline, without allocating: the roots and
/// the poses of one P3P solve (the search runs millions of them). Reads as
/// a slice; iterates by value.
#[derive(Clone, Copy, Debug)]
pub struct Few<T: Copy, const N: usize> {
    items: [T; N],
    len: usize,
}

impl<T: Copy, const N: usize> Few<T, N> {
    /// An empty list (`fill` only initialises the unused slots).
    fn new(fill: T) -> Self {
        Few {
            items: [fill; N],
            len: 0,
        }
    }

    /// Appends `value`. The capacity is sized so that it is never
    /// exceeded; a value past it would be dropped.
    fn push(&mut self, value: T) {
        debug_assert!(self.len < N, "Few: capacity {N} exceeded");
        if self.len < N {
            self.items[self.len] = value;
            self.len += 1;
        }
    }
}

impl<T: Copy, const N: usize> std::ops::Deref for Few<T, N> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.items[..self.len]
    }
}

impl<T: Copy, const N: usize> IntoIterator for Few<T, N> {
    type Item = T;
    type IntoIter = std::iter::Take<std::array::IntoIter<T, N>>;
    fn into_iter(self) -> Self::IntoIter {
        self.items.into_iter().take(self.len)
    }
}

impl<'a, T: Copy, const N: usize> IntoIterator for &'a Few<T, N> {
    type Item = &'a T;
    type IntoIter = std::slice::Iter<'a, T>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

/// Real roots of a polynomial of degree at most 4: at most two per
/// bracket (a touching critical point and a sign change), four brackets.
type Roots = Few<f64, 8>;

/// The poses of one P3P solve: one per root, at most.
pub type Poses = Few<Isometry3<f64>, 8>;

/// Sorted real roots of the polynomial `c` (highest degree first, leading
/// coefficient nonzero, degree at most 4), near-double roots included
/// ([`NEAR_DOUBLE_IM`]): the roots are bracketed between the derivative's
/// real roots (found the same way) and Cauchy's bound, then refined.
fn real_roots(c: &[f64]) -> Roots {
    let mut roots = Roots::new(0.0);
    let degree = c.len() - 1;
    match degree {
        0 => return roots,
        1 => {
            roots.push(-c[1] / c[0]);
            return roots;
        }
        _ => {}
    }
    let mut derivative = [0.0; 4];
    for (i, k) in c[..degree].iter().enumerate() {
        derivative[i] = k * (degree - i) as f64;
    }
    let mut second = [0.0; 3];
    for (i, k) in derivative[..degree - 1].iter().enumerate() {
        second[i] = k * (degree - 1 - i) as f64;
    }
    let (derivative, second) = (&derivative[..degree], &second[..degree - 1]);
    let bound = 1.0 + c[1..].iter().fold(0.0f64, |m, k| m.max((k / c[0]).abs()));
    let mut points = Few::<f64, 10>::new(0.0);
    points.push(-bound);
    for x in real_roots(derivative) {
        if x.abs() < bound {
            points.push(x);
        }
    }
    points.push(bound);
    let push = |roots: &mut Roots, x: f64| {
        if roots
            .last()
            .is_none_or(|&r| (x - r).abs() > 1e-12 * (1.0 + x.abs()))
        {
            roots.push(x);
        }
    };
    for (i, pair) in points.windows(2).enumerate() {
        let (lo, hi) = (pair[0], pair[1]);
        let (p_lo, _) = eval(c, lo);
        let (p_hi, _) = eval(c, hi);
        // A critical point on or near the axis (not the outer bounds).
        if i > 0 {
            let (curv, _) = eval(second, lo);
            let touching = p_lo == 0.0
                || (curv != 0.0
                    && (2.0 * p_lo / curv) >= 0.0
                    && (2.0 * p_lo / curv).sqrt() <= NEAR_DOUBLE_IM * (1.0 + lo.abs()));
            if touching {
                push(&mut roots, lo);
            }
        }
        if p_lo != 0.0 && p_hi != 0.0 && (p_lo < 0.0) != (p_hi < 0.0) {
            push(&mut roots, bracketed_root(c, lo, hi, p_lo));
        }
    }
    roots
}

/// Real roots of `a4 x^4 + a3 x^3 + a2 x^2 + a1 x + a0`, sorted ([`real_roots`]:
/// bracketed by the derivative's roots, Newton with bisection; about 10x
/// faster than the companion matrix's eigenvalues this replaced). Lower
/// degrees when leading coefficients vanish.
fn quartic_roots(a: [f64; 5]) -> Roots {
    let mut out = Roots::new(0.0);
    if a.iter().any(|v| !v.is_finite()) {
        return out;
    }
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if scale == 0.0 || !scale.is_finite() {
        return out;
    }
    let c: [f64; 5] = a.map(|v| v / scale);
    // Drop vanishing leading coefficients.
    let first = c.iter().position(|v| v.abs() > 1e-12).unwrap_or(4);
    for x in real_roots(&c[first..]) {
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
pub fn grunert(model: &[Point3<f64>; 3], bearing: &[Vector3<f64>; 3]) -> Poses {
    let mut out = Poses::new(Isometry3::identity());
    let a2 = (model[1] - model[2]).norm_squared();
    let b2 = (model[0] - model[2]).norm_squared();
    let c2 = (model[0] - model[1]).norm_squared();
    if a2 < 1e-18 || b2 < 1e-18 || c2 < 1e-18 {
        return out;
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
    fn double_and_near_double_roots_are_kept() {
        // (x - 1)^2 (x - 2)(x + 3) = x^4 - x^3 - 7x^2 + 13x - 6.
        let r = quartic_roots([1.0, -1.0, -7.0, 13.0, -6.0]);
        assert_eq!(r.len(), 3, "{r:?}");
        for (a, b) in r.iter().zip([-3.0, 1.0, 2.0]) {
            assert!((a - b).abs() < 1e-6, "{r:?}");
        }
        // ((x - 1)^2 + 1e-8)(x - 2)(x + 3): a pair 1e-4 off the axis is
        // kept, one 0.1 off is not.
        let poly = |e: f64| {
            // (x^2 - 2x + 1 + e)(x^2 + x - 6)
            [1.0, -1.0, -7.0 + e, 13.0 + e, -6.0 - 6.0 * e]
        };
        let near = quartic_roots(poly(1e-8));
        assert_eq!(near.len(), 3, "{near:?}");
        assert!((near[1] - 1.0).abs() < 1e-6, "{near:?}");
        let far = quartic_roots(poly(1e-2));
        assert_eq!(far.len(), 2, "{far:?}");
    }

    #[test]
    fn roots_match_the_companion_matrix_on_random_quartics() {
        let mut rng = Rng::new(3);
        for _ in 0..2000 {
            let a: [f64; 5] = std::array::from_fn(|_| rng.range(-10.0, 10.0));
            let ours = quartic_roots(a);
            let m = nalgebra::Matrix4::from_fn(|i, j| {
                if i == 0 {
                    -a[j + 1] / a[0]
                } else if i == j + 1 {
                    1.0
                } else {
                    0.0
                }
            });
            let mut theirs: Vec<f64> = m
                .complex_eigenvalues()
                .iter()
                .filter(|z| z.im.abs() < 1e-9)
                .map(|z| z.re)
                .collect();
            theirs.sort_by(f64::total_cmp);
            // Every well-separated real eigenvalue is found, and every
            // root found is a root.
            for t in &theirs {
                assert!(
                    ours.iter().any(|o| (o - t).abs() < 1e-6 * (1.0 + t.abs())),
                    "{a:?}: {ours:?} vs {theirs:?}"
                );
            }
            for &o in &ours {
                let (p, _) = eval(&a, o);
                let size: f64 = a
                    .iter()
                    .enumerate()
                    .map(|(i, k)| k.abs() * o.abs().powi(4 - i as i32))
                    .sum();
                assert!(p.abs() <= 1e-3 * size.max(1.0), "{a:?}: {o} -> {p}");
            }
        }
    }

    #[test]
    fn quartic_roots_of_known_polynomial() {
        // (x - 1)(x - 2)(x + 3)(x^2 + 1) is quintic; use (x-1)(x-2)(x+3)(x-0.5).
        let roots = quartic_roots([1.0, -0.5, -7.0, 9.5, -3.0]);
        let mut r = roots.to_vec();
        r.sort_by(f64::total_cmp);
        let want = [-3.0, 0.5, 1.0, 2.0];
        assert_eq!(r.len(), 4, "{roots:?}");
        for (a, b) in r.iter().zip(want) {
            assert!((a - b).abs() < 1e-9, "{r:?}");
        }
    }
}
