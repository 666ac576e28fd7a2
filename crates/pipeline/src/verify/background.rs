//! What the acceptance test knows of an image: how densely candidates lie,
//! by score, over the image and around a hypothesis.

use nalgebra::{Isometry3, Point2};

use itertag_candidates::Roi;
use itertag_core::{Constellation, ScoredCandidate};

use super::params::FOOTPRINT_MARGIN_DIAMETERS;

/// Per-image facts the test needs: candidate densities by score.
#[derive(Clone, Debug)]
pub struct Background {
    /// Candidate scores, best first.
    sorted_scores: Vec<f64>,
    /// Every candidate's centre and score, in candidate order.
    points: Vec<(Point2<f64>, f64)>,
    area_px: f64,
    /// The windows the candidates were looked for in, when not the whole
    /// image (a tracked frame).
    searched: Option<Vec<Roi>>,
}

/// An image rectangle `[x0, x1] x [y0, y1]`, pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    /// Left edge.
    pub x0: f64,
    /// Top edge.
    pub y0: f64,
    /// Right edge.
    pub x1: f64,
    /// Bottom edge.
    pub y1: f64,
}

impl Window {
    pub(super) fn area(&self) -> f64 {
        (self.x1 - self.x0).max(0.0) * (self.y1 - self.y0).max(0.0)
    }

    pub(super) fn contains(&self, p: &Point2<f64>) -> bool {
        (self.x0..=self.x1).contains(&p.x) && (self.y0..=self.y1).contains(&p.y)
    }
}

impl Background {
    /// From the image's scored candidates.
    pub fn new(constellation: &Constellation, candidates: &[ScoredCandidate]) -> Self {
        let mut sorted_scores: Vec<f64> = candidates.iter().map(|c| c.score).collect();
        sorted_scores.sort_by(|a, b| b.total_cmp(a));
        let cam = &constellation.camera;
        Background {
            sorted_scores,
            points: candidates
                .iter()
                .map(|c| (c.candidate.centre_px, c.score))
                .collect(),
            area_px: f64::from(cam.width) * f64::from(cam.height),
            searched: None,
        }
    }

    /// From the scored candidates of a frame searched only in `searched`
    /// (disjoint windows, as [`Roi::merged`] gives them): densities are
    /// counts over the area searched, not over the image, so that a
    /// tracked frame's test weighs chance agreement by what was seen.
    pub fn within(
        constellation: &Constellation,
        candidates: &[ScoredCandidate],
        searched: &[Roi],
    ) -> Self {
        let mut background = Background::new(constellation, candidates);
        let area: usize = searched.iter().map(Roi::area).sum();
        background.area_px = (area as f64).max(1.0);
        background.searched = Some(searched.to_vec());
        background
    }

    /// The part of `window` that was searched, pixels.
    fn searched_area(&self, window: &Window) -> f64 {
        match &self.searched {
            None => window.area(),
            Some(rois) => rois
                .iter()
                .map(|r| {
                    let w = Window {
                        x0: window.x0.max(r.x0 as f64 - 0.5),
                        y0: window.y0.max(r.y0 as f64 - 0.5),
                        x1: window.x1.min(r.x1 as f64 - 0.5),
                        y1: window.y1.min(r.y1 as f64 - 0.5),
                    };
                    w.area()
                })
                .sum(),
        }
    }

    /// Density (per pixel) of candidates scoring at least `score`.
    pub fn density(&self, score: f64) -> f64 {
        let n = self.sorted_scores.partition_point(|&s| s >= score);
        n.max(1) as f64 / self.area_px
    }

    /// The larger of [`Background::density`] and the density of candidates
    /// scoring at least `score` inside `window`, not counting `exclude`
    /// (the confirmations anchoring the hypothesis' pose): where candidates
    /// crowd around a
    /// hypothesis (another part's marks, a dotted pattern) chance agreement
    /// is that much likelier than the image-wide density says.
    /// (On a tracked frame, over the part of `window` searched.)
    pub fn density_near(&self, score: f64, window: &Window, exclude: &[usize]) -> f64 {
        let area = self.searched_area(window);
        let global = self.density(score);
        if area < 1.0 {
            return global;
        }
        let n = self
            .points
            .iter()
            .enumerate()
            .filter(|(i, (p, s))| *s >= score && window.contains(p) && !exclude.contains(i))
            .count();
        global.max(n as f64 / area)
    }
}

/// Where a pose puts the constellation: the bounding box of the markers'
/// projections, widened on each side by [`FOOTPRINT_MARGIN_DIAMETERS`]
/// projected mark diameters,
/// clipped to the image.
pub fn footprint(constellation: &Constellation, pose: &Isometry3<f64>) -> Window {
    let cam = &constellation.camera;
    let (mut x0, mut y0, mut x1, mut y1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    let mut d_max: f64 = 0.0;
    for e in constellation.expected_marks(pose) {
        if e.camera_mm.z <= 0.0 {
            continue;
        }
        let Some(q) = e.centre_px else { continue };
        (x0, y0, x1, y1) = (x0.min(q.x), y0.min(q.y), x1.max(q.x), y1.max(q.y));
        d_max = d_max.max(e.diameter_px);
    }
    let margin = FOOTPRINT_MARGIN_DIAMETERS * d_max;
    Window {
        x0: (x0 - margin).max(0.0),
        y0: (y0 - margin).max(0.0),
        x1: (x1 + margin).min(f64::from(cam.width)),
        y1: (y1 + margin).min(f64::from(cam.height)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use itertag_core::{Candidate, CandidateFeatures};

    fn scored(x: f64, y: f64, score: f64) -> ScoredCandidate {
        ScoredCandidate {
            candidate: Candidate {
                centre_px: Point2::new(x, y),
                area_px: 50,
                bbox_px: [0, 0, 1, 1],
                features: CandidateFeatures::default(),
                half_max_blob: None,
                cut: None,
            },
            score,
            kept: score >= 0.5,
        }
    }

    #[test]
    fn densities_of_a_tracked_frame_are_over_the_searched_windows() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let c = Constellation::load(root.join("../../configs/knuckle.json")).expect("config");
        // Two 20 x 20 windows; 4 candidates in them, 2 scoring 0.9.
        let searched = [
            Roi {
                x0: 100,
                y0: 100,
                x1: 120,
                y1: 120,
            },
            Roi {
                x0: 300,
                y0: 100,
                x1: 320,
                y1: 120,
            },
        ];
        let cands = [
            scored(105.0, 105.0, 0.9),
            scored(110.0, 110.0, 0.2),
            scored(305.0, 105.0, 0.9),
            scored(310.0, 110.0, 0.3),
        ];
        let whole = Background::new(&c, &cands);
        let tracked = Background::within(&c, &cands, &searched);
        let image = f64::from(c.camera.width) * f64::from(c.camera.height);
        assert!((whole.density(0.5) - 2.0 / image).abs() < 1e-15);
        assert!((tracked.density(0.5) - 2.0 / 800.0).abs() < 1e-15);
        // Near a hypothesis: over the part of its window that was searched
        // (half of the first window), not the window's whole area.
        let window = Window {
            x0: 99.5,
            y0: 99.5,
            x1: 200.0,
            y1: 109.5,
        };
        let near = tracked.density_near(0.5, &window, &[]);
        assert!((near - 1.0 / 200.0).abs() < 1e-12, "{near}");
        assert!(whole.density_near(0.5, &window, &[]) < near);
    }
}
