//! Pose estimation against known poses, the checks on bad input and bad
//! answers, and the ambiguity analysis on layouts with known symmetry.

use itertag_core::dataset::expected_visible_markers;
use itertag_core::{Constellation, Rng};
use itertag_pose::ambiguity::{lint, margin};
use itertag_pose::errors::accuracy;
use itertag_pose::{Correspondence, PoseError, PoseOptions, Solver, estimate, p3p};
use nalgebra::Point2;

fn config(name: &str) -> Constellation {
    let path = format!("{}/../../configs/{name}.json", env!("CARGO_MANIFEST_DIR"));
    Constellation::load(path).expect("config")
}

fn seen(c: &Constellation, rng: &mut Rng) -> (nalgebra::Isometry3<f64>, Vec<Correspondence>) {
    loop {
        let pose = c.working_range.sample_object_to_camera(rng);
        let v = expected_visible_markers(c, &pose);
        let corr: Vec<Correspondence> = v
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.map(|pixel| Correspondence { marker: i, pixel }))
            .collect();
        if corr.len() == c.markers.len() {
            return (pose, corr);
        }
    }
}

#[test]
fn recovers_known_poses_of_every_config() {
    for name in ["knuckle", "pipe_flange", "bridging_link"] {
        let c = config(name);
        let mut rng = Rng::new(4);
        for _ in 0..40 {
            let (truth, corr) = seen(&c, &mut rng);
            let est = estimate(&c, &corr, &PoseOptions::default()).expect("pose");
            let e = accuracy(&truth, &est.object_to_camera);
            assert!(e.e_t < 1e-3 && e.e_r < 1e-4, "{name}: {e:?}");
            assert!(est.reprojection_rms_px < 1e-4);
            let planar = name == "pipe_flange";
            assert_eq!(est.solver == Solver::Ippe, planar, "{name}");
        }
    }
}

#[test]
fn noisy_centres_give_small_errors_and_honest_uncertainty() {
    let c = config("knuckle");
    let mut rng = Rng::new(9);
    let mut depth_errors = Vec::new();
    let mut stds = Vec::new();
    for _ in 0..200 {
        let (truth, mut corr) = seen(&c, &mut rng);
        for k in &mut corr {
            let (a, b) = rng.normal_pair();
            k.pixel += nalgebra::Vector2::new(0.3 * a, 0.3 * b);
        }
        let est = estimate(&c, &corr, &PoseOptions::default()).expect("pose");
        let d_true = truth.translation.vector.norm();
        depth_errors.push(est.object_to_camera.translation.vector.norm() - d_true);
        stds.push(est.depth_std_mm);
    }
    let rms = (depth_errors.iter().map(|e| e * e).sum::<f64>() / 200.0).sqrt();
    let predicted = (stds.iter().map(|s| s * s).sum::<f64>() / 200.0).sqrt();
    // The first-order covariance predicts the real spread within a factor 1.5.
    assert!(
        rms < 1.5 * predicted && rms > predicted / 1.5,
        "rms {rms} vs predicted {predicted}"
    );
}

#[test]
fn bad_inputs_and_meaningless_poses_are_refused() {
    let c = config("bridging_link");
    let mut rng = Rng::new(2);
    let (_, corr) = seen(&c, &mut rng);
    let o = PoseOptions::default();
    assert!(matches!(
        estimate(&c, &corr[..3], &o),
        Err(PoseError::TooFewPoints(3))
    ));
    let mut nan = corr.clone();
    nan[1].pixel.x = f64::NAN;
    assert!(matches!(
        estimate(&c, &nan, &o),
        Err(PoseError::NonFinite(1))
    ));
    let mut twice = corr.clone();
    twice[1].marker = twice[0].marker;
    assert!(matches!(
        estimate(&c, &twice, &o),
        Err(PoseError::BadCorrespondence(_))
    ));
    let collinear: Vec<Correspondence> = corr
        .iter()
        .enumerate()
        .map(|(i, k)| Correspondence {
            marker: k.marker,
            pixel: Point2::new(100.0 + 30.0 * i as f64, 200.0 + 10.0 * i as f64),
        })
        .collect();
    assert!(matches!(
        estimate(&c, &collinear, &o),
        Err(PoseError::Degenerate(_))
    ));
    let bunched: Vec<Correspondence> = corr
        .iter()
        .map(|k| Correspondence {
            marker: k.marker,
            pixel: Point2::new(300.0 + 0.01 * k.pixel.x, 200.0 + 0.01 * k.pixel.y),
        })
        .collect();
    assert!(estimate(&c, &bunched, &o).is_err());
}

#[test]
fn a_tiny_far_constellation_is_ill_conditioned() {
    // The knuckle at 12 m: some 15 px across; OpenCV returns a pose but
    // its distance is not determined by the points.
    let mut c = config("knuckle");
    c.working_range.distance_mm = [12_000.0, 12_001.0];
    let mut rng = Rng::new(3);
    let (_, corr) = seen(&c, &mut rng);
    let o = PoseOptions {
        min_spread_px: 0.0,
        ..PoseOptions::default()
    };
    match estimate(&c, &corr, &o) {
        Err(PoseError::Implausible(why)) => assert!(why.contains("ill-conditioned"), "{why}"),
        other => panic!("expected ill-conditioned, got {other:?}"),
    }
}

#[test]
fn p3p_hypotheses_contain_the_truth() {
    let c = config("pipe_flange");
    let mut rng = Rng::new(6);
    for _ in 0..30 {
        let (truth, corr) = seen(&c, &mut rng);
        let poses = p3p(&c, &[corr[0], corr[3], corr[5]]).expect("p3p");
        assert!(
            poses.iter().any(|p| accuracy(&truth, p).e_t < 0.05),
            "truth not among {} poses",
            poses.len()
        );
    }
}

#[test]
fn a_square_layout_is_ambiguous_and_the_shipped_ones_are_not() {
    // Four marks on a square: any rotation by 90 degrees explains the image.
    let mut square = config("pipe_flange");
    square.markers.truncate(4);
    for (m, (x, y)) in
        square
            .markers
            .iter_mut()
            .zip([(50.0, 50.0), (-50.0, 50.0), (-50.0, -50.0), (50.0, -50.0)])
    {
        m.position_mm = nalgebra::Point3::new(x, y, 0.0);
    }
    let mut rng = Rng::new(1);
    let (_, corr) = seen(&square, &mut rng);
    let (m, _) = margin(&square, &corr, 1.0, false).expect("an alternative exists");
    assert!(m < 1e-3, "square margin {m}");

    for name in ["knuckle", "pipe_flange", "bridging_link"] {
        let c = config(name);
        let report = lint(&c, 12, 1.0, false, 1);
        let all = &report.rows[0];
        assert!(all.missing.is_empty() && all.views == 12);
        assert_eq!(all.ambiguous, 0, "{name}: all marks seen yet ambiguous");
    }
}

/// OpenCV 4.6's SQPnP returned a 4.3 px RMS pose for these four knuckle
/// marks (rendered image 91, candidate centres) in this order, and a
/// 0.04 px one in another: the estimate must not depend on the order.
#[test]
fn four_marks_fit_in_any_order() {
    let c = config("knuckle");
    let pts = [
        (0usize, 325.6512291831879, 253.9524187153053),
        (2, 421.0012805523078, 240.00161460943156),
        (4, 533.5748893360161, 242.4619718309859),
        (1, 431.5, 318.5),
    ];
    for rotate in 0..4 {
        let corr: Vec<Correspondence> = (0..4)
            .map(|i| {
                let (m, x, y) = pts[(i + rotate) % 4];
                Correspondence {
                    marker: m,
                    pixel: Point2::new(x, y),
                }
            })
            .collect();
        let e = estimate(&c, &corr, &PoseOptions::default()).expect("pose");
        assert!(
            e.reprojection_rms_px < 0.2,
            "order {rotate}: rms {}",
            e.reprojection_rms_px
        );
        assert!((e.object_to_camera.translation.vector.z - 781.8).abs() < 2.0);
    }
}
