//! Per-region features and the sub-pixel centre.

use itertag_core::geometry::{convex_hull, polygon_area};
use itertag_core::{Appearance, Candidate, CandidateFeatures, GrayView, HalfMaxBlob};
use nalgebra::Point2;
use std::sync::OnceLock;

use crate::mser::Region;

/// Inner ring around a region, in equivalent radii: `[a r + b, a r + c]`.
const RING_SCALE: f64 = 1.5;
const RING_INNER_PX: f64 = 1.0;
const RING_OUTER_PX: f64 = 4.0;
/// Outer ring (halo or surroundings), in equivalent radii.
const OUTER_RING: (f64, f64) = (2.5, 3.5);
/// Grey level from which a pixel counts as saturated.
const SATURATED: u8 = 250;

/// The upper median (the element at `len / 2` in sorted order); reorders
/// `values`.
fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mid = values.len() / 2;
    *values.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// Visits the grey levels in the annulus `r0..r1` around `c`, excluding
/// region pixels, row by row.
///
/// Only the pixels that can lie in the annulus are visited: per row, the
/// span of the outer circle widened by a pixel, less the inner circle's
/// span narrowed by a pixel (a margin far beyond any rounding of these
/// bounds), so every pixel skipped fails the exact distance test applied
/// to those visited, and the values and their order are those of testing
/// the whole square.
fn for_annulus(
    image: GrayView<'_>,
    c: (f64, f64),
    r0: f64,
    r1: f64,
    inside: &impl Fn(i64, i64) -> bool,
    mut visit: impl FnMut(u8),
) {
    let reach = r1.ceil() as i64;
    let (cx, cy) = (c.0.round() as i64, c.1.round() as i64);
    let (r0_sq, r1_sq) = (r0 * r0, r1 * r1);
    let (last_x, last_y) = (image.width() as i64 - 1, image.height() as i64 - 1);
    for y in (cy - reach).max(0)..=(cy + reach).min(last_y) {
        let dy_sq = (y as f64 - c.1).powi(2);
        if dy_sq > r1_sq {
            continue;
        }
        // Truncation then a step outwards (inwards for the hole) bounds
        // the floor (ceiling) without a libm call.
        let outer = (r1_sq - dy_sq).sqrt() + 1.0;
        let x_lo = ((c.0 - outer) as i64 - 1).max(cx - reach).max(0);
        let x_hi = ((c.0 + outer) as i64 + 1).min(cx + reach).min(last_x);
        let inner = if dy_sq < r0_sq {
            (r0_sq - dy_sq).sqrt() - 1.0
        } else {
            0.0
        };
        let (hole_lo, hole_hi) = if inner > 0.0 {
            ((c.0 - inner) as i64 + 1, (c.0 + inner) as i64 - 1)
        } else {
            (i64::MAX, i64::MIN)
        };
        let row = image.row(y as usize);
        let mut x = x_lo;
        while x <= x_hi {
            if (hole_lo..=hole_hi).contains(&x) {
                x = hole_hi + 1;
                continue;
            }
            let d2 = (x as f64 - c.0).powi(2) + dy_sq;
            if !(d2 < r0_sq || d2 > r1_sq || inside(x, y)) {
                visit(row[x as usize]);
            }
            x += 1;
        }
    }
}

/// The upper median of grey levels given as a histogram: what [`median`]
/// gives for the same levels as `f64` (0 for none), without sorting.
fn histogram_median(counts: &[u32; 256]) -> f64 {
    let total: u64 = counts.iter().map(|&c| u64::from(c)).sum();
    let mid = total / 2;
    let mut seen = 0u64;
    for (level, &count) in counts.iter().enumerate() {
        seen += u64::from(count);
        if seen > mid {
            return level as f64;
        }
    }
    0.0
}

/// Area of the convex hull of integer points.
fn hull_area(pts: Vec<(i64, i64)>) -> f64 {
    let pts = pts.into_iter().map(|(x, y)| [x as f64, y as f64]).collect();
    polygon_area(&convex_hull(pts))
}

/// The share of the disc around a centre whose brightest pixels the
/// profile's peak sets aside (see [`PEAK_SPECK_PX`]).
const PEAK_SPECK_SHARE: f64 = 0.04;
/// At most this many pixels are set aside from the profile's peak: a hot
/// pixel or a 2x2 speckle, the radiation damage of a tolerant sensor.
const PEAK_SPECK_PX: usize = 4;

/// Samples on the ring of [`quick_contrast`].
const QUICK_RING_SAMPLES: usize = 32;

/// A cheap stand-in for [`describe`]'s `contrast`, to choose among the
/// nested regions of one place: the region's mean grey level minus the
/// median of 32 samples on a circle through the middle of `describe`'s
/// inner ring (signed by `sign`, scaled to `[-1, 1]`).
pub(crate) fn quick_contrast(image: GrayView<'_>, region: &Region, sign: f64) -> f64 {
    match ring_median(image, region) {
        Some((mean, ring)) => sign * (mean - ring) / 255.0,
        None => f64::NEG_INFINITY,
    }
}

/// The region's mean grey level and the median of 32 samples on a circle
/// through the middle of [`describe`]'s inner ring around it; `None` for
/// an empty region or a circle wholly outside the image.
pub(crate) fn ring_median(image: GrayView<'_>, region: &Region) -> Option<(f64, f64)> {
    if region.is_empty() {
        return None;
    }
    let n = region.len() as f64;
    let (mut sx, mut sy, mut sum) = (0.0, 0.0, 0.0);
    for &(x, y) in region {
        sx += f64::from(x);
        sy += f64::from(y);
        sum += f64::from(image.get(i64::from(x), i64::from(y)).unwrap_or(0));
    }
    let (cx, cy) = (sx / n, sy / n);
    let r_eq = (n / std::f64::consts::PI).sqrt();
    let radius = RING_SCALE * r_eq + 0.5 * (RING_INNER_PX + RING_OUTER_PX);
    let mut ring = [0.0; QUICK_RING_SAMPLES];
    let mut len = 0;
    for &(cos, sin) in quick_ring_directions() {
        let (x, y) = (cx + radius * cos, cy + radius * sin);
        if let Some(v) = image.get(x.round() as i64, y.round() as i64) {
            ring[len] = f64::from(v);
            len += 1;
        }
    }
    if len == 0 {
        return None;
    }
    Some((sum / n, median(&mut ring[..len])))
}

/// The unit directions `(cos a, sin a)` of [`quick_contrast`]'s samples,
/// `a = 2 pi k / QUICK_RING_SAMPLES`, computed once.
fn quick_ring_directions() -> &'static [(f64, f64); QUICK_RING_SAMPLES] {
    static DIRECTIONS: OnceLock<[(f64, f64); QUICK_RING_SAMPLES]> = OnceLock::new();
    DIRECTIONS.get_or_init(|| {
        std::array::from_fn(|k| {
            let a = std::f64::consts::TAU * k as f64 / QUICK_RING_SAMPLES as f64;
            (a.cos(), a.sin())
        })
    })
}

/// How far `area` lies outside `[lo, hi]`, in log units (0 inside).
fn outside(area: f64, (lo, hi): (f64, f64)) -> f64 {
    let area = area.max(0.5);
    if area > hi {
        (area / hi).ln()
    } else if area < lo {
        (lo / area).ln()
    } else {
        0.0
    }
}

/// Describes one region; `None` when it has the wrong polarity.
/// `typical_area_px`: a face-on mark's area at mid working distance;
/// `area_range_px`: the areas a whole mark can show over the range.
pub(crate) fn describe(
    image: GrayView<'_>,
    region: &Region,
    appearance: Appearance,
    typical_area_px: f64,
    area_range_px: (f64, f64),
) -> Option<Candidate> {
    if region.is_empty() {
        return None;
    }
    let sign = match appearance {
        Appearance::Bright => 1.0,
        Appearance::Dark => -1.0,
    };
    let mask = RegionMask::new(region);
    let shape = RegionShape::measure(image, region, &mask, sign);
    let nf = region.len() as f64;
    let r_eq = (nf / std::f64::consts::PI).sqrt();
    let rings = Rings::measure(image, shape.centroid, r_eq, &mask);
    let contrast = sign * (shape.mean - rings.background) / 255.0;
    if contrast <= 0.0 {
        return None;
    }
    let outer_contrast = sign * (rings.outer_median - rings.background) / 255.0;
    let centre_px = weighted_centre(image, &mask, &shape, r_eq, sign, rings.background);
    let profile = profile_features(
        image,
        centre_px,
        r_eq,
        sign,
        rings.background,
        typical_area_px,
    );
    // A mark cut by a straight edge: its arc gives the centre (the
    // features above stay those of the blob as seen).
    let plausible = nf >= 0.25 * area_range_px.0 && nf <= area_range_px.1;
    let arc_centre = if plausible {
        crate::arc::clipped_centre(
            image,
            centre_px,
            r_eq,
            sign,
            rings.background,
            shape.extreme - sign * rings.background,
        )
    } else {
        None
    };
    Some(Candidate {
        centre_px: arc_centre.map_or(centre_px, |a| a.0),
        area_px: region.len(),
        bbox_px: [mask.x0, mask.y0, mask.width as i32, mask.height as i32],
        features: CandidateFeatures {
            normalized_area: nf / typical_area_px.max(1.0),
            circularity: shape.circularity,
            solidity: shape.solidity,
            extent: nf / (mask.width * mask.height) as f64,
            mean_intensity: shape.mean / 255.0,
            centroid_x: shape.centroid.0 / image.width() as f64,
            centroid_y: shape.centroid.1 / image.height() as f64,
            contrast,
            peak_contrast: (shape.extreme - sign * rings.background) / 255.0,
            axis_ratio: shape.axis_ratio,
            inside_std: shape.inside_std / 255.0,
            ring_std: rings.ring_std / 255.0,
            saturated_fraction: shape.saturated as f64 / nf,
            outer_contrast,
            profile_flatness: profile.flatness,
            half_max_area: profile.half_max_area,
            half_max_axis_ratio: profile.half_max_axis_ratio,
            area_outside_range: outside(nf, area_range_px),
            half_max_area_outside_range: outside(
                profile.half_max_area * typical_area_px.max(1.0),
                area_range_px,
            ),
        },
        half_max_blob: Some(HalfMaxBlob {
            axis_ratio: profile.blob_axis_ratio,
            area_px: profile.blob_area_px,
            major_axis_rad: Some(profile.blob_major_axis_rad),
        }),
        cut: arc_centre.map(|a| a.1),
    })
}

/// A region's pixels as a mask over its bounding box (columns `x0..=x1`,
/// rows `y0..=y1`), and each row's first and last column.
struct RegionMask {
    x0: i32,
    y0: i32,
    x1: i32,
    y1: i32,
    width: usize,
    height: usize,
    mask: Vec<bool>,
    /// Each row's first and last column (`(i32::MAX, i32::MIN)`: none).
    rows: Vec<(i32, i32)>,
}

impl RegionMask {
    /// The mask of a non-empty region.
    fn new(region: &Region) -> Self {
        let (x0, y0, x1, y1) = crate::mser::bounding_box(region);
        let (width, height) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
        let mut mask = vec![false; width * height];
        let mut rows = vec![(i32::MAX, i32::MIN); height];
        for &(x, y) in region {
            mask[(y - y0) as usize * width + (x - x0) as usize] = true;
            let row = &mut rows[(y - y0) as usize];
            *row = (row.0.min(x), row.1.max(x));
        }
        RegionMask {
            x0,
            y0,
            x1,
            y1,
            width,
            height,
            mask,
            rows,
        }
    }

    /// Whether the pixel `(x, y)` is the region's.
    fn contains(&self, x: i64, y: i64) -> bool {
        x >= i64::from(self.x0)
            && y >= i64::from(self.y0)
            && x <= i64::from(self.x1)
            && y <= i64::from(self.y1)
            && self.mask
                [(y - i64::from(self.y0)) as usize * self.width + (x - i64::from(self.x0)) as usize]
    }

    /// Area of the convex hull of the region's pixel squares. The hull of
    /// the pixels' corners is that of each row's first and last pixel (the
    /// hull's vertices, found exactly on integer corners, are the same for
    /// any point set with that hull).
    fn hull_area(&self) -> f64 {
        let mut corners = Vec::with_capacity(8 * self.height);
        for (row, &(first, last)) in self.rows.iter().enumerate() {
            if first > last {
                continue;
            }
            let y = i64::from(self.y0) + row as i64;
            for x in [i64::from(first), i64::from(last)] {
                corners.extend([(x, y), (x + 1, y), (x, y + 1), (x + 1, y + 1)]);
            }
        }
        hull_area(corners)
    }
}

/// A region's shape and grey levels, from its own pixels.
struct RegionShape {
    /// Mean pixel position.
    centroid: (f64, f64),
    /// Minor over major axis of the second moments.
    axis_ratio: f64,
    /// Major over minor second moment (at least 1).
    elongation: f64,
    /// `4 pi area / perimeter^2`, the perimeter from the crack count.
    circularity: f64,
    /// Area over its convex hull's.
    solidity: f64,
    /// Mean grey level.
    mean: f64,
    /// Standard deviation of the grey levels.
    inside_std: f64,
    /// The most extreme grey level by the polarity `sign` (signed).
    extreme: f64,
    /// Pixels at [`SATURATED`] or above.
    saturated: usize,
}

impl RegionShape {
    /// Measures a non-empty region, `mask` its mask.
    fn measure(image: GrayView<'_>, region: &Region, mask: &RegionMask, sign: f64) -> Self {
        let nf = region.len() as f64;
        let (mut sx, mut sy) = (0.0, 0.0);
        for &(x, y) in region {
            sx += f64::from(x);
            sy += f64::from(y);
        }
        let centroid = (sx / nf, sy / nf);
        // Second moments, crack perimeter, grey stats.
        let (mut mxx, mut myy, mut mxy) = (0.0, 0.0, 0.0);
        let mut cracks = 0usize;
        let (mut sum, mut sum2, mut extreme, mut saturated) = (0.0, 0.0, f64::MIN, 0usize);
        for &(x, y) in region {
            let (dx, dy) = (f64::from(x) - centroid.0, f64::from(y) - centroid.1);
            mxx += dx * dx;
            myy += dy * dy;
            mxy += dx * dy;
            let (xi, yi) = (i64::from(x), i64::from(y));
            for (nx, ny) in [(xi - 1, yi), (xi + 1, yi), (xi, yi - 1), (xi, yi + 1)] {
                if !mask.contains(nx, ny) {
                    cracks += 1;
                }
            }
            let grey = image.get(xi, yi).unwrap_or(0);
            let v = f64::from(grey);
            sum += v;
            sum2 += v * v;
            extreme = extreme.max(sign * v);
            if grey >= SATURATED {
                saturated += 1;
            }
        }
        let mean = sum / nf;
        let (mxx, myy, mxy) = (mxx / nf + 1.0 / 12.0, myy / nf + 1.0 / 12.0, mxy / nf);
        let tr = mxx + myy;
        let disc = ((mxx - myy).powi(2) + 4.0 * mxy * mxy).sqrt();
        let (l1, l2) = ((tr + disc) / 2.0, ((tr - disc) / 2.0).max(1e-12));
        let perimeter = cracks as f64 * std::f64::consts::FRAC_PI_4;
        RegionShape {
            centroid,
            axis_ratio: (l2 / l1).sqrt(),
            elongation: l1 / l2,
            circularity: 4.0 * std::f64::consts::PI * nf / (perimeter * perimeter).max(1e-12),
            solidity: (nf / mask.hull_area().max(nf)).min(1.0),
            mean,
            inside_std: (sum2 / nf - mean * mean).max(0.0).sqrt(),
            extreme,
            saturated,
        }
    }
}

/// The grey levels around a region (its pixels left out): the inner ring
/// from `RING_SCALE r_eq + RING_INNER_PX` to `+ RING_OUTER_PX`, and the
/// outer ring beyond it ([`OUTER_RING`]).
struct Rings {
    /// The inner ring's median: the local background.
    background: f64,
    /// The inner ring's standard deviation.
    ring_std: f64,
    /// The outer ring's median.
    outer_median: f64,
}

impl Rings {
    /// The rings around `centroid` of a region of equivalent radius `r_eq`.
    fn measure(image: GrayView<'_>, centroid: (f64, f64), r_eq: f64, mask: &RegionMask) -> Self {
        let inside = |x: i64, y: i64| mask.contains(x, y);
        let (r0, r1) = (
            RING_SCALE * r_eq + RING_INNER_PX,
            RING_SCALE * r_eq + RING_OUTER_PX,
        );
        let mut ring =
            Vec::with_capacity((std::f64::consts::PI * (r1 * r1 - r0 * r0)) as usize + 16);
        for_annulus(image, centroid, r0, r1, &inside, |v| {
            ring.push(f64::from(v))
        });
        let ring_mean = ring.iter().sum::<f64>() / ring.len().max(1) as f64;
        let ring_std = (ring.iter().map(|v| (v - ring_mean).powi(2)).sum::<f64>()
            / ring.len().max(1) as f64)
            .sqrt();
        let background = median(&mut ring);
        // Only the outer ring's median is needed: a histogram of its levels
        // (large regions have rings of thousands of pixels).
        let mut outer = [0u32; 256];
        for_annulus(
            image,
            centroid,
            OUTER_RING.0 * r_eq + RING_OUTER_PX,
            OUTER_RING.1 * r_eq + RING_OUTER_PX + 2.0,
            &inside,
            |v| outer[usize::from(v)] += 1,
        );
        Rings {
            background,
            ring_std,
            outer_median: histogram_median(&outer),
        }
    }
}

/// Sub-pixel centre: the grey-weighted centroid above the local
/// `background`, over the region's box grown by two pixels and within
/// `r_eq` (stretched by the region's elongation, at most 4 times) plus two
/// pixels of its centroid; the centroid when nothing is above.
fn weighted_centre(
    image: GrayView<'_>,
    mask: &RegionMask,
    shape: &RegionShape,
    r_eq: f64,
    sign: f64,
    background: f64,
) -> Point2<f64> {
    let grow = 2;
    let centroid = shape.centroid;
    let (mut wsum, mut wx, mut wy) = (0.0, 0.0, 0.0);
    let limit2 = (r_eq * shape.elongation.sqrt().min(4.0) + 2.0).powi(2);
    for y in (mask.y0 - grow)..=(mask.y1 + grow) {
        for x in (mask.x0 - grow)..=(mask.x1 + grow) {
            let Some(v) = image.get(i64::from(x), i64::from(y)) else {
                continue;
            };
            if (f64::from(x) - centroid.0).powi(2) + (f64::from(y) - centroid.1).powi(2) > limit2 {
                continue;
            }
            let w = (sign * (f64::from(v) - background)).max(0.0);
            wsum += w;
            wx += w * f64::from(x);
            wy += w * f64::from(y);
        }
    }
    if wsum > 0.0 {
        Point2::new(wx / wsum, wy / wsum)
    } else {
        Point2::new(centroid.0, centroid.1)
    }
}

/// Grey-level profile around a centre, independent of the MSER region.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Profile {
    /// Pixels of the window above 80 % of the peak over those above 20 %.
    flatness: f64,
    /// The window's half-maximum set: its area over the typical mark area.
    half_max_area: f64,
    /// The window's half-maximum set: its axis ratio.
    half_max_axis_ratio: f64,
    /// The half-maximum blob holding the centre: its axis ratio.
    blob_axis_ratio: f64,
    /// The half-maximum blob holding the centre: its area, pixels.
    blob_area_px: f64,
    /// The half-maximum blob holding the centre: its major axis' direction
    /// (radians).
    blob_major_axis_rad: f64,
}

/// A fleck's half-maximum blob is smaller than this share of the
/// candidate region's area: the peak was set by a bright fleck on the
/// mark, not by the mark (see [`profile_features`]).
const FLECK_BLOB_SHARE: f64 = 0.5;
/// The plateau's half-maximum blob, the fleck set aside, is at least this
/// many times the fleck's blob when the fleck sat on a mark's plateau.
const FLECK_PLATEAU_GAIN: f64 = 4.0;
/// At most this share of the plateau's blob is set aside as the fleck: a
/// bright core larger than that is the mark's own.
const FLECK_MAX_SHARE: f64 = 0.25;

/// The [`Profile`] around a candidate's `centre` (`r_eq`: its region's
/// equivalent radius; `background`: its ring's median grey level), read in
/// a window of `3 r_eq + 3` pixels either side (4 to 40).
///
/// The half maximum is half the peak contrast near the centre
/// ([`Window::robust_peak`]). A bright fleck on a mark's plateau larger than the
/// peak sets aside (a radiation speckle or a hot pixel spread by defocus
/// and compression: 9-16 px at 215-250 on a plateau at 120) still sets it,
/// and the blob at its half is the fleck alone, or nothing where the
/// centre lies beside it. So when that blob is smaller than
/// [`FLECK_BLOB_SHARE`] of the region, the peak is taken again without
/// the pixels above that half; if the blob at the new half is at least
/// [`FLECK_PLATEAU_GAIN`] times the first and the pixels set aside at
/// most [`FLECK_MAX_SHARE`] of it, the fleck sat on a plateau and the new
/// peak is the mark's. A smooth blob fails the test: a Gaussian's blob at
/// a quarter of its peak is only twice that at half, all of it above.
fn profile_features(
    image: GrayView<'_>,
    centre: Point2<f64>,
    r_eq: f64,
    sign: f64,
    background: f64,
    typical_area_px: f64,
) -> Profile {
    let reach = (3.0 * r_eq + 3.0).clamp(4.0, 40.0);
    let (cx, cy) = (centre.x.round() as i64, centre.y.round() as i64);
    let r = reach.ceil() as i64;
    // Every test below compares a pixel's contrast by sign, a function of
    // its grey level alone: tabulated once, the window's areas above a
    // level come from its histogram of grey levels.
    let contrast: [f64; 256] = std::array::from_fn(|v| sign * (f64::from(v as u8) - background));
    // The window clipped to the image (pixels outside count nowhere).
    let (last_x, last_y) = (image.width() as i64 - 1, image.height() as i64 - 1);
    let window = Window {
        image,
        contrast: &contrast,
        centre,
        r,
        xs: ((cx - r).max(0), (cx + r).min(last_x)),
        ys: ((cy - r).max(0), (cy + r).min(last_y)),
    };
    let first = window.robust_peak(r_eq, f64::INFINITY);
    if first <= 0.0 {
        return Profile::default();
    }
    let mut levels = [0usize; 256];
    for y in window.ys.0..=window.ys.1 {
        for &v in &image.row(y as usize)[window.xs.0 as usize..=window.xs.1 as usize] {
            levels[usize::from(v)] += 1;
        }
    }
    // Pixels of the window at `level` or above.
    let count = |level: f64| {
        levels
            .iter()
            .zip(&contrast)
            .filter(|&(_, &c)| c >= level)
            .map(|(&n, _)| n)
            .sum::<usize>() as f64
    };
    let (mut peak, (mut blob, mut half)) = (first, window.half_max(0.5 * first));
    if (blob.len() as f64) < FLECK_BLOB_SHARE * std::f64::consts::PI * r_eq * r_eq {
        let fleck_level = 0.5 * first;
        let plateau = window.robust_peak(r_eq, fleck_level);
        // The window's pixels above the new half bound its blob: most
        // candidates fail the test on that count, before any pass.
        let most = count(0.5 * plateau);
        let set_aside = window.disc_count(r_eq, fleck_level) as f64;
        let gains = |wider: f64| {
            wider >= FLECK_PLATEAU_GAIN * blob.len().max(1) as f64
                && set_aside <= FLECK_MAX_SHARE * wider
        };
        if plateau > 0.0 && gains(most) {
            let (wider, wider_half) = window.half_max(0.5 * plateau);
            if gains(wider.len() as f64) {
                (peak, blob, half) = (plateau, wider, wider_half);
            }
        }
    }
    let (a20, a80) = (count(0.2 * peak), count(0.8 * peak));
    let (blob_axis_ratio, blob_major_axis_rad) = moment_shape(&blob);
    Profile {
        flatness: a80 / a20.max(1.0),
        half_max_area: half.len() as f64 / typical_area_px.max(1.0),
        half_max_axis_ratio: moment_shape(&half).0,
        blob_axis_ratio,
        blob_area_px: blob.len() as f64,
        blob_major_axis_rad,
    }
}

/// Pixel positions as offsets from a centre.
type Offsets = Vec<(f64, f64)>;

/// The window [`profile_features`] reads: the pixels of columns `xs` and
/// rows `ys` (inclusive, clipped to the image) around `centre`, at most
/// `r` from the pixel nearest it, and each grey level's `contrast`.
struct Window<'a> {
    image: GrayView<'a>,
    contrast: &'a [f64; 256],
    centre: Point2<f64>,
    r: i64,
    xs: (i64, i64),
    ys: (i64, i64),
}

impl Window<'_> {
    /// The contrasts of the pixels within `r_eq + 1` of the centre (its
    /// bounding box widened by a pixel and clipped to the window: every
    /// pixel beyond the box fails the test by more than a pixel's width).
    fn disc(&self, r_eq: f64) -> impl Iterator<Item = f64> + '_ {
        let reach = r_eq + 1.0;
        let reach_sq = reach.powi(2);
        let c = self.centre;
        let xs =
            ((c.x - reach) as i64 - 1).max(self.xs.0)..=((c.x + reach) as i64 + 1).min(self.xs.1);
        let ys =
            ((c.y - reach) as i64 - 1).max(self.ys.0)..=((c.y + reach) as i64 + 1).min(self.ys.1);
        ys.flat_map(move |y| {
            let row = self.image.row(y as usize);
            xs.clone().filter_map(move |x| {
                let (dx, dy) = (x as f64 - c.x, y as f64 - c.y);
                (dx * dx + dy * dy <= reach_sq).then(|| self.contrast[usize::from(row[x as usize])])
            })
        })
    }

    /// The peak: the largest contrast within `r_eq + 1` of the centre, of
    /// the pixels below `cap`, once the brightest [`PEAK_SPECK_SHARE`] of
    /// them (at most [`PEAK_SPECK_PX`] pixels) is set aside, so that a hot
    /// pixel or a 2x2 speckle on a dim mark does not set the half-maximum
    /// level above the mark itself; 0 when none is below `cap`.
    fn robust_peak(&self, r_eq: f64, cap: f64) -> f64 {
        let mut disc: Vec<f64> = self.disc(r_eq).filter(|&c| c < cap).collect();
        let skipped = ((PEAK_SPECK_SHARE * disc.len() as f64) as usize).min(PEAK_SPECK_PX);
        if disc.is_empty() {
            0.0
        } else {
            *disc
                .select_nth_unstable_by(skipped, |a, b| b.total_cmp(a))
                .1
        }
    }

    /// Pixels within `r_eq + 1` of the centre at `level` or above.
    fn disc_count(&self, r_eq: f64, level: f64) -> usize {
        self.disc(r_eq).filter(|&c| c >= level).count()
    }

    /// The window's pixels at `level` or above: the blob of them holding
    /// the centre ([`centre_blob`]), and all of them, as offsets from the
    /// centre in row order.
    fn half_max(&self, level: f64) -> (Offsets, Offsets) {
        let (cx, cy) = (self.centre.x.round() as i64, self.centre.y.round() as i64);
        let side = (2 * self.r + 1) as usize;
        let is_above: [bool; 256] = std::array::from_fn(|v| self.contrast[v] >= level);
        let mut above = vec![false; side * side];
        let mut all: Vec<(f64, f64)> = Vec::new();
        for y in self.ys.0..=self.ys.1 {
            let row = self.image.row(y as usize);
            let grid_row = (y - cy + self.r) as usize * side;
            for x in self.xs.0..=self.xs.1 {
                if is_above[usize::from(row[x as usize])] {
                    above[grid_row + (x - cx + self.r) as usize] = true;
                    all.push((x as f64 - self.centre.x, y as f64 - self.centre.y));
                }
            }
        }
        (
            centre_blob(&above, side, self.r, (cx, cy), self.centre),
            all,
        )
    }
}

/// The 4-connected part of the half-maximum set `above` (a `side` x
/// `side` grid, the window of half-width `r` around the pixel `(cx, cy)`)
/// that holds the pixel nearest the centre (or, below half-maximum, the
/// first 8-neighbour above it), as offsets from `centre`: a neighbouring
/// blob inside the window does not flatten it. Empty when none is above.
fn centre_blob(
    above: &[bool],
    side: usize,
    r: i64,
    (cx, cy): (i64, i64),
    centre: Point2<f64>,
) -> Vec<(f64, f64)> {
    let at = |i: usize| above[i];
    let middle = r as usize * side + r as usize;
    let seed = std::iter::once(middle)
        .chain((0..9).map(|k| (r as usize + k / 3 - 1) * side + r as usize + k % 3 - 1))
        .find(|&i| at(i));
    let mut blob: Vec<(f64, f64)> = Vec::new();
    if let Some(seed) = seed {
        let mut seen = vec![false; side * side];
        let mut stack = vec![seed];
        seen[seed] = true;
        while let Some(i) = stack.pop() {
            let (gx, gy) = ((i % side) as i64, (i / side) as i64);
            blob.push((
                (gx + cx - r) as f64 - centre.x,
                (gy + cy - r) as f64 - centre.y,
            ));
            for (nx, ny) in [(gx - 1, gy), (gx + 1, gy), (gx, gy - 1), (gx, gy + 1)] {
                if nx < 0 || ny < 0 || nx >= side as i64 || ny >= side as i64 {
                    continue;
                }
                let j = ny as usize * side + nx as usize;
                if !seen[j] && at(j) {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
    }
    blob
}

/// Minor over major axis of a point set's second moments (pixel squares:
/// 1/12 added per axis), and the direction of its major axis (radians in
/// `(-pi/2, pi/2]`, from the image's `x` axis towards `y`); `(0, 0)` for an
/// empty set.
fn moment_shape(points: &[(f64, f64)]) -> (f64, f64) {
    if points.is_empty() {
        return (0.0, 0.0);
    }
    let n = points.len() as f64;
    let (mx, my) = (
        points.iter().map(|v| v.0).sum::<f64>() / n,
        points.iter().map(|v| v.1).sum::<f64>() / n,
    );
    let (mut sxx, mut syy, mut sxy) = (1.0 / 12.0, 1.0 / 12.0, 0.0);
    for v in points {
        sxx += (v.0 - mx).powi(2) / n;
        syy += (v.1 - my).powi(2) / n;
        sxy += (v.0 - mx) * (v.1 - my) / n;
    }
    let tr = sxx + syy;
    let disc = ((sxx - syy).powi(2) + 4.0 * sxy * sxy).sqrt();
    (
        (((tr - disc) / 2.0).max(1e-12) / ((tr + disc) / 2.0)).sqrt(),
        0.5 * (2.0 * sxy).atan2(sxx - syy),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 40 x 40 image at grey 30 holding an antialiased disc of radius 5
    /// at (20.3, 18.6), `contrast` grey levels brighter, with `touch`
    /// applied to its pixels; and the disc's region (pixel centres within
    /// the radius).
    fn disc(contrast: f64, touch: impl Fn(&mut [u8])) -> (itertag_core::GrayImage, Region) {
        let (w, h) = (40usize, 40usize);
        let (cx, cy, r) = (20.3, 18.6, 5.0);
        let mut pixels = vec![30u8; w * h];
        let mut region = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let d = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
                let cover = (r + 0.5 - d).clamp(0.0, 1.0);
                pixels[y * w + x] = (30.0 + contrast * cover) as u8;
                if d <= r {
                    region.push((x as i32, y as i32));
                }
            }
        }
        touch(&mut pixels);
        (
            itertag_core::GrayImage::new(w, h, pixels).expect("img"),
            region,
        )
    }

    #[test]
    fn disc_features_are_disc_like_and_centre_is_subpixel() {
        let (cx, cy) = (20.3, 18.6);
        let (img, region) = disc(200.0, |_| {});
        let c =
            describe(img.view(), &region, Appearance::Bright, 78.5, (20.0, 300.0)).expect("bright");
        assert!(
            (c.centre_px.x - cx).abs() < 0.05 && (c.centre_px.y - cy).abs() < 0.05,
            "{:?}",
            c.centre_px
        );
        let f = c.features;
        assert!(
            f.circularity > 0.85 && f.circularity < 1.2,
            "{}",
            f.circularity
        );
        assert!(f.solidity > 0.85 && f.axis_ratio > 0.95, "{f:?}");
        assert!(f.contrast > 0.7, "{f:?}");
        // A disc within the range's mark areas is not outside it, whatever
        // its size; against a range of larger marks it is, by ln(lo / area).
        assert_eq!(f.area_outside_range, 0.0);
        assert_eq!(f.half_max_area_outside_range, 0.0);
        let near = describe(
            img.view(),
            &region,
            Appearance::Bright,
            78.5,
            (160.0, 900.0),
        )
        .expect("bright")
        .features;
        let area = region.len() as f64;
        assert!(
            (near.area_outside_range - (160.0 / area).ln()).abs() < 1e-9,
            "{near:?}"
        );
        assert!(near.half_max_area_outside_range > 0.3, "{near:?}");
        // The same region read as a dark mark has the wrong polarity.
        assert!(describe(img.view(), &region, Appearance::Dark, 78.5, (20.0, 300.0)).is_none());
    }

    #[test]
    fn a_neighbouring_blob_flattens_the_window_not_the_connected_blob() {
        // A disc with an equally bright disc 13 px away, inside the
        // profile window: the window's half-maximum set holds both (axis
        // ratio about 0.4), the blob holding the centre only the first.
        // A half disc (a fragment) is flat in both.
        let (w, h) = (60usize, 40usize);
        let paint = |discs: &[(f64, f64)], half: bool| {
            let mut pixels = vec![30u8; w * h];
            let mut region = Vec::new();
            for y in 0..h {
                for x in 0..w {
                    let mut v = 30.0f64;
                    for (k, &(cx, cy)) in discs.iter().enumerate() {
                        let d = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
                        let mut cover = (5.5 - d).clamp(0.0, 1.0);
                        if half && (x as f64) < cx {
                            cover = 0.0;
                        }
                        v += 200.0 * cover;
                        if k == 0 && cover > 0.5 {
                            region.push((x as i32, y as i32));
                        }
                    }
                    pixels[y * w + x] = v.min(255.0) as u8;
                }
            }
            let img = itertag_core::GrayImage::new(w, h, pixels).expect("img");
            describe(img.view(), &region, Appearance::Bright, 78.5, (20.0, 300.0)).expect("bright")
        };
        let pair = paint(&[(20.0, 20.0), (33.0, 20.0)], false);
        let window = pair.features.half_max_axis_ratio;
        let blob = pair.half_max_blob.expect("measured").axis_ratio;
        assert!(window < 0.6, "window {window}");
        assert!(blob > 0.9, "blob {blob}");
        let fragment = paint(&[(20.0, 20.0)], true);
        let blob = fragment.half_max_blob.expect("measured").axis_ratio;
        assert!(
            blob < 0.65 && fragment.features.half_max_axis_ratio < 0.65,
            "{fragment:?}"
        );
    }

    #[test]
    fn a_hot_pixel_on_a_dim_mark_does_not_set_its_half_maximum() {
        // A dim disc (100 grey levels above the background) with a 2x2
        // speckle at 255 inside it: half of the speckle's peak lies above
        // the disc, so a peak taken from the brightest pixel left a
        // half-maximum blob of the speckle alone.
        let (img, region) = disc(100.0, |pixels| {
            for (x, y) in [(21, 17), (22, 17), (21, 18), (22, 18)] {
                pixels[y * 40 + x] = 255;
            }
        });
        let c =
            describe(img.view(), &region, Appearance::Bright, 78.5, (20.0, 300.0)).expect("bright");
        let blob = c.half_max_blob.expect("blob");
        assert!(
            blob.area_px > 60.0,
            "the half-maximum blob is the disc's: {} px",
            blob.area_px
        );
        assert!(c.features.half_max_area > 0.75, "{:?}", c.features);
    }

    #[test]
    fn a_fleck_larger_than_a_speckle_on_a_dim_mark_does_not_set_its_half_maximum() {
        // A dim disc (100 grey levels above the background) with a 3x3
        // fleck at 255 beside its centre: more pixels than the peak sets
        // aside, so the first half maximum (112 above the background) lies
        // above the disc and its blob is the fleck alone, or nothing. Set
        // aside, the fleck leaves the disc's plateau as the peak.
        for (fx, fy) in [(20, 18), (23, 16)] {
            let (img, region) = disc(100.0, |pixels| {
                for y in fy..fy + 3 {
                    for x in fx..fx + 3 {
                        pixels[y * 40 + x] = 255;
                    }
                }
            });
            let c = describe(img.view(), &region, Appearance::Bright, 78.5, (20.0, 300.0))
                .expect("bright");
            let blob = c.half_max_blob.expect("blob");
            assert!(
                blob.area_px > 70.0 && blob.area_px < 100.0 && blob.axis_ratio > 0.85,
                "fleck at ({fx}, {fy}): the half-maximum blob is the disc's: {blob:?}"
            );
            assert!(c.features.half_max_area > 0.9, "{:?}", c.features);
        }
    }

    #[test]
    fn a_smooth_peak_keeps_its_half_maximum() {
        // A Gaussian blob (sigma 3 px, 200 grey levels at its peak) and a
        // region out to a tenth of its peak: the half-maximum blob (radius
        // 1.18 sigma) is under half the region (radius 2.15 sigma,
        // 130 px), but its peak is the blob's own, not a fleck's: without
        // it the blob at the new half (a quarter of the peak) is only
        // twice the first, and all of the first is set aside.
        let (w, h, sigma) = (40usize, 40usize, 3.0);
        let (cx, cy) = (20.3, 18.6);
        let mut pixels = vec![30u8; w * h];
        let mut region = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let d2 = (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2);
                let g = (-d2 / (2.0 * sigma * sigma)).exp();
                pixels[y * w + x] = (30.0 + 200.0 * g).round() as u8;
                if g >= 0.1 {
                    region.push((x as i32, y as i32));
                }
            }
        }
        let img = itertag_core::GrayImage::new(w, h, pixels).expect("img");
        let c =
            describe(img.view(), &region, Appearance::Bright, 78.5, (20.0, 300.0)).expect("bright");
        let blob = c.half_max_blob.expect("blob");
        // Pixels within 1.18 sigma of the centre: 39; the peak set aside
        // by a few pixels' width of its top, 48 measured. At a quarter of
        // the peak: 78 or more.
        assert!(
            blob.area_px > 35.0 && blob.area_px < 60.0,
            "{} px, not a half maximum's",
            blob.area_px
        );
    }

    #[test]
    fn histogram_median_is_the_upper_median() {
        for levels in [
            vec![],
            vec![7u8],
            vec![3, 1],
            vec![5, 5, 2, 9],
            vec![0, 255, 4, 4, 8],
        ] {
            let mut counts = [0u32; 256];
            for &v in &levels {
                counts[usize::from(v)] += 1;
            }
            let mut values: Vec<f64> = levels.iter().map(|&v| f64::from(v)).collect();
            assert_eq!(histogram_median(&counts), median(&mut values), "{levels:?}");
        }
    }

    #[test]
    fn hull_area_of_unit_square_corners() {
        assert_eq!(hull_area(vec![(0, 0), (2, 0), (2, 2), (0, 2), (1, 1)]), 4.0);
    }
}
