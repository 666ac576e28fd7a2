//! The effects written here in plain Rust (defocus, sensor, interlace), so
//! that they give the same bytes on every machine.

use itertag_core::{GrayImage, Rng};

/// Sub-samples per pixel side when a disk kernel's weights are integrated.
const KERNEL_SUBSAMPLES: usize = 8;

/// Salt of the hot-pixel map (a property of the sensor, not of a frame).
const HOT_PIXEL_SALT: u64 = 0x407b_1e55_ba5e_d00d;

/// The grey levels of `image` blurred by a disk of radius `radius_px`
/// (each tap weighted by the share of its pixel inside the disk; the
/// weights sum to 1, borders replicated); `radius_px == 0` copies.
pub(crate) fn defocus(image: &GrayImage, radius_px: f64) -> Vec<f64> {
    let src = image.pixels();
    if radius_px <= 0.0 {
        return src.iter().map(|&p| f64::from(p)).collect();
    }
    let taps = disk_kernel(radius_px);
    let (w, h) = (image.width() as i64, image.height() as i64);
    let mut out = vec![0.0; src.len()];
    for y in 0..h {
        for x in 0..w {
            let mut sum = 0.0;
            for &(dx, dy, weight) in &taps {
                let sx = (x + dx).clamp(0, w - 1);
                let sy = (y + dy).clamp(0, h - 1);
                sum += weight * f64::from(src[(sy * w + sx) as usize]);
            }
            out[(y * w + x) as usize] = sum;
        }
    }
    out
}

/// The taps `(dx, dy, weight)` of a disk of radius `radius_px`, weights
/// summing to 1.
pub(crate) fn disk_kernel(radius_px: f64) -> Vec<(i64, i64, f64)> {
    let reach = (radius_px + 0.5).ceil() as i64;
    let n = KERNEL_SUBSAMPLES;
    let step = 1.0 / n as f64;
    let r2 = radius_px * radius_px;
    let mut taps = Vec::new();
    for dy in -reach..=reach {
        for dx in -reach..=reach {
            let mut inside = 0usize;
            for sy in 0..n {
                for sx in 0..n {
                    let px = dx as f64 - 0.5 + (sx as f64 + 0.5) * step;
                    let py = dy as f64 - 0.5 + (sy as f64 + 0.5) * step;
                    if px * px + py * py <= r2 {
                        inside += 1;
                    }
                }
            }
            if inside > 0 {
                taps.push((dx, dy, inside as f64));
            }
        }
    }
    if taps.is_empty() {
        // A radius below the sub-sampling: the pixel itself.
        return vec![(0, 0, 1.0)];
    }
    let total: f64 = taps.iter().map(|t| t.2).sum();
    for t in &mut taps {
        t.2 /= total;
    }
    taps
}

/// Gain then offset on every level.
pub(crate) fn sensor(levels: &mut [f64], gain: f64, offset: f64) {
    if gain == 1.0 && offset == 0.0 {
        return;
    }
    for v in levels {
        *v = *v * gain + offset;
    }
}

/// Adds Gaussian noise of variance `sigma^2 + shot * max(v, 0)`.
pub(crate) fn noise(levels: &mut [f64], sigma: f64, shot: f64, rng: &mut Rng) {
    let var0 = sigma * sigma;
    let mut chunks = levels.chunks_exact_mut(2);
    for pair in &mut chunks {
        let (a, b) = rng.normal_pair();
        pair[0] += a * (var0 + shot * pair[0].max(0.0)).sqrt();
        pair[1] += b * (var0 + shot * pair[1].max(0.0)).sqrt();
    }
    for v in chunks.into_remainder() {
        *v += rng.normal() * (var0 + shot * v.max(0.0)).sqrt();
    }
}

/// SplitMix64's finaliser: a well-mixed hash of `x`.
fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// Sets the hot pixels to 255: pixel `i` is hot when a hash of `i` falls
/// below `fraction`, so the map is the same in every frame and a smaller
/// fraction's hot pixels are among a larger one's.
pub(crate) fn hot_pixels(levels: &mut [f64], fraction: f64) {
    if fraction <= 0.0 {
        return;
    }
    let unit = 1.0 / (1u64 << 53) as f64;
    for (i, v) in levels.iter_mut().enumerate() {
        if (mix(i as u64 ^ HOT_PIXEL_SALT) >> 11) as f64 * unit < fraction {
            *v = 255.0;
        }
    }
}

/// Sets 2x2 blocks to 255: their number is `fraction` of the pixels
/// (stochastically rounded), their top-left corners uniform over the
/// positions where a whole block fits.
pub(crate) fn speckles(
    levels: &mut [f64],
    width: usize,
    height: usize,
    fraction: f64,
    rng: &mut Rng,
) {
    let expected = fraction * (width * height) as f64;
    let count = (expected + rng.uniform()).floor() as usize;
    let (cols, rows) = (
        width.saturating_sub(1).max(1),
        height.saturating_sub(1).max(1),
    );
    for _ in 0..count {
        let x0 = rng.below(cols);
        let y0 = rng.below(rows);
        for y in y0..(y0 + 2).min(height) {
            for x in x0..(x0 + 2).min(width) {
                levels[y * width + x] = 255.0;
            }
        }
    }
}

/// Rounds to whole grey levels, clipped to 0..=255.
pub(crate) fn quantise(levels: &[f64]) -> Vec<u8> {
    levels
        .iter()
        .map(|&v| v.round().clamp(0.0, 255.0) as u8)
        .collect()
}

/// The odd rows moved right by `shift_px` (linear interpolation between
/// pixels, borders replicated); the even rows unchanged.
pub(crate) fn interlace(pixels: &[u8], width: usize, height: usize, shift_px: f64) -> Vec<u8> {
    let mut out = pixels.to_vec();
    let whole = shift_px.floor();
    let frac = shift_px - whole;
    let whole = whole as i64;
    let w = width as i64;
    for y in (1..height).step_by(2) {
        let row = &pixels[y * width..(y + 1) * width];
        let at = |x: i64| f64::from(row[x.clamp(0, w - 1) as usize]);
        for x in 0..w {
            // out(x) = in(x - shift): between in(x - whole - 1) and in(x - whole).
            let right = at(x - whole);
            let left = at(x - whole - 1);
            let v = right * (1.0 - frac) + left * frac;
            out[y * width + x as usize] = v.round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}
