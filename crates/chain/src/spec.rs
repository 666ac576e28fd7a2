//! The compact text form of a [`Chain`]: `key=value` items separated by
//! commas, e.g. `gain=0.45,offset=5,noise=3,hot=2e-4,jpeg=35`.

use std::fmt;

use crate::chain::Chain;
use crate::error::{ChainError, Result};

/// The keys of the text form, in the order `Display` writes them (the
/// order of the chain's stages).
pub const KEYS: &[(&str, &str)] = &[
    ("defocus", "disk blur radius, px (0 = sharp)"),
    ("gain", "multiplier on the grey level (1 = none)"),
    ("offset", "grey levels added after the gain (0 = none)"),
    ("noise", "Gaussian read noise sigma, grey levels (0 = none)"),
    (
        "shot",
        "shot-noise variance per grey level of signal (0 = none)",
    ),
    (
        "hot",
        "fraction of pixels stuck at 255, fixed per sensor (0 = none)",
    ),
    (
        "speckle",
        "fraction of pixels starting a 2x2 speckle at 255, per frame (0 = none)",
    ),
    (
        "interlace",
        "odd rows moved right by this many px (0 = none)",
    ),
    (
        "downscale",
        "resampled down by this factor and back (1 = none)",
    ),
    (
        "jpeg",
        "JPEG quality 1-100 of OpenCV's codec (omitted = no JPEG)",
    ),
];

/// The keys, comma-separated, for error messages.
pub(crate) const KNOWN_KEYS: &str =
    "defocus, gain, offset, noise, shot, hot, speckle, interlace, downscale, jpeg";

/// The text of an empty chain.
pub const NONE: &str = "none";

impl Chain {
    /// Reads the text form: comma-separated `key=value` items (see
    /// [`KEYS`]; spaces around items are ignored; `none` or an empty text
    /// is the default chain), then [`validates`](Chain::validate) it. An
    /// unknown or repeated key, a missing `=` or a bad number is an error
    /// naming the item and what was expected.
    ///
    /// ```
    /// let chain = itertag_chain::Chain::parse("gain=0.45,noise=3,jpeg=35")?;
    /// assert_eq!(chain.gain, 0.45);
    /// assert_eq!(chain.jpeg_quality, Some(35));
    /// assert_eq!(chain.to_string(), "gain=0.45,noise=3,jpeg=35");
    /// # Ok::<(), itertag_chain::ChainError>(())
    /// ```
    pub fn parse(text: &str) -> Result<Chain> {
        let mut chain = Chain::default();
        let trimmed = text.trim();
        if trimmed.is_empty() || trimmed == NONE {
            return Ok(chain);
        }
        let mut seen: Vec<&str> = Vec::new();
        for item in trimmed.split(',').map(str::trim) {
            let bad = |problem: String| ChainError::Spec {
                item: item.to_string(),
                problem,
            };
            if item.is_empty() {
                return Err(bad("empty item (two commas in a row?)".into()));
            }
            let Some((key, value)) = item.split_once('=') else {
                return Err(bad("expected `key=value`, found no `=`".into()));
            };
            let (key, value) = (key.trim(), value.trim());
            if seen.contains(&key) {
                return Err(bad(format!("`{key}` is given twice")));
            }
            let number = || {
                value
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| bad(format!("`{key}` expects a number, got `{value}`")))
            };
            match key {
                "defocus" => chain.defocus_px = number()?,
                "gain" => chain.gain = number()?,
                "offset" => chain.offset = number()?,
                "noise" => chain.noise_sigma = number()?,
                "shot" => chain.shot_noise = number()?,
                "hot" => chain.hot_pixels = number()?,
                "speckle" => chain.speckles = number()?,
                "interlace" => chain.interlace_px = number()?,
                "downscale" => chain.downscale = number()?,
                "jpeg" => {
                    let q = value.parse::<u8>().ok().filter(|q| (1..=100).contains(q));
                    chain.jpeg_quality = Some(q.ok_or_else(|| {
                        bad(format!(
                            "`jpeg` expects a whole quality from 1 to 100, got `{value}`"
                        ))
                    })?);
                }
                _ => return Err(bad(format!("unknown key `{key}`"))),
            }
            seen.push(key);
        }
        chain.validate()?;
        Ok(chain)
    }
}

impl fmt::Display for Chain {
    /// The text form [`Chain::parse`] reads: the fields that differ from
    /// the default, in stage order; `none` for the default chain.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let d = Chain::default();
        let mut items: Vec<String> = Vec::new();
        let mut number = |key: &str, value: f64, default: f64| {
            if value != default {
                items.push(format!("{key}={value}"));
            }
        };
        number("defocus", self.defocus_px, d.defocus_px);
        number("gain", self.gain, d.gain);
        number("offset", self.offset, d.offset);
        number("noise", self.noise_sigma, d.noise_sigma);
        number("shot", self.shot_noise, d.shot_noise);
        number("hot", self.hot_pixels, d.hot_pixels);
        number("speckle", self.speckles, d.speckles);
        number("interlace", self.interlace_px, d.interlace_px);
        number("downscale", self.downscale, d.downscale);
        if let Some(q) = self.jpeg_quality {
            items.push(format!("jpeg={q}"));
        }
        if items.is_empty() {
            f.write_str(NONE)
        } else {
            f.write_str(&items.join(","))
        }
    }
}

impl std::str::FromStr for Chain {
    type Err = ChainError;

    fn from_str(s: &str) -> Result<Chain> {
        Chain::parse(s)
    }
}
