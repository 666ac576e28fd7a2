//! The OpenCV MSER adapter: regions of one polarity as plain pixel lists.

use itertag_core::{Appearance, GrayImage, GrayView};
use opencv::core::{Mat, Point, Rect, Size, Vector};
use opencv::features2d::MSER;
use opencv::imgproc;
use opencv::prelude::*;

use crate::decode::gray_to_mat;
use crate::error::Result;
use crate::params::CandidateParams;

/// One MSER region: its pixels `(x, y)`.
pub(crate) type Region = Vec<(i32, i32)>;

/// Runs MSER for regions of the given polarity only. OpenCV's second pass
/// finds regions brighter than their surroundings; for dark marks we run
/// it on the inverted image. Running one pass halves the cost.
pub(crate) fn regions(
    image: GrayView<'_>,
    appearance: Appearance,
    params: &CandidateParams,
    area_limits: (i32, i32),
    smoothing_sigma_px: f64,
) -> Result<Vec<Region>> {
    let inverted;
    let source = match appearance {
        Appearance::Bright => image,
        Appearance::Dark => {
            let pixels = image.rows().flatten().map(|&p| 255 - p).collect();
            inverted = GrayImage::new(image.width(), image.height(), pixels)
                .expect("same size as the original");
            inverted.view()
        }
    };
    let mat = gray_to_mat(source)?;
    let mut mser = MSER::create(
        params.mser_delta,
        area_limits.0,
        area_limits.1,
        params.mser_max_variation,
        params.mser_min_diversity,
        200,
        1.01,
        0.003,
        5,
    )?;
    mser.set_pass2_only(true)?;
    let mut msers = Vector::<Vector<Point>>::new();
    let mut boxes = Vector::<Rect>::new();
    if smoothing_sigma_px > 0.05 {
        let mut smoothed = Mat::default();
        imgproc::gaussian_blur(
            &mat,
            &mut smoothed,
            Size::new(0, 0),
            smoothing_sigma_px,
            smoothing_sigma_px,
            opencv::core::BORDER_REPLICATE,
        )?;
        mser.detect_regions(&smoothed, &mut msers, &mut boxes)?;
    } else {
        mser.detect_regions(&mat, &mut msers, &mut boxes)?;
    }
    Ok(msers
        .iter()
        .map(|r| r.iter().map(|p| (p.x, p.y)).collect())
        .collect())
}

/// Bare default MSER (both passes, OpenCV's default parameters), for benchmarks.
pub fn bare_default_mser(image: &GrayImage) -> Result<usize> {
    let mat = gray_to_mat(image.view())?;
    let mut mser = MSER::create_def()?;
    let mut msers = Vector::<Vector<Point>>::new();
    let mut boxes = Vector::<Rect>::new();
    mser.detect_regions(&mat, &mut msers, &mut boxes)?;
    Ok(msers.len())
}
