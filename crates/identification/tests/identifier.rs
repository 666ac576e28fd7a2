//! The identifier end to end: trained from a config alone, it identifies
//! synthetic views; training is deterministic; models round-trip and refuse
//! the wrong constellation; bad point sets get clear errors.

use itertag_core::{Constellation, Rng};
use itertag_identification::{
    IdentificationError, Identifier, TrainingOptions, synthetic_views, train,
};
use nalgebra::Point2;

fn config(name: &str) -> Constellation {
    let path = format!("{}/../../configs/{name}.json", env!("CARGO_MANIFEST_DIR"));
    Constellation::load(path).expect("config")
}

fn quick() -> TrainingOptions {
    TrainingOptions {
        views: 1500,
        max_iterations: 150,
        ..TrainingOptions::improved()
    }
}

#[test]
fn a_trained_identifier_names_the_marks_of_unseen_views() {
    let c = config("bridging_link");
    let id = train(&c, &quick(), |_, _| {}).expect("train");
    let t = id.training.as_ref().expect("summary");
    assert!(t.validation_row_accuracy > 0.9, "{t:?}");
    // Fresh views (another seed), all marks present, 0.3 px noise.
    let mut rng = Rng::new(99);
    let views: Vec<_> = synthetic_views(&c, 600, 0.3, 0.0, &mut rng)
        .into_iter()
        .filter(|v| v.points.len() == c.markers.len())
        .take(100)
        .collect();
    assert!(views.len() >= 50);
    let right = views
        .iter()
        .filter(|v| {
            let got = id.identify(&v.points).expect("identify");
            v.labels
                .iter()
                .zip(&got.ids)
                .all(|(l, id)| c.markers[l.expect("no spurious")].id == *id)
        })
        .count();
    assert!(
        right as f64 >= 0.97 * views.len() as f64,
        "{right} of {}",
        views.len()
    );
    // Ids are distinct and scores are the chosen probabilities.
    let got = id.identify(&views[0].points).expect("identify");
    let mut ids = got.ids.clone();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), got.ids.len());
    let sum: f64 = got.scores.iter().sum();
    assert!((sum - got.total).abs() < 1e-12);
}

#[test]
fn training_is_deterministic_and_models_round_trip() {
    let c = config("knuckle");
    let options = TrainingOptions {
        views: 300,
        max_iterations: 20,
        ..TrainingOptions::default()
    };
    let a = train(&c, &options, |_, _| {}).expect("train");
    let b = train(&c, &options, |_, _| {}).expect("train");
    assert_eq!(a.to_json_value().to_string(), b.to_json_value().to_string());

    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("id.json");
    a.save(&path).expect("save");
    let loaded = Identifier::load(&path, &c).expect("load");
    let pts = [
        Point2::new(300.0, 200.0),
        Point2::new(380.0, 210.0),
        Point2::new(350.0, 290.0),
        Point2::new(420.0, 300.0),
    ];
    assert_eq!(
        a.probabilities(&pts).expect("p"),
        loaded.probabilities(&pts).expect("p")
    );

    // Another constellation is refused, naming both.
    let other = config("bridging_link");
    match Identifier::load(&path, &other) {
        Err(e @ IdentificationError::WrongConstellation { .. }) => {
            let msg = e.to_string();
            assert!(
                msg.contains("knuckle") && msg.contains("bridging_link"),
                "{msg}"
            );
        }
        other => panic!("expected WrongConstellation, got {other:?}"),
    }
    // A moved mark changes the fingerprint: refused too.
    let mut moved = c.clone();
    moved.markers[0].position_mm.x += 1.0;
    assert!(Identifier::load(&path, &moved).is_err());

    // Corrupt files name the field.
    let text = std::fs::read_to_string(&path).expect("read");
    let mut value: serde_json::Value = serde_json::from_str(&text).expect("json");
    value["network"]["params"]
        .as_array_mut()
        .expect("params")
        .pop();
    std::fs::write(&path, value.to_string()).expect("write");
    let msg = Identifier::load(&path, &c)
        .expect_err("short params")
        .to_string();
    assert!(
        msg.contains("network.params") && msg.contains("id.json"),
        "{msg}"
    );
    value["format"] = "itertag-identifier/9".into();
    std::fs::write(&path, value.to_string()).expect("write");
    let msg = Identifier::load(&path, &c).expect_err("format").to_string();
    assert!(msg.contains("format"), "{msg}");
    std::fs::write(&path, "{ not json").expect("write");
    assert!(Identifier::load(&path, &c).is_err());
    assert!(Identifier::load(dir.path().join("missing.json"), &c).is_err());
}

#[test]
fn bad_point_sets_get_clear_errors() {
    let c = config("knuckle");
    let options = TrainingOptions {
        views: 200,
        max_iterations: 5,
        ..TrainingOptions::default()
    };
    let id = train(&c, &options, |_, _| {}).expect("train");
    let p = |x, y| Point2::new(x, y);
    let cases: Vec<Vec<Point2<f64>>> = vec![
        vec![],
        vec![p(1.0, 2.0)],
        vec![p(1.0, 2.0), p(f64::INFINITY, 2.0)],
        vec![p(1.0, 2.0), p(3.0, 4.0), p(1.0, 2.0)],
        (0..6).map(|i| p(10.0 * i as f64, 5.0)).collect(),
    ];
    for pts in cases {
        assert!(
            matches!(id.identify(&pts), Err(IdentificationError::BadPoints(_))),
            "{pts:?}"
        );
    }
    // Two points: a defined (if weak) answer.
    let two = id
        .identify(&[p(300.0, 200.0), p(400.0, 260.0)])
        .expect("two points");
    assert_eq!(two.ids.len(), 2);
    assert_ne!(two.ids[0], two.ids[1]);
    // Bad options are refused.
    let bad = TrainingOptions {
        hidden_units: 0,
        ..TrainingOptions::default()
    };
    assert!(matches!(
        train(&c, &bad, |_, _| {}),
        Err(IdentificationError::BadOptions(_))
    ));
}
