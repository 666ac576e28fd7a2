//! Where a pose puts each mark: the one place the "in front of and facing
//! the camera" test, the projected diameter and the viewing angle of a
//! mark are computed, for every stage that predicts marks from a pose (the
//! renderer's labels, the verifier, the searches, the ambiguity lint and
//! the scorer's match tolerance).

use nalgebra::{Isometry3, Point2, Point3, Vector3};

use crate::config::Constellation;

/// How one mark of a constellation appears under a pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpectedMark {
    /// Index of the mark in [`Constellation::markers`].
    pub marker: usize,
    /// The mark's centre in the camera frame, mm.
    pub camera_mm: Point3<f64>,
    /// The mark's outward normal in the camera frame (unit).
    pub normal_camera: Vector3<f64>,
    /// The centre's projection, distortion included (`None` when the centre
    /// is not in front of the camera); it may lie outside the image.
    pub centre_px: Option<Point2<f64>>,
    /// The mark's projected diameter `fx * diameter_mm / z`, pixels
    /// (meaningless, possibly negative or infinite, when `z <= 0`).
    pub diameter_px: f64,
    /// In front of the camera (`z > 0`) with its outward normal pointing
    /// towards the camera: the face carrying the mark can be seen.
    pub facing: bool,
}

impl ExpectedMark {
    /// The predicted centre when the mark can be seen: facing the camera
    /// and its centre on the image (occlusion is not modelled).
    pub fn visible_centre(&self, constellation: &Constellation) -> Option<Point2<f64>> {
        if !self.facing {
            return None;
        }
        self.centre_px.filter(|q| constellation.camera.contains(q))
    }

    /// The predicted centre when the mark faces the camera, wherever it
    /// projects (on the image or off it).
    pub fn facing_centre(&self) -> Option<Point2<f64>> {
        if self.facing { self.centre_px } else { None }
    }

    /// The cosine of the angle between the viewing ray and the mark's
    /// normal (1: seen head-on; the axis ratio of its projected disc),
    /// unclamped.
    pub fn view_cosine(&self) -> f64 {
        -self.normal_camera.dot(&self.camera_mm.coords.normalize())
    }
}

impl Constellation {
    /// How mark `m` appears under `object_to_camera` (see [`ExpectedMark`]).
    ///
    /// # Panics
    /// When `m` is not a marker index.
    pub fn expected_mark(&self, object_to_camera: &Isometry3<f64>, m: usize) -> ExpectedMark {
        let marker = &self.markers[m];
        let p: Point3<f64> = object_to_camera * marker.position_mm;
        let n = object_to_camera.rotation * marker.normal.into_inner();
        ExpectedMark {
            marker: m,
            camera_mm: p,
            normal_camera: n,
            centre_px: self.camera.project(&p),
            diameter_px: self.camera.fx * self.marker.diameter_mm / p.z,
            facing: p.z > 0.0 && n.dot(&p.coords) < 0.0,
        }
    }

    /// How every mark appears under `object_to_camera`, in marker order.
    ///
    /// ```
    /// use itertag_core::Constellation;
    /// use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    ///
    /// let c = Constellation::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/knuckle.json"))?;
    /// // The part 700 mm straight ahead, turned so that its marks (normals
    /// // +z on the part) face the camera.
    /// let turn = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    /// let pose = Isometry3::from_parts(Translation3::new(0.0, 0.0, 700.0), turn);
    /// for e in c.expected_marks(&pose) {
    ///     if let Some(q) = e.visible_centre(&c) {
    ///         println!("mark {} at ({:.1}, {:.1}), {:.1} px across", c.markers[e.marker].id, q.x, q.y, e.diameter_px);
    ///     }
    /// }
    /// assert!(c.expected_marks(&pose).iter().any(|e| e.visible_centre(&c).is_some()));
    /// # Ok::<(), itertag_core::CoreError>(())
    /// ```
    pub fn expected_marks(&self, object_to_camera: &Isometry3<f64>) -> Vec<ExpectedMark> {
        (0..self.markers.len())
            .map(|m| self.expected_mark(object_to_camera, m))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn constellation() -> Constellation {
        let text = r#"{
          "format": "itertag-constellation/1", "name": "t",
          "marker": {"appearance": "bright", "diameter_mm": 10},
          "markers": [
            {"id": 1, "position_mm": [0, 0, 0], "normal": [0, 0, -1]},
            {"id": 2, "position_mm": [50, 0, 0], "normal": [0, 0, -1]},
            {"id": 3, "position_mm": [0, 50, 0], "normal": [0, 0, 1]},
            {"id": 4, "position_mm": [5000, 0, 0], "normal": [0, 0, -1]}
          ],
          "camera": {"width": 640, "height": 480, "fx": 800, "fy": 800, "cx": 320, "cy": 240},
          "working_range": {"distance_mm": [500, 1500], "max_tilt_deg": 60,
                            "roll_deg": [-180, 180], "max_off_axis_deg": 30}
        }"#;
        Constellation::from_json_str(text, std::path::Path::new("t.json")).expect("config")
    }

    #[test]
    fn head_on_marks_project_with_their_diameter_and_face_the_camera() {
        let c = constellation();
        let pose = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1000.0),
            UnitQuaternion::identity(),
        );
        let e = c.expected_marks(&pose);
        assert_eq!(e.len(), 4);
        // Mark 1 on the optical axis: the principal point, 800 * 10 / 1000 px.
        let q = e[0].visible_centre(&c).expect("mark 1 visible");
        assert!((q.x - 320.0).abs() < 1e-12 && (q.y - 240.0).abs() < 1e-12);
        assert!((e[0].diameter_px - 8.0).abs() < 1e-12);
        assert!((e[0].view_cosine() - 1.0).abs() < 1e-12);
        // 50 mm to the side at 1 m: 40 px right.
        let q = e[1].visible_centre(&c).expect("mark 2 visible");
        assert!((q.x - 360.0).abs() < 1e-9);
        // Mark 3 faces away: in front, projected, but not visible.
        assert!(!e[2].facing && e[2].centre_px.is_some());
        assert!(e[2].visible_centre(&c).is_none() && e[2].facing_centre().is_none());
        // Mark 4 faces the camera but projects off the image.
        assert!(e[3].facing && e[3].visible_centre(&c).is_none());
        assert!(e[3].facing_centre().is_some());
    }

    #[test]
    fn a_mark_behind_the_camera_is_neither_projected_nor_facing() {
        let c = constellation();
        let pose = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, -1000.0),
            UnitQuaternion::identity(),
        );
        let e = c.expected_mark(&pose, 0);
        assert!(!e.facing && e.centre_px.is_none() && e.visible_centre(&c).is_none());
    }

    #[test]
    fn a_tilted_mark_is_foreshortened_by_the_cosine_of_its_viewing_angle() {
        let c = constellation();
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 60f64.to_radians());
        let pose = Isometry3::from_parts(Translation3::new(0.0, 0.0, 1000.0), tilt);
        let e = c.expected_mark(&pose, 0);
        assert!(e.facing);
        assert!((e.view_cosine() - 0.5).abs() < 1e-12);
    }
}
