//! Pose errors against ground truth (the paper's Tables IV and V).
//!
//! Accuracy of one estimate: `e_x, e_y, e_z` are the absolute differences of
//! the translation components (mm), `e_t` the norm of the difference;
//! `e_R` is the angle of the error rotation `R_gt^T R_est` (degrees) and
//! `e_a, e_b, e_c` the absolute Euler angles of that error rotation with
//! `R = Rz(c) Ry(b) Rx(a)`.
//!
//! Precision of repeated estimates at one pose (a `pose_group`), each the
//! sample standard deviation (divisor `n - 1`) about the group mean (data
//! contract, Scoring): `e_x, e_y, e_z` of the translation components, `e_t`
//! of the translation vector (`sqrt(sum |t_i - mean|^2 / (n - 1))`); `e_R`
//! of the angle between each estimate's rotation and the group's mean
//! rotation, and `e_a, e_b, e_c` of the Euler angles of those deviations.

use nalgebra::{Isometry3, Quaternion, Rotation3, UnitQuaternion, Vector3};
use serde::Serialize;

use itertag_core::pose::euler_abc;

/// The eight pose error figures (mm and degrees).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PoseErrors {
    /// Translation error norm (mm).
    pub e_t: f64,
    /// Translation error along x (mm).
    pub e_x: f64,
    /// Translation error along y (mm).
    pub e_y: f64,
    /// Translation error along z (mm).
    pub e_z: f64,
    /// Rotation error angle (degrees).
    #[serde(rename = "e_R")]
    pub e_r: f64,
    /// Euler angle a, about x (degrees).
    pub e_a: f64,
    /// Euler angle b, about y (degrees).
    pub e_b: f64,
    /// Euler angle c, about z (degrees).
    pub e_c: f64,
}

impl PoseErrors {
    /// The figures in the spec's order with their names.
    pub fn named(&self) -> [(&'static str, f64); 8] {
        [
            ("e_t", self.e_t),
            ("e_x", self.e_x),
            ("e_y", self.e_y),
            ("e_z", self.e_z),
            ("e_R", self.e_r),
            ("e_a", self.e_a),
            ("e_b", self.e_b),
            ("e_c", self.e_c),
        ]
    }
}

fn euler_deg(r: &Rotation3<f64>) -> (f64, f64, f64) {
    let (a, b, c) = euler_abc(r);
    (a.to_degrees(), b.to_degrees(), c.to_degrees())
}

/// Accuracy of one estimate against the truth.
pub fn accuracy(truth: &Isometry3<f64>, estimate: &Isometry3<f64>) -> PoseErrors {
    let dt = estimate.translation.vector - truth.translation.vector;
    let err = truth.rotation.inverse() * estimate.rotation;
    let (a, b, c) = euler_deg(&err.to_rotation_matrix());
    PoseErrors {
        e_t: dt.norm(),
        e_x: dt.x.abs(),
        e_y: dt.y.abs(),
        e_z: dt.z.abs(),
        e_r: err.angle().to_degrees(),
        e_a: a.abs(),
        e_b: b.abs(),
        e_c: c.abs(),
    }
}

/// Precision (spread) of repeated estimates of one pose, sample standard
/// deviations (`n - 1`); `None` for fewer than 2 estimates.
pub fn precision(estimates: &[Isometry3<f64>]) -> Option<PoseErrors> {
    if estimates.len() < 2 {
        return None;
    }
    let n = estimates.len() as f64;
    // Bessel's correction: the mean is estimated from the same samples.
    let dof = n - 1.0;
    let mean_t = estimates
        .iter()
        .fold(Vector3::zeros(), |a, e| a + e.translation.vector)
        / n;
    let var = estimates.iter().fold(Vector3::zeros(), |a, e| {
        let d = e.translation.vector - mean_t;
        a + d.component_mul(&d)
    }) / dof;
    // Mean rotation: normalised sum of sign-aligned quaternions.
    let first = estimates[0].rotation;
    let sum = estimates
        .iter()
        .fold(Quaternion::new(0.0, 0.0, 0.0, 0.0), |a, e| {
            let q = e.rotation.into_inner();
            if q.dot(&first.into_inner()) < 0.0 {
                a - q
            } else {
                a + q
            }
        });
    let mean_r = UnitQuaternion::from_quaternion(sum);
    let (mut r2, mut a2, mut b2, mut c2) = (0.0, 0.0, 0.0, 0.0);
    for e in estimates {
        let d = mean_r.inverse() * e.rotation;
        let (a, b, c) = euler_deg(&d.to_rotation_matrix());
        r2 += d.angle().to_degrees().powi(2);
        a2 += a * a;
        b2 += b * b;
        c2 += c * c;
    }
    Some(PoseErrors {
        e_t: var.sum().sqrt(),
        e_x: var.x.sqrt(),
        e_y: var.y.sqrt(),
        e_z: var.z.sqrt(),
        e_r: (r2 / dof).sqrt(),
        e_a: (a2 / dof).sqrt(),
        e_b: (b2 / dof).sqrt(),
        e_c: (c2 / dof).sqrt(),
    })
}

/// Mean and maximum of a set of values (`None` when empty).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MeanMax {
    /// Mean.
    pub mean: f64,
    /// Maximum.
    pub max: f64,
}

/// Mean and maximum of `values`; `None` when empty.
pub fn mean_max(values: &[f64]) -> Option<MeanMax> {
    if values.is_empty() {
        return None;
    }
    Some(MeanMax {
        mean: values.iter().sum::<f64>() / values.len() as f64,
        max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn accuracy_of_known_offsets() {
        let truth = Isometry3::from_parts(
            Translation3::new(10.0, -5.0, 600.0),
            UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
        );
        let delta = Rotation3::from_axis_angle(&Vector3::x_axis(), 2f64.to_radians());
        let est = Isometry3::from_parts(
            Translation3::new(13.0, -1.0, 600.0),
            truth.rotation * UnitQuaternion::from_rotation_matrix(&delta),
        );
        let e = accuracy(&truth, &est);
        assert!((e.e_t - 5.0).abs() < 1e-9 && (e.e_x - 3.0).abs() < 1e-9);
        assert!((e.e_y - 4.0).abs() < 1e-9 && e.e_z.abs() < 1e-9);
        assert!((e.e_r - 2.0).abs() < 1e-9 && (e.e_a - 2.0).abs() < 1e-9);
        assert!(e.e_b.abs() < 1e-9 && e.e_c.abs() < 1e-9);
    }

    #[test]
    fn euler_errors_are_those_of_r_gt_transposed_times_r_est() {
        let truth = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 600.0),
            UnitQuaternion::from_euler_angles(0.7, -0.4, 2.0),
        );
        // R_gt^T R_est = Rz(-3 deg) Ry(2 deg) Rx(1 deg): e_a, e_b, e_c = 1, 2, 3.
        let (a, b, c) = (1f64.to_radians(), 2f64.to_radians(), -3f64.to_radians());
        let delta = Rotation3::from_axis_angle(&Vector3::z_axis(), c)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), b)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), a);
        let est = Isometry3::from_parts(
            truth.translation,
            truth.rotation * UnitQuaternion::from_rotation_matrix(&delta),
        );
        let e = accuracy(&truth, &est);
        assert!((e.e_a - 1.0).abs() < 1e-9, "{e:?}");
        assert!((e.e_b - 2.0).abs() < 1e-9, "{e:?}");
        assert!((e.e_c - 3.0).abs() < 1e-9, "{e:?}");
        assert!((e.e_r - delta.angle().to_degrees()).abs() < 1e-9);
        assert!(e.e_t.abs() < 1e-9);
    }

    #[test]
    fn precision_of_a_symmetric_spread() {
        let base = UnitQuaternion::from_euler_angles(0.3, 0.1, -1.0);
        let make = |dz: f64, angle: f64| {
            Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 500.0 + dz),
                base * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle.to_radians()),
            )
        };
        // Deviations +-1 mm and +-0.5 deg about the mean: the sample
        // standard deviation is sqrt(2 * 1^2 / (2 - 1)) = sqrt(2) mm (the
        // population one would be 1 mm), and sqrt(2) * 0.5 deg.
        let p = precision(&[make(-1.0, -0.5), make(1.0, 0.5)]).expect("two estimates");
        let s2 = std::f64::consts::SQRT_2;
        assert!((p.e_z - s2).abs() < 1e-9 && (p.e_t - s2).abs() < 1e-9);
        assert!(p.e_x.abs() < 1e-9 && p.e_y.abs() < 1e-9);
        assert!((p.e_r - 0.5 * s2).abs() < 1e-6 && (p.e_c - 0.5 * s2).abs() < 1e-6);
        assert!(p.e_a.abs() < 1e-6 && p.e_b.abs() < 1e-6);
        // Three estimates 0, 1, 5 mm along x: mean 2, sample variance
        // (4 + 1 + 9) / 2 = 7.
        let at = |x: f64| Isometry3::from_parts(Translation3::new(x, 0.0, 500.0), base);
        let p = precision(&[at(0.0), at(1.0), at(5.0)]).expect("three estimates");
        assert!((p.e_x - 7f64.sqrt()).abs() < 1e-9 && (p.e_t - 7f64.sqrt()).abs() < 1e-9);
        assert!(precision(&[make(0.0, 0.0)]).is_none());
    }
}
