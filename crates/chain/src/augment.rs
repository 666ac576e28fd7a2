//! [`Augmentation`]: the distributions training draws camera chains from.

use itertag_core::Rng;
use serde::{Deserialize, Serialize};

use crate::chain::{Chain, check_range, field_error};
use crate::error::Result;

/// Default gain range, drawn log-uniformly (a third of the light to 1.6x).
pub const DEFAULT_GAIN: [f64; 2] = [0.35, 1.6];
/// Default offset range, grey levels, uniform.
pub const DEFAULT_OFFSET: [f64; 2] = [-20.0, 20.0];
/// Default read-noise sigma range, grey levels, uniform.
pub const DEFAULT_NOISE_SIGMA: [f64; 2] = [0.0, 6.0];
/// Default shot-noise range, grey levels squared per grey level, uniform.
pub const DEFAULT_SHOT_NOISE: [f64; 2] = [0.0, 0.0];
/// Default hot-pixel fraction range, uniform.
pub const DEFAULT_HOT_PIXELS: [f64; 2] = [0.0, 5e-4];
/// Default speckle fraction range, uniform.
pub const DEFAULT_SPECKLES: [f64; 2] = [0.0, 5e-4];
/// Default defocus radius range, pixels, uniform.
pub const DEFAULT_DEFOCUS_PX: [f64; 2] = [0.0, 2.0];
/// Default share of draws with interlace.
pub const DEFAULT_INTERLACE_PROBABILITY: f64 = 0.5;
/// Default interlace displacement range when drawn, pixels, uniform.
pub const DEFAULT_INTERLACE_PX: [f64; 2] = [0.0, 2.0];
/// Default share of draws with JPEG compression.
pub const DEFAULT_JPEG_PROBABILITY: f64 = 0.5;
/// Default JPEG quality range when drawn, uniform over the whole numbers.
pub const DEFAULT_JPEG_QUALITY: [u8; 2] = [25, 95];
/// Default downscale factor range, uniform (none by default).
pub const DEFAULT_DOWNSCALE: [f64; 2] = [1.0, 1.0];

/// The distributions of the camera chains `train --augment` draws, one
/// chain per degraded copy of a training image; see the [crate docs](crate#augmentation) for
/// exactly what [`Augmentation::draw`] draws. Every range is `[lo, hi]`
/// (`lo == hi` fixes the value); the serde form uses the field names,
/// every field optional with the `DEFAULT_*` value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Augmentation {
    /// Gain (multiplier), drawn log-uniformly; default [`DEFAULT_GAIN`].
    pub gain: [f64; 2],
    /// Offset, grey levels, uniform; default [`DEFAULT_OFFSET`].
    pub offset: [f64; 2],
    /// Read-noise sigma, grey levels, uniform; default [`DEFAULT_NOISE_SIGMA`].
    pub noise_sigma: [f64; 2],
    /// Shot-noise coefficient, grey levels squared per grey level, uniform;
    /// default [`DEFAULT_SHOT_NOISE`] (none).
    pub shot_noise: [f64; 2],
    /// Hot-pixel fraction, uniform; default [`DEFAULT_HOT_PIXELS`].
    pub hot_pixels: [f64; 2],
    /// Speckle fraction, uniform; default [`DEFAULT_SPECKLES`].
    pub speckles: [f64; 2],
    /// Defocus radius, pixels, uniform; default [`DEFAULT_DEFOCUS_PX`].
    pub defocus_px: [f64; 2],
    /// Probability that a draw is interlaced; default
    /// [`DEFAULT_INTERLACE_PROBABILITY`].
    pub interlace_probability: f64,
    /// Interlace displacement of an interlaced draw, pixels, uniform;
    /// default [`DEFAULT_INTERLACE_PX`].
    pub interlace_px: [f64; 2],
    /// Probability that a draw is JPEG-compressed; default
    /// [`DEFAULT_JPEG_PROBABILITY`].
    pub jpeg_probability: f64,
    /// JPEG quality of a compressed draw, uniform over the whole numbers;
    /// default [`DEFAULT_JPEG_QUALITY`].
    pub jpeg_quality: [u8; 2],
    /// Downscale factor, uniform; default [`DEFAULT_DOWNSCALE`] (none).
    pub downscale: [f64; 2],
}

impl Default for Augmentation {
    fn default() -> Self {
        Augmentation {
            gain: DEFAULT_GAIN,
            offset: DEFAULT_OFFSET,
            noise_sigma: DEFAULT_NOISE_SIGMA,
            shot_noise: DEFAULT_SHOT_NOISE,
            hot_pixels: DEFAULT_HOT_PIXELS,
            speckles: DEFAULT_SPECKLES,
            defocus_px: DEFAULT_DEFOCUS_PX,
            interlace_probability: DEFAULT_INTERLACE_PROBABILITY,
            interlace_px: DEFAULT_INTERLACE_PX,
            jpeg_probability: DEFAULT_JPEG_PROBABILITY,
            jpeg_quality: DEFAULT_JPEG_QUALITY,
            downscale: DEFAULT_DOWNSCALE,
        }
    }
}

/// Uniform in `[lo, hi)` (`lo` when the range is one value); always one
/// value of `rng`.
fn uniform(rng: &mut Rng, [lo, hi]: [f64; 2]) -> f64 {
    lo + (hi - lo) * rng.uniform()
}

impl Augmentation {
    /// Checks that every range is ordered and that both its ends make a
    /// valid [`Chain`] field, and that the probabilities are in [0, 1].
    pub fn validate(&self) -> Result<()> {
        let ranges: [(&'static str, [f64; 2]); 9] = [
            ("gain", self.gain),
            ("offset", self.offset),
            ("noise_sigma", self.noise_sigma),
            ("shot_noise", self.shot_noise),
            ("hot_pixels", self.hot_pixels),
            ("speckles", self.speckles),
            ("defocus_px", self.defocus_px),
            ("interlace_px", self.interlace_px),
            ("downscale", self.downscale),
        ];
        for (field, [lo, hi]) in ranges {
            if lo.partial_cmp(&hi).is_none_or(|o| o.is_gt()) {
                return Err(field_error(
                    field,
                    field,
                    "a range [lo, hi] with lo <= hi",
                    format!("[{lo}, {hi}]"),
                ));
            }
        }
        check_range(
            "interlace_probability",
            "interlace_probability",
            self.interlace_probability,
            0.0,
            1.0,
        )?;
        check_range(
            "jpeg_probability",
            "jpeg_probability",
            self.jpeg_probability,
            0.0,
            1.0,
        )?;
        let [qlo, qhi] = self.jpeg_quality;
        if !(1 <= qlo && qlo <= qhi && qhi <= 100) {
            return Err(field_error(
                "jpeg_quality",
                "jpeg_quality",
                "a range of JPEG qualities within 1..=100, lo <= hi",
                format!("[{qlo}, {qhi}]"),
            ));
        }
        // Both ends as chains: every field's own range is checked there.
        for pick in [0, 1] {
            Chain {
                defocus_px: self.defocus_px[pick],
                gain: self.gain[pick],
                offset: self.offset[pick],
                noise_sigma: self.noise_sigma[pick],
                shot_noise: self.shot_noise[pick],
                hot_pixels: self.hot_pixels[pick],
                speckles: self.speckles[pick],
                interlace_px: self.interlace_px[pick],
                downscale: self.downscale[pick],
                jpeg_quality: Some(self.jpeg_quality[pick]),
            }
            .validate()?;
        }
        Ok(())
    }

    /// Draws one chain, consuming the same number of values from `rng`
    /// whatever the ranges (so that changing one range does not change the
    /// others' draws): gain log-uniform, then offset, noise, shot noise,
    /// hot pixels, speckles, defocus uniform; interlace with probability
    /// `interlace_probability` (else 0); downscale uniform; JPEG with
    /// probability `jpeg_probability` at a uniform whole quality (else
    /// none). The ranges are assumed [validated](Augmentation::validate).
    pub fn draw(&self, rng: &mut Rng) -> Chain {
        let [glo, ghi] = self.gain;
        let gain = (glo.ln() + (ghi.ln() - glo.ln()) * rng.uniform()).exp();
        let offset = uniform(rng, self.offset);
        let noise_sigma = uniform(rng, self.noise_sigma);
        let shot_noise = uniform(rng, self.shot_noise);
        let hot_pixels = uniform(rng, self.hot_pixels);
        let speckles = uniform(rng, self.speckles);
        let defocus_px = uniform(rng, self.defocus_px);
        let interlaced = rng.chance(self.interlace_probability);
        let interlace = uniform(rng, self.interlace_px);
        let downscale = uniform(rng, self.downscale);
        let compressed = rng.chance(self.jpeg_probability);
        let [qlo, qhi] = self.jpeg_quality;
        let quality = qlo + rng.below(usize::from(qhi - qlo) + 1) as u8;
        Chain {
            defocus_px,
            gain: gain.clamp(glo, ghi),
            offset,
            noise_sigma,
            shot_noise,
            hot_pixels,
            speckles,
            interlace_px: if interlaced { interlace } else { 0.0 },
            downscale,
            jpeg_quality: compressed.then_some(quality),
        }
    }
}
