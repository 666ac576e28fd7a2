//! Candidate-stage settings: MSER knobs with defaults, and the mark sizes
//! the constellation config implies.

use itertag_core::{Appearance, Constellation};
use serde::{Deserialize, Deserializer, Serialize};

/// Default MSER delta, grey levels: small, because engravings are low-contrast.
pub const DEFAULT_MSER_DELTA: i32 = 2;
/// Default MSER maximum variation (OpenCV's default is 0.25; marks under
/// defocus grow smoothly, so we accept more).
pub const DEFAULT_MSER_MAX_VARIATION: f64 = 1.0;
/// Default MSER minimum diversity (OpenCV's default).
pub const DEFAULT_MSER_MIN_DIVERSITY: f64 = 0.2;
/// Smallest region kept, as a fraction of the smallest expected mark area.
pub const DEFAULT_MIN_AREA_FRACTION: f64 = 0.3;
/// Largest region kept, as a multiple of the largest expected mark area
/// (marks bloom with halo and defocus).
pub const DEFAULT_MAX_AREA_FACTOR: f64 = 3.0;
/// Default target of the pre-smoothing: the image's noise (estimated per
/// image) is smoothed down to this fraction of the MSER delta, so that
/// sensor noise does not create extremal regions by the hundred.
pub const DEFAULT_NOISE_TO_DELTA: f64 = 0.5;
/// Default cap of the pre-smoothing sigma, as a fraction of the diameter of
/// a face-on mark at the far end of the working range: smoothing must not
/// wash out the smallest marks.
pub const DEFAULT_MAX_SMOOTHING_FRACTION: f64 = 0.15;
/// Never look at regions smaller than this, pixels.
pub const DEFAULT_MIN_AREA_PX: i32 = 4;
/// Default number of horizontal bands MSER runs on (see
/// [`CandidateParams::mser_bands`]).
pub const DEFAULT_MSER_BANDS: usize = 2;

/// Largest MSER delta, grey levels: the whole 8-bit range.
pub const MAX_MSER_DELTA: i32 = 255;
/// Most MSER bands (see [`CandidateParams::mser_bands`]); more are cut
/// down to what the image's height allows anyway.
pub const MAX_MSER_BANDS: usize = 256;

/// Algorithm knobs of the candidate stage (physical sizes come from the config).
///
/// Read from JSON (a bundle's `model.json`, `--params`), every setting is
/// checked ([`CandidateParams::check`]): a value out of its range is an
/// error naming the field and the range, never a silent clamp.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawCandidateParams")]
pub struct CandidateParams {
    /// MSER delta, grey levels. Default [`DEFAULT_MSER_DELTA`].
    pub mser_delta: i32,
    /// MSER maximum variation. Default [`DEFAULT_MSER_MAX_VARIATION`].
    pub mser_max_variation: f64,
    /// MSER minimum diversity. Default [`DEFAULT_MSER_MIN_DIVERSITY`].
    pub mser_min_diversity: f64,
    /// Smallest region as a fraction of the smallest expected mark area.
    /// Default [`DEFAULT_MIN_AREA_FRACTION`].
    pub min_area_fraction: f64,
    /// Largest region as a multiple of the largest expected mark area.
    /// Default [`DEFAULT_MAX_AREA_FACTOR`].
    pub max_area_factor: f64,
    /// Absolute smallest region, pixels. Default [`DEFAULT_MIN_AREA_PX`].
    pub min_area_px: i32,
    /// Residual noise after pre-smoothing, as a fraction of `mser_delta`.
    /// Default [`DEFAULT_NOISE_TO_DELTA`].
    pub noise_to_delta: f64,
    /// Largest pre-smoothing sigma as a fraction of the far face-on mark
    /// diameter (0 = no smoothing). Default [`DEFAULT_MAX_SMOOTHING_FRACTION`].
    pub max_smoothing_fraction: f64,
    /// MSER runs on this many horizontal bands of the image, overlapping by
    /// more than a mark's extent (1 = the whole image at once), so that the
    /// bands of one frame can run on several cores. A region is taken from
    /// the band its bounding box's centre falls in; regions that reach a
    /// band's cut edge (taller than the overlap: never a mark) are dropped.
    /// The bands are part of the algorithm and fixed by this setting: the
    /// candidates are the same however many threads run them. Default
    /// [`DEFAULT_MSER_BANDS`].
    pub mser_bands: usize,
    /// Which region of each set of overlapping (nested) regions becomes
    /// the candidate. Default [`NestChoice::HighestContrast`].
    pub nest_choice: NestChoice,
}

/// [`CandidateParams`] as read, before [`CandidateParams::check`]; missing
/// fields take the defaults.
#[derive(Deserialize)]
#[serde(default)]
struct RawCandidateParams {
    mser_delta: i32,
    mser_max_variation: f64,
    mser_min_diversity: f64,
    min_area_fraction: f64,
    max_area_factor: f64,
    min_area_px: i32,
    noise_to_delta: f64,
    max_smoothing_fraction: f64,
    mser_bands: usize,
    nest_choice: NestChoice,
}

impl Default for RawCandidateParams {
    fn default() -> Self {
        let d = CandidateParams::default();
        RawCandidateParams {
            mser_delta: d.mser_delta,
            mser_max_variation: d.mser_max_variation,
            mser_min_diversity: d.mser_min_diversity,
            min_area_fraction: d.min_area_fraction,
            max_area_factor: d.max_area_factor,
            min_area_px: d.min_area_px,
            noise_to_delta: d.noise_to_delta,
            max_smoothing_fraction: d.max_smoothing_fraction,
            mser_bands: d.mser_bands,
            nest_choice: d.nest_choice,
        }
    }
}

impl RawCandidateParams {
    /// The settings as read, not checked.
    fn unchecked(self) -> CandidateParams {
        let r = self;
        CandidateParams {
            mser_delta: r.mser_delta,
            mser_max_variation: r.mser_max_variation,
            mser_min_diversity: r.mser_min_diversity,
            min_area_fraction: r.min_area_fraction,
            max_area_factor: r.max_area_factor,
            min_area_px: r.min_area_px,
            noise_to_delta: r.noise_to_delta,
            max_smoothing_fraction: r.max_smoothing_fraction,
            mser_bands: r.mser_bands,
            nest_choice: r.nest_choice,
        }
    }
}

impl TryFrom<RawCandidateParams> for CandidateParams {
    type Error = ParamFault;

    fn try_from(raw: RawCandidateParams) -> Result<Self, ParamFault> {
        let params = raw.unchecked();
        params.check()?;
        Ok(params)
    }
}

/// A candidate setting out of its range: which, what it must be, and what
/// it is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamFault {
    /// The field, as [`CandidateParams`] and its JSON name it (`mser_delta`).
    pub field: &'static str,
    /// What it must hold, with the range.
    pub expected: &'static str,
    /// The value found.
    pub found: String,
}

impl std::fmt::Display for ParamFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "field `{}`: expected {}, found {}",
            self.field, self.expected, self.found
        )
    }
}

impl std::error::Error for ParamFault {}

impl CandidateParams {
    /// Checks every setting against its range (`nest_choice` is any of its
    /// values): the first one out of range is named with its range.
    pub fn check(&self) -> Result<(), ParamFault> {
        fn need(
            ok: bool,
            field: &'static str,
            expected: &'static str,
            found: String,
        ) -> Result<(), ParamFault> {
            if ok {
                Ok(())
            } else {
                Err(ParamFault {
                    field,
                    expected,
                    found,
                })
            }
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        need(
            (1..=MAX_MSER_DELTA).contains(&self.mser_delta),
            "mser_delta",
            "a whole number of grey levels from 1 to 255",
            self.mser_delta.to_string(),
        )?;
        need(
            positive(self.mser_max_variation),
            "mser_max_variation",
            "a number greater than 0",
            self.mser_max_variation.to_string(),
        )?;
        need(
            self.mser_min_diversity.is_finite() && (0.0..1.0).contains(&self.mser_min_diversity),
            "mser_min_diversity",
            "a number in [0, 1)",
            self.mser_min_diversity.to_string(),
        )?;
        need(
            non_negative(self.min_area_fraction),
            "min_area_fraction",
            "a number >= 0 (a fraction of the smallest mark's area)",
            self.min_area_fraction.to_string(),
        )?;
        need(
            positive(self.max_area_factor),
            "max_area_factor",
            "a number greater than 0 (a multiple of the largest mark's area)",
            self.max_area_factor.to_string(),
        )?;
        need(
            self.min_area_px >= 1,
            "min_area_px",
            "a whole number of pixels, at least 1",
            self.min_area_px.to_string(),
        )?;
        need(
            positive(self.noise_to_delta),
            "noise_to_delta",
            "a number greater than 0 (a fraction of mser_delta)",
            self.noise_to_delta.to_string(),
        )?;
        need(
            non_negative(self.max_smoothing_fraction),
            "max_smoothing_fraction",
            "a number >= 0 (0 = no smoothing)",
            self.max_smoothing_fraction.to_string(),
        )?;
        need(
            (1..=MAX_MSER_BANDS).contains(&self.mser_bands),
            "mser_bands",
            "a whole number of bands from 1 to 256",
            self.mser_bands.to_string(),
        )
    }

    /// Reads the settings (missing ones take the defaults) without
    /// checking them, for a reader that reports a [`ParamFault`] in its
    /// own terms (a bundle names the field `candidates.mser_delta`); call
    /// [`CandidateParams::check`] next. Plain deserialization checks.
    pub fn deserialize_unchecked<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        RawCandidateParams::deserialize(d).map(RawCandidateParams::unchecked)
    }
}

/// Which region of a nest of overlapping MSER regions is the candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum NestChoice {
    /// The smallest, as the paper does. A mark whose interior is not flat
    /// (a dim or textured mark, a foreshortened one) then often gives a
    /// speck of a few pixels inside itself, whose ring lies on the mark:
    /// its features look like noise.
    Smallest,
    /// The one standing out most from its surrounding ring (largest
    /// contrast, ties to the smaller): the mark's whole disc rather than a
    /// speck inside it or the disc with its halo.
    #[default]
    HighestContrast,
}

impl Default for CandidateParams {
    fn default() -> Self {
        CandidateParams {
            mser_delta: DEFAULT_MSER_DELTA,
            mser_max_variation: DEFAULT_MSER_MAX_VARIATION,
            mser_min_diversity: DEFAULT_MSER_MIN_DIVERSITY,
            min_area_fraction: DEFAULT_MIN_AREA_FRACTION,
            max_area_factor: DEFAULT_MAX_AREA_FACTOR,
            min_area_px: DEFAULT_MIN_AREA_PX,
            noise_to_delta: DEFAULT_NOISE_TO_DELTA,
            max_smoothing_fraction: DEFAULT_MAX_SMOOTHING_FRACTION,
            mser_bands: DEFAULT_MSER_BANDS,
            nest_choice: NestChoice::default(),
        }
    }
}

/// The projected mark sizes a config implies over its working range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpectedMarkSize {
    /// Smallest minor axis (farthest, most tilted), pixels.
    pub min_diameter_px: f64,
    /// Largest diameter (nearest), pixels.
    pub max_diameter_px: f64,
    /// Diameter face-on at mid distance, pixels.
    pub typical_diameter_px: f64,
    /// Diameter face-on at the far end of the range, pixels.
    pub far_diameter_px: f64,
    /// Bright or dark marks.
    pub appearance: Appearance,
}

/// Steepest view of a mark we plan for, degrees: beyond it a disc is a sliver.
const MAX_VIEW_ANGLE_DEG: f64 = 75.0;

impl ExpectedMarkSize {
    /// Derives the sizes from the config's marks, camera and working range.
    pub fn from_constellation(c: &Constellation) -> Self {
        let w = &c.working_range;
        let reach = c
            .markers
            .iter()
            .map(|m| m.position_mm.coords.norm())
            .fold(0.0, f64::max);
        let z_min = (w.distance_mm[0] - reach).max(w.distance_mm[0] * 0.25);
        let z_max = w.distance_mm[1] + reach;
        let normal_spread = c
            .markers
            .iter()
            .map(|m| m.normal.angle(&nalgebra::Vector3::z()).to_degrees())
            .fold(0.0, f64::max);
        let view = (w.max_tilt_deg + w.max_off_axis_deg + normal_spread).min(MAX_VIEW_ANGLE_DEG);
        let (f_min, f_max) = (c.camera.fx.min(c.camera.fy), c.camera.fx.max(c.camera.fy));
        let d = c.marker.diameter_mm;
        ExpectedMarkSize {
            min_diameter_px: f_min * d / z_max * view.to_radians().cos(),
            max_diameter_px: f_max * d / z_min,
            typical_diameter_px: f_min * d / (0.5 * (w.distance_mm[0] + w.distance_mm[1])),
            far_diameter_px: f_min * d / z_max,
            appearance: c.marker.appearance,
        }
    }

    /// Area of a disc of the typical diameter, pixels.
    pub fn typical_area_px(&self) -> f64 {
        std::f64::consts::FRAC_PI_4 * self.typical_diameter_px.powi(2)
    }

    /// The areas a whole mark can show over the working range, pixels:
    /// `(min, max)`, the farthest, most tilted disc (an ellipse of the far
    /// diameter and the smallest minor axis) and the nearest face-on one.
    pub fn mark_area_range_px(&self) -> (f64, f64) {
        let q = std::f64::consts::FRAC_PI_4;
        (
            q * self.far_diameter_px * self.min_diameter_px,
            q * self.max_diameter_px.powi(2),
        )
    }

    /// MSER area limits `(min, max)` in pixels under `params`.
    pub fn area_limits_px(&self, params: &CandidateParams) -> (i32, i32) {
        let min_disc = std::f64::consts::FRAC_PI_4 * self.min_diameter_px.powi(2);
        let max_disc = std::f64::consts::FRAC_PI_4 * (self.max_diameter_px + 2.0).powi(2);
        let lo = ((min_disc * params.min_area_fraction) as i32).max(params.min_area_px);
        let hi = ((max_disc * params.max_area_factor) as i32).max(lo + 1);
        (lo, hi)
    }
}

/// Robust estimate of the image's noise standard deviation, grey levels:
/// the median absolute difference of horizontal neighbours (every other
/// row), scaled for a Gaussian (`1.4826 / sqrt(2)`). Edges and texture
/// barely move the median.
pub fn estimate_noise(image: itertag_core::GrayView<'_>) -> f64 {
    let mut histogram = [0u64; 256];
    for row in image.rows().step_by(2) {
        for pair in row.windows(2) {
            histogram[usize::from(pair[0].abs_diff(pair[1]))] += 1;
        }
    }
    let total: u64 = histogram.iter().sum();
    if total == 0 {
        return 0.0;
    }
    let (mut seen, mut median) = (0u64, 0usize);
    for (value, &count) in histogram.iter().enumerate() {
        seen += count;
        if 2 * seen >= total {
            median = value;
            break;
        }
    }
    // A median of 0 on quantised data still means some noise: use half a level.
    let m = if median == 0 { 0.5 } else { median as f64 };
    1.4826 * m / std::f64::consts::SQRT_2
}

/// Gaussian sigma that brings noise `noise` down to `target` (both grey
/// levels): white noise smoothed with sigma `s` keeps `1 / (2 s sqrt(pi))`
/// of its standard deviation.
pub fn smoothing_for(noise: f64, target: f64) -> f64 {
    if noise <= target || target <= 0.0 {
        return 0.0;
    }
    noise / (2.0 * std::f64::consts::PI.sqrt() * target)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::de::value::{Error as DeError, MapDeserializer};

    /// `CandidateParams` read from a one-field object.
    fn read<V: serde::de::IntoDeserializer<'static, DeError>>(
        field: &'static str,
        value: V,
    ) -> Result<CandidateParams, String> {
        let d: MapDeserializer<'_, _, DeError> =
            MapDeserializer::new(std::iter::once((field, value)));
        CandidateParams::deserialize(d).map_err(|e| e.to_string())
    }

    #[test]
    fn the_defaults_pass_their_own_check() {
        assert_eq!(CandidateParams::default().check(), Ok(()));
        assert_eq!(read("mser_delta", 2i32), Ok(CandidateParams::default()));
    }

    #[test]
    fn every_setting_out_of_range_is_refused_by_name_with_its_range() {
        for (field, value, range) in [
            ("mser_delta", -2.0, "from 1 to 255"),
            ("mser_delta", 0.0, "from 1 to 255"),
            ("mser_delta", 256.0, "from 1 to 255"),
            ("mser_bands", 0.0, "from 1 to 256"),
            ("max_area_factor", -1.0, "greater than 0"),
            ("max_area_factor", 0.0, "greater than 0"),
            ("mser_max_variation", 0.0, "greater than 0"),
            ("mser_min_diversity", 1.0, "[0, 1)"),
            ("mser_min_diversity", -0.1, "[0, 1)"),
            ("min_area_fraction", -0.5, ">= 0"),
            ("min_area_px", 0.0, "at least 1"),
            ("noise_to_delta", 0.0, "greater than 0"),
            ("max_smoothing_fraction", -1.0, ">= 0 (0 = no smoothing)"),
        ] {
            let e = if ["mser_delta", "min_area_px"].contains(&field) {
                read(field, value as i32)
            } else if field == "mser_bands" {
                read(field, value as u64)
            } else {
                read(field, value)
            }
            .expect_err(field);
            assert!(e.starts_with(&format!("field `{field}`: expected")), "{e}");
            assert!(e.contains(range), "{field}: {e}");
            assert!(e.contains(&format!("found {}", value)), "{field}: {e}");
        }
        let nan = CandidateParams {
            max_area_factor: f64::NAN,
            ..CandidateParams::default()
        };
        assert_eq!(nan.check().map_err(|f| f.field), Err("max_area_factor"));
        let infinite = CandidateParams {
            mser_max_variation: f64::INFINITY,
            ..CandidateParams::default()
        };
        assert_eq!(
            infinite.check().map_err(|f| f.field),
            Err("mser_max_variation")
        );
    }

    #[test]
    fn unchecked_reading_leaves_the_check_to_the_caller() {
        let d: MapDeserializer<'_, _, DeError> =
            MapDeserializer::new(std::iter::once(("mser_bands", 0u64)));
        let p = CandidateParams::deserialize_unchecked(d).expect("read");
        assert_eq!(p.mser_bands, 0);
        assert_eq!(p.check().map_err(|f| f.field), Err("mser_bands"));
    }
}
