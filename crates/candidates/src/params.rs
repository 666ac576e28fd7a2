//! Candidate-stage settings: MSER knobs with defaults, and the mark sizes
//! the constellation config implies.

use itertag_core::{Appearance, Constellation};
use serde::{Deserialize, Serialize};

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

/// Algorithm knobs of the candidate stage (physical sizes come from the config).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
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
