//! Impostor scenes: null data with power.
//!
//! A target-free render tests the false-alarm bound where a lie is hard to
//! make: almost nothing there looks like the part. The scenes here put
//! mark-like structure where the part would be, so that hypotheses reach
//! the acceptance test and the bound's promise can be checked on them:
//!
//! - [`Impostor::Decoys`]: a random layout of marks with the part's
//!   diameter and appearance and a count near the part's (its count -1 to
//!   +2, at least 4), on a plane of the part's extent (half the scenes) or
//!   on the part's own faces at random places (the other half), posed
//!   through the working range as the part would be. Nothing of the part
//!   is there: every marker is labelled not visible, no pose.
//! - [`Impostor::NearMisses`]: the part itself with one or two marks moved
//!   by 1-3 diameters within their face. The moved marks are labelled not
//!   visible at their true projection (a moved mark reported under its id
//!   is wrong by the contract's Scoring); the others keep their labels, so
//!   the set is scored, not a null set.
//! - [`Impostor::Spots`]: a field of `count` mark-sized spots on a plane
//!   twice the part's extent each way, no part: every marker not visible.
//!
//! Each scene is a pure function of (part, kind, seed, pose group); its
//! body (faces, texture, holes) is built around its own marks.

use itertag_core::{Constellation, Marker, Rng};
use nalgebra::{Point3, Unit, Vector3};

/// Salt separating impostor layouts from every other random stream.
const LAYOUT_SALT: u64 = 0x1a40_5708_1a40_5708;
/// Smallest centre distance between two decoy marks, in diameters.
const DECOY_SEPARATION_DIAMETERS: f64 = 2.5;
/// Smallest centre distance between two spots, in diameters.
const SPOT_SEPARATION_DIAMETERS: f64 = 1.6;
/// Draws tried per mark before a layout gives up on its spacing.
const PLACEMENT_TRIES: usize = 200;
/// Range of a near-miss move, in diameters.
pub const NEAR_MISS_MOVE_DIAMETERS: [f64; 2] = [1.0, 3.0];

/// Which kind of impostor scene to render (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Impostor {
    /// A random layout of part-like marks, no part.
    Decoys,
    /// The part with one or two marks moved by 1-3 diameters.
    NearMisses,
    /// A field of this many mark-sized spots, no part.
    Spots {
        /// Spots per scene, at least 1.
        count: usize,
    },
}

impl Impostor {
    /// The name the CLI gives the kind (`decoys`, `near-misses`, `spots`).
    pub fn as_str(self) -> &'static str {
        match self {
            Impostor::Decoys => "decoys",
            Impostor::NearMisses => "near-misses",
            Impostor::Spots { .. } => "spots",
        }
    }

    /// Whether the part is in the scene (its labels then keep their
    /// visibility and the pose is the true one).
    pub fn shows_part(self) -> bool {
        self == Impostor::NearMisses
    }
}

/// The marks of one impostor scene.
#[derive(Debug, Clone)]
pub(crate) struct Layout {
    /// The constellation to render: the part's camera, working range and
    /// mark style, with the scene's marks.
    pub(crate) scene: Constellation,
    /// For near-misses, per part marker (config order): whether it moved.
    pub(crate) moved: Vec<bool>,
}

/// The layout of pose group `group` of an impostor set of `part`.
pub(crate) fn layout(part: &Constellation, kind: Impostor, seed: u64, group: u64) -> Layout {
    let mut rng = Rng::for_stream(seed ^ LAYOUT_SALT, group);
    let mut scene = part.clone();
    let mut moved = vec![false; part.markers.len()];
    match kind {
        Impostor::Decoys => {
            let n = (part.markers.len() as i64 + rng.below(4) as i64 - 1).max(4) as usize;
            scene.markers = if rng.chance(0.5) {
                planar(part, n, 1.0, DECOY_SEPARATION_DIAMETERS, &mut rng)
            } else {
                on_part_faces(part, n, &mut rng)
            };
        }
        Impostor::Spots { count } => {
            scene.markers = planar(part, count.max(1), 2.0, SPOT_SEPARATION_DIAMETERS, &mut rng);
        }
        Impostor::NearMisses => {
            let k = if part.markers.len() > 4 && rng.chance(0.5) {
                2
            } else {
                1
            };
            let mut order: Vec<usize> = (0..part.markers.len()).collect();
            for i in 0..k {
                let j = i + rng.below(order.len() - i);
                order.swap(i, j);
            }
            for &i in &order[..k] {
                scene.markers[i] = moved_mark(part, &scene.markers, i, &mut rng);
                moved[i] = true;
            }
        }
    }
    Layout { scene, moved }
}

/// The part's extent: the bounding box of its marks, at least four
/// diameters across each way, centred where the marks are.
fn extent(part: &Constellation) -> (Point3<f64>, Vector3<f64>) {
    let d = part.marker.diameter_mm;
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for m in &part.markers {
        lo = lo.inf(&m.position_mm.coords);
        hi = hi.sup(&m.position_mm.coords);
    }
    let centre = Point3::from((lo + hi) / 2.0);
    let size = (hi - lo).map(|s| s.max(4.0 * d));
    (centre, size)
}

fn marker(id: usize, position_mm: Point3<f64>, normal: Unit<Vector3<f64>>) -> Marker {
    Marker {
        id: id as u32 + 1,
        position_mm,
        normal,
    }
}

fn far_enough(placed: &[Point3<f64>], p: &Point3<f64>, min: f64) -> bool {
    placed.iter().all(|q| (q - p).norm() >= min)
}

/// `n` marks on the plane `z = centre z`, facing `+z`, spread over the
/// part's extent in x and y times `scale`, at least `separation` diameters
/// apart where room allows.
fn planar(
    part: &Constellation,
    n: usize,
    scale: f64,
    separation: f64,
    rng: &mut Rng,
) -> Vec<Marker> {
    let (centre, size) = extent(part);
    let d = part.marker.diameter_mm;
    let half = size * (scale / 2.0);
    let mut placed: Vec<Point3<f64>> = Vec::with_capacity(n);
    for _ in 0..n {
        let mut p = centre;
        for _ in 0..PLACEMENT_TRIES {
            p = Point3::new(
                centre.x + rng.range(-half.x, half.x),
                centre.y + rng.range(-half.y, half.y),
                centre.z,
            );
            if far_enough(&placed, &p, separation * d) {
                break;
            }
        }
        placed.push(p);
    }
    placed
        .into_iter()
        .enumerate()
        .map(|(i, p)| marker(i, p, Vector3::z_axis()))
        .collect()
}

/// `n` marks on the part's faces: each on the plane of a random part mark,
/// at a random place within the part's extent of that mark's plane.
fn on_part_faces(part: &Constellation, n: usize, rng: &mut Rng) -> Vec<Marker> {
    let (_, size) = extent(part);
    let d = part.marker.diameter_mm;
    let reach = size.x.max(size.y) / 2.0;
    let mut placed: Vec<Point3<f64>> = Vec::with_capacity(n);
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let host = &part.markers[rng.below(part.markers.len())];
        let (u, v) = in_plane_axes(&host.normal);
        let mut p = host.position_mm;
        for _ in 0..PLACEMENT_TRIES {
            let (a, b) = (rng.range(-reach, reach), rng.range(-reach, reach));
            p = host.position_mm + u * a + v * b;
            if far_enough(&placed, &p, DECOY_SEPARATION_DIAMETERS * d) {
                break;
            }
        }
        placed.push(p);
        out.push(marker(i, p, host.normal));
    }
    out
}

/// Two unit axes spanning the plane normal to `normal`.
fn in_plane_axes(normal: &Unit<Vector3<f64>>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if normal.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = normal.cross(&helper).normalize();
    let v = normal.cross(&u);
    (u, v)
}

/// Part mark `i` moved by 1-3 diameters within its plane, at least 1.5
/// diameters from every other mark where room allows.
fn moved_mark(part: &Constellation, current: &[Marker], i: usize, rng: &mut Rng) -> Marker {
    let m = &part.markers[i];
    let d = part.marker.diameter_mm;
    let (u, v) = in_plane_axes(&m.normal);
    let mut p = m.position_mm;
    for _ in 0..PLACEMENT_TRIES {
        let angle = rng.range(0.0, std::f64::consts::TAU);
        let r = d * rng.range(NEAR_MISS_MOVE_DIAMETERS[0], NEAR_MISS_MOVE_DIAMETERS[1]);
        p = m.position_mm + (u * angle.cos() + v * angle.sin()) * r;
        let others: Vec<Point3<f64>> = current
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .map(|(_, o)| o.position_mm)
            .collect();
        if far_enough(&others, &p, 1.5 * d) {
            break;
        }
    }
    Marker {
        id: m.id,
        position_mm: p,
        normal: m.normal,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn part() -> Constellation {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/knuckle.json");
        Constellation::load(path).expect("knuckle config")
    }

    #[test]
    fn decoys_keep_the_style_and_a_count_near_the_parts() {
        let part = part();
        for group in 0..50 {
            let l = layout(&part, Impostor::Decoys, 3, group);
            let n = l.scene.markers.len();
            assert!(n >= 4 && n + 1 >= part.markers.len() && n <= part.markers.len() + 2);
            assert_eq!(l.scene.marker, part.marker);
            assert_eq!(l.scene.camera, part.camera);
            let d = part.marker.diameter_mm;
            for (a, ma) in l.scene.markers.iter().enumerate() {
                for mb in &l.scene.markers[a + 1..] {
                    assert!((ma.position_mm - mb.position_mm).norm() >= 2.0 * d);
                }
            }
        }
    }

    #[test]
    fn a_near_miss_moves_one_or_two_marks_by_one_to_three_diameters() {
        let part = part();
        let d = part.marker.diameter_mm;
        let mut twos = 0;
        for group in 0..60 {
            let l = layout(&part, Impostor::NearMisses, 9, group);
            let k = l.moved.iter().filter(|&&m| m).count();
            assert!(k == 1 || k == 2);
            twos += usize::from(k == 2);
            for (i, (a, b)) in part.markers.iter().zip(&l.scene.markers).enumerate() {
                assert_eq!(a.id, b.id);
                let moved = (a.position_mm - b.position_mm).norm();
                if l.moved[i] {
                    assert!((d * 0.999..=d * 3.001).contains(&moved), "{moved}");
                    assert!((b.position_mm - a.position_mm).dot(&a.normal).abs() < 1e-9);
                } else {
                    assert_eq!(moved, 0.0);
                }
            }
        }
        assert!(twos > 10 && twos < 50, "{twos}");
    }

    #[test]
    fn layouts_are_a_function_of_seed_and_group() {
        let part = part();
        let a = layout(&part, Impostor::Spots { count: 30 }, 5, 7);
        let b = layout(&part, Impostor::Spots { count: 30 }, 5, 7);
        let c = layout(&part, Impostor::Spots { count: 30 }, 5, 8);
        assert_eq!(a.scene.markers, b.scene.markers);
        assert_ne!(a.scene.markers, c.scene.markers);
        assert_eq!(a.scene.markers.len(), 30);
    }
}
