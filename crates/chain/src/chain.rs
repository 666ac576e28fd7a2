//! The [`Chain`] type: its fields, their ranges and [`Chain::apply`].

use itertag_core::{GrayImage, Rng};
use serde::{Deserialize, Serialize};

use crate::error::{ChainError, Result};
use crate::{codec, effects};

/// Largest defocus radius, pixels (a disk of 32 px blurs a mark of any
/// size the detector looks for away; beyond it the direct convolution is slow).
pub const MAX_DEFOCUS_PX: f64 = 32.0;
/// Largest gain (a multiplier).
pub const MAX_GAIN: f64 = 100.0;
/// Largest offset magnitude, grey levels.
pub const MAX_OFFSET: f64 = 255.0;
/// Largest noise standard deviation, grey levels.
pub const MAX_NOISE_SIGMA: f64 = 255.0;
/// Largest shot-noise coefficient, grey levels of variance per grey level.
pub const MAX_SHOT_NOISE: f64 = 255.0;
/// Largest interlace displacement magnitude, pixels.
pub const MAX_INTERLACE_PX: f64 = 64.0;
/// Largest downscale factor.
pub const MAX_DOWNSCALE: f64 = 16.0;

/// Stream of the sensor noise in [`Chain::apply`]'s seed.
const NOISE_STREAM: u64 = 1;
/// Stream of the speckles (radiation hits) in [`Chain::apply`]'s seed.
const SPECKLE_STREAM: u64 = 2;

/// What a camera chain does to an 8-bit greyscale frame, stage by stage;
/// see the [crate docs](crate) for the order and what each effect models.
///
/// `Chain::default()` does nothing: [`Chain::apply`] returns the same bytes.
/// The text form (`gain=0.45,noise=3,jpeg=35`) is read by
/// [`Chain::parse`] and written by its `Display`; the serde form uses the
/// field names, every field optional.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Chain {
    /// Optics: radius of the disk (pillbox) blur of a defocused lens, pixels;
    /// 0 = sharp. Key `defocus`. At most [`MAX_DEFOCUS_PX`].
    pub defocus_px: f64,
    /// Sensor: multiplier on the grey level (exposure, amplifier gain);
    /// 1 = none, below 1 darker. Key `gain`. Above 0, at most [`MAX_GAIN`].
    pub gain: f64,
    /// Sensor: grey levels added after the gain (black level); 0 = none.
    /// Key `offset`. At most [`MAX_OFFSET`] in magnitude.
    pub offset: f64,
    /// Sensor: standard deviation of the additive Gaussian read noise,
    /// grey levels, fresh per pixel and frame; 0 = none. Key `noise`.
    pub noise_sigma: f64,
    /// Sensor: shot (photon) noise, variance in grey levels squared per grey
    /// level of signal: a pixel at level v gets a Gaussian of variance
    /// `noise_sigma^2 + shot_noise * v`; 0 = none. Key `shot`.
    pub shot_noise: f64,
    /// Sensor: fraction of pixels stuck bright (255), single pixels, the
    /// same pixels in every frame of one size, as on a real sensor whose
    /// radiation damage accumulates; 0 = none, in [0, 1]. Key `hot`.
    pub hot_pixels: f64,
    /// Sensor: fraction of pixels where a 2x2 bright (255) speckle starts,
    /// radiation hits, fresh per frame; 0 = none, in [0, 1]. Key `speckle`.
    pub speckles: f64,
    /// Analogue link: horizontal displacement of the odd rows (the second
    /// field of an interlaced frame) against the even rows, pixels, positive
    /// to the right: the combing of moving edges; 0 = none. Key `interlace`.
    /// At most [`MAX_INTERLACE_PX`] in magnitude.
    pub interlace_px: f64,
    /// Analogue link: resolution reduction factor, the frame resampled down
    /// by it (area average) and back up (bilinear); 1 = none, at most
    /// [`MAX_DOWNSCALE`]. Key `downscale`.
    pub downscale: f64,
    /// Recorder: JPEG quality (1-100) of OpenCV's encoder, the frame then
    /// decoded again (8x8 blocks, ringing); `None` = no compression.
    /// Key `jpeg`.
    pub jpeg_quality: Option<u8>,
}

impl Default for Chain {
    fn default() -> Self {
        Chain {
            defocus_px: 0.0,
            gain: 1.0,
            offset: 0.0,
            noise_sigma: 0.0,
            shot_noise: 0.0,
            hot_pixels: 0.0,
            speckles: 0.0,
            interlace_px: 0.0,
            downscale: 1.0,
            jpeg_quality: None,
        }
    }
}

/// A [`ChainError::Field`].
pub(crate) fn field_error(
    key: &'static str,
    field: &'static str,
    expected: impl Into<String>,
    got: impl std::fmt::Display,
) -> ChainError {
    ChainError::Field {
        key,
        field,
        expected: expected.into(),
        got: got.to_string(),
    }
}

/// Checks that `value` is a number in `[lo, hi]`.
pub(crate) fn check_range(
    key: &'static str,
    field: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
) -> Result<()> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(field_error(
            key,
            field,
            format!("a number in [{lo}, {hi}]"),
            value,
        ))
    }
}

/// Salt of the per-image chain seeds, so that they differ from the other
/// uses of the same seed (synth's poses and noise).
const CHAIN_SEED_SALT: u64 = 0xc4a1_7de6_7ade_5eed;

impl Chain {
    /// The seed of the chain applied to image `index` (0-based) of a run
    /// with `seed` (`itertag degrade`, `itertag synth --chain`): every
    /// image gets its own noise and speckles, the same in every run.
    pub fn image_seed(seed: u64, index: usize) -> u64 {
        Rng::for_stream(seed ^ CHAIN_SEED_SALT, index as u64).next_u64()
    }

    /// Whether the chain changes nothing (every field at its default).
    pub fn is_identity(&self) -> bool {
        *self == Chain::default()
    }

    /// Checks every field's range; the error names the field (its key and
    /// struct name) and what it must be.
    pub fn validate(&self) -> Result<()> {
        check_range(
            "defocus",
            "defocus_px",
            self.defocus_px,
            0.0,
            MAX_DEFOCUS_PX,
        )?;
        if !(self.gain.is_finite() && self.gain > 0.0 && self.gain <= MAX_GAIN) {
            return Err(field_error(
                "gain",
                "gain",
                format!("a multiplier above 0 and at most {MAX_GAIN}"),
                self.gain,
            ));
        }
        check_range("offset", "offset", self.offset, -MAX_OFFSET, MAX_OFFSET)?;
        check_range(
            "noise",
            "noise_sigma",
            self.noise_sigma,
            0.0,
            MAX_NOISE_SIGMA,
        )?;
        check_range("shot", "shot_noise", self.shot_noise, 0.0, MAX_SHOT_NOISE)?;
        check_range("hot", "hot_pixels", self.hot_pixels, 0.0, 1.0)?;
        check_range("speckle", "speckles", self.speckles, 0.0, 1.0)?;
        check_range(
            "interlace",
            "interlace_px",
            self.interlace_px,
            -MAX_INTERLACE_PX,
            MAX_INTERLACE_PX,
        )?;
        check_range("downscale", "downscale", self.downscale, 1.0, MAX_DOWNSCALE)?;
        if let Some(q) = self.jpeg_quality
            && !(1..=100).contains(&q)
        {
            return Err(field_error(
                "jpeg",
                "jpeg_quality",
                "a JPEG quality from 1 to 100",
                q,
            ));
        }
        Ok(())
    }

    /// Degrades `image` as the chain does, in the fixed physical order:
    ///
    /// 1. optics: defocus (disk blur);
    /// 2. sensor: gain, offset, read and shot noise, then hot pixels and
    ///    speckles, then clipping to 0..=255 and rounding to whole grey
    ///    levels (the only quantisation before the link);
    /// 3. analogue link: interlace (odd rows displaced), then downscale;
    /// 4. recorder: JPEG encoding and decoding.
    ///
    /// The result has the image's size and is a function of the image, the
    /// chain and `seed` only (the noise and speckles are drawn from
    /// [`Rng::for_stream`] streams of `seed`), on any machine. The default
    /// chain returns the same bytes. Validates the chain first.
    pub fn apply(&self, image: &GrayImage, seed: u64) -> Result<GrayImage> {
        self.validate()?;
        let (width, height) = (image.width(), image.height());
        if width == 0 || height == 0 {
            return Err(ChainError::Image {
                width,
                height,
                problem: "expected at least one pixel".into(),
            });
        }
        if self.is_identity() {
            return Ok(image.clone());
        }
        let mut levels = effects::defocus(image, self.defocus_px);
        effects::sensor(&mut levels, self.gain, self.offset);
        if self.noise_sigma > 0.0 || self.shot_noise > 0.0 {
            let mut rng = Rng::for_stream(seed, NOISE_STREAM);
            effects::noise(&mut levels, self.noise_sigma, self.shot_noise, &mut rng);
        }
        effects::hot_pixels(&mut levels, self.hot_pixels);
        if self.speckles > 0.0 {
            let mut rng = Rng::for_stream(seed, SPECKLE_STREAM);
            effects::speckles(&mut levels, width, height, self.speckles, &mut rng);
        }
        let mut pixels = effects::quantise(&levels);
        if self.interlace_px != 0.0 {
            pixels = effects::interlace(&pixels, width, height, self.interlace_px);
        }
        if self.downscale > 1.0 {
            pixels = codec::downscale(&pixels, width, height, self.downscale)?;
        }
        if let Some(quality) = self.jpeg_quality {
            pixels = codec::jpeg(&pixels, width, height, quality)?;
        }
        GrayImage::new(width, height, pixels).ok_or_else(|| ChainError::Image {
            width,
            height,
            problem: "a stage changed the number of pixels".into(),
        })
    }
}
