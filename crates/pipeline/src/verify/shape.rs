//! Shapes: the ellipse a pose predicts for a mark, the one a candidate
//! shows, and the chance that they agree under the null.

use nalgebra::{Isometry3, Point2, Point3};

use itertag_core::{Constellation, ScoredCandidate};

use super::background::Window;
use super::params::VerifyParams;

/// Smallest viewing cosine a predicted disc is given (a mark seen within
/// 3 degrees of edge-on): keeps its predicted area and axis ratio
/// positive.
const MIN_VIEW_COSINE: f64 = 0.05;

/// How a marker appears under a pose: its projected diameter `d` (pixels),
/// the cosine of its viewing angle (clamped to `[MIN_VIEW_COSINE, 1]`) and
/// the area of its foreshortened disc (pixels).
pub(super) struct View {
    /// Projected diameter, pixels.
    pub d: f64,
    /// Cosine of the viewing angle: the predicted disc's axis ratio.
    pub cos_view: f64,
    /// Area of the foreshortened disc, pixels.
    pub area: f64,
}

/// How marker `m` appears under `pose`.
pub(super) fn view(constellation: &Constellation, pose: &Isometry3<f64>, m: usize) -> View {
    let expected = constellation.expected_mark(pose, m);
    let d = expected.diameter_px;
    let cos_view = expected.view_cosine().clamp(MIN_VIEW_COSINE, 1.0);
    View {
        d,
        cos_view,
        area: std::f64::consts::FRAC_PI_4 * d * d * cos_view,
    }
}

/// The ellipse a pose predicts for marker `m`'s disc: `(minor over major
/// axis, major-axis direction in radians from the image's x axis towards
/// y)`, from the projections of the disc's rim at its two in-plane axes
/// (distortion included, locally affine). `None` for a mark behind the
/// camera.
pub fn predicted_shape(
    constellation: &Constellation,
    pose: &Isometry3<f64>,
    m: usize,
) -> Option<(f64, f64)> {
    let cam = &constellation.camera;
    let marker = &constellation.markers[m];
    let n = marker.normal.into_inner();
    let helper = if n.x.abs() < 0.9 {
        nalgebra::Vector3::x()
    } else {
        nalgebra::Vector3::y()
    };
    let u = n.cross(&helper).normalize();
    let v = n.cross(&u);
    let r = 0.5 * constellation.marker.diameter_mm;
    let at = |d: nalgebra::Vector3<f64>| -> Option<Point2<f64>> {
        let p: Point3<f64> = pose * (marker.position_mm + d);
        if p.z <= 0.0 { None } else { cam.project(&p) }
    };
    let a = (at(u * r)? - at(-u * r)?) * 0.5;
    let b = (at(v * r)? - at(-v * r)?) * 0.5;
    // Covariance of the rim: M M^T with M = [a b].
    let (sxx, syy, sxy) = (
        a.x * a.x + b.x * b.x,
        a.y * a.y + b.y * b.y,
        a.x * a.y + b.x * b.y,
    );
    let tr = sxx + syy;
    let disc = ((sxx - syy).powi(2) + 4.0 * sxy * sxy).sqrt();
    let major = 0.5 * (tr + disc);
    if major <= 0.0 {
        return None;
    }
    let ratio = ((0.5 * (tr - disc)).max(0.0) / major).sqrt();
    Some((ratio, 0.5 * (2.0 * sxy).atan2(sxx - syy)))
}

/// The measured ellipse of a candidate for the shape evidence: the
/// half-maximum blob's axis ratio and major-axis direction (`None` when
/// not measured, or for a clipped candidate, whose blob the cut flattens).
fn measured_shape(c: &itertag_core::Candidate) -> Option<(f64, f64)> {
    if c.cut.is_some() {
        return None;
    }
    let blob = c.half_max_blob?;
    Some((blob.axis_ratio, blob.major_axis_rad?))
}

/// The angle between two axes (directions modulo pi), radians.
fn axis_angle(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::PI);
    d.min(std::f64::consts::PI - d)
}

/// The chance, under the null, that the candidate at a prediction has a
/// shape as close to the ellipse `pose` predicts for marker `m` as
/// candidate `c`'s. Evidence only where the prediction is elongated (axis
/// ratio below `shape_evidence_round`), the mark large enough to measure
/// (`shape_min_diameter_px`), and `c`'s blob agrees with it (axis
/// ratios within `shape_evidence_ratio`, major axes within
/// `shape_evidence_angle_deg`); otherwise 1. The chance is the share of
/// the image's candidates whose major axis lies within the angle (one
/// without a measured shape counts as agreeing). The filter's features
/// are rotation invariant, so a candidate's direction says nothing of its
/// score: the share over all candidates holds for those as strong as `c`,
/// and it bounds the chance of the joint event (direction and ratio).
pub(super) fn shape_chance(
    constellation: &Constellation,
    params: &VerifyParams,
    candidates: &[ScoredCandidate],
    pose: &Isometry3<f64>,
    window: &Window,
    c: usize,
    m: usize,
) -> f64 {
    if !params.gates.shape_evidence {
        return 1.0;
    }
    let Some(predicted) = predicted_shape(constellation, pose, m) else {
        return 1.0;
    };
    // Too small a mark, or too round a prediction: its direction is noise.
    if predicted.0 >= params.gates.shape_evidence_round
        || view(constellation, pose, m).d < params.gates.shape_min_diameter_px
    {
        return 1.0;
    }
    let tolerance = params.gates.shape_evidence_angle_deg.to_radians();
    let agrees = measured_shape(&candidates[c].candidate).is_some_and(|s| {
        (s.0 - predicted.0).abs() <= params.gates.shape_evidence_ratio
            && axis_angle(s.1, predicted.1) <= tolerance
    });
    if !agrees {
        return 1.0;
    }
    let is_aligned = |o: &&ScoredCandidate| {
        measured_shape(&o.candidate).is_none_or(|s| axis_angle(s.1, predicted.1) <= tolerance)
    };
    let share = |population: &[&ScoredCandidate]| {
        let aligned = population.iter().filter(|o| is_aligned(o)).count();
        aligned.max(1) as f64 / population.len().max(1) as f64
    };
    let all: Vec<&ScoredCandidate> = candidates.iter().collect();
    // Where the hypothesis lies, its own confirmations included: another
    // part's marks (or a dotted pattern) share one viewing geometry, so
    // their shapes agree with each other and with a pose fitted to them,
    // which the image-wide share cannot see.
    let near: Vec<&ScoredCandidate> = candidates
        .iter()
        .filter(|o| window.contains(&o.candidate.centre_px))
        .collect();
    share(&all).max(share(&near))
}

/// How round a candidate's half-maximum profile is: the larger of the
/// window's half-maximum axis ratio (lowered when a neighbouring blob falls
/// in the window) and the connected blob's (lowered when noise cuts a faint
/// mark's blob apart). A fragment of a hidden mark is flat in both. For a
/// clipped candidate, the ellipse through its visible arc (the mark's
/// outline, where the cut flattens the blob): its centre is then held to
/// the stricter leave-one-out and seen-side rules instead.
pub(super) fn half_max_roundness(c: &itertag_core::Candidate) -> f64 {
    if let Some(ratio) = c.cut.and_then(|cut| cut.axis_ratio) {
        return ratio;
    }
    let window = c.features.half_max_axis_ratio;
    c.half_max_blob
        .map_or(window, |blob| blob.axis_ratio.max(window))
}
