//! Drawing random poses from a [`WorkingRange`].
//!
//! The contract defines the range by four quantities, and we draw each
//! uniformly: the distance uniformly in `distance_mm`; the direction of the
//! object origin uniformly (in solid angle) over the cone of half-angle
//! `max_off_axis_deg` around the optical axis; the object's `-z` axis
//! uniformly (in solid angle) over the cone of half-angle `max_tilt_deg`
//! around the optical axis (the camera's viewing direction); and the roll
//! about the optical axis uniformly in `roll_deg`. At roll 0 and no tilt the
//! object's `x` axis points along the image's `x` and its `y` axis along the
//! image's `-y` (up).

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::config::WorkingRange;
use crate::rng::Rng;

/// A unit vector drawn uniformly (in solid angle) from the cone of half-angle
/// `max_angle_rad` around `+z`.
fn direction_in_cone(rng: &mut Rng, max_angle_rad: f64) -> Vector3<f64> {
    let cos_theta = 1.0 - rng.uniform() * (1.0 - max_angle_rad.cos());
    let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
    let phi = rng.range(0.0, std::f64::consts::TAU);
    Vector3::new(sin_theta * phi.cos(), sin_theta * phi.sin(), cos_theta)
}

impl WorkingRange {
    /// Draws an object-to-camera pose uniformly from the range.
    pub fn sample_object_to_camera(&self, rng: &mut Rng) -> Isometry3<f64> {
        let distance = rng.range(self.distance_mm[0], self.distance_mm[1]);
        let towards_origin = direction_in_cone(rng, self.max_off_axis_deg.to_radians());
        let minus_z = direction_in_cone(rng, self.max_tilt_deg.to_radians());
        let roll = rng
            .range(self.roll_deg[0], self.roll_deg[1].max(self.roll_deg[0]))
            .to_radians();

        // Facing the camera: object x -> camera x, y -> -y, z -> -z.
        let facing = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let rolled = Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
        let tilted = Rotation3::rotation_between(&Vector3::z(), &minus_z)
            .unwrap_or_else(Rotation3::identity);
        let rotation = tilted * rolled * facing;
        let t = towards_origin * distance;
        Isometry3::from_parts(
            Translation3::new(t.x, t.y, t.z),
            UnitQuaternion::from_rotation_matrix(&rotation),
        )
    }
}

/// How far outside the working range a pose may lie and still be taken for
/// a real one: the range describes planned operation, and a part is
/// sometimes seen a little beyond it. Distance is measured well (rendered
/// test poses: depth errors under 1%), so 10% either way; every pose the
/// range admits makes chance agreement likelier (`f` of the acceptance
/// test grows with it), and another part's marks fitting a pose 22% beyond
/// the range was a false identification with a 25% slack.
pub const RANGE_SLACK_DISTANCE: [f64; 2] = [0.9, 1.1];
/// Extra tilt (degrees) accepted beyond `max_tilt_deg`.
pub const RANGE_SLACK_TILT_DEG: f64 = 10.0;
/// Extra roll (degrees) accepted on each side of `roll_deg`.
pub const RANGE_SLACK_ROLL_DEG: f64 = 15.0;

/// The roll of a pose as [`WorkingRange::sample_object_to_camera`] defines
/// it (degrees, in `(-180, 180]`).
pub fn pose_roll_deg(object_to_camera: &Isometry3<f64>) -> f64 {
    let r = object_to_camera.rotation.to_rotation_matrix();
    let minus_z = r * -Vector3::z();
    let tilted =
        Rotation3::rotation_between(&Vector3::z(), &minus_z).unwrap_or_else(Rotation3::identity);
    let facing = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let rolled = tilted.inverse() * r * facing.inverse();
    let m = rolled.matrix();
    m[(1, 0)].atan2(m[(0, 0)]).to_degrees()
}

impl WorkingRange {
    /// Whether a pose is within the range, widened by the `RANGE_SLACK_*`
    /// margins (the off-axis angle is not checked: the image bounds limit it).
    pub fn admits(&self, object_to_camera: &Isometry3<f64>) -> bool {
        let (tilt, _, distance) = pose_geometry(object_to_camera);
        if distance < self.distance_mm[0] * RANGE_SLACK_DISTANCE[0]
            || distance > self.distance_mm[1] * RANGE_SLACK_DISTANCE[1]
            || tilt > self.max_tilt_deg + RANGE_SLACK_TILT_DEG
        {
            return false;
        }
        let span = self.roll_deg[1] - self.roll_deg[0];
        if span + 2.0 * RANGE_SLACK_ROLL_DEG >= 360.0 {
            return true;
        }
        let roll = pose_roll_deg(object_to_camera);
        let lo = self.roll_deg[0] - RANGE_SLACK_ROLL_DEG;
        // Compare on the circle: shift roll into [lo, lo + 360).
        let shifted = lo + (roll - lo).rem_euclid(360.0);
        shifted <= self.roll_deg[1] + RANGE_SLACK_ROLL_DEG
    }
}

/// The pose's tilt, off-axis angle, and distance, for checking samples.
pub fn pose_geometry(object_to_camera: &Isometry3<f64>) -> (f64, f64, f64) {
    let minus_z = object_to_camera.rotation * -Vector3::z();
    let t = object_to_camera.translation.vector;
    let tilt = minus_z.angle(&Vector3::z());
    let off_axis = t.angle(&Vector3::z());
    (tilt.to_degrees(), off_axis.to_degrees(), t.norm())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_poses_are_admitted_and_their_roll_recovered() {
        let range = WorkingRange {
            distance_mm: [450.0, 900.0],
            max_tilt_deg: 40.0,
            roll_deg: [-30.0, 60.0],
            max_off_axis_deg: 8.0,
        };
        let mut rng = Rng::new(5);
        for _ in 0..500 {
            let pose = range.sample_object_to_camera(&mut rng);
            assert!(range.admits(&pose));
            let roll = pose_roll_deg(&pose);
            assert!((-30.0 - 1e-6..=60.0 + 1e-6).contains(&roll), "roll {roll}");
        }
        let far = WorkingRange {
            distance_mm: [2000.0, 2100.0],
            ..range.clone()
        };
        let pose = far.sample_object_to_camera(&mut rng);
        assert!(!range.admits(&pose));
        let rolled = WorkingRange {
            roll_deg: [150.0, 170.0],
            ..range.clone()
        };
        let pose = rolled.sample_object_to_camera(&mut rng);
        assert!(!range.admits(&pose));
    }

    #[test]
    fn samples_stay_in_range_and_fill_it() {
        let range = WorkingRange {
            distance_mm: [450.0, 900.0],
            max_tilt_deg: 40.0,
            roll_deg: [-180.0, 180.0],
            max_off_axis_deg: 8.0,
        };
        let mut rng = Rng::new(11);
        let (mut max_tilt, mut max_off, mut dmin, mut dmax) = (0.0f64, 0.0f64, f64::MAX, 0.0f64);
        for _ in 0..5000 {
            let pose = range.sample_object_to_camera(&mut rng);
            let (tilt, off, d) = pose_geometry(&pose);
            assert!(tilt <= 40.0 + 1e-9 && off <= 8.0 + 1e-9);
            assert!((450.0..=900.0).contains(&d));
            max_tilt = max_tilt.max(tilt);
            max_off = max_off.max(off);
            dmin = dmin.min(d);
            dmax = dmax.max(d);
        }
        assert!(max_tilt > 39.0 && max_off > 7.8 && dmin < 460.0 && dmax > 890.0);
    }

    #[test]
    fn untilted_pose_faces_the_camera() {
        let range = WorkingRange {
            distance_mm: [500.0, 500.0],
            max_tilt_deg: 0.0,
            roll_deg: [0.0, 0.0],
            max_off_axis_deg: 0.0,
        };
        let pose = range.sample_object_to_camera(&mut Rng::new(1));
        let z = pose.rotation * Vector3::z();
        let y = pose.rotation * Vector3::y();
        assert!((z + Vector3::z()).norm() < 1e-12);
        assert!((y + Vector3::y()).norm() < 1e-12);
        assert!((pose.translation.vector - Vector3::new(0.0, 0.0, 500.0)).norm() < 1e-9);
    }
}
