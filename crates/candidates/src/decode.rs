//! Reading image files into [`GrayImage`] (the OpenCV I/O adapter).
//!
//! Accepts what the data contract names: 8- and 16-bit greyscale, RGB and
//! RGBA PNG, JPEG and TIFF. 16-bit images are scaled to 8 bits (value / 257,
//! so 65535 maps to 255); colour is converted with OpenCV's luma weights.

use std::path::Path;

use itertag_core::{GrayImage, GrayView};
use opencv::boxed_ref::BoxedRef;
use opencv::core::{CV_8U, CV_8UC1, CV_16U, Mat, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

use crate::error::{CandidateError, Result};

/// Decodes an image file to 8-bit greyscale.
pub fn read_image(path: &Path) -> Result<GrayImage> {
    let bytes = std::fs::read(path).map_err(|source| CandidateError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    decode_image(&bytes, path)
}

/// Decodes image bytes to 8-bit greyscale; `path` names them in errors.
pub fn decode_image(bytes: &[u8], path: &Path) -> Result<GrayImage> {
    let not_image = |reason: &str| CandidateError::NotAnImage {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    };
    if bytes.is_empty() {
        return Err(not_image("empty file"));
    }
    let buf = Vector::<u8>::from_slice(bytes);
    let mat = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_UNCHANGED)
        .map_err(|e| not_image(&e.message))?;
    if mat.empty() || mat.rows() <= 0 || mat.cols() <= 0 {
        return Err(not_image("unknown format or truncated data"));
    }
    decode_mat(mat, path).and_then(|m| mat_to_gray(&m))
}

/// A decoded `Mat` (1, 3 or 4 channels, 8 or 16 bits) as one 8-bit
/// channel; `path` names it in errors.
pub(crate) fn decode_mat(mat: Mat, path: &Path) -> Result<Mat> {
    let not_image = |reason: &str| CandidateError::NotAnImage {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    };
    let grey = match mat.channels() {
        1 => mat,
        3 => convert(&mat, imgproc::COLOR_BGR2GRAY)?,
        4 => convert(&mat, imgproc::COLOR_BGRA2GRAY)?,
        n => return Err(not_image(&format!("{n} channels"))),
    };
    match grey.depth() {
        CV_8U => Ok(grey),
        CV_16U => {
            let mut out = Mat::default();
            grey.convert_to(&mut out, CV_8U, 1.0 / 257.0, 0.0)?;
            Ok(out)
        }
        d => Err(not_image(&format!(
            "unsupported pixel depth (OpenCV type {d})"
        ))),
    }
}

fn convert(mat: &Mat, code: i32) -> Result<Mat> {
    let mut out = Mat::default();
    imgproc::cvt_color_def(mat, &mut out, code)?;
    Ok(out)
}

/// Copies a single-channel 8-bit `Mat` into a [`GrayImage`].
pub(crate) fn mat_to_gray(mat: &Mat) -> Result<GrayImage> {
    let (w, h) = (mat.cols() as usize, mat.rows() as usize);
    let mut pixels = Vec::with_capacity(w * h);
    for y in 0..h as i32 {
        pixels.extend_from_slice(mat.at_row::<u8>(y)?);
    }
    Ok(GrayImage::new(w, h, pixels).expect("size matches by construction"))
}

/// Wraps a [`GrayView`] as a read-only `Mat` without copying (OpenCV's
/// `Mat` takes a row step, so strided buffers are read in place).
pub(crate) fn gray_to_mat<'a>(image: GrayView<'a>) -> Result<BoxedRef<'a, Mat>> {
    let (rows, cols) = (to_i32(image.height())?, to_i32(image.width())?);
    if image.is_contiguous() {
        let data = &image.data()[..image.width() * image.height()];
        return Ok(Mat::new_rows_cols_with_data(rows, cols, data)?);
    }
    // SAFETY: `GrayView::new` guarantees `data` holds
    // `(height - 1) * stride + width` bytes, exactly what OpenCV reads for
    // a `rows x cols` 8-bit matrix with this step. The `Mat` is returned
    // as a `BoxedRef` tied to the view's lifetime, which gives only shared
    // (read-only) access, so the borrowed bytes are never written and
    // outlive the header.
    #[allow(unsafe_code)]
    let mat = unsafe {
        Mat::new_rows_cols_with_data_unsafe(
            rows,
            cols,
            CV_8UC1,
            image.data().as_ptr().cast::<std::ffi::c_void>().cast_mut(),
            image.stride(),
        )
    }?;
    Ok(BoxedRef::from(mat))
}

fn to_i32(n: usize) -> Result<i32> {
    i32::try_from(n).map_err(|_| CandidateError::TooLarge(n))
}

/// Encodes an image as an 8-bit greyscale PNG.
pub fn encode_png(image: &GrayImage) -> Result<Vec<u8>> {
    let mat = gray_to_mat(image.view())?;
    let mut buf = Vector::<u8>::new();
    imgcodecs::imencode_def(".png", &mat, &mut buf)?;
    Ok(buf.to_vec())
}
