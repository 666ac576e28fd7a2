//! Reading image files into [`GrayImage`] (the OpenCV I/O adapter).
//!
//! Accepts what the data contract names: 8- and 16-bit greyscale, RGB and
//! RGBA PNG, JPEG and TIFF. 16-bit images are scaled to 8 bits (value / 257,
//! so 65535 maps to 255); colour is converted with OpenCV's luma weights.
//!
//! Before OpenCV sees a file, its header is read here (the `header`
//! module): an image of more than [`header::MAX_IMAGE_PIXELS`] pixels is
//! refused without decoding, and a PNG or JPEG that is cut short or
//! corrupt is refused with the reason, instead of libpng's or libjpeg's
//! lines on standard error. OpenCV's own error texts (assertions) are
//! translated into what they mean for the file.

pub(crate) mod header;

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
        source: explain_missing(path, source),
    })?;
    decode_image(&bytes, path)
}

/// A missing file's error, saying so when the path is a symbolic link to
/// nothing (the OS only says "No such file or directory").
pub(crate) fn explain_missing(path: &Path, error: std::io::Error) -> std::io::Error {
    if error.kind() != std::io::ErrorKind::NotFound {
        return error;
    }
    match std::fs::read_link(path) {
        Ok(target) => std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!(
                "it is a symbolic link to {}, which does not exist (a dangling link)",
                target.display()
            ),
        ),
        Err(_) => error,
    }
}

/// Silences OpenCV's own log, once, unless the environment sets
/// `OPENCV_LOG_LEVEL`: its warnings (GStreamer's, the codecs') went to
/// standard error before the real error, which comes back here as a value
/// naming the file.
pub(crate) fn quiet_opencv_log() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("OPENCV_LOG_LEVEL").is_none() {
            // Failing to change the log level changes nothing else.
            let _ = opencv::core::set_log_level(opencv::core::LogLevel::LOG_LEVEL_SILENT);
        }
    });
}

/// Decodes image bytes to 8-bit greyscale; `path` names them in errors.
/// The header is checked first: an image of more than 2^28 pixels
/// (16384 x 16384) is refused before decoding, and so is a PNG or JPEG
/// that is cut short or corrupt.
pub fn decode_image(bytes: &[u8], path: &Path) -> Result<GrayImage> {
    let not_image = |reason: &str| CandidateError::NotAnImage {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    };
    if bytes.is_empty() {
        return Err(not_image("empty file"));
    }
    quiet_opencv_log();
    let checked = header::check(bytes).map_err(|reason| not_image(&reason))?;
    if let Some((width, height)) = checked.size {
        if width.saturating_mul(height) > header::MAX_IMAGE_PIXELS {
            return Err(too_many_pixels(path, checked.format, width, height));
        }
    }
    let buf = Vector::<u8>::from_slice(&checked.bytes);
    let mat = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_UNCHANGED)
        .map_err(|e| not_image(&opencv_reason(&e, checked.format)))?;
    if mat.empty() || mat.rows() <= 0 || mat.cols() <= 0 {
        return Err(not_image(&match checked.format {
            Some(f) => format!("OpenCV cannot decode this {}: corrupt data", f.name()),
            None => "unknown format".to_string(),
        }));
    }
    decode_mat(mat, path).and_then(|m| mat_to_gray(&m))
}

/// The error of an image whose header gives more than
/// [`header::MAX_IMAGE_PIXELS`] pixels.
fn too_many_pixels(
    path: &Path,
    format: Option<header::Format>,
    width: u64,
    height: u64,
) -> CandidateError {
    let side = (header::MAX_IMAGE_PIXELS as f64).sqrt() as u64;
    CandidateError::Read {
        path: path.to_path_buf(),
        source: std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "its {} header gives {width}x{height} pixels ({:.0} megapixels), more than itertag decodes (at most {} pixels, e.g. {side}x{side}); refused before decoding",
                format.map_or("image", header::Format::name),
                (width * height) as f64 / 1e6,
                header::MAX_IMAGE_PIXELS
            ),
        ),
    }
}

/// What an OpenCV decoding error means for the file, without OpenCV's
/// source locations and assertion texts.
fn opencv_reason(e: &opencv::Error, format: Option<header::Format>) -> String {
    let what = format.map_or("image", header::Format::name);
    if e.message.contains("CV_IO_MAX_IMAGE_PIXELS") {
        format!("this {what} is larger than OpenCV decodes (2^30 pixels)")
    } else if e.message.contains("Insufficient memory") || e.message.contains("Failed to allocate")
    {
        format!("not enough memory to decode this {what}")
    } else {
        format!("OpenCV cannot decode this {what}: corrupt data or a variant it does not read")
    }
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

#[cfg(test)]
mod tests {
    use super::header::tests::{chunk, png};
    use super::*;

    #[test]
    fn an_oversized_image_is_refused_from_its_header_at_once() {
        let bytes = png(30_000, 30_000, &[0x78, 0x9C, 0x03, 0x00, 0, 0, 0, 1]);
        let started = std::time::Instant::now();
        let e = decode_image(&bytes, Path::new("huge.png")).expect_err("refused");
        assert!(started.elapsed() < std::time::Duration::from_millis(500));
        let text = e.to_string();
        assert!(
            text.starts_with("huge.png: cannot read: its PNG header gives 30000x30000 pixels")
                && text.contains("at most 268435456 pixels")
                && text.contains("refused before decoding"),
            "{text}"
        );
    }

    #[test]
    fn a_cut_png_is_named_so_and_ancillary_chunks_change_no_pixel() {
        let pixels: Vec<u8> = (0..64u8).map(|v| v * 3).collect();
        let image = GrayImage::new(8, 8, pixels).expect("image");
        let encoded = encode_png(&image).expect("encode");
        let cut = &encoded[..encoded.len() - 30];
        let text = decode_image(cut, Path::new("cut.png"))
            .expect_err("cut")
            .to_string();
        assert!(
            text.starts_with("cut.png: not a readable image (truncated or corrupt PNG: "),
            "{text}"
        );
        // An iCCP profile libpng would complain about, and a text chunk.
        let mut with_extras = encoded.clone();
        let iend = with_extras.len() - 12;
        let extras: Vec<u8> = chunk(b"iCCP", b"bad\0\0garbage")
            .into_iter()
            .chain(chunk(b"tEXt", b"Comment\0x"))
            .collect();
        with_extras.splice(iend..iend, extras);
        let back = decode_image(&with_extras, Path::new("x.png")).expect("decodes");
        assert_eq!(back, image);
    }

    #[test]
    fn a_cut_jpeg_is_refused_and_a_whole_one_read() {
        let pixels: Vec<u8> = (0..64 * 48).map(|i| (i % 251) as u8).collect();
        let image = GrayImage::new(64, 48, pixels).expect("image");
        let mat = gray_to_mat(image.view()).expect("mat");
        let mut buf = Vector::<u8>::new();
        imgcodecs::imencode_def(".jpg", &mat, &mut buf).expect("encode");
        let jpeg = buf.to_vec();
        let back = decode_image(&jpeg, Path::new("x.jpg")).expect("whole");
        assert_eq!((back.width(), back.height()), (64, 48));
        let text = decode_image(&jpeg[..jpeg.len() - 100], Path::new("cut.jpg"))
            .expect_err("cut")
            .to_string();
        assert!(
            text.contains(
                "cut.jpg: not a readable image (truncated or corrupt JPEG: no end-of-image marker"
            ),
            "{text}"
        );
    }

    #[test]
    fn a_dangling_link_is_named_as_one() {
        let tmp = tempfile::tempdir().expect("tmp");
        let link = tmp.path().join("a.png");
        std::os::unix::fs::symlink(tmp.path().join("gone.png"), &link).expect("link");
        let text = read_image(&link).expect_err("dangling").to_string();
        assert!(
            text.contains("cannot read: it is a symbolic link to")
                && text.contains("gone.png, which does not exist"),
            "{text}"
        );
    }
}
