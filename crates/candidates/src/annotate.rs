//! Annotated images: candidates drawn over the grey image, in colour.

use std::path::Path;

use itertag_core::{GrayImage, ScoredCandidate};
use opencv::core::{Point, Scalar, Vector};
use opencv::{imgcodecs, imgproc};

use crate::decode::gray_to_mat;
use crate::error::Result;

/// Writes `image` with every candidate circled (green: kept by the filter,
/// red: rejected, yellow: unscored) to a PNG file, atomically.
pub fn write_annotated(
    path: &Path,
    image: &GrayImage,
    candidates: &[ScoredCandidate],
    scored: bool,
) -> Result<()> {
    let grey = gray_to_mat(image.view())?;
    let mut colour = opencv::core::Mat::default();
    imgproc::cvt_color_def(&grey, &mut colour, imgproc::COLOR_GRAY2BGR)?;
    for s in candidates {
        let c = &s.candidate;
        let r = ((c.area_px as f64 / std::f64::consts::PI).sqrt() + 3.0).round() as i32;
        let colour_of = if !scored {
            Scalar::new(0.0, 220.0, 255.0, 0.0)
        } else if s.kept {
            Scalar::new(0.0, 255.0, 0.0, 0.0)
        } else {
            Scalar::new(0.0, 0.0, 255.0, 0.0)
        };
        let centre = Point::new(c.centre_px.x.round() as i32, c.centre_px.y.round() as i32);
        imgproc::circle(&mut colour, centre, r, colour_of, 1, imgproc::LINE_AA, 0)?;
    }
    let mut buf = Vector::<u8>::new();
    imgcodecs::imencode_def(".png", &colour, &mut buf)?;
    itertag_core::io::write_atomic(path, buf.as_slice())?;
    Ok(())
}
