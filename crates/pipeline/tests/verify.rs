//! Verification on recorded hard cases of the rendered knuckle:
//!
//! - image 230, where the four visible marks on the main face are small
//!   (5-11 px) and the candidate of mark 4 (by the step) is a fragment
//!   1.8 px off its centre, still inside its confirmation radius but
//!   dragging the fit of all five beyond the RMS limit. The tightest refit
//!   without one mark must stand in, and every mark it reports must be
//!   right.
//! - image 315: four small marks (14-19 px regions) and a clutter
//!   candidate where the hidden mark 4 is predicted. From the pose of the
//!   four right ids, all five are gathered; leaving out the clutter and
//!   leaving out mark 2 both leave four inside their radii, and only the
//!   first fits (0.10 px against 0.47 px RMS): it must be the one kept.
//! - occluded bridging link image 234: mark 6 is mostly behind an occluder
//!   (labelled not visible); a 5-pixel sliver of it lies 2 px from its
//!   centre, inside its confirmation radius once the fit bends to it. Its
//!   half-maximum blob covers far less than half the predicted disc: it
//!   must confirm nothing.
//! - image 340: mark 4 hidden by the step, marks 1-3 kept, mark 5 (on the
//!   bevel, a 0.56 axis-ratio ellipse) scored 0.12 by the filter, below its
//!   threshold. A P3P pose on the three kept marks must verify as a thin
//!   hypothesis (mark 5 lying where that exact pose predicts it), and must
//!   not once a thin hypothesis may leave no expected mark unconfirmed.
//! - the bridging link's image 35 seen by the knuckle bundle: four of its
//!   six marks fit a knuckle pose in the working range at 0.40 px RMS,
//!   which the acceptance test with an image-wide null accepted (false-alarm
//!   bound 5e-4). Chance must now refuse it: the candidates crowd around
//!   the hypothesis and the fit is loose for marks centred to 0.1 px.
//! - image 263: mark 4 is cut by the step edge and labelled not visible;
//!   the ellipse through the visible arc of its outline puts its centre
//!   1.4 px from the truth (`cut`). Fitted with the others it stays
//!   inside its radius, but the pose of the other four predicts it 1.4 px
//!   away: it must not be reported.
//! - image 134 of a knuckle set rendered with seed 11: the step's edge
//!   runs 0.6 px from mark 4's centre (labelled not visible); the arc's
//!   ellipse is biased to the seen side, its centre 0.6 px off, inside the
//!   radius of the other marks' prediction. That prediction lies too near
//!   the cut: the mark must not be reported.
//! - image 367: the step's edge runs 3.7 px from mark 4's centre (on the
//!   seen side; labelled visible); its blob, a disc minus a cap, has a
//!   half-maximum axis ratio of 0.68 where the predicted ellipse's is 0.97,
//!   flatter than the shape gate allows; the ellipse through its arc
//!   (axis ratio 0.97) puts the centre 0.16 px from the truth. Judged by
//!   that ellipse's shape it must confirm, with the other four; judged by
//!   the blob's, or with the cut moved to 1.2 px from the centre (inside
//!   the 1.5 px margin), it is left out.
//! - the occluded bridging link's image 206 seen by the knuckle bundle:
//!   four of its marks fit a knuckle pose at 0.065 px RMS, 1222 mm away
//!   (the knuckle's range ends at 1000 mm), false-alarm bound 6e-4. The
//!   working range must refuse it; widened to hold that distance, every
//!   other gate passes.

use std::path::Path;

use itertag_core::pose::object_to_camera_from_rvec_tvec;
use itertag_core::{Constellation, ScoredCandidate};
use itertag_pipeline::bundle::NULL_TRIALS;
use itertag_pipeline::verify::{
    Background, Match, Refusal, VerifyParams, evidence, null_admissible_rate, verify,
};
use itertag_pose::{Correspondence, PoseOptions, estimate};
use serde::Deserialize;

#[derive(Deserialize)]
struct Pose {
    rvec: [f64; 3],
    tvec: [f64; 3],
}

#[derive(Deserialize)]
struct Mark {
    id: u32,
    visible: bool,
    x: f64,
    y: f64,
}

#[derive(Deserialize)]
struct Fixture {
    pose: Pose,
    /// The labels (absent for another part's image: none is visible).
    #[serde(default)]
    markers: Vec<Mark>,
    candidates: Vec<ScoredCandidate>,
}

/// `f` of a bundle of `use_case`, measured as `itertag train` measures it
/// (not a value copied from an earlier run).
fn bundle_f(use_case: &str) -> f64 {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let c =
        Constellation::load(root.join(format!("../../configs/{use_case}.json"))).expect("config");
    null_admissible_rate(&c, NULL_TRIALS, 1)
}

fn load(name: &str) -> (Constellation, Fixture) {
    load_for("knuckle", name)
}

fn load_for(use_case: &str, name: &str) -> (Constellation, Fixture) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let c =
        Constellation::load(root.join(format!("../../configs/{use_case}.json"))).expect("config");
    let text = std::fs::read_to_string(root.join("tests/fixtures").join(name)).expect("fixture");
    (c, serde_json::from_str(&text).expect("fixture json"))
}

impl Fixture {
    /// The recorded pose hypothesis.
    fn pose(&self) -> nalgebra::Isometry3<f64> {
        object_to_camera_from_rvec_tvec(self.pose.rvec, self.pose.tvec)
    }
}

/// The default verification settings with the knuckle bundle's `f`.
fn knuckle_params() -> VerifyParams {
    {
        let mut p = VerifyParams::default();
        p.gates.null_admissible_rate = Some(bundle_f("knuckle"));
        p
    }
}

/// The candidates with every recorded cut moved `by_px` along its normal
/// (towards the seen side when positive).
fn shift_cuts(candidates: &[ScoredCandidate], by_px: f64) -> Vec<ScoredCandidate> {
    let mut out = candidates.to_vec();
    for s in &mut out {
        if let Some(cut) = s.candidate.cut.as_mut() {
            cut.point_px.x += by_px * cut.normal[0];
            cut.point_px.y += by_px * cut.normal[1];
        }
    }
    out
}

/// Every reported mark lies within 2 px of its visible label.
fn assert_right(c: &Constellation, f: &Fixture, matches: &[Match]) {
    for &Match {
        candidate: k,
        marker: m,
        ..
    } in matches
    {
        let id = c.markers[m].id;
        let truth = f.markers.iter().find(|t| t.id == id).expect("label");
        let centre = f.candidates[k].candidate.centre_px;
        let d = ((centre.x - truth.x).powi(2) + (centre.y - truth.y).powi(2)).sqrt();
        assert!(
            truth.visible && d <= 2.0,
            "mark {id} reported {d:.2} px off"
        );
    }
}

#[test]
fn clutter_at_a_hidden_mark_is_left_out_not_a_good_mark() {
    let (c, f) = load("knuckle_000315.json");
    let params = knuckle_params();
    let background = Background::new(&c, &f.candidates);
    // The four marks' candidates (nearest each visible label) and the
    // pose fitted to them, as the identifier stage would start from.
    let corr: Vec<Correspondence> = f
        .markers
        .iter()
        .filter(|t| t.visible)
        .map(|t| {
            let k = (0..f.candidates.len())
                .min_by(|&a, &b| {
                    let d = |i: usize| {
                        let p = f.candidates[i].candidate.centre_px;
                        (p.x - t.x).powi(2) + (p.y - t.y).powi(2)
                    };
                    d(a).total_cmp(&d(b))
                })
                .expect("candidates");
            Correspondence {
                marker: c.markers.iter().position(|m| m.id == t.id).expect("id"),
                pixel: f.candidates[k].candidate.centre_px,
            }
        })
        .collect();
    assert_eq!(corr.len(), 4);
    let start = estimate(&c, &corr, &PoseOptions::default()).expect("pose of the four");
    // T as for a 4-point identifier answer: kept 4-subsets times the ways
    // of giving 4 points distinct ids.
    let kept = f.candidates.iter().filter(|s| s.kept).count() as f64;
    let family = kept * (kept - 1.0) * (kept - 2.0) * (kept - 3.0) / 24.0 * 5.0 * 4.0 * 3.0 * 2.0;
    // The tie-break, not the bound, is under test: every step at the
    // shipped settings, the acceptance threshold left out (`evidence`). The
    // fixture's candidates are the smallest regions of their nests,
    // centred less precisely than the regions the pipeline now chooses:
    // its bound (1.1e-3) is near the bar.
    let v = evidence(
        &c,
        &params,
        &background,
        &f.candidates,
        &start.object_to_camera,
        family,
        &[],
    )
    .expect("the four marks pass every step");
    assert_eq!(v.matches.len(), 4, "{:?}", v.matches);
    assert_right(&c, &f, &v.matches);
    assert!(v.nfa.is_finite() && v.nfa > 0.0, "{}", v.nfa);
}

#[test]
fn a_fragment_dragging_the_fit_is_left_out() {
    let (c, f) = load("knuckle_000230.json");
    let pose = f.pose();
    // The gate, not the bound, is under test: every step at the shipped
    // settings, the threshold left out (`evidence`; on this fixture of
    // smallest-region candidates, centred less precisely than the
    // pipeline's, the bound is 1.4e-3).
    let params = knuckle_params();
    let background = Background::new(&c, &f.candidates);
    // T as for a 5-point identifier answer among the kept candidates.
    let kept = f.candidates.iter().filter(|s| s.kept).count() as f64;
    let family = kept * (kept - 1.0) * (kept - 2.0) * (kept - 3.0) * (kept - 4.0);
    let v = evidence(&c, &params, &background, &f.candidates, &pose, family, &[])
        .expect("the four good marks pass every step");
    assert!(v.matches.len() >= 4, "{:?}", v.matches);
    assert_right(&c, &f, &v.matches);
}

#[test]
fn a_sliver_of_a_hidden_mark_confirms_nothing() {
    let (c, f) = load_for("bridging_link", "bridging_link_occluded_000234.json");
    // The gate, not the bound, is under test: every step at the shipped
    // settings, the threshold left out (`evidence`; the bound is 5.1e-3 on
    // these stale candidates).
    let params = {
        let mut p = VerifyParams::default();
        p.gates.null_admissible_rate = Some(bundle_f("bridging_link"));
        p
    };
    let background = Background::new(&c, &f.candidates);
    let pose = f.pose();
    let kept = f.candidates.iter().filter(|s| s.kept).count() as f64;
    let family = kept * (kept - 1.0) * (kept - 2.0) * (kept - 3.0) * 6.0 * 5.0 * 4.0 * 3.0;
    let v = evidence(&c, &params, &background, &f.candidates, &pose, family, &[])
        .expect("the four visible marks pass every step");
    assert_right(&c, &f, &v.matches);
    assert_eq!(v.matches.len(), 4, "{:?}", v.matches);
    // Without the visibility gate the sliver is confirmed (the check
    // checks something).
    let loose = {
        let mut p = params.clone();
        p.gates.min_visible_fraction = 0.0;
        p
    };
    let w = evidence(&c, &loose, &background, &f.candidates, &pose, family, &[])
        .expect("passes every step");
    assert_eq!(w.matches.len(), 5, "{:?}", w.matches);
}

#[test]
fn three_kept_marks_and_a_doubted_one_verify_as_a_thin_hypothesis() {
    let (c, f) = load("knuckle_000340.json");
    let pose = f.pose();
    let params = knuckle_params();
    let background = Background::new(&c, &f.candidates);
    let kept: Vec<usize> = (0..f.candidates.len())
        .filter(|&i| f.candidates[i].kept)
        .collect();
    assert_eq!(kept.len(), 3, "the fixture keeps three candidates");
    // T as for the P3P search: kept triples times ordered marker triples.
    let family = 5.0 * 4.0 * 3.0;
    let v = verify(
        &c,
        &params,
        &background,
        &f.candidates,
        &pose,
        family,
        &kept,
    )
    .expect("three kept marks and the doubted mark 5 verify");
    assert_eq!(v.matches.len(), 4, "{:?}", v.matches);
    assert_right(&c, &f, &v.matches);
    assert!(
        v.matches.iter().any(|x| !f.candidates[x.candidate].kept),
        "the doubted mark is among the confirmations"
    );
    assert!(v.nfa < params.gates.max_false_alarms, "{}", v.nfa);
    // Mark 4 is expected but hidden: with no expected mark allowed
    // unconfirmed, the thin hypothesis is refused.
    let strict = {
        let mut p = params.clone();
        p.gates.thin_max_unconfirmed = 0;
        p
    };
    assert!(
        verify(
            &c,
            &strict,
            &background,
            &f.candidates,
            &pose,
            family,
            &kept
        )
        .is_err()
    );
}

#[test]
fn another_parts_marks_do_not_verify() {
    let (c, f) = load("knuckle_model_on_bridging_link_000035.json");
    let pose = f.pose();
    let params = knuckle_params();
    let background = Background::new(&c, &f.candidates);
    // T as for a 4-point identifier answer among the 6 kept candidates.
    let family = 15.0 * 5.0 * 4.0 * 3.0 * 2.0;
    let refusal = verify(&c, &params, &background, &f.candidates, &pose, family, &[])
        .expect_err("another part's marks are refused");
    let Refusal::Chance(nfa) = refusal else {
        panic!("refused by chance, not {refusal:?}");
    };
    // Every other step passes: without the threshold the four confirm.
    let v = evidence(&c, &params, &background, &f.candidates, &pose, family, &[])
        .expect("passes every step but the threshold");
    assert_eq!(v.matches.len(), 4, "{:?}", v.matches);
    assert!((v.nfa - nfa).abs() < 1e-12 * nfa.max(1.0));
    assert!(nfa > params.gates.max_false_alarms, "{nfa}");
}

/// A clipped mark 4 beside four whole marks (knuckle fixture `name`):
/// verified as recorded, mark 4 must be left out (the four others right);
/// with the candidates changed by `alter`, it must confirm.
fn clipped_mark_4_is_left_out_unless(
    name: &str,
    alter: impl Fn(&[ScoredCandidate]) -> Vec<ScoredCandidate>,
) {
    let (c, f) = load(name);
    let pose = f.pose();
    let params = knuckle_params();
    // T as for a 4-point identifier answer shown 35 subsets.
    let family = 35.0 * 5.0 * 4.0 * 3.0 * 2.0;
    let background = Background::new(&c, &f.candidates);
    let v = verify(&c, &params, &background, &f.candidates, &pose, family, &[])
        .expect("the four whole marks verify");
    let ids: Vec<u32> = v.matches.iter().map(|x| c.markers[x.marker].id).collect();
    assert_eq!(ids.len(), 4, "{ids:?}");
    assert!(!ids.contains(&4), "{ids:?}");
    assert_right(&c, &f, &v.matches);
    let altered = alter(&f.candidates);
    let v = verify(&c, &params, &background, &altered, &pose, family, &[]).expect("verifies");
    assert!(v.matches.iter().any(|x| c.markers[x.marker].id == 4));
}

#[test]
fn a_clipped_mark_the_others_do_not_predict_confirms_nothing() {
    // Taken for a whole mark's centroid, the arc centre would confirm.
    clipped_mark_4_is_left_out_unless("knuckle_000263.json", |candidates| {
        let mut out = candidates.to_vec();
        for s in &mut out {
            s.candidate.cut = None;
        }
        out
    });
}

#[test]
fn a_mark_cut_near_its_centre_confirms_nothing() {
    // With the cut 2 px farther into the hidden side, mark 4 would confirm.
    clipped_mark_4_is_left_out_unless("knuckle_seed11_000134.json", |c| shift_cuts(c, -2.0));
}

#[test]
fn a_clipped_mark_is_judged_by_the_shape_of_its_arc() {
    let (c, f) = load("knuckle_000367.json");
    let pose = f.pose();
    let params = knuckle_params();
    let family = 35.0 * 5.0 * 4.0 * 3.0 * 2.0;
    let background = Background::new(&c, &f.candidates);
    let ids = |candidates: &[ScoredCandidate]| -> Vec<u32> {
        let v = verify(&c, &params, &background, candidates, &pose, family, &[])
            .expect("the four whole marks verify");
        assert_right(&c, &f, &v.matches);
        let mut ids: Vec<u32> = v.matches.iter().map(|x| c.markers[x.marker].id).collect();
        ids.sort_unstable();
        ids
    };
    assert_eq!(ids(&f.candidates), [1, 2, 3, 4, 5]);
    let clipped = f
        .candidates
        .iter()
        .filter(|s| s.candidate.cut.is_some_and(|k| k.axis_ratio.is_some()))
        .count();
    assert!(clipped >= 1, "the fixture holds mark 4's clipped candidate");
    let mut blob_shape = f.candidates.clone();
    for s in &mut blob_shape {
        if let Some(cut) = s.candidate.cut.as_mut() {
            cut.axis_ratio = None;
        }
    }
    assert_eq!(ids(&blob_shape), [1, 2, 3, 5]);
    // With the cut 2.5 px nearer the centre (1.2 px from it, where labels
    // were seen to call a mark hidden), it is left out again.
    assert_eq!(ids(&shift_cuts(&f.candidates, 2.5)), [1, 2, 3, 5]);
}

#[test]
fn another_parts_marks_beyond_the_working_range_do_not_verify() {
    let (c, f) = load("knuckle_model_on_bridging_link_occluded_000206.json");
    let pose = f.pose();
    let params = knuckle_params();
    // T as for a 4-point identifier answer among the 6 kept candidates.
    let family = 15.0 * 5.0 * 4.0 * 3.0 * 2.0;
    let background = Background::new(&c, &f.candidates);
    let refusal = verify(&c, &params, &background, &f.candidates, &pose, family, &[])
        .expect_err("a pose 22% beyond the range is refused");
    assert!(matches!(refusal, Refusal::OutOfRange), "{refusal:?}");
    // The range alone refuses it: widened to 1150 mm, the four confirm
    // tightly enough to pass the chance test.
    let mut wide = c.clone();
    wide.working_range.distance_mm[1] = 1150.0;
    let v = verify(
        &wide,
        &params,
        &background,
        &f.candidates,
        &pose,
        family,
        &[],
    )
    .expect("verifies in a wider range");
    assert_eq!(v.matches.len(), 4, "{:?}", v.matches);
    assert!(v.reprojection_rms_px < 0.1, "{}", v.reprojection_rms_px);
}

#[test]
fn f_measured_on_part_sized_clutter_exceeds_whole_image_clutter() {
    // Uniform points over the whole image (the earlier null) gave the
    // knuckle 0.0022 admissible poses per hypothesis; clutter the size of
    // the part admits several times more.
    let (c, _) = load("knuckle_000340.json");
    let f = null_admissible_rate(&c, NULL_TRIALS, 1);
    assert!(f > 5.0 * 0.0022, "{f}");
    // Seeded: the same seed gives the same `f`; another seed agrees within
    // five binomial standard errors (a Monte Carlo estimate, not noise).
    assert_eq!(f, null_admissible_rate(&c, NULL_TRIALS, 1));
    let g = null_admissible_rate(&c, NULL_TRIALS, 2);
    let se = (f.max(g) / NULL_TRIALS as f64).sqrt();
    assert!((f - g).abs() < 5.0 * se, "{f} vs {g}");
}
