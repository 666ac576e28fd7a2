//! The OpenCV adapter: JPEG coding, resampling and image-file encoding.
//! Nothing of OpenCV leaves this module.

use itertag_core::GrayImage;
use opencv::core::{Mat, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

use crate::error::{ChainError, Result};

fn cv(action: &'static str) -> impl FnOnce(opencv::Error) -> ChainError {
    move |source| ChainError::OpenCv { action, source }
}

fn too_large(width: usize, height: usize) -> ChainError {
    ChainError::Image {
        width,
        height,
        problem: "expected at most 2^31 - 1 pixels a side".into(),
    }
}

/// A `Mat` over `pixels` (copied, so that no borrow outlives the call).
fn to_mat(pixels: &[u8], width: usize, height: usize) -> Result<Mat> {
    let (w, h) = (
        i32::try_from(width).map_err(|_| too_large(width, height))?,
        i32::try_from(height).map_err(|_| too_large(width, height))?,
    );
    let view = Mat::new_rows_cols_with_data(h, w, pixels).map_err(cv("wrapping an image"))?;
    view.try_clone().map_err(cv("copying an image"))
}

/// The bytes of a single-channel 8-bit `Mat` of `width x height`.
fn from_mat(mat: &Mat, width: usize, height: usize, action: &'static str) -> Result<Vec<u8>> {
    let size = mat.size().map_err(cv(action))?;
    if mat.channels() != 1 || size.width as usize != width || size.height as usize != height {
        return Err(ChainError::Image {
            width,
            height,
            problem: format!(
                "{action} gave {}x{} pixels of {} channels",
                size.width,
                size.height,
                mat.channels()
            ),
        });
    }
    let continuous = if mat.is_continuous() {
        mat.clone()
    } else {
        mat.try_clone().map_err(cv(action))?
    };
    Ok(continuous.data_bytes().map_err(cv(action))?.to_vec())
}

/// The frame encoded by OpenCV's JPEG encoder at `quality` and decoded
/// again as greyscale.
pub(crate) fn jpeg(pixels: &[u8], width: usize, height: usize, quality: u8) -> Result<Vec<u8>> {
    let mat = to_mat(pixels, width, height)?;
    let mut bytes = Vector::<u8>::new();
    let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, i32::from(quality)]);
    imgcodecs::imencode(".jpg", &mat, &mut bytes, &params).map_err(cv("JPEG encoding"))?;
    let decoded =
        imgcodecs::imdecode(&bytes, imgcodecs::IMREAD_GRAYSCALE).map_err(cv("JPEG decoding"))?;
    from_mat(&decoded, width, height, "JPEG decoding")
}

/// The frame resampled down by `factor` (area average) and back up to its
/// size (bilinear).
pub(crate) fn downscale(
    pixels: &[u8],
    width: usize,
    height: usize,
    factor: f64,
) -> Result<Vec<u8>> {
    let mat = to_mat(pixels, width, height)?;
    let small = Size::new(
        ((width as f64 / factor).round() as i32).max(1),
        ((height as f64 / factor).round() as i32).max(1),
    );
    let mut low = Mat::default();
    imgproc::resize(&mat, &mut low, small, 0.0, 0.0, imgproc::INTER_AREA)
        .map_err(cv("resampling down"))?;
    let mut back = Mat::default();
    imgproc::resize(
        &low,
        &mut back,
        Size::new(width as i32, height as i32),
        0.0,
        0.0,
        imgproc::INTER_LINEAR,
    )
    .map_err(cv("resampling back up"))?;
    from_mat(&back, width, height, "resampling back up")
}

/// `image` encoded as an image file of the format its `extension` names
/// (`png`, `jpg`/`jpeg` at OpenCV's default quality 95, `tif`/`tiff`), for
/// writing a degraded copy under its original name.
pub fn encode_image(image: &GrayImage, extension: &str) -> Result<Vec<u8>> {
    let ext = match extension.to_ascii_lowercase().as_str() {
        "png" => ".png",
        "jpg" | "jpeg" => ".jpg",
        "tif" | "tiff" => ".tif",
        other => {
            return Err(ChainError::Image {
                width: image.width(),
                height: image.height(),
                problem: format!(
                    "cannot write a `.{other}` file; expected a name ending in .png, .jpg, .jpeg, .tif or .tiff"
                ),
            });
        }
    };
    let mat = to_mat(image.pixels(), image.width(), image.height())?;
    let mut bytes = Vector::<u8>::new();
    imgcodecs::imencode_def(ext, &mat, &mut bytes).map_err(cv("image encoding"))?;
    Ok(bytes.to_vec())
}
