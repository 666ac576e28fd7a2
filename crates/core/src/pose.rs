//! Rigid poses: the object-to-camera transform and its `rvec`/`tvec` form.
//!
//! Convention: `p_cam = R(rvec) * p_obj + tvec`, where `R(rvec)` is the
//! Rodrigues rotation of `rvec` (radians) and `tvec` is in millimetres,
//! exactly as `cv::solvePnP` returns it. We carry the transform as an
//! [`Isometry3`] named `object_to_camera` wherever it appears.
//!
//! Euler angles `(a, b, c)` for the error tables follow `R = Rz(c) Ry(b) Rx(a)`.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Builds the object-to-camera transform from OpenCV's `rvec` (Rodrigues,
/// radians) and `tvec` (mm).
pub fn object_to_camera_from_rvec_tvec(rvec: [f64; 3], tvec: [f64; 3]) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_scaled_axis(Vector3::from(rvec));
    Isometry3::from_parts(Translation3::new(tvec[0], tvec[1], tvec[2]), rotation)
}

/// OpenCV's `rvec` (Rodrigues, radians) and `tvec` (mm) of an object-to-camera transform.
pub fn rvec_tvec(object_to_camera: &Isometry3<f64>) -> ([f64; 3], [f64; 3]) {
    let r = object_to_camera.rotation.scaled_axis();
    let t = object_to_camera.translation.vector;
    ([r.x, r.y, r.z], [t.x, t.y, t.z])
}

/// Euler angles `(a, b, c)` in radians with `R = Rz(c) * Ry(b) * Rx(a)`.
pub fn euler_abc(rotation: &Rotation3<f64>) -> (f64, f64, f64) {
    // nalgebra's (roll, pitch, yaw) is exactly R = Rz(yaw) Ry(pitch) Rx(roll).
    rotation.euler_angles()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rvec_round_trip() {
        let rvec = [0.3, -1.2, 2.1];
        let tvec = [12.0, -5.0, 640.0];
        let iso = object_to_camera_from_rvec_tvec(rvec, tvec);
        let (r, t) = rvec_tvec(&iso);
        for k in 0..3 {
            assert!((r[k] - rvec[k]).abs() < 1e-12);
            assert!((t[k] - tvec[k]).abs() < 1e-12);
        }
    }

    #[test]
    fn euler_convention_is_zyx() {
        let (a, b, c) = (0.1, -0.2, 0.3);
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), c)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), b)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), a);
        let (ea, eb, ec) = euler_abc(&r);
        assert!((ea - a).abs() < 1e-12 && (eb - b).abs() < 1e-12 && (ec - c).abs() < 1e-12);
    }
}
