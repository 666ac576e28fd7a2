//! Whether the pieces a region spans are one blob: the depth of the grey
//! valley between them against their contrast to the surroundings.
//!
//! A region over several sizeable nests usually spans several marks (two
//! marks on a common halo): their own regions are the candidates and the
//! spanning one is none. But block compression, speckle or a textured
//! surface break one mark's bright plateau into sizeable pieces too, and
//! then the mark's whole region is the one to keep. The two differ in the
//! valley between the pieces: between marks it falls most of the way to
//! the background; inside one mark it is a ripple of the plateau.

use itertag_core::GrayView;

use crate::features::ring_median;
use crate::mser::Region;

/// A valley this shallow, as a fraction of the dimmest piece's peak above
/// the surroundings, makes the pieces one blob.
///
/// On the two real video marks JPEG quality 35 had broken up (each into
/// pieces of 12-14 px) the valley was 0.015 and 0.03 of the mark's
/// contrast; two marks whose valley stays above three quarters of their
/// contrast are one blob to any camera.
pub(crate) const ONE_BLOB_MAX_VALLEY_DEPTH: f64 = 0.25;

/// At most this many pieces are compared (a bit each).
const MAX_PIECES: usize = 64;

/// The valley depth of `region`'s `pieces`: the level at which the pieces
/// (each region pixel's piece in `piece_of`, `u32::MAX` for none) first
/// connect inside the region, flooding from the brightest pixel down
/// (4-connected; levels are `sign`-oriented, so dark marks flood from the
/// darkest), below the dimmest piece's peak, as a fraction of that peak
/// above the median of a ring around the region. `None` when it cannot
/// be measured: fewer than two or more than [`MAX_PIECES`] pieces, a
/// piece without a pixel in the region, no ring inside the image, or a
/// peak not above the ring.
pub(crate) fn valley_depth(
    image: GrayView<'_>,
    region: &Region,
    piece_of: &[u32],
    pieces: &[u32],
    sign: f64,
) -> Option<f64> {
    if pieces.len() < 2 || pieces.len() > MAX_PIECES || region.len() != piece_of.len() {
        return None;
    }
    let level = |v: u8| if sign >= 0.0 { v } else { 255 - v };
    let (x0, y0, x1, y1) = crate::mser::bounding_box(region);
    let w = (x1 - x0 + 1) as usize;
    let h = (y1 - y0 + 1) as usize;
    // Local grid: the region pixel's index + 1 (0: outside the region).
    let mut grid = vec![0u32; w * h];
    let cell = |x: i32, y: i32| (y - y0) as usize * w + (x - x0) as usize;
    let mut levels = Vec::with_capacity(region.len());
    let mut bit = Vec::with_capacity(region.len());
    let mut peak = vec![None::<u8>; pieces.len()];
    for (i, (&(x, y), &p)) in region.iter().zip(piece_of).enumerate() {
        grid[cell(x, y)] = i as u32 + 1;
        let l = level(image.get(i64::from(x), i64::from(y)).unwrap_or(0));
        levels.push(l);
        let b = pieces.iter().position(|&q| q == p);
        if let Some(k) = b {
            peak[k] = Some(peak[k].map_or(l, |m: u8| m.max(l)));
        }
        bit.push(b.map_or(0u64, |k| 1u64 << k));
    }
    let dimmest_peak = peak.iter().try_fold(u8::MAX, |m, p| p.map(|p| m.min(p)))?;
    let all = if pieces.len() == 64 {
        u64::MAX
    } else {
        (1u64 << pieces.len()) - 1
    };
    // By level, brightest first (a stable sort: ties in region order).
    let mut order: Vec<u32> = (0..region.len() as u32).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(levels[i as usize]));
    let mut parent: Vec<u32> = (0..region.len() as u32).collect();
    let mut mask = bit;
    let mut flooded = vec![false; region.len()];
    fn root(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            let up = parent[parent[x as usize] as usize];
            parent[x as usize] = up;
            x = up;
        }
        x
    }
    let mut valley = None;
    'flood: for &i in &order {
        flooded[i as usize] = true;
        let (x, y) = region[i as usize];
        for (nx, ny) in [(x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)] {
            if nx < x0 || ny < y0 || nx > x1 || ny > y1 {
                continue;
            }
            let j = grid[cell(nx, ny)];
            if j == 0 || !flooded[(j - 1) as usize] {
                continue;
            }
            let (a, b) = (root(&mut parent, i), root(&mut parent, j - 1));
            if a != b {
                parent[b as usize] = a;
                mask[a as usize] |= mask[b as usize];
            }
            if mask[a as usize] == all {
                valley = Some(levels[i as usize]);
                break 'flood;
            }
        }
    }
    // Disconnected pieces (they never meet inside the region): as deep
    // as the region's lowest level.
    let valley = valley.unwrap_or_else(|| levels.iter().copied().min().unwrap_or(0));
    let (_, ring) = ring_median(image, region)?;
    let background = if sign >= 0.0 { ring } else { 255.0 - ring };
    let contrast = f64::from(dimmest_peak) - background;
    if contrast <= 0.0 {
        return None;
    }
    Some((f64::from(dimmest_peak) - f64::from(valley)).max(0.0) / contrast)
}

#[cfg(test)]
mod tests {
    use super::*;
    use itertag_core::GrayImage;

    /// A 40 x 40 image at `background`, with `paint` applied, and the
    /// region of the pixels at or above `threshold` (bright polarity).
    fn scene(
        background: u8,
        paint: impl Fn(i32, i32) -> Option<u8>,
        threshold: u8,
    ) -> (GrayImage, Region) {
        let mut pixels = vec![background; 40 * 40];
        let mut region = Vec::new();
        for y in 0..40 {
            for x in 0..40 {
                if let Some(v) = paint(x, y) {
                    pixels[(y * 40 + x) as usize] = v;
                    if v >= threshold {
                        region.push((x, y));
                    }
                }
            }
        }
        (GrayImage::new(40, 40, pixels).unwrap(), region)
    }

    /// Each pixel's piece: 0 left of `split_x` and 1 right of it where
    /// `in_piece(grey)`, else `u32::MAX`.
    fn pieces_of(
        image: &GrayImage,
        region: &Region,
        split_x: i32,
        in_piece: impl Fn(u8) -> bool,
    ) -> Vec<u32> {
        region
            .iter()
            .map(|&(x, y)| {
                if !in_piece(image.view().get(i64::from(x), i64::from(y)).unwrap()) {
                    u32::MAX
                } else if x < split_x {
                    0
                } else {
                    1
                }
            })
            .collect()
    }

    /// The valley depth of a disc of radius 8 at 250 with a column of 235
    /// through it on a background of 50 (15 / 200 deep), or of its
    /// negative measured as a dark mark.
    fn ripple_depth(dark: bool) -> f64 {
        let level = |v: u8| if dark { 255 - v } else { v };
        let (image, region) = scene(
            level(50),
            |x, y| {
                let inside = (x - 20).pow(2) + (y - 20).pow(2) <= 64;
                inside.then_some(level(if x == 20 { 235 } else { 250 }))
            },
            if dark { 0 } else { 200 },
        );
        let piece_of = pieces_of(&image, &region, 20, |v| level(v) >= 240);
        let sign = if dark { -1.0 } else { 1.0 };
        valley_depth(image.view(), &region, &piece_of, &[0, 1], sign).unwrap()
    }

    #[test]
    fn a_ripple_on_one_plateau_is_shallow() {
        let d = ripple_depth(false);
        assert!((d - 0.075).abs() < 1e-9, "{d}");
        assert!(d <= ONE_BLOB_MAX_VALLEY_DEPTH);
    }

    #[test]
    fn dark_polarity_floods_from_the_darkest() {
        let d = ripple_depth(true);
        assert!((d - 0.075).abs() < 1e-9, "{d}");
    }

    #[test]
    fn two_marks_on_a_halo_are_deep() {
        // Two discs of radius 4 at 250, 12 px apart, on a halo of 120
        // joining them (background 50): the valley is 130 / 200 deep.
        let (image, region) = scene(
            50,
            |x, y| {
                let a = (x - 14).pow(2) + (y - 20).pow(2) <= 16;
                let b = (x - 26).pow(2) + (y - 20).pow(2) <= 16;
                let halo = (14..=26).contains(&x) && (17..=23).contains(&y);
                if a || b {
                    Some(250)
                } else {
                    halo.then_some(120)
                }
            },
            100,
        );
        let piece_of = pieces_of(&image, &region, 20, |v| v >= 240);
        let d = valley_depth(image.view(), &region, &piece_of, &[0, 1], 1.0).unwrap();
        assert!((d - 0.65).abs() < 1e-9, "{d}");
        assert!(d > ONE_BLOB_MAX_VALLEY_DEPTH);
    }

    #[test]
    fn unmeasurable_cases_give_none() {
        let (image, region) = scene(
            50,
            |x, y| ((x - 20).pow(2) + (y - 20).pow(2) <= 64).then_some(250),
            200,
        );
        let piece_of = pieces_of(&image, &region, 20, |v| v >= 240);
        // One piece only; a piece with no pixel; a peak below the ring.
        assert!(valley_depth(image.view(), &region, &piece_of, &[0], 1.0).is_none());
        assert!(valley_depth(image.view(), &region, &piece_of, &[0, 7], 1.0).is_none());
        assert!(valley_depth(image.view(), &region, &piece_of, &[0, 1], -1.0).is_none());
    }
}
