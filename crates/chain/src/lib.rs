//! `itertag-chain`: what a real camera chain does to a frame.
//!
//! Input: an 8-bit [`GrayImage`](itertag_core::GrayImage), a [`Chain`] and
//! a seed. Output: the degraded image of the same size, a function of the
//! three only (same image, chain and seed, same bytes, on any machine).
//! The chain models the cameras used in radiation environments (tube or
//! radiation-tolerant CMOS cameras behind a long analogue cable, a video
//! recorder), so that rendered training sets can look like their frames
//! (`itertag synth --chain`) and a real dataset can be made harder
//! (`itertag degrade`). It does not detect anything, and it does not
//! estimate a chain from real frames.
//!
//! # The stages, in the order [`Chain::apply`] applies them
//!
//! 1. **Optics.** `defocus_px`: the lens out of focus, a disk (pillbox)
//!    kernel of that radius, each tap weighted by the share of its pixel
//!    inside the disk; the weights sum to 1, so a flat image and the mean
//!    stay, and a single bright pixel spreads over a disk of the radius.
//!    Borders are replicated.
//! 2. **Sensor**, on the blurred levels before any rounding. `gain` then
//!    `offset`: exposure and black level, `v * gain + offset`. Noise:
//!    Gaussian with variance `noise_sigma^2 + shot_noise * v` (read noise
//!    plus photon shot noise), fresh per pixel and frame. `hot_pixels`: that
//!    fraction of the pixels stuck at 255, single pixels, the same pixels in
//!    every frame of one size (a fixed map of a damaged sensor; a smaller
//!    fraction's hot pixels are among a larger one's). `speckles`: radiation
//!    hits, that fraction of the pixels (stochastically rounded to a count)
//!    start a 2x2 block at 255, at places fresh per frame. Then clipping to
//!    0..=255 and rounding to whole grey levels.
//! 3. **Analogue link.** `interlace_px`: the two fields of an interlaced
//!    frame were exposed at different moments, so the odd rows are displaced
//!    horizontally against the even rows by that many pixels (linear
//!    interpolation for a fraction): vertical edges become combed.
//!    `downscale`: a low-resolution link or digitiser, the frame resampled
//!    down by the factor (OpenCV area average) and back up (bilinear).
//! 4. **Recorder.** `jpeg_quality`: OpenCV's JPEG encoder at that quality,
//!    then its decoder (8x8 blocks, ringing around edges, flattened
//!    texture).
//!
//! A recorder that stores a whole sequence as one video file is
//! [`VideoRecorder`]: Motion JPEG at a quality, or MPEG-4 with motion
//! between frames ([`VideoCodec`]), written with OpenCV's videoio
//! (`itertag degrade --video`). Reading it back is
//! `itertag_candidates::VideoReader`'s job.
//!
//! Every field's default does nothing; the default chain returns the same
//! bytes. The random effects draw from [`Rng::for_stream`](itertag_core::Rng::for_stream)
//! streams of the seed (noise and speckles each their own), so changing the
//! speckle fraction does not change the noise.
//!
//! The text form, for the command line, is comma-separated `key=value`
//! items ([`spec::KEYS`]): `defocus=1.5,gain=0.45,offset=5,noise=3,hot=2e-4,speckle=1e-4,interlace=1.5,jpeg=35`;
//! [`Chain::parse`] reads it and `Display` writes it back.
//!
//! # Augmentation
//!
//! [`Augmentation`] holds the distributions `train --augment` draws a chain
//! per degraded copy of a training image from; [`Augmentation::draw`]
//! draws, with the defaults:
//!
//! | field | drawn |
//! |---|---|
//! | `gain` | log-uniform in [0.35, 1.6] |
//! | `offset` | uniform in [-20, 20) grey levels |
//! | `noise_sigma` | uniform in [0, 6) grey levels |
//! | `shot_noise` | 0 (range [0, 0]) |
//! | `hot_pixels` | uniform in [0, 5e-4) |
//! | `speckles` | uniform in [0, 5e-4) |
//! | `defocus_px` | uniform in [0, 2) px |
//! | `interlace_px` | 0 in half the draws, else uniform in [0, 2) px |
//! | `downscale` | 1 (range [1, 1]) |
//! | `jpeg_quality` | none in half the draws, else uniform over 25..=95 |
//!
//! Each draw takes the same number of values from the generator whatever
//! the ranges.
//!
//! ```
//! use itertag_chain::Chain;
//! use itertag_core::GrayImage;
//!
//! let image = GrayImage::new(16, 16, vec![100; 256]).expect("size");
//! let chain = Chain::parse("gain=0.5,offset=10")?;
//! let dark = chain.apply(&image, 7)?;
//! assert!(dark.pixels().iter().all(|&p| p == 60));
//! # Ok::<(), itertag_chain::ChainError>(())
//! ```

mod augment;
mod chain;
mod codec;
mod effects;
mod error;
mod recorder;
pub mod spec;
#[cfg(test)]
mod tests;

pub use augment::{
    Augmentation, DEFAULT_DEFOCUS_PX, DEFAULT_DOWNSCALE, DEFAULT_GAIN, DEFAULT_HOT_PIXELS,
    DEFAULT_INTERLACE_PROBABILITY, DEFAULT_INTERLACE_PX, DEFAULT_JPEG_PROBABILITY,
    DEFAULT_JPEG_QUALITY, DEFAULT_NOISE_SIGMA, DEFAULT_OFFSET, DEFAULT_SHOT_NOISE,
    DEFAULT_SPECKLES,
};
pub use chain::{
    Chain, MAX_DEFOCUS_PX, MAX_DOWNSCALE, MAX_GAIN, MAX_INTERLACE_PX, MAX_NOISE_SIGMA, MAX_OFFSET,
    MAX_SHOT_NOISE,
};
pub use codec::encode_image;
pub use error::{ChainError, Result};
pub use recorder::{VIDEO_CODECS, VIDEO_FPS, VideoCodec, VideoRecorder};
