//! Marker candidates: what the candidate stage produces and the filter
//! consumes. Defined here so that the two stages share plain data and
//! never depend on each other.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// Shape and appearance of one candidate region (all dimensionless unless
/// the name says otherwise; contrasts are signed so that positive means
/// "like a mark of the config's appearance" and scaled to `[-1, 1]`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CandidateFeatures {
    /// Region area over the expected mark area at mid working distance.
    pub normalized_area: f64,
    /// `4 pi A / P^2` (1 for a disc).
    pub circularity: f64,
    /// Area over convex hull area.
    pub solidity: f64,
    /// Area over bounding-box area.
    pub extent: f64,
    /// Mean grey level of the region, `0..1`.
    pub mean_intensity: f64,
    /// Region centroid `x` over the image width.
    pub centroid_x: f64,
    /// Region centroid `y` over the image height.
    pub centroid_y: f64,
    /// Mean of the region minus the median of a surrounding ring.
    pub contrast: f64,
    /// Most extreme grey level of the region minus the ring median.
    pub peak_contrast: f64,
    /// Minor over major axis of the region's second moments (1 for a disc).
    pub axis_ratio: f64,
    /// Standard deviation of grey levels inside, `0..1`.
    pub inside_std: f64,
    /// Standard deviation of grey levels in the ring, `0..1`.
    pub ring_std: f64,
    /// Fraction of region pixels at 250 or above.
    pub saturated_fraction: f64,
    /// Mean contrast of a second ring further out (halo or surroundings).
    pub outer_contrast: f64,
    /// Profile flatness: pixels above 80% of the peak contrast over pixels
    /// above 20%, around the centre (a sharp-edged disc is near 0.6-0.8, a
    /// Gaussian glint near 0.14). Independent of which MSER region was kept.
    pub profile_flatness: f64,
    /// Pixels above half the peak contrast around the centre, over the
    /// expected mark area at mid distance.
    pub half_max_area: f64,
    /// Minor over major axis of the half-maximum set.
    pub half_max_axis_ratio: f64,
    /// How far the region's area lies outside the areas a mark can have
    /// over the config's working range: `ln(area / max)` above it,
    /// `ln(min / area)` below, 0 inside. Unlike `normalized_area`, it says
    /// nothing about where in the range a mark is, so a filter trained on
    /// a few images does not learn the sizes those images happened to hold.
    /// 0 in files written before it existed.
    #[serde(default)]
    pub area_outside_range: f64,
    /// As `area_outside_range`, for the half-maximum set's area.
    #[serde(default)]
    pub half_max_area_outside_range: f64,
}

/// Which features a filter model uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeatureSet {
    /// The paper's: normalised area, circularity, solidity, extent, mean
    /// intensity and centroid.
    Paper,
    /// The paper's plus local contrast, peak contrast, axis ratio, texture
    /// inside and around, saturation, an outer ring and the grey-level
    /// profile around the centre (flatness, half-maximum area and shape).
    Extended,
    /// `Extended` with both areas measured against the working range
    /// (`area_outside_range`, `half_max_area_outside_range`) instead of
    /// against the mid-range mark: a mark nearer or farther than any
    /// training mark, but within the range, looks no different (the
    /// filter cannot use where in the range a region's size lies).
    Ranged,
}

impl FeatureSet {
    /// Feature names in vector order. The paper's features are the first
    /// seven of ours, so one list serves both.
    pub fn names(self) -> &'static [&'static str] {
        match self {
            FeatureSet::Paper => &FEATURE_NAMES[..PAPER_FEATURES],
            FeatureSet::Extended => &FEATURE_NAMES,
            FeatureSet::Ranged => &RANGED_NAMES,
        }
    }

    /// The feature vector of a candidate, in [`FeatureSet::names`] order.
    pub fn vector(self, f: &CandidateFeatures) -> Vec<f64> {
        let all = [
            f.normalized_area,
            f.circularity,
            f.solidity,
            f.extent,
            f.mean_intensity,
            f.centroid_x,
            f.centroid_y,
            f.contrast,
            f.peak_contrast,
            f.axis_ratio,
            f.inside_std,
            f.ring_std,
            f.saturated_fraction,
            f.outer_contrast,
            f.profile_flatness,
            f.half_max_area,
            f.half_max_axis_ratio,
        ];
        if self == FeatureSet::Ranged {
            let mut v = all.to_vec();
            v[0] = f.area_outside_range;
            v[HALF_MAX_AREA] = f.half_max_area_outside_range;
            return v;
        }
        all[..self.names().len()].to_vec()
    }
}

/// Position of `half_max_area` in [`FEATURE_NAMES`].
const HALF_MAX_AREA: usize = 15;

/// [`FeatureSet::Ranged`]'s features, in vector order: [`FEATURE_NAMES`]
/// with both areas measured against the working range.
const RANGED_NAMES: [&str; 17] = {
    let mut names = FEATURE_NAMES;
    names[0] = "area_outside_range";
    names[HALF_MAX_AREA] = "half_max_area_outside_range";
    names
};

/// How many of [`FEATURE_NAMES`] are the paper's.
const PAPER_FEATURES: usize = 7;

/// Every feature, in vector order (the paper's first).
const FEATURE_NAMES: [&str; 17] = [
    "normalized_area",
    "circularity",
    "solidity",
    "extent",
    "mean_intensity",
    "centroid_x",
    "centroid_y",
    "contrast",
    "peak_contrast",
    "axis_ratio",
    "inside_std",
    "ring_std",
    "saturated_fraction",
    "outer_contrast",
    "profile_flatness",
    "half_max_area",
    "half_max_axis_ratio",
];

/// One candidate region.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Sub-pixel centre (intensity-weighted centroid), image pixels.
    pub centre_px: Point2<f64>,
    /// Region area, pixels.
    pub area_px: usize,
    /// Bounding box `[x, y, width, height]`, pixels.
    pub bbox_px: [i32; 4],
    /// Shape and appearance.
    pub features: CandidateFeatures,
    /// The 4-connected half-maximum blob holding the centre (unlike
    /// `features.half_max_*`, a neighbouring blob within the profile window
    /// does not enter it); used by the verifier's gates, not by the filter.
    /// `None` when not measured (files written before it existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub half_max_blob: Option<HalfMaxBlob>,
    /// For a mark cut by a straight edge: the cut, and `centre_px` is that
    /// of the ellipse through the visible arc of its outline, not the
    /// blob's centroid (which a cut moves off the centre). Such a centre
    /// is less sure: the verifier accepts it only where the pose fitted
    /// without it predicts it, well on the visible side of the cut.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cut: Option<Cut>,
}

/// A straight edge hiding part of a mark (a line in the image).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cut {
    /// A point on the line, image pixels.
    pub point_px: Point2<f64>,
    /// Unit normal, pointing to the side the mark is seen on.
    pub normal: [f64; 2],
    /// Minor over major axis of the ellipse through the visible arc: the
    /// whole mark's shape, where the blob's own moments are flattened by
    /// the cut. Absent in files written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis_ratio: Option<f64>,
}

impl Cut {
    /// Signed distance of `p` from the line, positive on the seen side.
    pub fn seen_side_px(&self, p: &Point2<f64>) -> f64 {
        (p.x - self.point_px.x) * self.normal[0] + (p.y - self.point_px.y) * self.normal[1]
    }
}

/// The half-maximum blob around a candidate's centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HalfMaxBlob {
    /// Minor over major axis of its second moments (1 for a disc).
    pub axis_ratio: f64,
    /// Its area, pixels.
    pub area_px: f64,
    /// Direction of its major axis (second moments), radians in
    /// `(-pi/2, pi/2]` from the image's `x` axis towards `y`; meaningless
    /// for a round blob. `None` in files written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub major_axis_rad: Option<f64>,
}

/// A candidate with the filter's verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoredCandidate {
    /// The candidate.
    pub candidate: Candidate,
    /// Probability that it is a mark, `[0, 1]`.
    pub score: f64,
    /// Whether the score passed the filter's threshold.
    pub kept: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectors_match_their_names_and_paper_is_a_prefix() {
        let f = CandidateFeatures {
            normalized_area: 1.0,
            circularity: 2.0,
            solidity: 3.0,
            extent: 4.0,
            mean_intensity: 5.0,
            centroid_x: 6.0,
            centroid_y: 7.0,
            contrast: 8.0,
            peak_contrast: 9.0,
            axis_ratio: 10.0,
            inside_std: 11.0,
            ring_std: 12.0,
            saturated_fraction: 13.0,
            outer_contrast: 14.0,
            profile_flatness: 15.0,
            half_max_area: 16.0,
            half_max_axis_ratio: 17.0,
            area_outside_range: 18.0,
            half_max_area_outside_range: 19.0,
        };
        let ranged = FeatureSet::Ranged.vector(&f);
        assert_eq!(ranged.len(), FeatureSet::Ranged.names().len());
        let mut expected: Vec<f64> = (1..=17).map(f64::from).collect();
        (expected[0], expected[15]) = (18.0, 19.0);
        assert_eq!(ranged, expected);
        assert_eq!(
            FeatureSet::Ranged.names()[15],
            "half_max_area_outside_range"
        );
        let ours = FeatureSet::Extended.vector(&f);
        let paper = FeatureSet::Paper.vector(&f);
        assert_eq!(ours.len(), FeatureSet::Extended.names().len());
        assert_eq!(paper.len(), FeatureSet::Paper.names().len());
        assert_eq!(ours, (1..=17).map(f64::from).collect::<Vec<_>>());
        assert_eq!(paper, ours[..7]);
        assert_eq!(FeatureSet::Paper.names()[4], "mean_intensity");
    }
}
