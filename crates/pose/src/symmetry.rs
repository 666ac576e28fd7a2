//! Exact symmetries of a layout: rigid motions of the object that map its
//! marks (positions and normals) onto each other.
//!
//! If a rotation `S` of the object carries every mark `i` onto mark
//! `pi(i)`, then the pose `P S^-1` puts mark `pi(i)` exactly where `P` puts
//! mark `i`: the two poses make the same image with the ids permuted, and
//! no image can tell them apart. Whether that matters depends on the
//! working range: a square of four marks is unambiguous if the roll is
//! limited to +-40 degrees (the twins are 90 degrees apart), and its ids
//! cannot be known at all with roll free. [`symmetries`] finds every such
//! motion and measures, over views drawn from the working range, how often
//! the twin pose is also admitted by it.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use itertag_core::{Constellation, Rng};

/// Two mark positions closer than this fraction of the layout's span are
/// taken to coincide (layouts are specified to well under a millimetre).
const POSITION_TOLERANCE: f64 = 1e-3;

/// Normals within this angle (degrees) are taken to be the same.
const NORMAL_TOLERANCE_DEG: f64 = 1.0;

/// A rigid motion of the object that maps the layout onto itself.
#[derive(Clone, Debug, Serialize)]
pub struct Symmetry {
    /// `(id, id it is mistaken for)` for every mark the motion moves, by id.
    pub swaps: Vec<(u32, u32)>,
    /// Rotation angle, degrees (in `(0, 180]`).
    pub angle_deg: f64,
    /// Rotation axis in object coordinates (unit).
    pub axis: [f64; 3],
    /// Of the views sampled from the working range, the share whose twin
    /// pose (`P S^-1`) the working range also admits: where the ids
    /// cannot be known.
    pub admitted_fraction: f64,
    /// Views sampled.
    pub views: usize,
    /// The motion, object to object (`p -> S p`).
    #[serde(skip)]
    pub motion: Isometry3<f64>,
    /// `permutation[i]`: the marker index mark `i` is carried onto.
    #[serde(skip)]
    pub permutation: Vec<usize>,
}

impl Symmetry {
    /// The swaps as text: `1<->3, 2<->4` for exchanges, `1->2->3->4->1`
    /// for longer cycles.
    pub fn describe_swaps(&self) -> String {
        let mut seen: Vec<u32> = Vec::new();
        let mut parts = Vec::new();
        for &(a, _) in &self.swaps {
            if seen.contains(&a) {
                continue;
            }
            let mut cycle = vec![a];
            let mut next = a;
            while let Some(&(_, b)) = self.swaps.iter().find(|(x, _)| *x == next) {
                if b == a {
                    break;
                }
                cycle.push(b);
                next = b;
            }
            seen.extend(&cycle);
            if cycle.len() == 2 {
                parts.push(format!("{}<->{}", cycle[0], cycle[1]));
            } else {
                let mut text: Vec<String> = cycle.iter().map(u32::to_string).collect();
                text.push(a.to_string());
                parts.push(text.join("->"));
            }
        }
        parts.join(", ")
    }
}

/// The proper rotation (and translation) taking `from` onto `to` in the
/// least-squares sense (Kabsch).
fn rigid_fit(from: &[Point3<f64>], to: &[Point3<f64>]) -> Isometry3<f64> {
    let n = from.len() as f64;
    let cf = from.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let ct = to.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut h = Matrix3::zeros();
    for (a, b) in from.iter().zip(to) {
        h += (a.coords - cf) * (b.coords - ct).transpose();
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Isometry3::identity();
    };
    let mut d = Matrix3::identity();
    if (v_t.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = v_t.transpose() * d * u.transpose();
    let rotation = Rotation3::from_matrix_unchecked(r);
    let t = ct - rotation * cf;
    Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// Every non-trivial rigid motion mapping the layout onto itself, with
/// how often the working range admits the twin pose (over `views` poses
/// drawn from it, seeded). Layouts whose marks all lie on one line have
/// no well-defined motion and are reported as having none (a pose needs
/// marks off the line anyway).
pub fn symmetries(constellation: &Constellation, views: usize, seed: u64) -> Vec<Symmetry> {
    let marks = &constellation.markers;
    let n = marks.len();
    let positions: Vec<Point3<f64>> = marks.iter().map(|m| m.position_mm).collect();
    let span = positions
        .iter()
        .flat_map(|a| positions.iter().map(move |b| (a - b).norm()))
        .fold(0.0, f64::max);
    if n < 3 || span <= 0.0 {
        return Vec::new();
    }
    // The reference triple: the widest triangle.
    let mut reference: Option<([usize; 3], f64)> = None;
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                let area = (positions[j] - positions[i])
                    .cross(&(positions[k] - positions[i]))
                    .norm();
                if reference.is_none_or(|r| area > r.1) {
                    reference = Some(([i, j, k], area));
                }
            }
        }
    }
    let Some((reference, area)) = reference else {
        return Vec::new();
    };
    if area <= 1e-9 * span * span {
        return Vec::new();
    }
    let tolerance = POSITION_TOLERANCE * span;
    let cos_normal = NORMAL_TOLERANCE_DEG.to_radians().cos();
    let from: Vec<Point3<f64>> = reference.iter().map(|&i| positions[i]).collect();
    let mut found: Vec<Vec<usize>> = Vec::new();
    let mut out = Vec::new();
    for a in 0..n {
        for b in 0..n {
            for c in 0..n {
                if a == b || b == c || a == c || [a, b, c] == reference {
                    continue;
                }
                let to = [positions[a], positions[b], positions[c]];
                let motion = rigid_fit(&from, &to);
                // Every mark onto some mark, facing the same way.
                let permutation: Option<Vec<usize>> = (0..n)
                    .map(|i| {
                        let p = motion * positions[i];
                        let normal = motion.rotation * marks[i].normal.into_inner();
                        (0..n).find(|&j| {
                            (positions[j] - p).norm() <= tolerance
                                && normal.dot(&marks[j].normal.into_inner()) >= cos_normal
                        })
                    })
                    .collect();
                let Some(permutation) = permutation else {
                    continue;
                };
                let mut sorted = permutation.clone();
                sorted.sort_unstable();
                sorted.dedup();
                let identity = permutation.iter().enumerate().all(|(i, &j)| i == j);
                if sorted.len() != n || identity || found.contains(&permutation) {
                    continue;
                }
                found.push(permutation.clone());
                let (axis, angle) = motion
                    .rotation
                    .axis_angle()
                    .map_or(([0.0, 0.0, 1.0], 0.0), |(axis, angle)| {
                        ([axis.x, axis.y, axis.z], angle)
                    });
                let admitted_fraction = admitted(constellation, &motion, views, seed);
                out.push(Symmetry {
                    swaps: (0..n)
                        .filter(|&i| permutation[i] != i)
                        .map(|i| (marks[i].id, marks[permutation[i]].id))
                        .collect(),
                    angle_deg: angle.to_degrees(),
                    axis,
                    admitted_fraction,
                    views,
                    motion,
                    permutation,
                });
            }
        }
    }
    out
}

/// The share of `views` working-range poses `P` whose twin `P S^-1` the
/// working range admits.
fn admitted(
    constellation: &Constellation,
    motion: &Isometry3<f64>,
    views: usize,
    seed: u64,
) -> f64 {
    if views == 0 {
        return 0.0;
    }
    let range = &constellation.working_range;
    let mut rng = Rng::for_stream(seed, 0x5e_11);
    let inverse = motion.inverse();
    let admitted = (0..views)
        .filter(|_| {
            let pose = range.sample_object_to_camera(&mut rng);
            range.admits(&(pose * inverse))
        })
        .count();
    admitted as f64 / views as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout(points: &[(f64, f64)], roll_deg: [f64; 2]) -> Constellation {
        let markers: Vec<String> = points
            .iter()
            .enumerate()
            .map(|(i, (x, y))| format!(r#"{{"id": {}, "position_mm": [{x}, {y}, 0.0]}}"#, i + 1))
            .collect();
        let text = format!(
            r#"{{"format": "itertag-constellation/1", "name": "t",
            "marker": {{"appearance": "bright", "diameter_mm": 6.0}},
            "markers": [{}],
            "camera": {{"width": 720, "height": 576, "fx": 1150.0, "fy": 1150.0, "cx": 359.5, "cy": 287.5}},
            "working_range": {{"distance_mm": [500.0, 900.0], "max_tilt_deg": 30.0,
                "roll_deg": [{}, {}], "max_off_axis_deg": 5.0}}}}"#,
            markers.join(","),
            roll_deg[0],
            roll_deg[1]
        );
        Constellation::from_json_str(&text, std::path::Path::new("t.json")).expect("config")
    }

    #[test]
    fn a_square_has_three_rotations_and_free_roll_admits_them_all() {
        let square = [(-40.0, -40.0), (40.0, -40.0), (40.0, 40.0), (-40.0, 40.0)];
        let s = symmetries(&layout(&square, [-180.0, 180.0]), 200, 1);
        let mut angles: Vec<i64> = s.iter().map(|s| s.angle_deg.round() as i64).collect();
        angles.sort_unstable();
        assert_eq!(angles, vec![90, 90, 180]);
        assert!(s.iter().all(|s| s.admitted_fraction == 1.0));
        let half = s.iter().find(|s| s.angle_deg > 170.0).expect("180 degrees");
        assert_eq!(half.describe_swaps(), "1<->3, 2<->4");
        assert!((half.axis[2].abs() - 1.0).abs() < 1e-9, "about the normal");
        // Roll limited to +-20 degrees: the twins lie 90 or 180 degrees off.
        let limited = symmetries(&layout(&square, [-20.0, 20.0]), 200, 1);
        assert_eq!(limited.len(), 3);
        assert!(limited.iter().all(|s| s.admitted_fraction == 0.0));
    }

    #[test]
    fn a_rectangle_has_one_rotation_and_an_irregular_layout_none() {
        let rectangle = [(-70.0, -60.0), (70.0, -60.0), (70.0, 60.0), (-70.0, 60.0)];
        let s = symmetries(&layout(&rectangle, [-180.0, 180.0]), 50, 1);
        assert_eq!(s.len(), 1);
        assert!((s[0].angle_deg - 180.0).abs() < 1e-6);
        let irregular = [
            (0.0, 0.0),
            (50.0, 3.0),
            (47.0, 41.0),
            (-8.0, 33.0),
            (20.0, 60.0),
        ];
        assert!(symmetries(&layout(&irregular, [-180.0, 180.0]), 50, 1).is_empty());
    }

    #[test]
    fn a_twelve_mark_ring_has_the_square_rotations() {
        let mut points = Vec::new();
        let corners = [(-45.0, -45.0), (45.0, -45.0), (45.0, 45.0), (-45.0, 45.0)];
        for i in 0..4 {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            for t in [0.0, 1.0 / 3.0, 2.0 / 3.0] {
                points.push((a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t));
            }
        }
        let s = symmetries(&layout(&points, [-180.0, 180.0]), 50, 1);
        assert_eq!(s.len(), 3);
        let quarter = s
            .iter()
            .find(|s| (s.angle_deg - 90.0).abs() < 1e-6)
            .expect("90");
        assert_eq!(quarter.swaps.len(), 12, "every mark moves");
    }
}
