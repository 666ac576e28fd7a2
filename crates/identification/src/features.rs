//! The network's inputs: sorted offsets from each detected mark to the others.
//!
//! As the paper (section III-C): image points are undistorted and normalised
//! with `K^-1`; the row of detected mark `i` holds the offsets
//! `(dx, dy) = q_j - q_i` to every other detected mark `j`. With `M` of the
//! constellation's `N` marks detected, a row has `M - 1` known pairs and
//! `N - M` unknown ones. The paper replaces unknown inputs "by the mean value
//! of their respective row": an unknown pair here is `(m, m)`, where `m` is
//! the mean of the row's `2 (M - 1)` known values. The pairs (known and
//! filled) are then sorted by ascending `dx` (ties by `dy`), keeping each
//! `dx` with its `dy`. `M` detected marks give `M` rows of `2 (N - 1)` values.
//!
//! [`Encoding::Scaled`] is our variant: offsets are divided by the RMS
//! distance of the detected points from their centroid, so the input does
//! not depend on the working distance (the network then only has to learn
//! the layout's shape under rotation and tilt).

use nalgebra::{DMatrix, Point2};
use serde::{Deserialize, Serialize};

use itertag_core::Camera;

use crate::error::{IdentificationError, Result};

/// How offsets are encoded into the network's input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Encoding {
    /// The paper: offsets in normalised camera coordinates (`K^-1 x`).
    Paper,
    /// Offsets divided by the detected points' RMS radius about their centroid.
    Scaled,
    /// As `Scaled`, and each row rotated so that the direction from its
    /// point to the centroid of the detected points is `+x`: the input no
    /// longer depends on roll either.
    Canonical,
}

impl Encoding {
    /// The name used in model files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Encoding::Paper => "paper",
            Encoding::Scaled => "scaled",
            Encoding::Canonical => "canonical",
        }
    }
}

/// Undistorts pixel centres and normalises them with `K^-1`.
pub fn normalise(camera: &Camera, pixels: &[Point2<f64>]) -> Vec<Point2<f64>> {
    pixels.iter().map(|p| camera.undistort(p)).collect()
}

/// Largest coordinate magnitude accepted, pixels.
pub const MAX_COORDINATE_PX: f64 = 1e6;

/// Checks that a point set can be identified against `n_ids` marks: at
/// least 2 points, at most `n_ids`, all finite and within
/// [`MAX_COORDINATE_PX`], no two at the same place.
pub fn check_points(pixels: &[Point2<f64>], n_ids: usize) -> Result<()> {
    if pixels.len() < 2 {
        return Err(IdentificationError::BadPoints(format!(
            "need at least 2 points, got {}",
            pixels.len()
        )));
    }
    if pixels.len() > n_ids {
        return Err(IdentificationError::BadPoints(format!(
            "got {} points but the constellation has only {n_ids} marks; pick at most {n_ids} (e.g. the best-scored candidates)",
            pixels.len()
        )));
    }
    if let Some(i) = pixels
        .iter()
        .position(|p| !p.x.is_finite() || !p.y.is_finite())
    {
        return Err(IdentificationError::BadPoints(format!(
            "point {i} is not finite ({}, {})",
            pixels[i].x, pixels[i].y
        )));
    }
    // Far outside any image: the network's inputs would overflow.
    if let Some(i) = pixels
        .iter()
        .position(|p| p.x.abs() > MAX_COORDINATE_PX || p.y.abs() > MAX_COORDINATE_PX)
    {
        return Err(IdentificationError::BadPoints(format!(
            "point {i} ({}, {}) is more than {MAX_COORDINATE_PX} px from the image origin",
            pixels[i].x, pixels[i].y
        )));
    }
    for i in 0..pixels.len() {
        for j in i + 1..pixels.len() {
            if (pixels[i] - pixels[j]).norm() < 1e-9 {
                return Err(IdentificationError::BadPoints(format!(
                    "points {i} and {j} are at the same place ({}, {})",
                    pixels[i].x, pixels[i].y
                )));
            }
        }
    }
    Ok(())
}

/// The raw (not yet z-scored) input rows for normalised points `q`, one row
/// per point, `2 (n_ids - 1)` columns. `q` must have 2..=`n_ids` points.
pub fn rows(q: &[Point2<f64>], n_ids: usize, encoding: Encoding) -> DMatrix<f64> {
    let m = q.len();
    let width = 2 * (n_ids - 1);
    let centroid = q
        .iter()
        .fold(nalgebra::Vector2::zeros(), |a, p| a + p.coords)
        / m as f64;
    let scale = match encoding {
        Encoding::Paper => 1.0,
        Encoding::Scaled | Encoding::Canonical => {
            let r2 = q
                .iter()
                .map(|p| (p.coords - centroid).norm_squared())
                .sum::<f64>()
                / m as f64;
            if r2 > 0.0 { 1.0 / r2.sqrt() } else { 1.0 }
        }
    };
    let mut out = DMatrix::zeros(m, width);
    let mut pairs: Vec<(f64, f64)> = Vec::with_capacity(n_ids - 1);
    for i in 0..m {
        pairs.clear();
        // Rotation taking the direction to the centroid onto +x.
        let (cos, sin) = match encoding {
            Encoding::Canonical => {
                let d = centroid - q[i].coords;
                let len = d.norm();
                if len > 0.0 {
                    (d.x / len, d.y / len)
                } else {
                    (1.0, 0.0)
                }
            }
            _ => (1.0, 0.0),
        };
        for j in 0..m {
            if j != i {
                let (dx, dy) = ((q[j].x - q[i].x) * scale, (q[j].y - q[i].y) * scale);
                pairs.push((cos * dx + sin * dy, -sin * dx + cos * dy));
            }
        }
        let known = pairs.len();
        if known < n_ids - 1 {
            let mean = pairs.iter().map(|(x, y)| x + y).sum::<f64>() / (2 * known) as f64;
            pairs.resize(n_ids - 1, (mean, mean));
        }
        if encoding == Encoding::Canonical {
            // In the row's own frame the others lie towards +x; their angle
            // orders them around the layout, stable under small noise
            // (sorting by dx swaps marks at similar dx on either side).
            pairs.sort_by(|a, b| a.1.atan2(a.0).total_cmp(&b.1.atan2(b.0)));
        } else {
            pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        }
        for (k, (dx, dy)) in pairs.iter().enumerate() {
            out[(i, 2 * k)] = *dx;
            out[(i, 2 * k + 1)] = *dy;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_sorted_offsets_with_row_mean_fill() {
        let q = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 2.0),
            Point2::new(-1.0, 0.5),
        ];
        let r = rows(&q, 4, Encoding::Paper);
        assert_eq!(r.shape(), (3, 6));
        // Row 0: offsets (1, 2) and (-1, 0.5); mean of known values 0.625.
        let row0: Vec<f64> = r.row(0).iter().copied().collect();
        assert_eq!(row0, vec![-1.0, 0.5, 0.625, 0.625, 1.0, 2.0]);
        // Row 1: offsets (-1, -2), (-2, -1.5); mean -1.625 sorts first.
        let row1: Vec<f64> = r.row(1).iter().copied().collect();
        assert_eq!(row1, vec![-2.0, -1.5, -1.625, -1.625, -1.0, -2.0]);
    }

    #[test]
    fn scaled_rows_do_not_depend_on_distance() {
        let q: Vec<Point2<f64>> = [(0.0, 0.0), (1.0, 2.0), (-1.0, 0.5), (0.3, -0.7)]
            .iter()
            .map(|&(x, y)| Point2::new(x, y))
            .collect();
        let far: Vec<Point2<f64>> = q.iter().map(|p| Point2::from(p.coords * 0.25)).collect();
        let a = rows(&q, 5, Encoding::Scaled);
        let b = rows(&far, 5, Encoding::Scaled);
        assert!((a - b).abs().max() < 1e-12);
    }

    #[test]
    fn bad_point_sets_are_refused() {
        let p = |x, y| Point2::new(x, y);
        assert!(check_points(&[p(1.0, 1.0)], 5).is_err());
        assert!(check_points(&[p(1.0, 1.0), p(f64::NAN, 2.0)], 5).is_err());
        assert!(check_points(&[p(1.0, 1.0), p(1.0, 1.0)], 5).is_err());
        assert!(check_points(&[p(1.0, 1.0), p(2.0, 1.0), p(3.0, 1.0)], 2).is_err());
        assert!(check_points(&[p(1.0, 1.0), p(2.0, 1.0)], 5).is_ok());
    }
}
