//! `itertag-candidates`: the first stage. Finds regions that may be marks.
//!
//! Input: an 8-bit [`GrayImage`](itertag_core::GrayImage) (or a strided [`GrayView`]) and the constellation config. Output: a
//! list of [`Candidate`]s, each with a sub-pixel centre and the features the
//! filter needs. Method (paper section III-A): OpenCV MSER, one polarity
//! only (the config's appearance), area limits derived from the expected
//! mark size ([`ExpectedMarkSize`]); of each set of overlapping regions only
//! the smallest is kept. Before MSER the image is smoothed just enough to
//! bring its estimated noise below the MSER delta
//! ([`CandidateDetector::smoothing_sigma_px`]), so a noisier camera needs
//! no retuning. A region of the wrong polarity against its
//! surrounding ring is dropped. MSER runs on overlapping horizontal bands
//! ([`CandidateParams::mser_bands`]) that
//! [`CandidateDetector::detect_threads`] can run on several cores; the
//! candidates do not depend on the thread count.
//!
//! Also here: reading image files ([`read_image`]), because it is OpenCV I/O.
//! Not here: deciding which candidates are marks (the `filtering` crate).

mod annotate;
mod decode;
mod error;
mod features;
mod mser;
pub mod params;

pub use annotate::write_annotated;
pub use decode::{decode_image, encode_png, read_image};
pub use error::{CandidateError, Result};
pub use itertag_core::Candidate;
pub use mser::bare_default_mser;
pub use params::{CandidateParams, ExpectedMarkSize};

use itertag_core::{Constellation, GrayView};

/// The candidate stage, configured for one constellation.
#[derive(Debug, Clone)]
pub struct CandidateDetector {
    params: CandidateParams,
    expected: ExpectedMarkSize,
    area_limits_px: (i32, i32),
}

impl CandidateDetector {
    /// Derives the detector's limits from the config.
    pub fn new(constellation: &Constellation, params: CandidateParams) -> Self {
        let expected = ExpectedMarkSize::from_constellation(constellation);
        CandidateDetector {
            area_limits_px: expected.area_limits_px(&params),
            params,
            expected,
        }
    }

    /// The expected mark sizes.
    pub fn expected(&self) -> &ExpectedMarkSize {
        &self.expected
    }

    /// The MSER area limits in use, pixels.
    pub fn area_limits_px(&self) -> (i32, i32) {
        self.area_limits_px
    }

    /// Rows by which neighbouring MSER bands overlap: twice the nearest
    /// mark's diameter with its halo, so a mark region and the larger
    /// regions MSER compares it with are seen whole by the band owning it
    /// (measured on 200 rendered images per use case: the candidates are
    /// those of one-band MSER in every knuckle image; in 12 pipe-flange
    /// images 12 of 8488 candidates differ).
    pub fn band_overlap_px(&self) -> usize {
        (2.0 * (self.expected.max_diameter_px + 8.0))
            .ceil()
            .max(16.0) as usize
    }

    /// The settings in use.
    pub fn params(&self) -> &CandidateParams {
        &self.params
    }

    /// The pre-smoothing this image gets: enough to bring its estimated
    /// noise to `noise_to_delta * mser_delta`, at most
    /// `max_smoothing_fraction` of the far face-on mark diameter.
    pub fn smoothing_sigma_px<'a>(&self, image: impl Into<GrayView<'a>>) -> f64 {
        let image = image.into();
        let target = self.params.noise_to_delta * f64::from(self.params.mser_delta);
        let cap = self.params.max_smoothing_fraction * self.expected.far_diameter_px;
        params::smoothing_for(params::estimate_noise(image), target).min(cap)
    }

    /// Finds the candidates of an image (empty when there are none).
    ///
    /// Takes an owned image (`&GrayImage`) or a strided view of a buffer
    /// the caller holds ([`GrayView`]), read in place.
    /// Runs on the calling thread only; [`detect_threads`](Self::detect_threads)
    /// spreads one frame's MSER bands over several (same result).
    pub fn detect<'a>(&self, image: impl Into<GrayView<'a>>) -> Result<Vec<Candidate>> {
        self.detect_threads(image, 1)
    }

    /// [`detect`](Self::detect) with up to `threads` threads for the MSER
    /// bands of this one frame (0: all cores). The candidates are the same
    /// for any `threads`; use 1 when frames already run in parallel.
    pub fn detect_threads<'a>(
        &self,
        image: impl Into<GrayView<'a>>,
        threads: usize,
    ) -> Result<Vec<Candidate>> {
        let image = image.into();
        if image.width() < 3 || image.height() < 3 {
            return Ok(Vec::new());
        }
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
        };
        let mut regions = mser::regions(
            image,
            self.expected.appearance,
            &self.params,
            self.area_limits_px,
            self.smoothing_sigma_px(image),
            self.band_overlap_px(),
            threads,
        )?;
        // Smallest of each overlapping set: visit regions by increasing
        // area, keep one only if none of its pixels is already taken.
        // Regions of one pass are nested or disjoint, so equal areas never
        // overlap unless equal; the first pixel fixes the order of ties.
        regions.sort_by_key(|r| (r.len(), r.first().map(|&(x, y)| (y, x))));
        let mut taken = vec![false; image.width() * image.height()];
        let mut out = Vec::new();
        for region in &regions {
            let idx = |&(x, y): &(i32, i32)| y as usize * image.width() + x as usize;
            if region.iter().any(|p| taken[idx(p)]) {
                continue;
            }
            for p in region {
                taken[idx(p)] = true;
            }
            if let Some(c) = features::describe(
                image,
                region,
                self.expected.appearance,
                self.expected.typical_area_px(),
            ) {
                out.push(c);
            }
        }
        Ok(out)
    }
}
