//! The OpenCV adapter: encoding 8-bit greyscale images as PNG.

use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;

/// Encodes a `width x height` 8-bit greyscale buffer as PNG bytes.
pub(crate) fn encode_png(pixels: &[u8], width: usize, height: usize) -> opencv::Result<Vec<u8>> {
    let mat = Mat::new_rows_cols_with_data(height as i32, width as i32, pixels)?;
    let mut out = Vector::<u8>::new();
    imgcodecs::imencode_def(".png", &mat, &mut out)?;
    Ok(out.to_vec())
}
