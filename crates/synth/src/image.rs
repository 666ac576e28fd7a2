//! A float image buffer and the few whole-image operations the renderer needs.

/// A single-channel `f32` image, row-major.
#[derive(Debug, Clone)]
pub(crate) struct FloatImage {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) data: Vec<f32>,
}

impl FloatImage {
    pub(crate) fn new(width: usize, height: usize, value: f32) -> Self {
        FloatImage {
            width,
            height,
            data: vec![value; width * height],
        }
    }

    /// Separable Gaussian blur with standard deviation `sigma` pixels
    /// (borders replicated). A no-op for `sigma < 0.05`.
    pub(crate) fn gaussian_blur(&mut self, sigma: f32) {
        if sigma < 0.05 {
            return;
        }
        let radius = (3.0 * sigma).ceil() as isize;
        let kernel: Vec<f32> = (-radius..=radius)
            .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
            .collect();
        let norm: f32 = kernel.iter().sum();
        let kernel: Vec<f32> = kernel.iter().map(|k| k / norm).collect();
        let (w, h) = (self.width as isize, self.height as isize);
        let mut tmp = vec![0.0f32; self.data.len()];
        let r = radius as usize;
        let mut padded = vec![0.0f32; self.width + 2 * r];
        for y in 0..h as usize {
            let row = &self.data[y * self.width..(y + 1) * self.width];
            padded[r..r + self.width].copy_from_slice(row);
            let (first, last) = (row[0], row[self.width - 1]);
            padded[..r].fill(first);
            padded[r + self.width..].fill(last);
            let out = &mut tmp[y * self.width..(y + 1) * self.width];
            for (x, o) in out.iter_mut().enumerate() {
                let window = &padded[x..x + kernel.len()];
                *o = window.iter().zip(&kernel).map(|(a, b)| a * b).sum();
            }
        }
        for y in 0..h {
            let out = &mut self.data[(y * w) as usize..((y + 1) * w) as usize];
            out.fill(0.0);
            for (k, &kv) in kernel.iter().enumerate() {
                let yy = (y + k as isize - radius).clamp(0, h - 1);
                let src = &tmp[(yy * w) as usize..((yy + 1) * w) as usize];
                for (o, &s) in out.iter_mut().zip(src) {
                    *o += kv * s;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_preserves_mean_and_spreads_an_impulse() {
        let mut img = FloatImage::new(41, 41, 0.0);
        img.data[20 * 41 + 20] = 1.0;
        img.gaussian_blur(2.0);
        let sum: f32 = img.data.iter().sum();
        assert!((sum - 1.0).abs() < 1e-4);
        let centre = img.data[20 * 41 + 20];
        let expected = 1.0 / (2.0 * std::f32::consts::PI * 4.0);
        assert!((centre - expected).abs() < 2e-3, "{centre} vs {expected}");
    }
}
