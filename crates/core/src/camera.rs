//! The pinhole camera with OpenCV's five-coefficient distortion model.
//!
//! Conventions (written once here, linked from everywhere else): image
//! coordinates are OpenCV's, `x` right, `y` down, the centre of the top-left
//! pixel at `(0, 0)`; the camera frame is OpenCV's, `x` right, `y` down, `z`
//! forward along the optical axis.

use nalgebra::{Matrix3, Point2, Point3, Vector3};
use serde_json::{Value, json};

/// Number of fixed-point iterations when inverting the distortion model.
/// OpenCV's `undistortPoints` uses 5; we use more and stop at convergence so
/// that even strong barrel distortion at the image corners inverts to 1e-9.
const UNDISTORT_MAX_ITERATIONS: usize = 50;

/// Convergence threshold of the distortion inversion, in normalised units.
const UNDISTORT_TOLERANCE: f64 = 1e-12;

/// Largest image width or height a camera may have, pixels.
pub const MAX_IMAGE_SIDE_PX: u32 = 1 << 15;

/// A camera value that breaks the rules every [`Camera`] keeps (the rules
/// the constellation config's `camera` is read with): which field, and
/// what is expected there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CameraFault {
    /// The field as the config's `camera` names it (`width`, `fx`,
    /// `distortion`, ...).
    pub field: &'static str,
    /// What the field must hold.
    pub expected: &'static str,
}

/// Intrinsics and distortion of the camera used at detection time.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along `x`, pixels.
    pub fx: f64,
    /// Focal length along `y`, pixels.
    pub fy: f64,
    /// Principal point `x`, pixels.
    pub cx: f64,
    /// Principal point `y`, pixels.
    pub cy: f64,
    /// OpenCV distortion `[k1, k2, p1, p2, k3]`.
    pub distortion: [f64; 5],
}

impl Camera {
    /// Checks the rules a camera must keep, the same the constellation
    /// config's `camera` is read with: an image of 1 to
    /// [`MAX_IMAGE_SIDE_PX`] pixels a side, finite focal lengths greater
    /// than 0, a finite principal point and finite distortion. A camera
    /// that passes can be written into a config and read back.
    pub fn check(&self) -> Result<(), CameraFault> {
        let side = "an image size from 1 to 32768 pixels";
        let focal = "a finite number greater than 0";
        let finite = "a finite number";
        let fault = |field, expected| Err(CameraFault { field, expected });
        if !(1..=MAX_IMAGE_SIDE_PX).contains(&self.width) {
            return fault("width", side);
        }
        if !(1..=MAX_IMAGE_SIDE_PX).contains(&self.height) {
            return fault("height", side);
        }
        for (field, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return fault(field, focal);
            }
        }
        for (field, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return fault(field, finite);
            }
        }
        if !self.distortion.iter().all(|k| k.is_finite()) {
            return fault("distortion", "an array of 5 finite numbers");
        }
        Ok(())
    }

    /// The camera as the constellation config's `camera` object.
    pub fn to_json_value(&self) -> Value {
        json!({
            "width": self.width, "height": self.height,
            "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
            "distortion": self.distortion,
        })
    }

    /// The intrinsic matrix `K`.
    pub fn intrinsic_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx, 0.0, self.cx, //
            0.0, self.fy, self.cy, //
            0.0, 0.0, 1.0,
        )
    }

    /// Whether all distortion coefficients are zero.
    pub fn is_distortion_free(&self) -> bool {
        self.distortion.iter().all(|&k| k == 0.0)
    }

    /// Applies the distortion model to normalised coordinates `(x, y) = (X/Z, Y/Z)`.
    pub fn distort_normalized(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        (xd, yd)
    }

    /// Projects a point in the camera frame (mm) to pixels, distortion
    /// included, as `cv::projectPoints` does. `None` when the point is not in
    /// front of the camera.
    pub fn project(&self, p_cam: &Point3<f64>) -> Option<Point2<f64>> {
        if p_cam.z.is_nan() || p_cam.z <= 0.0 {
            return None;
        }
        let (xd, yd) = self.distort_normalized(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
        Some(Point2::new(self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// The undistorted normalised coordinates `(X/Z, Y/Z)` of a pixel: the
    /// inverse of [`Camera::project`] up to depth. Same result as
    /// `cv::undistortPoints` without `R`/`P`, iterated to convergence.
    pub fn undistort(&self, pixel: &Point2<f64>) -> Point2<f64> {
        let xd = (pixel.x - self.cx) / self.fx;
        let yd = (pixel.y - self.cy) / self.fy;
        if self.is_distortion_free() {
            return Point2::new(xd, yd);
        }
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            let nx = (xd - dx) / radial;
            let ny = (yd - dy) / radial;
            let step = (nx - x).abs() + (ny - y).abs();
            x = nx;
            y = ny;
            if step < UNDISTORT_TOLERANCE {
                break;
            }
        }
        Point2::new(x, y)
    }

    /// The unit ray direction, in the camera frame, through a pixel.
    pub fn ray(&self, pixel: &Point2<f64>) -> Vector3<f64> {
        let n = self.undistort(pixel);
        Vector3::new(n.x, n.y, 1.0).normalize()
    }

    /// Whether a pixel position lies on the image (pixel centres run from
    /// `0` to `width - 1`; the image area from `-0.5` to `width - 0.5`).
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x < f64::from(self.width) - 0.5
            && pixel.y < f64::from(self.height) - 0.5
    }

    /// Every value in which `other` differs from this camera, a phrase
    /// each in the order size, K, distortion ("fy 1041.07 {mine}, 1000.0
    /// {theirs}"), numbers in their shortest round-trip form; empty when
    /// the two are the same camera.
    pub fn differences(&self, other: &Camera, mine: &str, theirs: &str) -> Vec<String> {
        let number = |v: f64| serde_json::to_string(&v).unwrap_or_else(|_| "null".into());
        let mut out = Vec::new();
        if (self.width, self.height) != (other.width, other.height) {
            out.push(format!(
                "image size {}x{} {mine}, {}x{} {theirs}",
                self.width, self.height, other.width, other.height
            ));
        }
        for (name, a, b) in [
            ("fx", self.fx, other.fx),
            ("fy", self.fy, other.fy),
            ("cx", self.cx, other.cx),
            ("cy", self.cy, other.cy),
        ] {
            if a != b {
                out.push(format!(
                    "{name} {} {mine}, {} {theirs}",
                    number(a),
                    number(b)
                ));
            }
        }
        let names = ["k1", "k2", "p1", "p2", "k3"];
        for ((name, a), b) in names.iter().zip(self.distortion).zip(other.distortion) {
            if a != b {
                out.push(format!(
                    "{name} {} {mine}, {} {theirs}",
                    number(a),
                    number(b)
                ));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_name_every_value_that_differs() {
        let a = Camera {
            width: 720,
            height: 576,
            fx: 1043.5182731,
            fy: 1041.0701944,
            cx: 362.147823,
            cy: 285.902114,
            distortion: [-0.08312, 0.1417, 0.000912, -0.000433, 0.0],
        };
        let mut b = a.clone();
        assert!(a.differences(&b, "here", "there").is_empty());
        b.width = 1280;
        b.fy = 1000.0;
        b.distortion[4] = 0.01;
        assert_eq!(
            a.differences(&b, "in the file", "there"),
            [
                "image size 720x576 in the file, 1280x576 there",
                "fy 1041.0701944 in the file, 1000.0 there",
                "k3 0.0 in the file, 0.01 there",
            ]
        );
    }

    fn distorted_camera() -> Camera {
        Camera {
            width: 720,
            height: 576,
            fx: 1150.0,
            fy: 1148.0,
            cx: 361.2,
            cy: 286.9,
            distortion: [-0.21, 0.12, 0.001, -0.0015, -0.03],
        }
    }

    /// Round-trip tolerance of distort/undistort: far below a pixel's 1e-3.
    const ROUND_TRIP_PX: f64 = 1e-6;

    #[test]
    fn undistort_inverts_project_over_the_whole_image() {
        let cam = distorted_camera();
        for v in (0..576).step_by(37) {
            for u in (0..720).step_by(41) {
                let px = Point2::new(f64::from(u), f64::from(v));
                let n = cam.undistort(&px);
                let back = cam.project(&Point3::new(n.x * 700.0, n.y * 700.0, 700.0));
                let back = back.expect("in front");
                assert!((back - px).norm() < ROUND_TRIP_PX, "{px} -> {back}");
            }
        }
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        let cam = distorted_camera();
        assert!(cam.project(&Point3::new(0.0, 0.0, -10.0)).is_none());
        assert!(cam.project(&Point3::new(1.0, 0.0, 0.0)).is_none());
        assert!(cam.project(&Point3::new(f64::NAN, 0.0, f64::NAN)).is_none());
    }
}
