//! The OpenCV MSER adapter: regions of one polarity as plain pixel lists.

use itertag_core::{Appearance, GrayImage, GrayView};
use opencv::core::{Mat, Point, Rect, Size, Vector};
use opencv::features2d::MSER;
use opencv::imgproc;
use opencv::prelude::*;

use crate::decode::gray_to_mat;
use crate::error::Result;
use crate::params::CandidateParams;
use crate::roi::Roi;

/// One MSER region: its pixels `(x, y)`.
pub(crate) type Region = Vec<(i32, i32)>;

/// The bounding box of a region's pixels: `(x0, y0, x1, y1)`, inclusive
/// (`(i32::MAX, i32::MAX, i32::MIN, i32::MIN)` for an empty region).
pub(crate) fn bounding_box(region: &Region) -> (i32, i32, i32, i32) {
    let (mut x0, mut y0, mut x1, mut y1) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
    for &(x, y) in region {
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    (x0, y0, x1, y1)
}

/// Runs MSER for regions of the given polarity only. OpenCV's second pass
/// finds regions brighter than their surroundings; for dark marks we run
/// it on the inverted image. Running one pass halves the cost.
///
/// The (smoothed) image is cut into `params.mser_bands` horizontal bands,
/// each extended by `overlap_px` rows on its inner sides; band `k` gives
/// the regions whose bounding-box centre row lies in its own rows and that
/// do not reach an extended edge inside the image. Up to `threads` bands
/// run at once (the result does not depend on it).
pub(crate) fn regions(
    image: GrayView<'_>,
    appearance: Appearance,
    params: &CandidateParams,
    area_limits: (i32, i32),
    smoothing_sigma_px: f64,
    overlap_px: usize,
    threads: usize,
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
    let smoothed = if smoothing_sigma_px > 0.05 {
        let mut smoothed = Mat::default();
        imgproc::gaussian_blur(
            &mat,
            &mut smoothed,
            Size::new(0, 0),
            smoothing_sigma_px,
            smoothing_sigma_px,
            opencv::core::BORDER_REPLICATE,
        )?;
        Some(smoothed)
    } else {
        None
    };
    let bands = band_rows(image.height(), params.mser_bands, overlap_px);
    match &smoothed {
        Some(m) => run_bands(m, &bands, params, area_limits, threads),
        None => run_bands(&mat, &bands, params, area_limits, threads),
    }
}

/// As [`regions`], but MSER runs only on each of `owned` (disjoint
/// windows) widened by `overlap_px` on every side inside the image; a
/// window gives the regions whose bounding-box centre lies in it and that
/// do not reach a widened edge inside the image. The blur of each widened
/// window reads the pixels beyond it (OpenCV filters a sub-matrix with its
/// parent's pixels), so it equals the whole frame's blur there.
pub(crate) fn window_regions(
    image: GrayView<'_>,
    appearance: Appearance,
    params: &CandidateParams,
    area_limits: (i32, i32),
    smoothing_sigma_px: f64,
    overlap_px: usize,
    owned: &[Roi],
) -> Result<Vec<Region>> {
    let (width, height) = (image.width(), image.height());
    let inverted;
    let source = match appearance {
        Appearance::Bright => image,
        Appearance::Dark => {
            // Only what the widened windows and their blur read (3 sigma
            // of OpenCV's kernel, and a pixel) is inverted.
            let reach = overlap_px + (3.0 * smoothing_sigma_px).ceil() as usize + 2;
            let mut pixels = vec![0u8; width * height];
            for own in owned {
                let (x0, x1) = (own.x0.saturating_sub(reach), (own.x1 + reach).min(width));
                for y in own.y0.saturating_sub(reach)..(own.y1 + reach).min(height) {
                    let row = &image.row(y)[x0..x1];
                    for (d, &p) in pixels[y * width + x0..y * width + x1].iter_mut().zip(row) {
                        *d = 255 - p;
                    }
                }
            }
            inverted = GrayImage::new(width, height, pixels).expect("same size as the original");
            inverted.view()
        }
    };
    let mat = gray_to_mat(source)?;
    let mut out = Vec::new();
    for own in owned {
        let seen = Roi {
            x0: own.x0.saturating_sub(overlap_px),
            y0: own.y0.saturating_sub(overlap_px),
            x1: (own.x1 + overlap_px).min(width),
            y1: (own.y1 + overlap_px).min(height),
        };
        let rect = Rect::new(
            seen.x0 as i32,
            seen.y0 as i32,
            seen.width() as i32,
            seen.height() as i32,
        );
        let roi = Mat::roi(&mat, rect)?;
        let (points, boxes) = if smoothing_sigma_px > 0.05 {
            let mut smoothed = Mat::default();
            imgproc::gaussian_blur(
                &roi,
                &mut smoothed,
                Size::new(0, 0),
                smoothing_sigma_px,
                smoothing_sigma_px,
                opencv::core::BORDER_REPLICATE,
            )?;
            mser_regions(&smoothed, params, area_limits)?
        } else {
            mser_regions(&roi, params, area_limits)?
        };
        let (ox, oy) = (seen.x0 as i32, seen.y0 as i32);
        let m = EDGE_MARGIN_ROWS;
        for (i, b) in boxes.as_slice().iter().enumerate() {
            let (left, top) = (b.x + ox, b.y + oy);
            let (right, bottom) = (left + b.width - 1, top + b.height - 1);
            let (cx, cy) = ((left + right) / 2, (top + bottom) / 2);
            let owned = (own.x0 as i32..own.x1 as i32).contains(&cx)
                && (own.y0 as i32..own.y1 as i32).contains(&cy);
            let cut = (seen.x0 > 0 && left < ox + m)
                || (seen.y0 > 0 && top < oy + m)
                || (seen.x1 < width && right >= seen.x1 as i32 - m)
                || (seen.y1 < height && bottom >= seen.y1 as i32 - m);
            if owned && !cut {
                let r = points.get(i)?;
                out.push(r.as_slice().iter().map(|p| (p.x + ox, p.y + oy)).collect());
            }
        }
    }
    Ok(out)
}

/// OpenCV MSER (the one polarity) on `input`: the regions' points and
/// their bounding boxes (in the same order), in `input`'s coordinates.
/// Left as OpenCV's vectors: reading a region's points copies them, so
/// callers read only the regions they keep.
fn mser_regions(
    input: &impl opencv::core::ToInputArray,
    params: &CandidateParams,
    area_limits: (i32, i32),
) -> Result<(Vector<Vector<Point>>, Vector<Rect>)> {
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
    mser.detect_regions(input, &mut msers, &mut boxes)?;
    Ok((msers, boxes))
}

/// Runs [`band_regions`] on every band, up to `threads` at once; regions in
/// band order.
fn run_bands<M: MatTraitConst + Sync>(
    input: &M,
    bands: &[Band],
    params: &CandidateParams,
    area_limits: (i32, i32),
    threads: usize,
) -> Result<Vec<Region>> {
    let run = |band: &Band| band_regions(input, band, params, area_limits);
    let per_band: Vec<Result<Vec<Region>>> = if threads > 1 && bands.len() > 1 {
        std::thread::scope(|s| {
            let handles: Vec<_> = bands[1..].iter().map(|b| s.spawn(move || run(b))).collect();
            let mut out = vec![run(&bands[0])];
            out.extend(handles.into_iter().map(|h| {
                h.join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
            }));
            out
        })
    } else {
        bands.iter().map(run).collect()
    };
    let mut all = Vec::new();
    for r in per_band {
        all.extend(r?);
    }
    Ok(all)
}

/// Rows from a band's inner edge within which a region counts as reaching
/// it (and so as possibly truncated).
const EDGE_MARGIN_ROWS: i32 = 3;

/// One horizontal band: the rows it owns and the rows MSER sees.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Band {
    /// Owned rows `own.0..own.1`.
    own: (usize, usize),
    /// Rows MSER runs on, `seen.0..seen.1` (the owned rows plus overlap).
    seen: (usize, usize),
}

/// Cuts `height` rows into at most `bands` bands (each owning at least
/// `2 * overlap` rows), extended by `overlap` on their inner sides.
fn band_rows(height: usize, bands: usize, overlap: usize) -> Vec<Band> {
    let most = (height / (2 * overlap).max(1)).max(1);
    let n = bands.clamp(1, most);
    (0..n)
        .map(|k| {
            let own = (k * height / n, (k + 1) * height / n);
            Band {
                own,
                seen: (own.0.saturating_sub(overlap), (own.1 + overlap).min(height)),
            }
        })
        .collect()
}

/// MSER on one band; regions in image coordinates, filtered as described
/// in [`regions`] (reaching an edge: within [`EDGE_MARGIN_ROWS`]).
fn band_regions(
    input: &impl MatTraitConst,
    band: &Band,
    params: &CandidateParams,
    area_limits: (i32, i32),
) -> Result<Vec<Region>> {
    let (y0, y1) = (band.seen.0 as i32, band.seen.1 as i32);
    let roi = Mat::roi(input, Rect::new(0, y0, input.cols(), y1 - y0))?;
    let (points, boxes) = mser_regions(&roi, params, area_limits)?;
    let height = input.rows();
    let mut out = Vec::with_capacity(boxes.len());
    for (i, b) in boxes.as_slice().iter().enumerate() {
        let (top, bottom) = (b.y + y0, b.y + y0 + b.height - 1);
        let centre = (top + bottom) / 2;
        let owned = centre >= band.own.0 as i32 && centre < band.own.1 as i32;
        // OpenCV's regions stop a row or two short of the input's border:
        // a region that near an inner edge of the band may be truncated.
        let cut_top = y0 > 0 && top < y0 + EDGE_MARGIN_ROWS;
        let cut_bottom = y1 < height && bottom >= y1 - EDGE_MARGIN_ROWS;
        if owned && !cut_top && !cut_bottom {
            // Read in place: element-wise `iter()` crosses the FFI per point.
            let r = points.get(i)?;
            out.push(r.as_slice().iter().map(|p| (p.x, p.y + y0)).collect());
        }
    }
    Ok(out)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_own_every_row_once_and_see_their_overlap() {
        for (h, n, ov) in [
            (576, 2, 60),
            (577, 3, 10),
            (100, 4, 30),
            (10, 2, 16),
            (1, 1, 5),
        ] {
            let bands = band_rows(h, n, ov);
            assert!(!bands.is_empty() && bands.len() <= n);
            assert_eq!(bands[0].own.0, 0);
            assert_eq!(bands.last().map(|b| b.own.1), Some(h));
            for w in bands.windows(2) {
                assert_eq!(w[0].own.1, w[1].own.0, "{h} {n} {ov}");
            }
            for b in &bands {
                assert!(b.own.1 - b.own.0 >= (2 * ov).min(h), "{h} {n} {ov}: {b:?}");
                assert_eq!(b.seen.0, b.own.0.saturating_sub(ov));
                assert_eq!(b.seen.1, (b.own.1 + ov).min(h));
            }
        }
        assert_eq!(band_rows(576, 0, 60).len(), 1, "0 bands means one");
    }
}
