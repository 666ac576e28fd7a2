//! How distinguishable a layout is: can another assignment of ids, with
//! some pose, explain the same image points?
//!
//! For a set of observed points with their true ids, the *margin* is the
//! smallest, over every assignment that differs from the truth, of the
//! largest reprojection distance left after fitting a pose to that
//! assignment. Alternatives are enumerated completely: the three observed
//! points spanning the largest triangle must map to some ordered triple of
//! distinct markers (`N (N-1) (N-2)` choices); each triple gives up to four
//! P3P poses ([`crate::native_p3p::grunert`]); under each, every other
//! observed point takes the nearest still-unused marker that faces the
//! camera; assignments that come close are refined with
//! Levenberg-Marquardt on all points; an alternative counts when its
//! refined pose explains every point within `REFINE_FACTOR` tolerances.
//! Mirrored and rotated poses are covered because P3P returns them all.
//! Within the working range, a mark can come no nearer the camera than
//! the range's nearest distance minus the part's extent: an ordered
//! triple of marks with a side too short to span the angle between its
//! points' rays at that distance is skipped without its P3P solve (for
//! twenty marks, most triples; the result is the same). A margin below the detection
//! noise (a pixel or two) means the points do not say which mark is which:
//! the layout is ambiguous there.
//!
//! [`lint`] samples poses over the working range and reports, with all
//! marks seen and with each single mark and each pair missing (as long as
//! 4 remain), how often the margin falls below a tolerance. The sets of
//! missing marks of one view that share their widest triple share its P3P
//! poses: one search per view and distinct widest triple (about ten for
//! twenty marks, against 211 sets), each pose first tested against every
//! point at once (a set whose points include one that no unused mark comes
//! near cannot take the pose). The result is the same as searching each
//! set on its own. [`LintPlan`] plans that work before doing it, refuses
//! layouts it would take too long for ([`MAX_LINT_SOLVES`],
//! [`MAX_LINT_MARKS`]) and working ranges in which no view sees every mark,
//! and reports progress.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Isometry3, Point2, Point3, Vector3};
use serde::Serialize;

use itertag_core::dataset::expected_visible_markers;
use itertag_core::sampling::RANGE_SLACK_DISTANCE;
use itertag_core::{Constellation, Rng};

use crate::native_p3p::grunert;
use crate::solve::{Correspondence, PoseOptions, refine};
use crate::{PoseError, Result};

/// Assignments whose unrefined residual is below this many times the
/// tolerance are refined before being judged.
pub const REFINE_FACTOR: f64 = 8.0;

/// Poses drawn from the working range per requested view, at most (only
/// those seeing every mark are kept).
const DRAWS_PER_VIEW: usize = 50;

/// The most P3P solves [`LintPlan::new`] accepts, counting every ordered
/// triple of every search: about 4 us each with their poses' projections
/// (release build, development machine), so about four CPU minutes when
/// none is skipped (`within_working_range` false). Within the working
/// range most are skipped before solving: twenty marks over the default
/// 100 views plan about 7 million and take about 4.5 s on one core (26 s
/// over any pose).
pub const MAX_LINT_SOLVES: u64 = 60_000_000;

/// The most marks [`LintPlan::new`] accepts: a search costs
/// `N (N-1) (N-2)` P3P solves and `N` projections per pose, so one view
/// of a hundred marks is already a million solves.
pub const MAX_LINT_MARKS: usize = 100;

fn triangle_area(a: &Point2<f64>, b: &Point2<f64>, c: &Point2<f64>) -> f64 {
    ((b - a).perp(&(c - a))).abs() * 0.5
}

/// The three points spanning the largest triangle (indices; of equal
/// ones, the first in lexicographic order).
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

/// Every triple of `points` (indices `i < j < k`), widest first, equal
/// ones in lexicographic order: the first one that avoids a set of left-out
/// points is what [`widest_triple`] picks among the others (leaving points
/// out keeps the order of the rest, and the areas are computed the same).
fn triples_by_area(points: &[Point2<f64>]) -> Vec<([usize; 3], f64)> {
    let n = points.len();
    let mut out = Vec::with_capacity(n * n.saturating_sub(1) * n.saturating_sub(2) / 6);
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                out.push(([i, j, k], triangle_area(&points[i], &points[j], &points[k])));
            }
        }
    }
    // Stable: equal areas stay in lexicographic order.
    out.sort_by(|a, b| b.1.total_cmp(&a.1));
    out
}

/// One set of observed points whose best alternative assignment is
/// searched: the points of a view minus some left out.
struct Case {
    /// The points seen, in the view's order.
    observed: Vec<Correspondence>,
    /// Their true markers.
    truth: Vec<usize>,
    /// The widest triple, as positions in `observed`.
    triple: [usize; 3],
    /// The other positions in `observed`, in order.
    others: Vec<usize>,
    /// The positions in the view's points that this set leaves out.
    left_out: Vec<usize>,
}

impl Case {
    /// `shared` minus `left_out` (positions in `shared`), whose widest
    /// triple is `shared_triple` (positions in `shared`, none left out).
    fn new(shared: &[Correspondence], left_out: &[usize], shared_triple: [usize; 3]) -> Case {
        let kept: Vec<usize> = (0..shared.len())
            .filter(|i| !left_out.contains(i))
            .collect();
        let observed: Vec<Correspondence> = kept.iter().map(|&i| shared[i]).collect();
        let position = |s: usize| kept.iter().position(|&k| k == s).unwrap_or(0);
        let triple = shared_triple.map(position);
        Case {
            truth: observed.iter().map(|c| c.marker).collect(),
            others: (0..observed.len())
                .filter(|i| !triple.contains(i))
                .collect(),
            observed,
            triple,
            left_out: left_out.to_vec(),
        }
    }
}

/// The best alternative found so far: largest residual, pixels, and the
/// marker per observed point.
type Alternative = Option<(f64, Vec<usize>)>;

/// The search for alternatives of the sets of one view that share their
/// widest triple.
struct Search<'a> {
    constellation: &'a Constellation,
    models: Vec<Point3<f64>>,
    /// Distances between the marks, mm, `n * n`.
    sides: Vec<f64>,
    /// Nearest any mark comes to the camera under a pose the (widened)
    /// working range admits, mm: the range's nearest distance minus the
    /// farthest mark from the part's origin (0 without the range).
    nearest_mm: f64,
    tolerance_px: f64,
    within_working_range: bool,
    options: PoseOptions,
}

impl<'a> Search<'a> {
    fn new(
        constellation: &'a Constellation,
        tolerance_px: f64,
        within_working_range: bool,
    ) -> Self {
        let models: Vec<Point3<f64>> = constellation
            .markers
            .iter()
            .map(|m| m.position_mm)
            .collect();
        let sides = models
            .iter()
            .flat_map(|a| models.iter().map(move |b| (a - b).norm()))
            .collect();
        let farthest = models.iter().map(|p| p.coords.norm()).fold(0.0, f64::max);
        let nearest_mm = if within_working_range {
            (constellation.working_range.distance_mm[0] * RANGE_SLACK_DISTANCE[0] - farthest)
                .max(0.0)
        } else {
            0.0
        };
        Search {
            constellation,
            models,
            sides,
            nearest_mm,
            tolerance_px,
            within_working_range,
            options: PoseOptions {
                max_depth_uncertainty: f64::INFINITY,
                min_spread_px: 0.0,
                min_axis_ratio: 0.0,
                ..PoseOptions::default()
            },
        }
    }

    /// The best alternative for each of `cases`, all subsets of `shared`
    /// whose widest triple is `triple` (positions in `shared`).
    fn run(
        &self,
        shared: &[Correspondence],
        triple: [usize; 3],
        cases: &[Case],
    ) -> Vec<Alternative> {
        let c = self.constellation;
        let n = self.models.len();
        let coarse = REFINE_FACTOR * self.tolerance_px;
        let rays: [Vector3<f64>; 3] = triple.map(|i| c.camera.ray(&shared[i].pixel));
        let [s01, s02, s12] = self.shortest_sides(shared, triple, &rays);
        let side = |a: usize, b: usize| self.sides[a * n + b];
        let others: Vec<usize> = (0..shared.len()).filter(|i| !triple.contains(i)).collect();
        let max_left_out = cases.iter().map(|c| c.left_out.len()).max().unwrap_or(0);
        let mut best: Vec<Alternative> = vec![None; cases.len()];
        let mut projected: Vec<Option<Point2<f64>>> = vec![None; n];
        let mut used = vec![false; n];
        let mut far: Vec<usize> = Vec::with_capacity(max_left_out + 1);
        for a in 0..n {
            for b in 0..n {
                if a == b || side(a, b) < s01 {
                    continue;
                }
                for m3 in 0..n {
                    if m3 == a || m3 == b || side(a, m3) < s02 || side(b, m3) < s12 {
                        continue;
                    }
                    let marks = [a, b, m3];
                    let models = [self.models[a], self.models[b], self.models[m3]];
                    for pose in grunert(&models, &rays) {
                        if !physical(c, &pose, &marks) {
                            continue;
                        }
                        project_facing(c, &pose, &mut projected);
                        // The points no unused mark comes near: every set
                        // taking this pose must leave them all out.
                        far.clear();
                        let mut hopeless = false;
                        for &o in &others {
                            let pixel = shared[o].pixel;
                            let near = projected.iter().enumerate().any(|(m, q)| {
                                !marks.contains(&m)
                                    && q.is_some_and(|q| (q - pixel).norm() <= coarse)
                            });
                            if !near {
                                far.push(o);
                                if far.len() > max_left_out {
                                    hopeless = true;
                                    break;
                                }
                            }
                        }
                        if hopeless {
                            continue;
                        }
                        for (case, slot) in cases.iter().zip(best.iter_mut()) {
                            if far.iter().all(|o| case.left_out.contains(o)) {
                                self.assign(case, &pose, marks, &projected, &mut used, slot);
                            }
                        }
                    }
                }
            }
        }
        best
    }

    /// The shortest each side of the widest triple's marks can be, mm,
    /// in an alternative that counts (pairs 0-1, 0-2, 1-2): its refined
    /// pose is admitted, so every mark is at least `nearest_mm` from the
    /// camera, and it explains each point within `REFINE_FACTOR` times the
    /// tolerance, so each mark lies within `spread[i]` (radians) of the
    /// point's ray. Two points at least `d` away, seen `phi` apart, are at
    /// least `2 d sin(phi / 2)` apart: an ordered triple of marks with a
    /// shorter side cannot be the start of an alternative, and its P3P
    /// solve is skipped (for twenty marks, most of them).
    fn shortest_sides(
        &self,
        shared: &[Correspondence],
        triple: [usize; 3],
        rays: &[Vector3<f64>; 3],
    ) -> [f64; 3] {
        if self.nearest_mm <= 0.0 {
            return [0.0; 3];
        }
        let cam = &self.constellation.camera;
        let coarse = REFINE_FACTOR * self.tolerance_px;
        // The widest angle between a point's ray and the ray of a pixel
        // `coarse` away, over 16 directions, widened by a tenth for the
        // directions between them (the distortion map is smooth).
        let spread: [f64; 3] = std::array::from_fn(|k| {
            let p = shared[triple[k]].pixel;
            let widest = (0..16)
                .map(|d| {
                    let phi = f64::from(d) * std::f64::consts::PI / 8.0;
                    let q = Point2::new(p.x + coarse * phi.cos(), p.y + coarse * phi.sin());
                    rays[k].angle(&cam.ray(&q))
                })
                .fold(0.0, f64::max);
            if widest.is_finite() {
                1.1 * widest
            } else {
                f64::INFINITY
            }
        });
        let side = |i: usize, j: usize| {
            let phi = rays[i].angle(&rays[j]) - spread[i] - spread[j];
            if phi > 0.0 {
                2.0 * self.nearest_mm * (0.5 * phi).sin()
            } else {
                0.0
            }
        };
        [side(0, 1), side(0, 2), side(1, 2)]
    }

    /// Completes the assignment of `case` under `pose` (its widest triple
    /// on `marks`), greedily nearest first, and keeps it in `best` when it
    /// is a closer alternative.
    fn assign(
        &self,
        case: &Case,
        pose: &Isometry3<f64>,
        marks: [usize; 3],
        projected: &[Option<Point2<f64>>],
        used: &mut [bool],
        best: &mut Alternative,
    ) {
        let coarse = REFINE_FACTOR * self.tolerance_px;
        let mut assignment = case.truth.clone();
        used.fill(false);
        for (&position, &m) in case.triple.iter().zip(&marks) {
            assignment[position] = m;
            used[m] = true;
        }
        let mut worst: f64 = 0.0;
        for &o in &case.others {
            let mut nearest = (f64::INFINITY, usize::MAX);
            for (m, p) in projected.iter().enumerate() {
                if let (false, Some(p)) = (used[m], p) {
                    let d = (p - case.observed[o].pixel).norm();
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
        if worst > coarse || assignment == case.truth {
            return;
        }
        let alt: Vec<Correspondence> = case
            .observed
            .iter()
            .zip(&assignment)
            .map(|(o, &m)| Correspondence {
                marker: m,
                pixel: o.pixel,
            })
            .collect();
        let Ok(est) = refine(self.constellation, &alt, pose, &self.options) else {
            return;
        };
        if self.within_working_range
            && !self
                .constellation
                .working_range
                .admits(&est.object_to_camera)
        {
            return;
        }
        let r = est.residuals_px.iter().copied().fold(0.0, f64::max);
        // An alternative counts when it explains every point within the
        // coarse reach (what `shortest_sides` assumes).
        if r <= coarse && best.as_ref().is_none_or(|b| r < b.0) {
            *best = Some((r, assignment));
        }
    }
}

/// Whether a P3P pose is physical: finite, and the three marks it rests on
/// in front of the camera and facing it.
fn physical(constellation: &Constellation, pose: &Isometry3<f64>, marks: &[usize; 3]) -> bool {
    let finite = pose.translation.vector.iter().all(|v| v.is_finite())
        && pose.rotation.coords.iter().all(|v| v.is_finite());
    finite
        && marks
            .iter()
            .all(|&m| constellation.expected_mark(pose, m).facing)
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

/// The best alternative to the true assignment of `observed` (at least 4
/// points): its largest residual in pixels, and the alternative itself
/// (marker index per observed point). `None` when no other assignment,
/// under a physical pose (admitted by the working range when
/// `within_working_range`), explains every point within
/// `REFINE_FACTOR * tolerance_px` (margin effectively infinite).
pub fn margin(
    constellation: &Constellation,
    observed: &[Correspondence],
    tolerance_px: f64,
    within_working_range: bool,
) -> Option<(f64, Vec<usize>)> {
    if observed.len() < 4 {
        return None;
    }
    let triple = widest_triple(observed);
    let case = Case::new(observed, &[], triple);
    Search::new(constellation, tolerance_px, within_working_range)
        .run(observed, triple, std::slice::from_ref(&case))
        .pop()
        .flatten()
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

/// What [`lint`] measures and over how many views.
#[derive(Clone, Debug, PartialEq)]
pub struct LintOptions {
    /// Poses to sample from the working range (only those seeing every
    /// mark count; at most `50 * views` are drawn).
    pub views: usize,
    /// Margin below which a view counts as ambiguous, pixels.
    pub tolerance_px: f64,
    /// Count only alternatives whose pose the working range (widened by its
    /// slack) admits.
    pub within_working_range: bool,
    /// Seed of the sampled poses.
    pub seed: u64,
}

/// One search of a [`LintPlan`]: a view and the sets of missing marks that
/// share their widest triple in it.
#[derive(Clone, Debug)]
struct PlannedSearch {
    view: usize,
    /// Marker indices (the view sees every mark, in marker order).
    triple: [usize; 3],
    /// Indices into [`LintPlan::sets`].
    sets: Vec<usize>,
}

/// The work of a lint, planned before it is done: the views drawn and one
/// search per view and distinct widest triple of its sets of missing
/// marks. [`LintPlan::new`] refuses what cannot be checked or would take
/// too long; [`LintPlan::run`] does it.
#[derive(Clone, Debug)]
pub struct LintPlan<'a> {
    constellation: &'a Constellation,
    options: LintOptions,
    /// Sets of missing marks (marker indices): none, each single mark, each
    /// pair (while 4 remain).
    sets: Vec<Vec<usize>>,
    /// Per view seeing every mark: every mark's centre.
    views: Vec<Vec<Point2<f64>>>,
    searches: Vec<PlannedSearch>,
    /// Poses drawn.
    drawn: usize,
    /// Drawn poses that saw at least 4 marks.
    at_least_four: usize,
    /// The most marks a drawn pose saw.
    most_seen: usize,
}

/// `N (N-1) (N-2)`: ordered triples of distinct marks.
fn ordered_triples(n: usize) -> u64 {
    let n = n as u64;
    n * n.saturating_sub(1) * n.saturating_sub(2)
}

impl<'a> LintPlan<'a> {
    /// Plans a lint within the limits: refuses layouts of more than
    /// [`MAX_LINT_MARKS`] marks, working ranges in which no drawn pose sees
    /// every mark ([`PoseError::NoUsableView`]), and plans of more than
    /// [`MAX_LINT_SOLVES`] P3P solves ([`PoseError::TooLargeToLint`]).
    pub fn new(constellation: &'a Constellation, options: &LintOptions) -> Result<Self> {
        let marks = constellation.markers.len();
        let triples = ordered_triples(marks);
        if marks > MAX_LINT_MARKS {
            return Err(PoseError::TooManyMarksToLint {
                marks,
                triples,
                limit: MAX_LINT_MARKS,
            });
        }
        let (views, drawn, at_least_four, most_seen) = sample_views(constellation, options);
        if views.is_empty() {
            return Err(PoseError::NoUsableView {
                marks,
                drawn,
                at_least_four,
                most_seen,
            });
        }
        // At least one search per view: refuse before planning them all.
        let view_count = views.len();
        let too_large = |searches: usize| PoseError::TooLargeToLint {
            marks,
            views: view_count,
            searches,
            triples,
            solves: searches as u64 * triples,
            limit: MAX_LINT_SOLVES,
            views_within_limit: (MAX_LINT_SOLVES as f64
                / (triples.max(1) as f64 * searches as f64 / view_count as f64))
                as usize,
        };
        if view_count as u64 * triples > MAX_LINT_SOLVES {
            return Err(too_large(view_count));
        }
        let plan = Self::from_views(
            constellation,
            options,
            views,
            drawn,
            at_least_four,
            most_seen,
        );
        if plan.solves() > MAX_LINT_SOLVES {
            return Err(too_large(plan.searches.len()));
        }
        Ok(plan)
    }

    /// Plans a lint with no limit on the work (what [`lint`] runs). With no
    /// view seeing every mark the plan is empty and its report has no views.
    pub fn unlimited(constellation: &'a Constellation, options: &LintOptions) -> Self {
        let (views, drawn, at_least_four, most_seen) = sample_views(constellation, options);
        Self::from_views(
            constellation,
            options,
            views,
            drawn,
            at_least_four,
            most_seen,
        )
    }

    fn from_views(
        constellation: &'a Constellation,
        options: &LintOptions,
        views: Vec<Vec<Point2<f64>>>,
        drawn: usize,
        at_least_four: usize,
        most_seen: usize,
    ) -> Self {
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
        let mut searches = Vec::new();
        if n >= 4 {
            for (v, points) in views.iter().enumerate() {
                let ranked = triples_by_area(points);
                let mut groups: Vec<PlannedSearch> = Vec::new();
                for (s, missing) in sets.iter().enumerate() {
                    let Some(&(triple, _)) = ranked
                        .iter()
                        .find(|(t, _)| t.iter().all(|i| !missing.contains(i)))
                    else {
                        continue;
                    };
                    match groups.iter_mut().find(|g| g.triple == triple) {
                        Some(g) => g.sets.push(s),
                        None => groups.push(PlannedSearch {
                            view: v,
                            triple,
                            sets: vec![s],
                        }),
                    }
                }
                searches.extend(groups);
            }
        }
        LintPlan {
            constellation,
            options: options.clone(),
            sets,
            views,
            searches,
            drawn,
            at_least_four,
            most_seen,
        }
    }

    /// Views that saw every mark (the views of every row).
    pub fn views(&self) -> usize {
        self.views.len()
    }

    /// Poses drawn from the working range to find them.
    pub fn drawn(&self) -> usize {
        self.drawn
    }

    /// Drawn poses that saw at least 4 marks.
    pub fn at_least_four(&self) -> usize {
        self.at_least_four
    }

    /// The most marks a drawn pose saw.
    pub fn most_seen(&self) -> usize {
        self.most_seen
    }

    /// Searches planned: one per view and distinct widest triple of its
    /// sets of missing marks ([`LintPlan::run`] reports each as done).
    pub fn searches(&self) -> usize {
        self.searches.len()
    }

    /// P3P solves planned: `N (N-1) (N-2)` per search.
    pub fn solves(&self) -> u64 {
        self.searches.len() as u64 * ordered_triples(self.constellation.markers.len())
    }

    /// The margin of every (set, view), `sets * views` in set-major order
    /// (infinite: no alternative came near).
    fn margins(&self, on_search_done: &(dyn Fn() + Sync)) -> Vec<f64> {
        let c = self.constellation;
        let search = Search::new(
            c,
            self.options.tolerance_px,
            self.options.within_working_range,
        );
        let views = self.views.len();
        let next = AtomicUsize::new(0);
        let found: Vec<Mutex<Vec<f64>>> = self
            .searches
            .iter()
            .map(|_| Mutex::new(Vec::new()))
            .collect();
        let threads = std::thread::available_parallelism()
            .map_or(1, |t| t.get())
            .min(self.searches.len().max(1));
        std::thread::scope(|scope| {
            for _ in 0..threads {
                scope.spawn(|| {
                    loop {
                        let j = next.fetch_add(1, Ordering::Relaxed);
                        let Some(planned) = self.searches.get(j) else {
                            break;
                        };
                        let shared: Vec<Correspondence> = self.views[planned.view]
                            .iter()
                            .enumerate()
                            .map(|(marker, &pixel)| Correspondence { marker, pixel })
                            .collect();
                        let cases: Vec<Case> = planned
                            .sets
                            .iter()
                            .map(|&s| Case::new(&shared, &self.sets[s], planned.triple))
                            .collect();
                        let margins: Vec<f64> = search
                            .run(&shared, planned.triple, &cases)
                            .into_iter()
                            .map(|m| m.map_or(f64::INFINITY, |m| m.0))
                            .collect();
                        if let Ok(mut slot) = found[j].lock() {
                            *slot = margins;
                        }
                        on_search_done();
                    }
                });
            }
        });
        // Margins per (set, view).
        let mut all = vec![f64::INFINITY; self.sets.len() * views];
        for (planned, margins) in self.searches.iter().zip(found) {
            let margins = margins.into_inner().unwrap_or_default();
            for (&s, m) in planned.sets.iter().zip(margins) {
                all[s * views + planned.view] = m;
            }
        }
        all
    }

    /// Does the planned work on all cores (the report does not depend on
    /// their number), calling `on_search_done` after each search, from
    /// any thread.
    pub fn run(&self, on_search_done: &(dyn Fn() + Sync)) -> LintReport {
        let c = self.constellation;
        let views = self.views.len();
        let all = self.margins(on_search_done);
        let rows = self
            .sets
            .iter()
            .enumerate()
            .map(|(s, missing)| {
                let mut margins: Vec<f64> = all[s * views..(s + 1) * views].to_vec();
                margins.sort_by(f64::total_cmp);
                let finite = |v: f64| v.is_finite().then_some(v);
                LintRow {
                    missing: missing.iter().map(|&i| c.markers[i].id).collect(),
                    views: margins.len(),
                    ambiguous: margins
                        .iter()
                        .filter(|&&m| m < self.options.tolerance_px)
                        .count(),
                    min_margin_px: margins.first().copied().and_then(finite),
                    median_margin_px: margins.get(margins.len() / 2).copied().and_then(finite),
                }
            })
            .collect();
        LintReport {
            sampled_views: views,
            tolerance_px: self.options.tolerance_px,
            within_working_range: self.options.within_working_range,
            rows,
            symmetries: crate::symmetry::symmetries(c, SYMMETRY_VIEWS, self.options.seed),
        }
    }
}

/// Draws poses from the working range (seeded) until `options.views` see
/// every mark or `DRAWS_PER_VIEW` times as many were drawn: the centres
/// of every mark per kept view, the poses drawn, how many saw at least 4
/// marks and the most any saw.
#[allow(clippy::type_complexity)]
fn sample_views(
    constellation: &Constellation,
    options: &LintOptions,
) -> (Vec<Vec<Point2<f64>>>, usize, usize, usize) {
    let mut rng = Rng::for_stream(options.seed, 0x11_47);
    let mut views = Vec::new();
    let (mut drawn, mut at_least_four, mut most_seen) = (0, 0, 0);
    let max_draws = options.views.saturating_mul(DRAWS_PER_VIEW);
    while views.len() < options.views && drawn < max_draws {
        drawn += 1;
        let pose = constellation
            .working_range
            .sample_object_to_camera(&mut rng);
        let seen = expected_visible_markers(constellation, &pose);
        let count = seen.iter().filter(|p| p.is_some()).count();
        most_seen = most_seen.max(count);
        if count >= 4 {
            at_least_four += 1;
        }
        if let Some(all) = seen.into_iter().collect::<Option<Vec<_>>>() {
            views.push(all);
        }
    }
    (views, drawn, at_least_four, most_seen)
}

/// Samples `views` poses from the working range (seeded) and measures the
/// margin with all marks, each single mark and each pair missing. Marks not
/// facing the camera or off the image in a view are missing anyway; a row
/// counts only the views where exactly its marks are missing by choice and
/// all others are seen. Pairs are skipped when fewer than 4 marks remain.
/// No limit on the work and no error when no view sees every mark (the
/// rows then have no views): [`LintPlan::new`] checks both.
pub fn lint(
    constellation: &Constellation,
    views: usize,
    tolerance_px: f64,
    within_working_range: bool,
    seed: u64,
) -> LintReport {
    let options = LintOptions {
        views,
        tolerance_px,
        within_working_range,
        seed,
    };
    LintPlan::unlimited(constellation, &options).run(&|| {})
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::p3p;

    /// The search as it was before it shared work between sets: one set at
    /// a time, OpenCV's P3P (`SOLVEPNP_AP3P`). The oracle the fast search
    /// must agree with.
    fn reference_margin(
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
        let options = Search::new(constellation, tolerance_px, within_working_range).options;
        let truth: Vec<usize> = observed.iter().map(|c| c.marker).collect();
        let mut best: Option<(f64, Vec<usize>)> = None;
        let mut projected: Vec<Option<Point2<f64>>> = vec![None; n];
        for a in 0..n {
            for b in 0..n {
                for c in 0..n {
                    if a == b || b == c || a == c {
                        continue;
                    }
                    let triple = [(a, i0), (b, i1), (c, i2)].map(|(marker, i)| Correspondence {
                        marker,
                        pixel: observed[i].pixel,
                    });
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
                        if r <= coarse && best.as_ref().is_none_or(|b| r < b.0) {
                            best = Some((r, assignment));
                        }
                    }
                }
            }
        }
        best
    }

    /// Margins of the fast and the reference search agree to this many
    /// pixels: both refine the same alternatives with Levenberg-Marquardt,
    /// from P3P poses that differ by rounding.
    const AGREEMENT_PX: f64 = 1e-6;

    /// Alternatives closer than this many tolerances decide lint's verdicts
    /// (ambiguous below 1, near-symmetric below 3): the fast search must
    /// find every one the reference finds, as close. Some farther ones the
    /// reference finds only from poses that are no P3P solution: OpenCV's
    /// AP3P takes the real parts of complex roots of its quartic as roots,
    /// and the approximate poses they give sometimes land within the
    /// refinement window of an alternative that fits no triple exactly.
    const VERDICT_TOLERANCES: f64 = 3.0;

    fn layout(
        points: &[[f64; 3]],
        normals: Option<&[[f64; 3]]>,
        roll_deg: [f64; 2],
    ) -> Constellation {
        let markers: Vec<String> = points
            .iter()
            .enumerate()
            .map(|(i, [x, y, z])| {
                let normal = normals.map_or([0.0, 0.0, 1.0], |n| n[i]);
                format!(
                    r#"{{"id": {}, "position_mm": [{x}, {y}, {z}], "normal": [{}, {}, {}]}}"#,
                    i + 1,
                    normal[0],
                    normal[1],
                    normal[2]
                )
            })
            .collect();
        let text = format!(
            r#"{{"format": "itertag-constellation/1", "name": "t",
            "marker": {{"appearance": "bright", "diameter_mm": 6.0}},
            "markers": [{}],
            "camera": {{"width": 720, "height": 576, "fx": 1150.0, "fy": 1150.0, "cx": 359.5, "cy": 287.5,
                "distortion": [-0.09, 0.06, 0.0, 0.0, 0.0]}},
            "working_range": {{"distance_mm": [600.0, 900.0], "max_tilt_deg": 30.0,
                "roll_deg": [{}, {}], "max_off_axis_deg": 5.0}}}}"#,
            markers.join(","),
            roll_deg[0],
            roll_deg[1]
        );
        Constellation::from_json_str(&text, std::path::Path::new("t.json")).expect("config")
    }

    fn shipped(name: &str) -> Constellation {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs")
            .join(format!("{name}.json"));
        Constellation::load(&path).expect("shipped config")
    }

    /// Every (set, view) margin of the plan against the reference search
    /// on that set alone: every alternative within [`VERDICT_TOLERANCES`]
    /// is found, as close. Returns how many there were.
    /// A rectangle, a mark on its axis and one off it: with both inner
    /// marks missing its half turn explains every view exactly.
    const RECTANGLE: [[f64; 3]; 6] = [
        [-60.0, -30.0, 0.0],
        [60.0, -30.0, 0.0],
        [60.0, 30.0, 0.0],
        [-60.0, 30.0, 0.0],
        [0.0, 45.0, 0.0],
        [25.0, 10.0, 0.0],
    ];

    fn assert_agrees(c: &Constellation, views: usize, tolerance_px: f64, within: bool) -> usize {
        let options = LintOptions {
            views,
            tolerance_px,
            within_working_range: within,
            seed: 3,
        };
        let plan = LintPlan::unlimited(c, &options);
        assert!(plan.views() > 0, "no view sees every mark");
        let fast = plan.margins(&|| {});
        let mut finite = 0;
        for (s, missing) in plan.sets.iter().enumerate() {
            for (v, points) in plan.views.iter().enumerate() {
                let observed: Vec<Correspondence> = points
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| !missing.contains(i))
                    .map(|(marker, &pixel)| Correspondence { marker, pixel })
                    .collect();
                let want = reference_margin(c, &observed, tolerance_px, within)
                    .map_or(f64::INFINITY, |m| m.0);
                let got = fast[s * plan.views() + v];
                if want < VERDICT_TOLERANCES * tolerance_px {
                    assert!(
                        got <= want + AGREEMENT_PX,
                        "missing {missing:?}, view {v}: reference {want}, fast {got}"
                    );
                    finite += 1;
                }
            }
        }
        finite
    }

    #[test]
    fn the_fast_search_finds_what_the_set_by_set_search_finds() {
        // Irregular, on two levels and a bevel (the knuckle): few or no
        // near alternatives.
        assert_agrees(&shipped("knuckle"), 3, 1.0, true);
        // A rectangle and a mark on its axis: with that mark missing the
        // half turn explains every view; alternatives also with any pose
        // (mirrors of the plane) and at a lax tolerance.
        let c = layout(&RECTANGLE, None, [-180.0, 180.0]);
        let near = assert_agrees(&c, 3, 1.0, true);
        assert!(near > 0, "the rectangle's half turn is found");
        assert_agrees(&c, 2, 3.0, false);
        // The flange with any pose and a lax tolerance: many far
        // alternatives.
        assert_agrees(&shipped("pipe_flange"), 6, 3.0, false);
        // A square ring of eight: rotations with marks missing, and ties
        // between equally wide triples.
        let mut ring = Vec::new();
        for [x, y] in [
            [-1.0, -1.0],
            [0.0, -1.0],
            [1.0, -1.0],
            [1.0, 0.0],
            [1.0, 1.0],
            [0.0, 1.0],
            [-1.0, 1.0],
            [-1.0, 0.0],
        ] {
            ring.push([50.0 * x, 50.0 * y, 0.0]);
        }
        let near = assert_agrees(&layout(&ring, None, [-180.0, 180.0]), 2, 1.0, true);
        assert!(near > 0, "the ring's quarter turns are found");
    }

    #[test]
    fn skipping_short_triples_loses_no_alternative_at_the_nearest_distance() {
        // The rectangle without its two inner marks is explained exactly
        // by its half turn, at the same distance as the truth. With
        // every view at the nearest distance and a tight tolerance, the
        // skipped triples' bound is within about a quarter of the true
        // sides: a bound that is much too strict skips the half turn.
        let mut c = layout(&RECTANGLE, None, [-180.0, 180.0]);
        c.working_range.distance_mm = [1500.0, 1530.0];
        let search = Search::new(&c, 0.25, true);
        assert!(search.nearest_mm > 1000.0, "{}", search.nearest_mm);
        assert_agrees(&c, 3, 0.25, true);
        let options = LintOptions {
            views: 4,
            tolerance_px: 0.25,
            within_working_range: true,
            seed: 5,
        };
        let plan = LintPlan::unlimited(&c, &options);
        let margins = plan.margins(&|| {});
        let inner_missing = plan
            .sets
            .iter()
            .position(|s| s == &[4, 5])
            .expect("the set without marks 5 and 6");
        for v in 0..plan.views() {
            let m = margins[inner_missing * plan.views() + v];
            assert!(m < 0.25, "view {v}: the half turn's margin {m}");
        }
    }

    #[test]
    fn the_widest_triple_avoiding_left_out_points_is_the_widest_of_the_rest() {
        // A grid: many triangles of equal area, so the tie-break matters.
        let mut rng = Rng::new(5);
        for trial in 0..40 {
            let points: Vec<Correspondence> = (0..9)
                .map(|i| Correspondence {
                    marker: i,
                    pixel: if trial % 2 == 0 {
                        Point2::new(
                            f64::from(i as u32 % 3) * 10.0,
                            f64::from(i as u32 / 3) * 10.0,
                        )
                    } else {
                        Point2::new(rng.range(0.0, 100.0), rng.range(0.0, 100.0))
                    },
                })
                .collect();
            let ranked = triples_by_area(&points.iter().map(|c| c.pixel).collect::<Vec<_>>());
            for a in 0..9 {
                for b in a..9 {
                    let left_out = if a == b { vec![a] } else { vec![a, b] };
                    let kept: Vec<usize> = (0..9).filter(|i| !left_out.contains(i)).collect();
                    let rest: Vec<Correspondence> = kept.iter().map(|&i| points[i]).collect();
                    let want = widest_triple(&rest).map(|i| kept[i]);
                    let got = ranked
                        .iter()
                        .find(|(t, _)| t.iter().all(|i| !left_out.contains(i)))
                        .map(|(t, _)| *t);
                    assert_eq!(got, Some(want), "trial {trial}, left out {left_out:?}");
                }
            }
        }
    }

    #[test]
    fn a_view_shares_one_search_between_the_sets_with_the_same_widest_triple() {
        let points: Vec<[f64; 3]> = (0..20)
            .map(|i| {
                let t = f64::from(i) * 2.399_963;
                let r = 12.0 + 3.6 * f64::from(i);
                [r * t.cos(), r * t.sin(), 0.0]
            })
            .collect();
        let c = layout(&points, None, [-45.0, 45.0]);
        let options = LintOptions {
            views: 4,
            tolerance_px: 1.0,
            within_working_range: true,
            seed: 1,
        };
        let plan = LintPlan::new(&c, &options).expect("a plan");
        assert_eq!(plan.views(), 4);
        assert_eq!(plan.sets.len(), 1 + 20 + 190);
        // Only the sets that leave out a mark of the widest triple need
        // another search.
        let per_view = plan.searches() as f64 / 4.0;
        assert!(
            (2.0..=20.0).contains(&per_view),
            "{per_view} searches per view"
        );
        assert_eq!(plan.solves(), plan.searches() as u64 * 20 * 19 * 18);
        // Every set is in exactly one search of each view.
        for v in 0..4 {
            let mut sets: Vec<usize> = plan
                .searches
                .iter()
                .filter(|s| s.view == v)
                .flat_map(|s| s.sets.iter().copied())
                .collect();
            sets.sort_unstable();
            assert_eq!(sets, (0..211).collect::<Vec<_>>());
        }
        let done = AtomicUsize::new(0);
        let report = plan.run(&|| {
            done.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(done.into_inner(), plan.searches(), "progress per search");
        assert_eq!(report.rows.len(), 211);
        assert!(report.rows.iter().all(|r| r.views == 4 && r.ambiguous == 0));
    }

    #[test]
    fn plans_without_a_view_or_too_large_are_refused() {
        let square = [
            [-40.0, -40.0, 0.0],
            [40.0, -40.0, 0.0],
            [40.0, 40.0, 0.0],
            [-40.0, 40.0, 0.0],
            [0.0, 10.0, 0.0],
        ];
        let options = LintOptions {
            views: 10,
            tolerance_px: 1.0,
            within_working_range: true,
            seed: 1,
        };
        // Every normal facing away from the camera.
        let away = [[0.0, 0.0, -1.0]; 5];
        let c = layout(&square, Some(&away), [-45.0, 45.0]);
        match LintPlan::new(&c, &options) {
            Err(e @ PoseError::NoUsableView { .. }) => {
                let text = e.to_string();
                assert!(
                    text.contains("none of the 500 poses")
                        && text.contains("0 of them see at least 4"),
                    "{text}"
                );
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(LintPlan::unlimited(&c, &options).views(), 0);
        let report = lint(&c, 10, 1.0, true, 1);
        assert_eq!(report.sampled_views, 0);
        // No views asked for: none drawn, none usable.
        let none = LintOptions {
            views: 0,
            ..options.clone()
        };
        let c = layout(&square, None, [-45.0, 45.0]);
        assert!(matches!(
            LintPlan::new(&c, &none),
            Err(PoseError::NoUsableView { drawn: 0, .. })
        ));
        // Too many marks for even one view.
        let many: Vec<[f64; 3]> = (0..=MAX_LINT_MARKS)
            .map(|i| {
                [
                    f64::from(i as u32 % 11) * 8.0,
                    f64::from(i as u32 / 11) * 8.0,
                    0.0,
                ]
            })
            .collect();
        let c = layout(&many, None, [-45.0, 45.0]);
        match LintPlan::new(&c, &options) {
            Err(e @ PoseError::TooManyMarksToLint { .. }) => {
                assert!(
                    e.to_string()
                        .contains(&format!("at most {MAX_LINT_MARKS} marks")),
                    "{e}"
                );
            }
            other => panic!("{other:?}"),
        }
        // Sixty marks over a hundred views: fewer views fit.
        let sixty: Vec<[f64; 3]> = (0..60)
            .map(|i| {
                [
                    f64::from(i % 10) * 9.0 - 40.0,
                    f64::from(i / 10) * 9.0 - 25.0,
                    0.0,
                ]
            })
            .collect();
        let c = layout(&sixty, None, [-45.0, 45.0]);
        let hundred = LintOptions {
            views: 100,
            ..options
        };
        match LintPlan::new(&c, &hundred) {
            Err(PoseError::TooLargeToLint {
                views,
                solves,
                limit,
                views_within_limit,
                ..
            }) => {
                assert!(solves > limit && views == 100, "{solves} {views}");
                assert!(
                    (1..100).contains(&views_within_limit),
                    "{views_within_limit}"
                );
                let fewer = LintOptions {
                    views: views_within_limit,
                    ..hundred
                };
                let plan = LintPlan::new(&c, &fewer).expect("fewer views fit");
                assert!(plan.solves() <= MAX_LINT_SOLVES);
            }
            other => panic!("{other:?}"),
        }
    }
}
