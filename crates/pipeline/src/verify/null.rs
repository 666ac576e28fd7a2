//! `f` of the acceptance test: how many admissible poses a hypothesis of
//! clutter yields, measured once per model.

use nalgebra::Point2;

use itertag_core::Constellation;
use itertag_pose::Correspondence;

/// Smallest side of the square the clutter triples are drawn in, pixels
/// (a constellation smaller than this in the image is still drawn from a
/// patch where a P3P triple is well separated).
const MIN_CLUTTER_SIDE_PX: f64 = 20.0;

/// Smallest distance between the three points of a clutter triple, pixels:
/// candidates closer than this are one blob for the candidate stage, and
/// a triangle that small admits no pose of the part.
const MIN_CLUTTER_SEPARATION_PX: f64 = 10.0;

/// Measures `f` of the acceptance test: over `trials` random triples of
/// image points each given a random ordered triple of markers, the mean
/// number of P3P poses that are physical (in front, those marks facing the
/// camera) and admitted by the working range. The points are drawn as
/// clutter that looks like a part would: uniformly within a square the
/// size of the constellation's image at mid working distance, placed
/// uniformly on the image, at least `MIN_CLUTTER_SEPARATION_PX` (10 px) apart (another part's marks or a
/// dotted pattern; uniform points over the whole image would rarely admit
/// a pose, and would understate `f` tens of times). Seeded; a floor of
/// `1 / trials` keeps it positive.
pub fn null_admissible_rate(constellation: &Constellation, trials: usize, seed: u64) -> f64 {
    let mut rng = itertag_core::Rng::for_stream(seed, 0xadd1);
    let cam = &constellation.camera;
    let n = constellation.markers.len();
    let w = &constellation.working_range;
    let span = constellation
        .markers
        .iter()
        .flat_map(|a| {
            constellation
                .markers
                .iter()
                .map(move |b| (a.position_mm - b.position_mm).norm())
        })
        .fold(0.0, f64::max);
    let (width, height) = (f64::from(cam.width) - 1.0, f64::from(cam.height) - 1.0);
    let side = (cam.fx * span / (0.5 * (w.distance_mm[0] + w.distance_mm[1])))
        .clamp(MIN_CLUTTER_SIDE_PX, width.min(height));
    let mut admitted = 0usize;
    let mut done = 0usize;
    while done < trials {
        let (x0, y0) = (rng.range(0.0, width - side), rng.range(0.0, height - side));
        let pts: Vec<Point2<f64>> = (0..3)
            .map(|_| Point2::new(x0 + rng.range(0.0, side), y0 + rng.range(0.0, side)))
            .collect();
        if (pts[0] - pts[1]).norm() < MIN_CLUTTER_SEPARATION_PX
            || (pts[1] - pts[2]).norm() < MIN_CLUTTER_SEPARATION_PX
            || (pts[0] - pts[2]).norm() < MIN_CLUTTER_SEPARATION_PX
        {
            continue;
        }
        let a = rng.below(n);
        let mut b = rng.below(n - 1);
        if b >= a {
            b += 1;
        }
        let mut c = rng.below(n - 2);
        for taken in [a.min(b), a.max(b)] {
            if c >= taken {
                c += 1;
            }
        }
        done += 1;
        let triple = [
            Correspondence {
                marker: a,
                pixel: pts[0],
            },
            Correspondence {
                marker: b,
                pixel: pts[1],
            },
            Correspondence {
                marker: c,
                pixel: pts[2],
            },
        ];
        if let Ok(poses) = itertag_pose::p3p(constellation, &triple) {
            admitted += poses
                .iter()
                .filter(|p| constellation.working_range.admits(p))
                .count();
        }
    }
    (admitted as f64 / trials as f64).max(1.0 / trials as f64)
}
