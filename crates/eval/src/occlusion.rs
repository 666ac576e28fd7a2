//! Table III: how identification copes with one mark missing.
//!
//! Over views where every mark was detected: identify all of them (the
//! "all present" column), then, for each mark `k`, drop its detection and
//! identify the rest; a view counts as right when every remaining mark gets
//! its right id (a rejection counts as not right). For each such case the
//! geometry decides whether it could be right at all: when another
//! assignment of ids, with some physical pose, puts the same marks within
//! `ambiguity_tolerance_px` of the same points
//! ([`itertag_pose::ambiguity::margin`]; alternatives within the working
//! range only), the case is *indistinguishable*
//! and counted separately, so the report names the layouts' blind spots
//! from the geometry instead of blaming the identifier for them.
//!
//! Two ways to judge a case: [`occlusion_table`] judges an identifier's
//! answer for the given points alone (synthetic views, the identifier
//! without verification); [`image_rule_table`] judges a whole frame by the
//! data contract's image rule ([`itertag_core::metrics::judge_identification`]),
//! which `evaluate` uses for its Table III: every candidate near mark k's
//! label removed ([`without_mark`]), the rest identified and verified, and
//! an extra id reported on clutter is a failure.

use serde::Serialize;

use nalgebra::Point2;

use itertag_core::metrics::{Judgement, judge_identification};
use itertag_core::{Constellation, ImageLabel};
use itertag_pose::Correspondence;
use itertag_pose::ambiguity::margin;

use itertag_pipeline::parallel;

/// Counts for one column of Table III.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Cell {
    /// Views evaluated.
    pub views: usize,
    /// Views where every remaining mark got its right id.
    pub right: usize,
    /// Views not answered rightly that are geometrically
    /// indistinguishable (the geometry is only consulted for failures).
    pub indistinguishable: usize,
    /// Right views among the distinguishable ones.
    pub right_distinguishable: usize,
    /// Views where an identification was reported and some id was wrong
    /// (a rejection is neither right nor wrong).
    pub wrong: usize,
    /// Views identified with no wrong marker but fewer than 4 right ones
    /// (image rule only; neither right nor wrong).
    pub too_few: usize,
}

impl Cell {
    /// True correspondence rate, right / views (`None` without views).
    pub fn rate(&self) -> Option<f64> {
        (self.views > 0).then(|| self.right as f64 / self.views as f64)
    }

    /// Rate over the distinguishable views only.
    pub fn rate_distinguishable(&self) -> Option<f64> {
        let n = self.views - self.indistinguishable;
        (n > 0).then(|| self.right_distinguishable as f64 / n as f64)
    }

    fn add(&mut self, other: &Cell) {
        self.views += other.views;
        self.right += other.right;
        self.indistinguishable += other.indistinguishable;
        self.right_distinguishable += other.right_distinguishable;
        self.wrong += other.wrong;
        self.too_few += other.too_few;
    }
}

/// Table III for one identification procedure.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct OcclusionTable {
    /// All marks present.
    pub all_present: Cell,
    /// `(id, cell)` with mark `id` missing, in config order.
    pub missing: Vec<(u32, Cell)>,
}

/// What an identification procedure answers for a set of points: for each
/// point the marker index (config order) it was given, `None` for a point
/// it did not report; `None` overall when it declines (rejects the view).
pub type Answer = Option<Vec<Option<usize>>>;

fn judge(
    constellation: &Constellation,
    observed: &[Correspondence],
    answer: &Answer,
    tolerance_px: f64,
) -> Cell {
    let right = answer.as_ref().is_some_and(|a| {
        a.len() == observed.len() && a.iter().zip(observed).all(|(m, o)| *m == Some(o.marker))
    });
    let wrong = answer.as_ref().is_some_and(|a| {
        a.iter()
            .zip(observed)
            .any(|(m, o)| m.is_some_and(|m| m != o.marker))
    });
    // The geometry is consulted for the failures only (it is costly): a
    // right answer shows the case was distinguishable.
    let indistinguishable = !right
        && margin(constellation, observed, tolerance_px, true)
            .is_some_and(|(m, _)| m < tolerance_px);
    Cell {
        views: 1,
        right: usize::from(right),
        indistinguishable: usize::from(indistinguishable),
        right_distinguishable: usize::from(right && !indistinguishable),
        wrong: usize::from(wrong),
        too_few: 0,
    }
}

/// Computes Table III over `views`, each holding every constellation mark
/// once (any order). `identify(view_index, observed)` answers for the
/// observed correspondences (the truth is in them; a procedure must only
/// look at the pixels, or at its own data for that view).
pub fn occlusion_table(
    constellation: &Constellation,
    views: &[Vec<Correspondence>],
    identify: impl Fn(usize, &[Correspondence]) -> Answer + Sync,
    ambiguity_tolerance_px: f64,
    threads: usize,
) -> OcclusionTable {
    let n = constellation.markers.len();
    let indexed: Vec<(usize, &Vec<Correspondence>)> = views.iter().enumerate().collect();
    let per_view: Vec<(Cell, Vec<Cell>)> = parallel::map(&indexed, threads, |&(v, view)| {
        let all = judge(
            constellation,
            view,
            &identify(v, view),
            ambiguity_tolerance_px,
        );
        let missing = (0..n)
            .map(|k| {
                let rest: Vec<Correspondence> =
                    view.iter().filter(|c| c.marker != k).copied().collect();
                if rest.len() != n - 1 {
                    return Cell::default();
                }
                judge(
                    constellation,
                    &rest,
                    &identify(v, &rest),
                    ambiguity_tolerance_px,
                )
            })
            .collect();
        (all, missing)
    });
    OcclusionTable::sum(constellation, &per_view)
}

impl OcclusionTable {
    /// The table of per-view cells: `(all present, one cell per mark
    /// missing in config order)` for each view, summed.
    fn sum(constellation: &Constellation, per_view: &[(Cell, Vec<Cell>)]) -> Self {
        let mut table = OcclusionTable {
            all_present: Cell::default(),
            missing: constellation
                .markers
                .iter()
                .map(|m| (m.id, Cell::default()))
                .collect(),
        };
        for (all, missing) in per_view {
            table.all_present.add(all);
            for (slot, cell) in table.missing.iter_mut().zip(missing) {
                slot.1.add(cell);
            }
        }
        table
    }
}

/// An [`Answer`] from an identifier that names every point (`ids` by point).
pub fn answer_from_ids(constellation: &Constellation, ids: &[u32]) -> Answer {
    Some(
        ids.iter()
            .map(|id| constellation.markers.iter().position(|m| m.id == *id))
            .collect(),
    )
}

/// The candidates left when mark `id` is removed from a frame: the indices
/// of `centres` farther than mark `id`'s match tolerance from its label
/// (every candidate within it goes, fragments included). With no labelled
/// centre for the mark nothing is removed.
pub fn without_mark(
    constellation: &Constellation,
    label: &ImageLabel,
    centres: &[Point2<f64>],
    id: u32,
    tolerance_override_px: Option<f64>,
) -> Vec<usize> {
    let Some(truth) = label.marker(id).and_then(|m| m.centre_px) else {
        return (0..centres.len()).collect();
    };
    let tol = tolerance_override_px.unwrap_or_else(|| label.match_tolerance_px(constellation, id));
    (0..centres.len())
        .filter(|&i| (centres[i] - truth).norm() > tol)
        .collect()
}

/// Judges one Table III case of a frame by the image rule: every
/// candidate within the match tolerance of mark `removed`'s label is taken
/// out ([`without_mark`]), `identify` is given the indices (into
/// `centres`) of the rest and answers the reported markers `(id, centre)`,
/// or `None` when it rejects; the answer is judged over the whole frame
/// (mark `removed` is not required, an id reported on clutter is wrong).
pub fn judge_case(
    constellation: &Constellation,
    label: &ImageLabel,
    centres: &[Point2<f64>],
    removed: u32,
    tolerance_override_px: Option<f64>,
    identify: impl FnOnce(&[usize]) -> Option<Vec<(u32, Point2<f64>)>>,
) -> Judgement {
    let keep = without_mark(
        constellation,
        label,
        centres,
        removed,
        tolerance_override_px,
    );
    match identify(&keep) {
        None => Judgement::NotIdentified,
        Some(reported) => {
            judge_identification(constellation, label, true, &reported, tolerance_override_px)
        }
    }
}

fn image_rule_cell(
    constellation: &Constellation,
    observed: &[Correspondence],
    judgement: Judgement,
    tolerance_px: f64,
) -> Cell {
    let right = judgement == Judgement::Right;
    let indistinguishable = !right
        && margin(constellation, observed, tolerance_px, true)
            .is_some_and(|(m, _)| m < tolerance_px);
    Cell {
        views: 1,
        right: usize::from(right),
        indistinguishable: usize::from(indistinguishable),
        right_distinguishable: usize::from(right && !indistinguishable),
        wrong: usize::from(judgement == Judgement::Wrong),
        too_few: usize::from(judgement == Judgement::TooFew),
    }
}

/// Table III by the image rule over whole frames. `views[v]` holds, for
/// every constellation mark of frame `v`, the candidate matching it (used
/// only for the geometric indistinguishability of failures); `judge(v, removed)` runs
/// the identification on frame `v` with marker index `removed` (config
/// order) taken out, or nothing for the "all present" column, and judges
/// the answer by the image rule.
pub fn image_rule_table(
    constellation: &Constellation,
    views: &[Vec<Correspondence>],
    judge: impl Fn(usize, Option<usize>) -> Judgement + Sync,
    ambiguity_tolerance_px: f64,
    threads: usize,
) -> OcclusionTable {
    let n = constellation.markers.len();
    let indexed: Vec<(usize, &Vec<Correspondence>)> = views.iter().enumerate().collect();
    let per_view: Vec<(Cell, Vec<Cell>)> = parallel::map(&indexed, threads, |&(v, view)| {
        let all = image_rule_cell(constellation, view, judge(v, None), ambiguity_tolerance_px);
        let missing = (0..n)
            .map(|k| {
                let rest: Vec<Correspondence> =
                    view.iter().filter(|c| c.marker != k).copied().collect();
                image_rule_cell(
                    constellation,
                    &rest,
                    judge(v, Some(k)),
                    ambiguity_tolerance_px,
                )
            })
            .collect();
        (all, missing)
    });
    OcclusionTable::sum(constellation, &per_view)
}

#[cfg(test)]
mod tests {
    use super::*;
    use itertag_core::{MarkerLabel, Split};

    fn knuckle() -> Constellation {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/knuckle.json");
        Constellation::load(path).expect("shipped config")
    }

    /// Marks 1..=5 at x = 100, ..., 500 (y = 50), all visible; no pose, so
    /// every match tolerance is 3 px.
    fn label() -> ImageLabel {
        ImageLabel {
            file: "f.png".into(),
            split: Split::Test,
            object_to_camera: None,
            pose_group: None,
            markers: (1..=5)
                .map(|id| MarkerLabel {
                    id,
                    centre_px: Some(Point2::new(f64::from(id) * 100.0, 50.0)),
                    visible: true,
                    difficult: false,
                })
                .collect(),
            labelled: true,
        }
    }

    /// What a stand-in identification reports for the given candidates.
    type Reported = Option<Vec<(u32, Point2<f64>)>>;

    fn p(x: f64) -> Point2<f64> {
        Point2::new(x, 50.0)
    }

    /// Candidates: every mark, a fragment of mark 1 (2 px off), a blob
    /// 4 px from mark 1 (outside its tolerance) and clutter at x = 650.
    fn centres() -> Vec<Point2<f64>> {
        vec![
            p(100.0),
            p(200.0),
            p(300.0),
            p(400.0),
            p(500.0),
            p(102.0),
            p(104.0),
            p(650.0),
        ]
    }

    /// An oracle: the id of each given candidate's labelled mark within
    /// 3 px, nothing for the others.
    fn oracle(given: &[usize]) -> Vec<(u32, Point2<f64>)> {
        let c = centres();
        given
            .iter()
            .filter_map(|&i| {
                let id = ((c[i].x / 100.0).round() as u32).clamp(1, 9);
                ((c[i].x - f64::from(id) * 100.0).abs() <= 3.0).then_some((id, c[i]))
            })
            .collect()
    }

    #[test]
    fn every_candidate_near_the_removed_mark_goes_fragments_included() {
        let (c, l) = (knuckle(), label());
        assert_eq!(
            without_mark(&c, &l, &centres(), 1, None),
            vec![1, 2, 3, 4, 6, 7]
        );
        assert_eq!(
            without_mark(&c, &l, &centres(), 3, None),
            vec![0, 1, 3, 4, 5, 6, 7]
        );
        // With a wider tolerance the 4 px blob goes too.
        assert_eq!(
            without_mark(&c, &l, &centres(), 1, Some(5.0)),
            vec![1, 2, 3, 4, 7]
        );
    }

    #[test]
    fn table_three_cases_are_judged_by_the_image_rule() {
        let (c, l) = (knuckle(), label());
        let case = |removed: u32, f: &dyn Fn(&[usize]) -> Reported| {
            judge_case(&c, &l, &centres(), removed, None, f)
        };
        // The other four found: right (mark 1 is not required).
        assert_eq!(case(1, &|g| Some(oracle(g))), Judgement::Right);
        // The identifier never sees mark 1 or its fragment.
        assert_eq!(
            case(1, &|g| {
                assert!(!g.contains(&0) && !g.contains(&5), "{g:?}");
                Some(oracle(g))
            }),
            Judgement::Right
        );
        // An extra id on clutter, or on the blob beyond the tolerance: wrong.
        assert_eq!(
            case(1, &|g| {
                let mut r = oracle(g);
                r.push((1, p(650.0)));
                Some(r)
            }),
            Judgement::Wrong
        );
        assert_eq!(
            case(1, &|g| {
                let mut r = oracle(g);
                r.push((1, p(104.0)));
                Some(r)
            }),
            Judgement::Wrong
        );
        // Two of the rest swapped: wrong.
        assert_eq!(
            case(5, &|_| Some(vec![
                (2, p(100.0)),
                (1, p(200.0)),
                (3, p(300.0)),
                (4, p(400.0))
            ])),
            Judgement::Wrong
        );
        // Three right and nothing wrong: too few, neither right nor wrong.
        assert_eq!(
            case(2, &|g| Some(oracle(g).into_iter().take(3).collect())),
            Judgement::TooFew
        );
        // A rejection.
        assert_eq!(case(4, &|_| None), Judgement::NotIdentified);
    }

    #[test]
    fn image_rule_cells_count_right_wrong_and_too_few() {
        let c = knuckle();
        let pose = itertag_core::pose::object_to_camera_from_rvec_tvec(
            [std::f64::consts::PI, 0.0, 0.0],
            [0.0, 0.0, 650.0],
        );
        let view: Vec<Correspondence> = itertag_core::dataset::project_markers(&c, &pose)
            .iter()
            .enumerate()
            .map(|(marker, px)| Correspondence {
                marker,
                pixel: px.expect("in front"),
            })
            .collect();
        let views = vec![view.clone(), view.clone(), view];
        // View 0 always right; view 1 wrong without marker 0, too few
        // without marker 1, rejected without the others; view 2 right but
        // without marker 2.
        let judge = |v: usize, removed: Option<usize>| match (v, removed) {
            (0, _) | (1, None) | (2, None) => Judgement::Right,
            (1, Some(0)) => Judgement::Wrong,
            (1, Some(1)) => Judgement::TooFew,
            (1, Some(_)) | (2, Some(2)) => Judgement::NotIdentified,
            (2, Some(_)) => Judgement::Right,
            _ => unreachable!(),
        };
        let t = image_rule_table(&c, &views, judge, 1.0, 1);
        assert_eq!(t.all_present.views, 3);
        assert_eq!(t.all_present.rate(), Some(1.0));
        let cell = |k: usize| t.missing[k].1;
        assert_eq!((cell(0).right, cell(0).wrong, cell(0).too_few), (2, 1, 0));
        assert_eq!((cell(1).right, cell(1).wrong, cell(1).too_few), (2, 0, 1));
        assert_eq!((cell(2).right, cell(2).wrong, cell(2).too_few), (1, 0, 0));
        assert_eq!(cell(2).rate(), Some(1.0 / 3.0));
        assert_eq!(cell(3).rate(), Some(2.0 / 3.0));
        assert_eq!(t.missing[0].0, c.markers[0].id);
    }
}
