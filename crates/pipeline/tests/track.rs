//! The tracker on the committed real video frames
//! (`tests/fixtures/four_dots_video`): a prior only says where to look,
//! so a wrong one is corrected (the frame's own evidence gives the ids) or
//! costs a full detection, and is never reported; a sequence is tracked
//! at least as well as it is detected frame by frame.

use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use itertag_candidates::read_image;
use itertag_core::{Dataset, ImageLabel, Split};
use itertag_pipeline::verify::Method;
use itertag_pipeline::{DetectOptions, DetectionResult, Pipeline, Prior, Status, Tracker};

mod common;

/// The contract's match tolerance floor, pixels (the dots are 20-30 px
/// across).
const TOLERANCE_PX: f64 = 2.0;

fn video() -> (Dataset, Pipeline) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/four_dots_video");
    let dataset = Dataset::load(&root).expect("the committed video frames");
    let pipeline = Pipeline::new(common::train_bundle(&dataset));
    (dataset, pipeline)
}

/// Whether an identified result is right by the labels: every reported
/// marker at its own id's labelled centre, at least 4 of them. Panics on a
/// wrong one (the one thing a tracker must never do).
fn judge(label: &ImageLabel, r: &DetectionResult, what: &str) -> bool {
    if r.status != Status::Identified {
        return false;
    }
    for m in &r.markers {
        let truth = label.marker(m.id).expect("every id is labelled");
        let c = truth.centre_px.expect("labelled centre");
        assert!(
            truth.visible && (m.x - c.x).hypot(m.y - c.y) <= TOLERANCE_PX,
            "{what}: {}: id {} reported at ({:.1}, {:.1}), labelled at ({:.1}, {:.1}) (method {:?})",
            label.file,
            m.id,
            m.x,
            m.y,
            c.x,
            c.y,
            r.method
        );
    }
    r.markers.len() >= 4
}

/// A rotation by `deg` degrees about the object's z axis (the marks'
/// normal): the 4-dot rectangle's marks land on one another's places.
fn spun(pose: &Isometry3<f64>, deg: f64) -> Isometry3<f64> {
    pose * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians())
}

/// The pose moved in the camera frame by `(dx, dy, 0)` mm.
fn moved(pose: &Isometry3<f64>, dx: f64, dy: f64) -> Isometry3<f64> {
    Translation3::new(dx, dy, 0.0) * pose
}

#[test]
fn a_wrong_prior_is_corrected_or_rejected_never_reported() {
    let (dataset, pipeline) = video();
    let tests: Vec<&ImageLabel> = dataset
        .images
        .iter()
        .filter(|i| i.split == Split::Test)
        .collect();
    let poses: Vec<Isometry3<f64>> = tests
        .iter()
        .map(|l| l.object_to_camera.expect("labelled pose"))
        .collect();
    // (name, the prior for frame k from its labelled pose)
    type Wrong = fn(&[Isometry3<f64>], usize) -> Isometry3<f64>;
    let priors: [(&str, Wrong); 5] = [
        ("right", |p, k| p[k]),
        ("ids spun 180 degrees", |p, k| spun(&p[k], 180.0)),
        ("ids spun 90 degrees", |p, k| spun(&p[k], 90.0)),
        ("moved 60 mm sideways", |p, k| moved(&p[k], 60.0, 0.0)),
        ("another frame's pose", |p, k| p[(k + 3) % p.len()]),
    ];
    let mut tested_twice = 0;
    for (what, prior_of) in priors {
        let (mut right, mut tracked) = (0, 0);
        for (k, label) in tests.iter().enumerate() {
            let image = read_image(&dataset.image_path(label)).expect("frame");
            let mut tracker = Tracker::new(&pipeline, DetectOptions::default());
            tracker.set_prior(Some(Prior::at(prior_of(&poses, k))));
            let r = tracker.track(image.view(), &label.file);
            right += usize::from(judge(label, &r, what));
            tracked += usize::from(r.method == Some(Method::Tracked));
            // A frame found only by the full detection after its windows'
            // test was tested twice: its bound is the sum of the two, the
            // full test's own and the windows' threshold (or the full
            // test's alone when too few windows fell on the image to try).
            if r.status == Status::Identified && r.method != Some(Method::Tracked) {
                let full = pipeline.detect_image(image.view(), &label.file);
                let (b, own) = (
                    r.false_alarm_bound.expect("bound"),
                    full.false_alarm_bound.expect("bound"),
                );
                let t = pipeline.max_false_alarms();
                let twice = (b - (own + t)).abs() <= 1e-12 * b;
                assert!(
                    twice || b == own,
                    "{what}: frame {k}: bound {b:e}, its full test's {own:e}"
                );
                tested_twice += usize::from(twice);
            }
        }
        // Whatever the prior, the frames come out as a full detection
        // finds them (7 of the 8 test frames, `real_video.rs`).
        assert!(right >= 7, "{what}: {right} of {} right", tests.len());
        if what == "right" {
            assert!(tracked >= 6, "right prior: {tracked} tracked");
        }
        if what.starts_with("ids spun 180") {
            // The windows sit on the right marks under the wrong ids: the
            // frame's own evidence gives the right ids, in the windows.
            assert!(tracked >= 6, "{what}: {tracked} tracked");
        }
    }
    assert!(tested_twice >= 3, "{tested_twice} frames tested twice");
}

#[test]
fn a_sequence_is_tracked_at_least_as_well_as_detected() {
    let (dataset, pipeline) = video();
    // Every committed frame in order: pairs 5 frames apart, 27 frames
    // between pairs (where the track must be dropped or be re-found).
    let mut tracker = Tracker::new(&pipeline, DetectOptions::default());
    let (mut full_right, mut track_right, mut tracked) = (0, 0, 0);
    for (k, label) in dataset.images.iter().enumerate() {
        let path = dataset.image_path(label);
        let r = tracker.track_file(&path, &label.file);
        assert_eq!(r.frame, Some(k as u64));
        track_right += usize::from(judge(label, &r, "tracked sequence"));
        tracked += usize::from(r.method == Some(Method::Tracked));
        let full = pipeline.detect_file(&path, &label.file);
        full_right += usize::from(judge(label, &full, "full detection"));
    }
    assert!(
        track_right >= full_right,
        "tracking {track_right} right, full detection {full_right}"
    );
    assert!(tracked >= 6, "{tracked} of 16 frames tracked");
    assert!(
        full_right >= 14,
        "{full_right} of 16 right by full detection"
    );
}

#[test]
fn a_bad_frame_gets_an_error_and_the_track_goes_on() {
    let (dataset, pipeline) = video();
    // A test frame a full detection identifies rightly.
    let label = dataset
        .images
        .iter()
        .filter(|l| l.split == Split::Test)
        .find(|l| {
            judge(
                l,
                &pipeline.detect_file(&dataset.image_path(l), &l.file),
                "full",
            )
        })
        .expect("an identified test frame");
    let image = read_image(&dataset.image_path(label)).expect("frame");
    let mut tracker = Tracker::new(&pipeline, DetectOptions::default());
    let first = tracker.track(image.view(), "a");
    assert!(judge(label, &first, "first"));
    // A frame that cannot be read: an error with its index, the track kept.
    let missing = tracker.track_file(Path::new("/nonexistent/frame.png"), "b");
    assert_eq!((missing.status, missing.frame), (Status::Error, Some(1)));
    assert!(
        missing
            .error
            .as_deref()
            .unwrap_or("")
            .contains("/nonexistent/frame.png")
    );
    assert_eq!(
        tracker.prior().map(|p| p.age),
        Some(2),
        "a failed decode keeps the track, a frame older"
    );
    let again = tracker.track(image.view(), "c");
    assert!(judge(label, &again, "after the gap"));
    assert_eq!(again.method, Some(Method::Tracked));
    // After a gap the motion is not known (two poses a frame apart are
    // needed); a frame later it is: the last two poses' relative motion.
    assert!(
        tracker
            .prior()
            .is_some_and(|p| p.velocity.is_none() && p.age == 1)
    );
    let next = tracker.track(image.view(), "c2");
    let a = again.pose.as_ref().expect("pose").object_to_camera;
    let b = next.pose.as_ref().expect("pose").object_to_camera;
    let v = tracker
        .prior()
        .and_then(|p| p.velocity)
        .expect("motion known");
    assert!(((v * a).translation.vector - b.translation.vector).norm() < 1e-6);
    // A frame with nothing to find ends the track.
    let (w, h) = (image.width(), image.height());
    let blank = itertag_core::GrayImage::new(w, h, vec![30; w * h]).expect("image");
    let none = tracker.track(blank.view(), "blank");
    assert_ne!(none.status, Status::Identified);
    assert!(
        tracker.prior().is_none(),
        "an unidentified frame ends the track"
    );
    let fresh = tracker.track(image.view(), "c3");
    assert_ne!(fresh.method, Some(Method::Tracked));
    // A frame of another size: an error naming both sizes; the track ends.
    let small = itertag_core::GrayImage::new(10, 10, vec![0; 100]).expect("image");
    let wrong = tracker.track(small.view(), "d");
    assert_eq!(wrong.status, Status::Error);
    assert!(wrong.error.as_deref().unwrap_or("").contains("10x10"));
    assert!(tracker.prior().is_none());
    let after = tracker.track(image.view(), "e");
    assert!(judge(label, &after, "after the wrong size"));
    assert_ne!(after.method, Some(Method::Tracked));
    assert_eq!(after.frame, Some(7));
}

#[test]
fn a_tracked_frame_out_of_time_is_rejected_never_identified() {
    let (dataset, pipeline) = video();
    let options = DetectOptions {
        threads: 1,
        budget: Some(std::time::Duration::from_nanos(1)),
    };
    let mut tracker = Tracker::new(&pipeline, options);
    for label in dataset.images.iter().filter(|l| l.split == Split::Test) {
        let pose = label.object_to_camera.expect("labelled pose");
        // A right prior: the windows' attempt would find the part in time.
        tracker.set_prior(Some(Prior::at(pose)));
        let r = tracker.track_file(&dataset.image_path(label), &label.file);
        assert_eq!(r.status, Status::Rejected, "{}: {:?}", label.file, r.reason);
        assert_eq!(
            r.reason.as_deref(),
            Some(itertag_pipeline::result::TIME_BUDGET)
        );
    }
}
