//! The centre of a partly hidden mark from the visible arc of its outline.
//!
//! A mark cut by a straight edge (a step of the part, a tool's edge) shows
//! a disc minus a cap: its grey-weighted centroid moves away from the cut,
//! by 0.6-3 px on the rendered knuckle's step-clipped mark, where whole
//! marks are centred to 0.1 px. The outline of such a blob is an elliptic
//! arc plus a straight chord. Here the outline is found at half maximum
//! along rays from the centroid; when an ellipse through all of it fits
//! badly but a straight run of it (the chord) can be split off and the rest
//! fits an ellipse tightly, spanning more than half of it, the ellipse's
//! centre is the mark's. The cut is then placed where the profile across
//! the chord is midway between the levels either side (the chord itself,
//! at half the blob's peak, lies off the edge, into the occluder, when
//! that is brighter than the background). Otherwise (whole marks,
//! clutter, other shapes) there is no answer and the centroid stands.

use itertag_core::{Cut, GrayView};
use nalgebra::{Matrix5, Point2, Vector5};
use std::sync::OnceLock;

/// Rays cast from the centroid.
const RAYS: usize = 48;
/// Step along a ray, pixels.
const STEP_PX: f64 = 0.25;
/// An ellipse through every outline point fitting this well (RMS, pixels)
/// means an unclipped outline: nothing to do.
const WHOLE_RMS_PX: f64 = 0.12;
/// Outline points within this of the chord's line belong to it, pixels.
const CHORD_TOLERANCE_PX: f64 = 0.3;
/// Fewest rays on the chord (a shorter cut hardly moves the centroid).
const MIN_CHORD_RAYS: usize = 6;
/// Outline points this close to the chord's line (beyond its tolerance)
/// are left out of the arc: where the cut meets the outline, blur mixes
/// the two.
const CORNER_MARGIN_PX: f64 = 1.0;
/// Fewest arc points for the ellipse fit.
const MIN_ARC_POINTS: usize = 16;
/// Largest RMS of the arc about its fitted ellipse, pixels.
const ARC_RMS_PX: f64 = 0.12;
/// The ellipse through the whole outline must fit at least this many
/// times worse (RMS) than the one through the arc alone. Leaving a few
/// points out always tightens a fit a little: on whole marks of the real
/// 4-dot video, clean or through a noisy, compressing chain, the gain was
/// 1.0-1.6, while on the rendered knuckle's step-clipped marks, where the
/// arc's centre was the better one, it was 2.8 or more.
const MIN_RMS_GAIN: f64 = 2.0;
/// Smallest distance of the centre from the cut, pixels.
const MIN_CENTRE_MARGIN_PX: f64 = 1.0;
/// Smallest share of the ellipse seen.
const MIN_SEEN_FRACTION: f64 = 0.6;
/// Smallest marks (equivalent radius, pixels) whose outline is measured.
const MIN_RADIUS_PX: f64 = 3.0;
/// The profile across the cut is sampled this far either side of the
/// chord, pixels; the levels either side are its means over the outer
/// `EDGE_BAND_PX`.
const EDGE_REACH_PX: f64 = 3.0;
/// See `EDGE_REACH_PX`, pixels.
const EDGE_BAND_PX: f64 = 1.0;
/// Smallest step across the cut, as a fraction of the blob's contrast: a
/// fainter edge cannot place the cut.
const MIN_EDGE_STEP: f64 = 0.3;

/// A line through outline points: how many lie on it, one of them, and
/// its unit normal.
#[derive(Clone, Copy)]
struct Chord {
    count: usize,
    point: (f64, f64),
    normal: (f64, f64),
}

/// The rays' unit directions `(cos a, sin a)`, `a = 2 pi k / RAYS`,
/// computed once.
fn ray_directions() -> &'static [(f64, f64); RAYS] {
    static DIRECTIONS: OnceLock<[(f64, f64); RAYS]> = OnceLock::new();
    DIRECTIONS.get_or_init(|| {
        std::array::from_fn(|k| {
            let angle = std::f64::consts::TAU * k as f64 / RAYS as f64;
            (angle.cos(), angle.sin())
        })
    })
}

/// Bilinear grey level at `(x, y)`; `None` outside the image.
fn bilinear(image: GrayView<'_>, x: f64, y: f64) -> Option<f64> {
    let (x0, y0) = (x.floor(), y.floor());
    let (tx, ty) = (x - x0, y - y0);
    let (xi, yi) = (x0 as i64, y0 as i64);
    let v = |dx: i64, dy: i64| image.get(xi + dx, yi + dy).map(f64::from);
    let (a, b, c, d) = (v(0, 0)?, v(1, 0)?, v(0, 1)?, v(1, 1)?);
    Some((a * (1.0 - tx) + b * tx) * (1.0 - ty) + (c * (1.0 - tx) + d * tx) * ty)
}

/// A conic `a x^2 + b xy + c y^2 + d x + e y + f = 0` with `a + c = 1`,
/// fitted by least squares to points (relative to some origin); `None`
/// when degenerate or not an ellipse. Returns the coefficients.
fn fit_ellipse(points: &[(f64, f64)]) -> Option<[f64; 6]> {
    if points.len() < 5 {
        return None;
    }
    // Unknowns (a, b, d, e, f) with c = 1 - a:
    // a (x^2 - y^2) + b xy + d x + e y + f = -y^2.
    let mut ata = Matrix5::<f64>::zeros();
    let mut atb = Vector5::<f64>::zeros();
    for &(x, y) in points {
        let row = Vector5::new(x * x - y * y, x * y, x, y, 1.0);
        ata += row * row.transpose();
        atb += row * (-y * y);
    }
    let s = ata.cholesky()?.solve(&atb);
    let (a, b, d, e, f) = (s[0], s[1], s[2], s[3], s[4]);
    let c = 1.0 - a;
    let conic = [a, b, c, d, e, f];
    (b * b - 4.0 * a * c < 0.0 && conic.iter().all(|v| v.is_finite())).then_some(conic)
}

/// Centre of a conic (where its gradient vanishes).
fn conic_centre(q: &[f64; 6]) -> Option<(f64, f64)> {
    let [a, b, c, d, e, _] = *q;
    let det = 4.0 * a * c - b * b;
    if det.abs() < 1e-12 {
        return None;
    }
    Some(((b * e - 2.0 * c * d) / det, (b * d - 2.0 * a * e) / det))
}

/// Approximate geometric distance of a point from a conic (value over
/// gradient norm).
fn conic_distance(q: &[f64; 6], (x, y): (f64, f64)) -> f64 {
    let [a, b, c, d, e, f] = *q;
    let v = a * x * x + b * x * y + c * y * y + d * x + e * y + f;
    let gx = 2.0 * a * x + b * y + d;
    let gy = b * x + 2.0 * c * y + e;
    v.abs() / (gx * gx + gy * gy).sqrt().max(1e-12)
}

fn rms(q: &[f64; 6], points: &[(f64, f64)]) -> f64 {
    let s: f64 = points.iter().map(|&p| conic_distance(q, p).powi(2)).sum();
    (s / points.len().max(1) as f64).sqrt()
}

/// How far the edge lies from the chord (found at half the blob's peak),
/// along `n` (towards the seen side), pixels: where the profile across it,
/// at each chord point, is midway between the levels either side (the
/// median over the chord). The half-maximum line lies on the edge only
/// when the occluder shows the background's level; a brighter one pulls
/// it into the hidden side, by about a blur width. `None` when a profile
/// leaves the image or the step across the cut is faint.
fn edge_shift(
    image: GrayView<'_>,
    centroid: Point2<f64>,
    chord: &[(f64, f64)],
    n: (f64, f64),
    sign: f64,
    background: f64,
    peak: f64,
) -> Option<f64> {
    let steps = (2.0 * EDGE_REACH_PX / STEP_PX).round() as usize;
    let mut shifts: Vec<f64> = Vec::with_capacity(chord.len());
    for &s in chord {
        let mut profile: Vec<(f64, f64)> = Vec::with_capacity(steps + 1);
        for k in 0..=steps {
            let t = -EDGE_REACH_PX + k as f64 * STEP_PX;
            let v = bilinear(
                image,
                centroid.x + s.0 + t * n.0,
                centroid.y + s.1 + t * n.1,
            )?;
            profile.push((t, sign * (v - background)));
        }
        let band = |from: f64, to: f64| {
            let (sum, count) = profile
                .iter()
                .filter(|(t, _)| *t >= from - 1e-9 && *t <= to + 1e-9)
                .fold((0.0, 0usize), |(s, c), (_, v)| (s + v, c + 1));
            sum / count.max(1) as f64
        };
        let outside = band(-EDGE_REACH_PX, -EDGE_REACH_PX + EDGE_BAND_PX);
        let inside = band(EDGE_REACH_PX - EDGE_BAND_PX, EDGE_REACH_PX);
        if inside - outside < MIN_EDGE_STEP * peak {
            return None;
        }
        let mid = 0.5 * (inside + outside);
        // The crossing nearest the chord.
        let crossing = profile
            .windows(2)
            .filter(|w| (w[0].1 - mid) * (w[1].1 - mid) <= 0.0 && w[0].1 != w[1].1)
            .map(|w| w[0].0 + (mid - w[0].1) / (w[1].1 - w[0].1) * (w[1].0 - w[0].0))
            .min_by(|a, b| a.abs().total_cmp(&b.abs()))?;
        shifts.push(crossing);
    }
    if shifts.is_empty() {
        return None;
    }
    shifts.sort_by(f64::total_cmp);
    Some(shifts[shifts.len() / 2])
}

/// The chord of an outline (one point per ray, relative to the
/// centroid): the line through two outline points with the most points
/// within [`CHORD_TOLERANCE_PX`], found among pairs a few rays apart.
/// (The points' coordinates as arrays: the count vectorises.)
fn best_chord(points: &[(f64, f64)]) -> Option<Chord> {
    let xs: [f64; RAYS] = std::array::from_fn(|k| points[k].0);
    let ys: [f64; RAYS] = std::array::from_fn(|k| points[k].1);
    let mut best: Option<Chord> = None;
    for i in 0..RAYS {
        for gap in 3..=RAYS / 4 {
            let (p, q) = (points[i], points[(i + gap) % RAYS]);
            let (ux, uy) = (q.0 - p.0, q.1 - p.1);
            let len = (ux * ux + uy * uy).sqrt();
            if len < 1e-6 {
                continue;
            }
            let n = (-uy / len, ux / len);
            let count = xs
                .iter()
                .zip(&ys)
                .filter(|&(&x, &y)| ((x - p.0) * n.0 + (y - p.1) * n.1).abs() <= CHORD_TOLERANCE_PX)
                .count();
            if best.is_none_or(|b| count > b.count) {
                best = Some(Chord {
                    count,
                    point: p,
                    normal: n,
                });
            }
        }
    }
    best
}

/// Outline points at half maximum (`level` above `background`, signed
/// by `sign`), relative to `centroid`, one per ray where the ray leaves
/// the blob within `reach` (`at_centroid`: the contrast at the centroid);
/// `None` when a ray leaves the image.
fn outline(
    image: GrayView<'_>,
    centroid: Point2<f64>,
    sign: f64,
    background: f64,
    level: f64,
    at_centroid: f64,
    reach: f64,
) -> Option<Vec<(f64, f64)>> {
    let mut points: Vec<(f64, f64)> = Vec::with_capacity(RAYS);
    for &(dx, dy) in ray_directions() {
        let mut prev = (0.0, at_centroid);
        let mut t = STEP_PX;
        while t <= reach {
            let v =
                sign * (bilinear(image, centroid.x + t * dx, centroid.y + t * dy)? - background);
            if v < level {
                let frac = (prev.1 - level) / (prev.1 - v).max(1e-12);
                let r = prev.0 + frac * (t - prev.0);
                points.push((r * dx, r * dy));
                break;
            }
            prev = (t, v);
            t += STEP_PX;
        }
    }
    Some(points)
}

/// The share of the ellipse `q` (centre `(cx, cy)`) on the seen side of a
/// cut with unit normal `n` that lies `c_side` from the centre: in the
/// ellipse's own unit-circle frame the cut lies at `h = c_side / w` from
/// the centre (`w`: the ellipse's half-width across the cut), and a cap
/// `acos h - h sqrt(1 - h^2)` of `pi` is hidden. `None` for a conic that
/// is no real ellipse.
fn seen_fraction(q: &[f64; 6], (cx, cy): (f64, f64), n: (f64, f64), c_side: f64) -> Option<f64> {
    let [a, b, c, _, _, _] = *q;
    let det = a * c - 0.25 * b * b;
    let inside = -(a * cx * cx + b * cx * cy + c * cy * cy + q[3] * cx + q[4] * cy + q[5]);
    if det <= 0.0 || inside <= 0.0 {
        return None;
    }
    let w = (inside * (c * n.0 * n.0 - b * n.0 * n.1 + a * n.1 * n.1) / det).sqrt();
    let h = (c_side / w).clamp(-1.0, 1.0);
    Some(1.0 - (h.acos() - h * (1.0 - h * h).sqrt()) / std::f64::consts::PI)
}

/// The centre of a mark cut by a straight edge, from the arc of its
/// outline (module docs), and the cut; or `None` when the outline is whole, not an
/// ellipse plus a chord, or not measurable. `centroid`: the blob's
/// centroid; `r_eq`: its equivalent radius; `sign`: 1 for bright marks, -1
/// for dark; `background`: the local background grey level; `peak`: the
/// blob's contrast (signed, above background).
pub(crate) fn clipped_centre(
    image: GrayView<'_>,
    centroid: Point2<f64>,
    r_eq: f64,
    sign: f64,
    background: f64,
    peak: f64,
) -> Option<(Point2<f64>, Cut)> {
    if r_eq < MIN_RADIUS_PX || peak <= 0.0 {
        return None;
    }
    let level = 0.5 * peak;
    let reach = 3.0 * r_eq + 3.0;
    let at_centroid = sign * (bilinear(image, centroid.x, centroid.y)? - background);
    if at_centroid < level {
        return None;
    }
    let points = outline(image, centroid, sign, background, level, at_centroid, reach)?;
    if points.len() < RAYS {
        // Some ray never left the blob: it runs into something else.
        return None;
    }
    let whole_rms = fit_ellipse(&points).map_or(f64::INFINITY, |q| rms(&q, &points));
    if whole_rms <= WHOLE_RMS_PX {
        return None;
    }
    let best = best_chord(&points);
    let Chord {
        count,
        point: p,
        normal: mut n,
    } = best?;
    if count < MIN_CHORD_RAYS {
        return None;
    }
    // Orient the normal from the line towards the centroid (the origin).
    let offset = -(p.0 * n.0 + p.1 * n.1);
    if offset < 0.0 {
        n = (-n.0, -n.1);
    }
    let side = |s: (f64, f64)| (s.0 - p.0) * n.0 + (s.1 - p.1) * n.1;
    // The arc: every point well on the centroid's side of the line. (A
    // point beyond the line means the outline is not a disc minus a cap.)
    if points
        .iter()
        .any(|&s| side(s) < -CHORD_TOLERANCE_PX - CORNER_MARGIN_PX)
    {
        return None;
    }
    let arc: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|&s| side(s) > CHORD_TOLERANCE_PX + CORNER_MARGIN_PX)
        .collect();
    if arc.len() < MIN_ARC_POINTS {
        return None;
    }
    let q = fit_ellipse(&arc)?;
    let arc_rms = rms(&q, &arc);
    if arc_rms > ARC_RMS_PX || whole_rms < MIN_RMS_GAIN * arc_rms {
        return None;
    }
    let (cx, cy) = conic_centre(&q)?;
    // The cut hides a cap: the centre lies on the centroid's side of the
    // line but nearer the line than the centroid is, within the blob's
    // reach, and the whole ellipse is larger than what is seen.
    if !(side((cx, cy)) > 0.0 && side((cx, cy)) < side((0.0, 0.0))) || cx.hypot(cy) > r_eq {
        return None;
    }
    // The cut itself: the chord's line moved onto the edge.
    let chord: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|&s| side(s).abs() <= CHORD_TOLERANCE_PX)
        .collect();
    let shift = edge_shift(image, centroid, &chord, n, sign, background, peak)?;
    let p = (p.0 + shift * n.0, p.1 + shift * n.1);
    let c_side = (cx - p.0) * n.0 + (cy - p.1) * n.1;
    // Only clearly visible marks: the centre at least `MIN_CENTRE_MARGIN_PX`
    // inside the cut, and the share of the ellipse seen at least
    // `MIN_SEEN_FRACTION` (a mark whose centre or more than half of whose
    // disc is hidden is not visible, and near that line the pixels cannot
    // tell; `seen_fraction`).
    let seen = seen_fraction(&q, (cx, cy), n, c_side)?;
    if c_side < MIN_CENTRE_MARGIN_PX || seen < MIN_SEEN_FRACTION {
        return None;
    }
    // Axis ratio of the ellipse: square root of the ratio of the
    // eigenvalues of its quadratic form.
    let [a, b, c, _, _, _] = q;
    let mean = 0.5 * (a + c);
    let half_gap = (0.25 * (a - c) * (a - c) + 0.25 * b * b).sqrt();
    let axis_ratio = ((mean - half_gap) / (mean + half_gap)).max(0.0).sqrt();
    let cut = Cut {
        point_px: Point2::new(centroid.x + p.0, centroid.y + p.1),
        normal: [n.0, n.1],
        axis_ratio: Some(axis_ratio),
    };
    Some((Point2::new(centroid.x + cx, centroid.y + cy), cut))
}

#[cfg(test)]
mod tests {
    use super::*;
    use itertag_core::GrayImage;

    /// A bright ellipse (semi-axes `ax`, `ay`, rotated by `rot`) on a dark
    /// background, 4x supersampled; pixels with `hide(x, y)` show the
    /// background.
    fn paint(
        centre: (f64, f64),
        (ax, ay, rot): (f64, f64, f64),
        hide: impl Fn(f64, f64) -> bool,
    ) -> GrayImage {
        let (w, h) = (64usize, 64usize);
        let mut px = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut cover = 0.0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let (fx, fy) = (
                            x as f64 + (sx as f64 + 0.5) / 4.0 - 0.5,
                            y as f64 + (sy as f64 + 0.5) / 4.0 - 0.5,
                        );
                        let (dx, dy) = (fx - centre.0, fy - centre.1);
                        let (u, v) = (
                            dx * rot.cos() + dy * rot.sin(),
                            -dx * rot.sin() + dy * rot.cos(),
                        );
                        if (u / ax).powi(2) + (v / ay).powi(2) <= 1.0 && !hide(fx, fy) {
                            cover += 1.0 / 16.0;
                        }
                    }
                }
                px[y * w + x] = (30.0 + 200.0 * cover) as u8;
            }
        }
        GrayImage::new(w, h, px).expect("image")
    }

    fn centroid(img: &GrayImage) -> Point2<f64> {
        let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for y in 0..img.height() {
            for x in 0..img.width() {
                let v = f64::from(img.view().get(x as i64, y as i64).unwrap_or(0)) - 30.0;
                s += v;
                sx += v * x as f64;
                sy += v * y as f64;
            }
        }
        Point2::new(sx / s, sy / s)
    }

    #[test]
    fn a_disc_cut_by_an_edge_is_centred_by_its_arc() {
        let centre = (31.3, 30.6);
        // A straight edge 2.5 px from the centre hides the cap beyond it.
        let img = paint(centre, (8.0, 6.5, 0.4), |x, y| {
            0.8 * x + 0.6 * y > 0.8 * 31.3 + 0.6 * 30.6 + 2.5
        });
        let c = centroid(&img);
        let off = (c - Point2::new(centre.0, centre.1)).norm();
        assert!(off > 1.0, "the centroid moves off: {off}");
        let r_eq = (std::f64::consts::PI * 8.0 * 6.5 * 0.8 / std::f64::consts::PI).sqrt();
        let (got, cut) = clipped_centre(img.view(), c, r_eq, 1.0, 30.0, 200.0).expect("clipped");
        let err = (got - Point2::new(centre.0, centre.1)).norm();
        assert!(err < 0.2, "arc centre {got} off by {err}");
        // The cut: 2.5 px from the centre, the centre on its seen side.
        let side = cut.seen_side_px(&Point2::new(centre.0, centre.1));
        assert!((side - 2.5).abs() < 0.3, "{side}");
        // The whole mark's shape, not the flattened blob's: 6.5 / 8.
        let ratio = cut.axis_ratio.expect("axis ratio");
        assert!((ratio - 6.5 / 8.0).abs() < 0.03, "{ratio}");
    }

    /// `img` blurred by a Gaussian of `sigma` pixels (separable, clamped
    /// at the borders).
    fn blur(img: &GrayImage, sigma: f64) -> GrayImage {
        let (w, h) = (img.width(), img.height());
        let reach = (3.0 * sigma).ceil() as i64;
        let kernel: Vec<f64> = (-reach..=reach)
            .map(|k| (-0.5 * (k as f64 / sigma).powi(2)).exp())
            .collect();
        let total: f64 = kernel.iter().sum();
        let at = |x: i64, y: i64| f64::from(img.view().get(x, y).unwrap_or(0));
        let mut rows = vec![0.0; w * h];
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                rows[y as usize * w + x as usize] = (-reach..=reach)
                    .map(|k| kernel[(k + reach) as usize] * at((x + k).clamp(0, w as i64 - 1), y))
                    .sum::<f64>()
                    / total;
            }
        }
        let mut px = vec![0u8; w * h];
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let v: f64 = (-reach..=reach)
                    .map(|k| {
                        let yy = (y + k).clamp(0, h as i64 - 1) as usize;
                        kernel[(k + reach) as usize] * rows[yy * w + x as usize]
                    })
                    .sum::<f64>()
                    / total;
                px[y as usize * w + x as usize] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
        GrayImage::new(w, h, px).expect("image")
    }

    #[test]
    fn the_cut_is_placed_on_the_edge_of_a_bright_occluder() {
        // A disc of radius 8 (level 230 on 30) cut 2.5 px from its centre
        // by an occluder showing 120, blurred (sigma 1.2 px): half the
        // blob's peak lies off the edge, into the occluder.
        let centre = (31.3, 30.6);
        let normal = (0.8, 0.6);
        let mut img = paint(centre, (8.0, 8.0, 0.0), |x, y| {
            0.8 * x + 0.6 * y > 0.8 * 31.3 + 0.6 * 30.6 + 2.5
        });
        let mut px: Vec<u8> = Vec::with_capacity(64 * 64);
        for y in 0..64 {
            for x in 0..64 {
                let v = img.view().get(x, y).unwrap_or(0);
                // Occluder pixels (beyond the edge, away from the disc's
                // interior too) show 120.
                let d = 0.8 * x as f64 + 0.6 * y as f64 - (0.8 * 31.3 + 0.6 * 30.6 + 2.5);
                let cover = (d + 0.5).clamp(0.0, 1.0);
                px.push((f64::from(v) * (1.0 - cover) + 120.0 * cover).round() as u8);
            }
        }
        img = blur(&GrayImage::new(64, 64, px).expect("image"), 1.2);
        // Where half the peak lies along the normal through the centre.
        let view = img.view();
        let half = 30.0 + 0.5 * 200.0;
        let mut half_max_at = f64::NAN;
        let mut t = 0.0;
        while t < 8.0 {
            let v = bilinear(view, centre.0 + t * normal.0, centre.1 + t * normal.1).unwrap();
            if v < half {
                half_max_at = t;
                break;
            }
            t += 0.05;
        }
        assert!(
            half_max_at - 2.5 > 0.3,
            "half maximum {half_max_at:.2} px from the centre: the test needs it off the edge"
        );
        // The blob's centroid (above half maximum, as a region would be).
        let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for y in 0..64 {
            for x in 0..64 {
                if f64::from(view.get(x, y).unwrap_or(0)) > half {
                    n += 1.0;
                    sx += x as f64;
                    sy += y as f64;
                }
            }
        }
        let c = Point2::new(sx / n, sy / n);
        let (_, cut) = clipped_centre(view, c, 7.0, 1.0, 30.0, 200.0).expect("clipped");
        let side = cut.seen_side_px(&Point2::new(centre.0, centre.1));
        assert!((side - 2.5).abs() < 0.2, "cut {side:.2} px from the centre");
    }

    #[test]
    fn a_mark_cut_near_its_centre_gives_no_answer() {
        // The edge 0.5 px from the centre: about half the disc is hidden,
        // too close to the labels' line to call it visible.
        let img = paint((31.3, 30.6), (8.0, 6.5, 0.4), |x, y| {
            0.8 * x + 0.6 * y > 0.8 * 31.3 + 0.6 * 30.6 + 0.5
        });
        let c = centroid(&img);
        assert!(clipped_centre(img.view(), c, 5.0, 1.0, 30.0, 200.0).is_none());
    }

    #[test]
    fn whole_marks_and_other_shapes_give_no_answer() {
        let whole = paint((31.3, 30.6), (8.0, 6.5, 0.4), |_, _| false);
        let c = centroid(&whole);
        assert!(clipped_centre(whole.view(), c, 6.5, 1.0, 30.0, 200.0).is_none());
        // A square is not a disc minus a cap.
        let square = paint((31.3, 30.6), (40.0, 40.0, 0.0), |x, y| {
            (x - 31.3).abs() > 7.0 || (y - 30.6).abs() > 7.0
        });
        let c = centroid(&square);
        assert!(clipped_centre(square.view(), c, 7.9, 1.0, 30.0, 200.0).is_none());
    }
}
