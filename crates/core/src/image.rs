//! The plain 8-bit greyscale image every stage takes.

/// An 8-bit greyscale image, row-major, `pixels.len() == width * height`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GrayImage {
    width: usize,
    height: usize,
    pixels: Vec<u8>,
}

impl GrayImage {
    /// Wraps pixels; `None` when the length does not match the size.
    pub fn new(width: usize, height: usize, pixels: Vec<u8>) -> Option<Self> {
        (pixels.len() == width.checked_mul(height)?).then_some(GrayImage {
            width,
            height,
            pixels,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row-major pixels.
    pub fn pixels(&self) -> &[u8] {
        &self.pixels
    }

    /// The pixel at `(x, y)`; `None` outside the image.
    pub fn get(&self, x: i64, y: i64) -> Option<u8> {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            None
        } else {
            Some(self.pixels[y as usize * self.width + x as usize])
        }
    }
}

impl GrayImage {
    /// A borrowed view of the whole image.
    pub fn view(&self) -> GrayView<'_> {
        GrayView {
            width: self.width,
            height: self.height,
            stride: self.width,
            data: &self.pixels,
        }
    }
}

impl<'a> From<&'a GrayImage> for GrayView<'a> {
    fn from(image: &'a GrayImage) -> Self {
        image.view()
    }
}

/// A borrowed 8-bit greyscale image with a row stride: what a caller
/// already holds in memory (a camera buffer, a `cv::Mat` region), read in
/// place. Row `y` starts at `data[y * stride]`; only the first `width`
/// bytes of a row belong to the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GrayView<'a> {
    width: usize,
    height: usize,
    stride: usize,
    data: &'a [u8],
}

impl<'a> GrayView<'a> {
    /// Wraps a buffer; `None` unless `width, height >= 1`,
    /// `stride >= width` and `data` holds at least
    /// `(height - 1) * stride + width` bytes (the last row need not be
    /// padded).
    pub fn new(width: usize, height: usize, stride: usize, data: &'a [u8]) -> Option<Self> {
        if width == 0 || height == 0 || stride < width {
            return None;
        }
        let needed = (height - 1).checked_mul(stride)?.checked_add(width)?;
        (data.len() >= needed).then_some(GrayView {
            width,
            height,
            stride,
            data,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Bytes from one row's start to the next.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// The underlying buffer (rows `stride` bytes apart).
    pub fn data(&self) -> &'a [u8] {
        self.data
    }

    /// Row `y` (`width` bytes); `y` must be below the height.
    pub fn row(&self, y: usize) -> &'a [u8] {
        let start = y * self.stride;
        &self.data[start..start + self.width]
    }

    /// Every row, top to bottom.
    pub fn rows(&self) -> impl Iterator<Item = &'a [u8]> + '_ {
        (0..self.height).map(|y| self.row(y))
    }

    /// The pixel at `(x, y)`; `None` outside the image.
    pub fn get(&self, x: i64, y: i64) -> Option<u8> {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            None
        } else {
            Some(self.data[y as usize * self.stride + x as usize])
        }
    }

    /// Whether the rows are contiguous (`stride == width`).
    pub fn is_contiguous(&self) -> bool {
        self.stride == self.width
    }

    /// Copies the pixels into an owned image.
    pub fn to_image(&self) -> GrayImage {
        let mut pixels = Vec::with_capacity(self.width * self.height);
        for row in self.rows() {
            pixels.extend_from_slice(row);
        }
        GrayImage {
            width: self.width,
            height: self.height,
            pixels,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strided_view_reads_only_the_image() {
        // 3x2 image in rows of 5 bytes, last row unpadded.
        let data = [1, 2, 3, 99, 99, 4, 5, 6];
        let v = GrayView::new(3, 2, 5, &data).expect("valid view");
        assert_eq!(v.row(1), &[4, 5, 6]);
        assert_eq!(v.get(2, 1), Some(6));
        assert_eq!(v.get(3, 0), None);
        assert_eq!(v.to_image().pixels(), &[1, 2, 3, 4, 5, 6]);
        assert!(GrayView::new(3, 2, 5, &data[..7]).is_none());
        assert!(GrayView::new(3, 2, 2, &data).is_none());
        assert!(GrayView::new(0, 2, 5, &data).is_none());
    }
}
