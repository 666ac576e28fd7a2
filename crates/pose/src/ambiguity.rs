//! How distinguishable a layout is: can another assignment of ids, with
//! some pose, explain the same image points?
//!
//! For a set of observed points with their true ids, the *margin* is the
//! smallest, over every assignment that differs from the truth, of the
//! largest reprojection distance left after fitting a pose to that
//! assignment. Alternatives are enumerated completely: the three observed
//! points spanning the largest triangle must map to some ordered triple of
//! distinct markers (`N (N-1) (N-2)` choices); each triple gives up to four
//! P3P poses; under each, every other observed point takes the nearest
//! still-unused marker that faces the camera; assignments that come close
//! are refined with Levenberg-Marquardt on all points. Mirrored and rotated
//! poses are covered because P3P returns them all. A margin below the
//! detection noise (a pixel or two) means the points do not say which
//! mark is which: the layout is ambiguous there.
//!
//! [`lint`] samples poses over the working range and reports, with all
//! marks seen and with each single mark and each pair missing (as long as
//! 4 remain), how often the margin falls below a tolerance.

use nalgebra::{Isometry3, Point2};
use serde::Serialize;

use itertag_core::dataset::expected_visible_markers;
use itertag_core::{Constellation, Rng};

use crate::solve::{Correspondence, PoseOptions, p3p, refine};

/// Assignments whose unrefined residual is below this many times the
/// tolerance are refined before being judged.
const REFINE_FACTOR: f64 = 8.0;

fn triangle_area(a: &Point2<f64>, b: &Point2<f64>, c: &Point2<f64>) -> f64 {
    ((b - a).perp(&(c - a))).abs() * 0.5
}

/// The three points spanning the largest triangle (indices).
fn widest_triple(points: &[Correspondence]) -> [usize; 3] {
    let mut best = ([0, 1, 2], -1.0);
    for i in 0..points.len() {
        for j in i + 1..points.len() {
            for k in j + 1..points.len() {
                let a = triangle_area(&points[i].pixel, &points[j].pixel, &points[k].pixel);
                if a > best.1 {
                    best = ([i, j, k], a);
                }
            }
        }
    }
    best.0
}

/// The best alternative to the true assignment of `observed` (at least 4
/// points): its largest residual in pixels, and the alternative itself
/// (marker index per observed point). `None` when no other assignment
/// gives a physical pose within `REFINE_FACTOR * tolerance_px` (margin
/// effectively infinite).
pub fn margin(
    constellation: &Constellation,
    observed: &[Correspondence],
    tolerance_px: f64,
    within_working_range: bool,
) -> Option<(f64, Vec<usize>)> {
    if observed.len() < 4 {
        return None;
    }
    let n = constellation.markers.len();
    let [i0, i1, i2] = widest_triple(observed);
    let others: Vec<usize> = (0..observed.len())
        .filter(|&i| i != i0 && i != i1 && i != i2)
        .collect();
    let coarse = REFINE_FACTOR * tolerance_px;
    let options = PoseOptions {
        max_depth_uncertainty: f64::INFINITY,
        min_spread_px: 0.0,
        min_axis_ratio: 0.0,
        ..PoseOptions::default()
    };
    let truth: Vec<usize> = observed.iter().map(|c| c.marker).collect();
    let mut best: Option<(f64, Vec<usize>)> = None;
    let mut projected: Vec<Option<Point2<f64>>> = vec![None; n];
    for a in 0..n {
        for b in 0..n {
            for c in 0..n {
                if a == b || b == c || a == c {
                    continue;
                }
                let triple = [
                    Correspondence {
                        marker: a,
                        pixel: observed[i0].pixel,
                    },
                    Correspondence {
                        marker: b,
                        pixel: observed[i1].pixel,
                    },
                    Correspondence {
                        marker: c,
                        pixel: observed[i2].pixel,
                    },
                ];
                let Ok(poses) = p3p(constellation, &triple) else {
                    continue;
                };
                for pose in poses {
                    project_facing(constellation, &pose, &mut projected);
                    let mut assignment = truth.clone();
                    assignment[i0] = a;
                    assignment[i1] = b;
                    assignment[i2] = c;
                    let mut used = vec![false; n];
                    used[a] = true;
                    used[b] = true;
                    used[c] = true;
                    let mut worst: f64 = 0.0;
                    for &o in &others {
                        let mut nearest = (f64::INFINITY, usize::MAX);
                        for (m, p) in projected.iter().enumerate() {
                            if let (false, Some(p)) = (used[m], p) {
                                let d = (p - observed[o].pixel).norm();
                                if d < nearest.0 {
                                    nearest = (d, m);
                                }
                            }
                        }
                        worst = worst.max(nearest.0);
                        if nearest.1 == usize::MAX || worst > coarse {
                            break;
                        }
                        used[nearest.1] = true;
                        assignment[o] = nearest.1;
                    }
                    if worst > coarse || assignment == truth {
                        continue;
                    }
                    let alt: Vec<Correspondence> = observed
                        .iter()
                        .zip(&assignment)
                        .map(|(o, &m)| Correspondence {
                            marker: m,
                            pixel: o.pixel,
                        })
                        .collect();
                    let Ok(est) = refine(constellation, &alt, &pose, &options) else {
                        continue;
                    };
                    if within_working_range
                        && !constellation.working_range.admits(&est.object_to_camera)
                    {
                        continue;
                    }
                    let r = est.residuals_px.iter().copied().fold(0.0, f64::max);
                    if best.as_ref().is_none_or(|b| r < b.0) {
                        best = Some((r, assignment));
                    }
                }
            }
        }
    }
    best
}

fn project_facing(
    constellation: &Constellation,
    pose: &Isometry3<f64>,
    out: &mut [Option<Point2<f64>>],
) {
    for (m, slot) in out.iter_mut().enumerate() {
        *slot = constellation.expected_mark(pose, m).facing_centre();
    }
}

/// One row of the lint table: a set of missing marks.
#[derive(Clone, Debug, Serialize)]
pub struct LintRow {
    /// Ids of the marks removed (empty: all marks seen).
    pub missing: Vec<u32>,
    /// Sampled views where the remaining marks (at least 4) were all seen.
    pub views: usize,
    /// Views whose margin was below the tolerance (ambiguous).
    pub ambiguous: usize,
    /// Smallest margin over the views, pixels (`None`: no alternative came
    /// near in any view).
    pub min_margin_px: Option<f64>,
    /// Median margin (`None` when the median view had no near alternative).
    pub median_margin_px: Option<f64>,
}

impl LintRow {
    /// Fraction of views that were ambiguous.
    pub fn ambiguous_fraction(&self) -> f64 {
        self.ambiguous as f64 / self.views.max(1) as f64
    }
}

/// Distinguishability of a layout over its working range.
#[derive(Clone, Debug, Serialize)]
pub struct LintReport {
    /// Views sampled.
    pub sampled_views: usize,
    /// Margin below which a view counts as ambiguous, pixels.
    pub tolerance_px: f64,
    /// Whether only alternatives within the working range counted.
    pub within_working_range: bool,
    /// All marks, then each single mark missing, then each pair.
    pub rows: Vec<LintRow>,
    /// The layout's exact symmetries ([`crate::symmetry::symmetries`], over
    /// [`SYMMETRY_VIEWS`] working-range views): ids no image can tell
    /// apart wherever the working range admits the twin pose.
    pub symmetries: Vec<crate::symmetry::Symmetry>,
}

/// Working-range views over which a symmetry's admitted share is measured.
pub const SYMMETRY_VIEWS: usize = 2000;

/// Samples `views` poses from the working range (seeded) and measures the
/// margin with all marks, each single mark and each pair missing. Marks not
/// facing the camera or off the image in a view are missing anyway; a row
/// counts only the views where exactly its marks are missing by choice and
/// all others are seen. Pairs are skipped when fewer than 4 marks remain.
pub fn lint(
    constellation: &Constellation,
    views: usize,
    tolerance_px: f64,
    within_working_range: bool,
    seed: u64,
) -> LintReport {
    let n = constellation.markers.len();
    let mut sets: Vec<Vec<usize>> = vec![Vec::new()];
    // Single marks missing while 4 remain (n >= 5), pairs while 4 remain (n >= 6).
    if n >= 5 {
        sets.extend((0..n).map(|i| vec![i]));
    }
    if n >= 6 {
        for i in 0..n {
            sets.extend((i + 1..n).map(|j| vec![i, j]));
        }
    }
    let mut rng = Rng::for_stream(seed, 0x11_47);
    let mut poses = Vec::with_capacity(views);
    let mut attempts = 0;
    while poses.len() < views && attempts < views * 50 {
        attempts += 1;
        let pose = constellation
            .working_range
            .sample_object_to_camera(&mut rng);
        let seen = expected_visible_markers(constellation, &pose);
        if seen.iter().all(Option::is_some) {
            poses.push(seen);
        }
    }
    // Margins per (set, view), computed on all cores in a fixed layout so
    // the report does not depend on the thread count.
    let jobs: Vec<(usize, usize)> = (0..sets.len())
        .flat_map(|s| (0..poses.len()).map(move |v| (s, v)))
        .collect();
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<f64>> = jobs
        .iter()
        .map(|_| std::sync::Mutex::new(f64::INFINITY))
        .collect();
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let j = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&(s, v)) = jobs.get(j) else { break };
                    let observed: Vec<Correspondence> = poses[v]
                        .iter()
                        .enumerate()
                        .filter(|(i, _)| !sets[s].contains(i))
                        .filter_map(|(i, p)| p.map(|pixel| Correspondence { marker: i, pixel }))
                        .collect();
                    let m = margin(constellation, &observed, tolerance_px, within_working_range)
                        .map_or(f64::INFINITY, |m| m.0);
                    if let Ok(mut slot) = results[j].lock() {
                        *slot = m;
                    }
                }
            });
        }
    });
    let all: Vec<f64> = results
        .into_iter()
        .map(|m| m.into_inner().unwrap_or(f64::INFINITY))
        .collect();
    let rows = sets
        .iter()
        .enumerate()
        .map(|(s, missing)| {
            let mut margins: Vec<f64> = all[s * poses.len()..(s + 1) * poses.len()].to_vec();
            margins.sort_by(f64::total_cmp);
            let finite = |v: f64| v.is_finite().then_some(v);
            LintRow {
                missing: missing
                    .iter()
                    .map(|&i| constellation.markers[i].id)
                    .collect(),
                views: margins.len(),
                ambiguous: margins.iter().filter(|&&m| m < tolerance_px).count(),
                min_margin_px: margins.first().copied().and_then(finite),
                median_margin_px: margins.get(margins.len() / 2).copied().and_then(finite),
            }
        })
        .collect();
    LintReport {
        sampled_views: poses.len(),
        tolerance_px,
        within_working_range,
        rows,
        symmetries: crate::symmetry::symmetries(constellation, SYMMETRY_VIEWS, seed),
    }
}
