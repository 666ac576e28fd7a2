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

use std::path::Path;

use itertag_core::pose::object_to_camera_from_rvec_tvec;
use itertag_core::{Constellation, ScoredCandidate};
use itertag_pipeline::verify::{Background, VerifyParams, verify};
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
    markers: Vec<Mark>,
    candidates: Vec<ScoredCandidate>,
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

/// Every reported mark lies within 2 px of its visible label.
fn assert_right(c: &Constellation, f: &Fixture, matches: &[(usize, usize)]) {
    for &(k, m) in matches {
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
    let params = VerifyParams {
        null_admissible_rate: Some(0.0022),
        ..VerifyParams::default()
    };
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
    let kept = f.candidates.iter().filter(|s| s.kept).count() as f64;
    let family = kept * (kept - 1.0) * (kept - 2.0) * (kept - 3.0) * 5.0 * 4.0 * 3.0 * 2.0;
    let v = verify(
        &c,
        &params,
        &background,
        &f.candidates,
        &start.object_to_camera,
        family,
    )
    .expect("the four marks verify");
    assert_eq!(v.matches.len(), 4, "{:?}", v.matches);
    assert_right(&c, &f, &v.matches);
    assert!(v.nfa < params.max_false_alarms, "{}", v.nfa);
}

#[test]
fn a_fragment_dragging_the_fit_is_left_out() {
    let (c, f) = load("knuckle_000230.json");
    let pose = object_to_camera_from_rvec_tvec(f.pose.rvec, f.pose.tvec);
    let params = VerifyParams {
        null_admissible_rate: Some(0.0022),
        ..VerifyParams::default()
    };
    let background = Background::new(&c, &f.candidates);
    // T as for a 5-point identifier answer among the kept candidates.
    let kept = f.candidates.iter().filter(|s| s.kept).count() as f64;
    let family = kept * (kept - 1.0) * (kept - 2.0) * (kept - 3.0) * (kept - 4.0);
    let v = verify(&c, &params, &background, &f.candidates, &pose, family)
        .expect("the four good marks verify");
    assert!(v.matches.len() >= 4, "{:?}", v.matches);
    assert_right(&c, &f, &v.matches);
    assert!(v.nfa < params.max_false_alarms, "{}", v.nfa);
}

#[test]
fn a_sliver_of_a_hidden_mark_confirms_nothing() {
    let (c, f) = load_for("bridging_link", "bridging_link_occluded_000234.json");
    let params = VerifyParams {
        null_admissible_rate: Some(0.0022),
        ..VerifyParams::default()
    };
    let background = Background::new(&c, &f.candidates);
    let pose = object_to_camera_from_rvec_tvec(f.pose.rvec, f.pose.tvec);
    let kept = f.candidates.iter().filter(|s| s.kept).count() as f64;
    let family = kept * (kept - 1.0) * (kept - 2.0) * (kept - 3.0) * 6.0 * 5.0 * 4.0 * 3.0;
    let v = verify(&c, &params, &background, &f.candidates, &pose, family)
        .expect("the four visible marks verify");
    assert_right(&c, &f, &v.matches);
    assert_eq!(v.matches.len(), 4, "{:?}", v.matches);
    // Without the visibility gate the sliver is confirmed (the check
    // checks something).
    let loose = VerifyParams {
        min_visible_fraction: 0.0,
        ..params.clone()
    };
    let w = verify(&c, &loose, &background, &f.candidates, &pose, family).expect("verifies");
    assert_eq!(w.matches.len(), 5, "{:?}", w.matches);
}
