//! Verification on a recorded hard case: rendered knuckle image 230, where
//! the four visible marks on the main face are small (5-11 px) and the
//! candidate of mark 4 (by the step) is a fragment 1.8 px off its centre,
//! still inside its confirmation radius but dragging the fit of all five
//! beyond the RMS limit. The tightest refit without one mark must stand
//! in, and every mark it reports must be right.

use std::path::Path;

use itertag_core::pose::object_to_camera_from_rvec_tvec;
use itertag_core::{Constellation, ScoredCandidate};
use itertag_pipeline::verify::{Background, VerifyParams, verify};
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

#[test]
fn a_fragment_dragging_the_fit_is_left_out() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let c = Constellation::load(root.join("../../configs/knuckle.json")).expect("config");
    let text =
        std::fs::read_to_string(root.join("tests/fixtures/knuckle_000230.json")).expect("fixture");
    let f: Fixture = serde_json::from_str(&text).expect("fixture json");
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
    for &(k, m) in &v.matches {
        let id = c.markers[m].id;
        let truth = f.markers.iter().find(|t| t.id == id).expect("label");
        let centre = f.candidates[k].candidate.centre_px;
        let d = ((centre.x - truth.x).powi(2) + (centre.y - truth.y).powi(2)).sqrt();
        assert!(
            truth.visible && d <= 2.0,
            "mark {id} reported {d:.2} px off"
        );
    }
    assert!(v.nfa < params.max_false_alarms, "{}", v.nfa);
}
