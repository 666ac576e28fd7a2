//! `itertag-candidates`: the first stage. Finds regions that may be marks.
//!
//! Input: an 8-bit [`GrayImage`](itertag_core::GrayImage) (or a strided [`GrayView`]) and the constellation config. Output: a
//! list of [`Candidate`]s, each with a sub-pixel centre and the features the
//! filter needs. Method (paper section III-A): OpenCV MSER, one polarity
//! only (the config's appearance), area limits derived from the expected
//! mark size ([`ExpectedMarkSize`]); of each set of overlapping (nested)
//! regions one is kept: by default the one standing out most from its
//! surrounding ring ([`NestChoice::HighestContrast`]: the mark's whole disc,
//! where the paper's smallest region is often a speck inside a dim or
//! textured mark), or the smallest as the paper does
//! ([`NestChoice::Smallest`], `CandidateParams::nest_choice`). Before MSER
//! the image is smoothed just enough to bring its estimated noise below the
//! MSER delta
//! ([`CandidateDetector::smoothing_sigma_px`]), so a noisier camera needs
//! no retuning. A region of the wrong polarity against its
//! surrounding ring is dropped. MSER runs on overlapping horizontal bands
//! ([`CandidateParams::mser_bands`]) that
//! [`CandidateDetector::detect_threads`] can run on several cores; the
//! candidates do not depend on the thread count. The centre is the
//! grey-weighted centroid, except for a mark cut by a straight edge (a
//! step, a tool's edge), centred by the ellipse through the visible arc of
//! its outline, and the cut is recorded (see the `arc` module).
//!
//! Also here: reading image files ([`read_image`]), because it is OpenCV I/O.
//! Not here: deciding which candidates are marks (the `filtering` crate).

mod annotate;
mod arc;
mod decode;
mod error;
mod features;
mod mser;
pub mod params;
mod roi;
#[cfg(test)]
mod timing;
mod valley;
mod video;

pub use annotate::write_annotated;
pub use decode::{decode_image, encode_png, read_image};
pub use error::{CandidateError, Result};
pub use itertag_core::Candidate;
pub use mser::bare_default_mser;
pub use params::{CandidateParams, ExpectedMarkSize, NestChoice};
pub use roi::Roi;
pub use video::{MAX_FAILED_FRAMES, VideoReader};

use itertag_core::{Appearance, Constellation, GrayView};

/// How many times larger than a region its nest's largest region must be
/// for the region, when smaller than a whole mark can be, to be a fleck on
/// a mark rather than the mark (see `CandidateDetector::choose`).
const FLECK_AREA_RATIO: usize = 4;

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

    /// How far beyond a window MSER sees in
    /// [`detect_in_windows`](Self::detect_in_windows): half the nearest
    /// mark's diameter and 8 px, so that a mark region in the window and
    /// the slightly larger regions MSER compares it with are seen whole
    /// (a tracker's window is centred on a predicted mark). Wider does not
    /// make a window's candidates those of the full frame (nests are
    /// formed from what the window shows; measured on the real video's
    /// tracked frames, a mark's candidate differed as often with twice
    /// this margin, or the bands' overlap), and costs time.
    pub fn window_overlap_px(&self) -> usize {
        (0.5 * self.expected.max_diameter_px + 8.0).ceil().max(8.0) as usize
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
    /// the caller holds ([`GrayView`]), read in place. Runs on the calling
    /// thread only; [`detect_threads`](Self::detect_threads) spreads one
    /// frame's MSER bands over several (same result).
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
        Ok(self.detect_until(image, threads, None)?.unwrap_or_default())
    }

    /// [`detect_threads`](Self::detect_threads) that gives up once
    /// `deadline` has passed (checked between MSER and the description of
    /// each nest of regions, the stage's costly part on busy frames):
    /// `None` then. Without a deadline, always `Some`.
    pub fn detect_until<'a>(
        &self,
        image: impl Into<GrayView<'a>>,
        threads: usize,
        deadline: Option<std::time::Instant>,
    ) -> Result<Option<Vec<Candidate>>> {
        let image = image.into();
        if image.width() < 3 || image.height() < 3 {
            return Ok(Some(Vec::new()));
        }
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
        };
        let regions = mser::regions(
            image,
            self.expected.appearance,
            &self.params,
            self.area_limits_px,
            self.smoothing_sigma_px(image),
            self.band_overlap_px(),
            threads,
        )?;
        Ok(self.candidates_of(image, regions, deadline))
    }

    /// The candidates inside `windows` only: MSER runs on each window
    /// (merged where windows overlap or touch, clipped to the image)
    /// widened by [`window_overlap_px`](Self::window_overlap_px) on every side
    /// inside the image, and keeps the regions whose bounding box centres
    /// lie in the window and that stay clear of the widened edges, as the
    /// bands of a full frame do. The smoothing is the whole frame's (its
    /// noise estimated over the whole frame, the blur reading pixels
    /// across the windows' edges), and features are computed on the whole
    /// frame (`centroid_x`/`centroid_y` normalised by its size): a mark
    /// inside a window gets the candidate a full-frame detection gives it
    /// (bar MSER's stability, which a region's surroundings beyond the
    /// widened window may change). Returns the candidates and the windows
    /// searched (disjoint), or `None` once `deadline` has passed. For
    /// tracking, where a previous frame says where the marks will be.
    pub fn detect_in_windows<'a>(
        &self,
        image: impl Into<GrayView<'a>>,
        windows: &[Roi],
        deadline: Option<std::time::Instant>,
    ) -> Result<Option<(Vec<Candidate>, Vec<Roi>)>> {
        let image = image.into();
        let searched = Roi::merged(windows, image.width(), image.height());
        if image.width() < 3 || image.height() < 3 || searched.is_empty() {
            return Ok(Some((Vec::new(), searched)));
        }
        let regions = mser::window_regions(
            image,
            self.expected.appearance,
            &self.params,
            self.area_limits_px,
            self.smoothing_sigma_px(image),
            self.window_overlap_px(),
            &searched,
        )?;
        Ok(self
            .candidates_of(image, regions, deadline)
            .map(|c| (c, searched)))
    }

    /// One candidate per nest of `regions` (see [`nests`](Self::nests)),
    /// described on `image`; `None` once `deadline` has passed.
    fn candidates_of(
        &self,
        image: GrayView<'_>,
        mut regions: Vec<mser::Region>,
        deadline: Option<std::time::Instant>,
    ) -> Option<Vec<Candidate>> {
        let over = || deadline.is_some_and(|d| std::time::Instant::now() >= d);
        let sign = match self.expected.appearance {
            Appearance::Bright => 1.0,
            Appearance::Dark => -1.0,
        };
        let nests = self.nests(image, sign, &mut regions);
        let mut out = Vec::with_capacity(nests.len());
        for nest in &nests {
            if over() {
                return None;
            }
            let chosen = self.choose(image, nest, &regions, sign);
            out.extend(features::describe(
                image,
                &regions[chosen],
                self.expected.appearance,
                self.expected.typical_area_px(),
                self.expected.mark_area_range_px(),
            ));
        }
        Some(out)
    }

    /// The region of `nest` (indices into `regions`) that is its
    /// candidate, by [`CandidateParams::nest_choice`].
    fn choose(
        &self,
        image: GrayView<'_>,
        nest: &[usize],
        regions: &[mser::Region],
        sign: f64,
    ) -> usize {
        match self.params.nest_choice {
            NestChoice::Smallest => nest[0],
            // One region (most nests): no choice to make.
            NestChoice::HighestContrast if nest.len() == 1 => nest[0],
            NestChoice::HighestContrast => {
                // A speck is never a whole mark: when the nest holds a
                // region a mark could be, a brighter speck beside it
                // (a hot pixel or speckle its halo reached) is not chosen.
                let speck_px = self.speck_px();
                let sizeable = nest.iter().any(|&ri| regions[ri].len() as f64 >= speck_px);
                // Nor is a fleck on a mark: a region smaller than a whole
                // mark can be, inside a region of its nest a whole mark
                // could be and FLECK_AREA_RATIO times its size (a
                // speckle or hot pixel on the mark's plateau, blurred by
                // the chain, stands out more from the plateau than the
                // mark from its surroundings).
                let whole_px = 2.0 * speck_px;
                let largest = nest.iter().map(|&ri| regions[ri].len()).max().unwrap_or(0);
                let fleck = |len: usize| {
                    (len as f64) < whole_px
                        && largest as f64 >= whole_px
                        && largest >= FLECK_AREA_RATIO * len
                };
                let mut best = (f64::NEG_INFINITY, nest[0]);
                for &ri in nest {
                    let len = regions[ri].len();
                    if (sizeable && (len as f64) < speck_px) || fleck(len) {
                        continue;
                    }
                    let c = features::quick_contrast(image, &regions[ri], sign);
                    if c > best.0 {
                        best = (c, ri);
                    }
                }
                best.1
            }
        }
    }

    /// Below this area (half the smallest a whole mark can show, in
    /// pixels) a region is a speck: a hot pixel, a speckle or a fleck of a
    /// textured mark's interior, never a mark.
    fn speck_px(&self) -> f64 {
        0.5 * self.expected.mark_area_range_px().0
    }

    /// Groups `regions` (sorted here by increasing area) into nests of
    /// overlapping regions: each nest's region indices, smallest first;
    /// nests in the order their first region was visited.
    fn nests(
        &self,
        image: GrayView<'_>,
        sign: f64,
        regions: &mut [mser::Region],
    ) -> Vec<Vec<usize>> {
        let (width, height) = (image.width(), image.height());
        // Overlapping sets ("nests"): regions of one pass are nested or
        // disjoint, so visiting them by increasing area, a region either
        // touches no earlier one (it starts a nest), lies over the regions
        // of one nest (it joins it) or over several. Over several, it joins
        // them into one when at most one of them holds a region of a
        // quarter of its area or of half the smallest mark area or more
        // (specks of a textured or noisy mark's interior, each a nest of
        // its own until the mark's region spans them), or when the grey
        // valley between those sizeable pieces is shallow against their
        // contrast (one mark's plateau broken up by compression blocks or
        // speckle); otherwise it spans marks (or marks on a common halo)
        // and is no candidate. The first pixel fixes the order of equal
        // areas.
        regions.sort_by_key(|r| (r.len(), r.first().map(|&(x, y)| (y, x))));
        let idx = |&(x, y): &(i32, i32)| y as usize * width + x as usize;
        let mut owner = vec![u32::MAX; width * height];
        let speck_px = self.speck_px();
        // Union-find over nest ids; `largest[root]`: its largest region.
        let mut parent: Vec<u32> = Vec::new();
        let mut largest: Vec<usize> = Vec::new();
        let mut member: Vec<(usize, u32)> = Vec::new(); // (region, nest id)
        let mut touched: Vec<u32> = Vec::new();
        // Piece sets found too deep (see `several_marks`).
        let mut deep: std::collections::HashSet<Vec<u32>> = std::collections::HashSet::new();
        for (ri, region) in regions.iter().enumerate() {
            touched.clear();
            let mut last = u32::MAX;
            for p in region {
                let o = owner[idx(p)];
                // Neighbouring pixels mostly share their owner.
                if o != u32::MAX && o != last {
                    last = o;
                    let r = root(&mut parent, o);
                    if !touched.contains(&r) {
                        touched.push(r);
                    }
                }
            }
            let id = match touched.len() {
                0 => {
                    parent.push(parent.len() as u32);
                    largest.push(0);
                    (parent.len() - 1) as u32
                }
                1 => touched[0],
                _ => {
                    let pieces = sizeable_pieces(&touched, &largest, region.len(), speck_px);
                    if pieces.len() > 1
                        && several_marks(
                            image,
                            sign,
                            region,
                            &pieces,
                            &owner,
                            &mut parent,
                            &mut deep,
                        )
                    {
                        continue;
                    }
                    let keep = touched[0];
                    for &r in &touched[1..] {
                        parent[r as usize] = keep;
                        largest[keep as usize] = largest[keep as usize].max(largest[r as usize]);
                    }
                    keep
                }
            };
            largest[id as usize] = largest[id as usize].max(region.len());
            member.push((ri, id));
            for p in region {
                owner[idx(p)] = id;
            }
        }
        // Nests in the order their first region was visited; regions in
        // visiting order (smallest first).
        let mut slot: Vec<Option<usize>> = vec![None; parent.len()];
        let mut nests: Vec<Vec<usize>> = Vec::new();
        for &(ri, id) in &member {
            let r = root(&mut parent, id) as usize;
            let k = *slot[r].get_or_insert_with(|| {
                nests.push(Vec::new());
                nests.len() - 1
            });
            nests[k].push(ri);
        }
        nests
    }
}

/// Of the nests a region of `area` pixels lies over (`touched`, by root),
/// the sizeable pieces: those whose largest region (`largest`, by nest id)
/// is a quarter of `area` or more, or at least a speck's `speck_px`.
fn sizeable_pieces(touched: &[u32], largest: &[usize], area: usize, speck_px: f64) -> Vec<u32> {
    touched
        .iter()
        .copied()
        .filter(|&r| {
            let a = largest[r as usize];
            4 * a >= area || a as f64 >= speck_px
        })
        .collect()
}

/// The root of nest `x` in the union-find `parent` (halving the path).
fn root(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let up = parent[parent[x as usize] as usize];
        parent[x as usize] = up;
        x = up;
    }
    x
}

/// Whether `region`, over several sizeable nests (`pieces`, their roots),
/// spans several marks: unless the valley between the pieces is a ripple
/// of one blob (see `valley`). `owner`: each pixel's nest id (row-major,
/// `u32::MAX` for none); `deep`: the piece sets already found too deep (a
/// larger region over the same pieces meets them at the same level: the
/// pieces connect above the smaller region's threshold, inside it), so
/// they are not flooded again.
fn several_marks(
    image: GrayView<'_>,
    sign: f64,
    region: &mser::Region,
    pieces: &[u32],
    owner: &[u32],
    parent: &mut [u32],
    deep: &mut std::collections::HashSet<Vec<u32>>,
) -> bool {
    let mut key = pieces.to_vec();
    key.sort_unstable();
    if deep.contains(&key) {
        return true;
    }
    let width = image.width();
    let piece_of: Vec<u32> = region
        .iter()
        .map(|&(x, y)| match owner[y as usize * width + x as usize] {
            u32::MAX => u32::MAX,
            o => root(parent, o),
        })
        .collect();
    let depth = valley::valley_depth(image, region, &piece_of, pieces, sign);
    if depth.is_none_or(|d| d > valley::ONE_BLOB_MAX_VALLEY_DEPTH) {
        deep.insert(key);
        return true;
    }
    false
}
