//! Training, scoring, saving and loading a filter model.

use itertag_core::{Appearance, Candidate, CandidateFeatures, FeatureSet, Rng};
use itertag_filtering::{FilterModel, ForestParams};
use nalgebra::Point2;

/// Synthetic candidates: marks are round and contrasted, others are not.
fn sample(rng: &mut Rng, mark: bool) -> (Candidate, bool) {
    let noise = |rng: &mut Rng, s: f64| rng.gaussian(0.0, s);
    let f = CandidateFeatures {
        normalized_area: if mark { 1.0 } else { 0.6 } + noise(rng, 0.3),
        circularity: if mark { 0.9 } else { 0.5 } + noise(rng, 0.12),
        solidity: 0.9 + noise(rng, 0.05),
        extent: 0.75 + noise(rng, 0.05),
        mean_intensity: rng.uniform(),
        centroid_x: rng.uniform(),
        centroid_y: rng.uniform(),
        contrast: if mark { 0.5 } else { 0.15 } + noise(rng, 0.1),
        peak_contrast: 0.5 + noise(rng, 0.2),
        axis_ratio: if mark { 0.9 } else { 0.5 } + noise(rng, 0.1),
        inside_std: 0.1,
        ring_std: 0.05,
        saturated_fraction: 0.0,
        outer_contrast: 0.0,
        profile_flatness: if mark { 0.6 } else { 0.2 } + noise(rng, 0.1),
        half_max_area: 1.0,
        half_max_axis_ratio: 0.8,
        area_outside_range: 0.0,
        half_max_area_outside_range: 0.0,
    };
    (
        Candidate {
            centre_px: Point2::new(1.0, 2.0),
            area_px: 20,
            bbox_px: [0, 0, 5, 5],
            features: f,
            half_max_blob: None,
            cut: None,
        },
        mark,
    )
}

#[test]
fn trains_scores_and_round_trips() {
    let mut rng = Rng::new(4);
    let train: Vec<_> = (0..600).map(|i| sample(&mut rng, i % 4 == 0)).collect();
    let model = FilterModel::train(
        &train,
        FeatureSet::Extended,
        Appearance::Bright,
        &ForestParams::default(),
    )
    .expect("train");
    assert!(model.training().oob_true_positive_rate >= 0.99);
    let test: Vec<_> = (0..400).map(|i| sample(&mut rng, i % 4 == 0)).collect();
    let scored = model
        .score(test.iter().map(|(c, _)| c.clone()).collect())
        .expect("score");
    let (mut tp, mut p, mut fp, mut kept) = (0, 0, 0, 0);
    for (s, (_, mark)) in scored.iter().zip(&test) {
        assert!((0.0..=1.0).contains(&s.score));
        p += usize::from(*mark);
        tp += usize::from(*mark && s.kept);
        kept += usize::from(s.kept);
        fp += usize::from(!*mark && s.kept);
    }
    assert!(tp as f64 / p as f64 > 0.95, "recall {tp}/{p}");
    assert!(
        (fp as f64 / kept as f64) < 0.15,
        "false positives {fp}/{kept}"
    );

    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("filter.json");
    model.save(&path).expect("save");
    let back = FilterModel::load(&path).expect("load");
    let again = back
        .score(test.iter().map(|(c, _)| c.clone()).collect())
        .expect("score");
    assert_eq!(
        scored, again,
        "a loaded model scores exactly as the trained one"
    );
    assert!(back.check_appearance(Appearance::Dark, &path).is_err());

    // Same data and seed, same model.
    let twin = FilterModel::train(
        &train,
        FeatureSet::Extended,
        Appearance::Bright,
        &ForestParams::default(),
    )
    .expect("train");
    assert_eq!(twin.threshold(), model.threshold());
}

#[test]
fn bad_models_and_too_little_data_are_clear_errors() {
    let dir = tempfile::tempdir().expect("tmp");
    let mut rng = Rng::new(5);
    let few: Vec<_> = (0..20).map(|i| sample(&mut rng, i == 0)).collect();
    let e = FilterModel::train(
        &few,
        FeatureSet::Paper,
        Appearance::Dark,
        &ForestParams::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("1 marker") && e.contains("label more images"),
        "{e}"
    );

    let train: Vec<_> = (0..200).map(|i| sample(&mut rng, i % 3 == 0)).collect();
    let model = FilterModel::train(
        &train,
        FeatureSet::Paper,
        Appearance::Dark,
        &ForestParams {
            trees: 5,
            ..Default::default()
        },
    )
    .expect("train");
    let path = dir.path().join("m.json");
    model.save(&path).expect("save");
    let text = std::fs::read_to_string(&path).expect("read");
    let edit = |from: &str, to: &str| {
        let p = dir.path().join("edited.json");
        std::fs::write(&p, text.replacen(from, to, 1)).expect("write");
        FilterModel::load(&p).unwrap_err().to_string()
    };
    assert!(edit("\"itertag-filter/1\"", "\"itertag-filter/9\"").contains("field `format`"));
    assert!(edit("\"circularity\"", "\"roundness\"").contains("retrain the filter"));
    let p = dir.path().join("broken.json");
    std::fs::write(&p, &text[..text.len() / 2]).expect("write");
    assert!(
        FilterModel::load(&p)
            .unwrap_err()
            .to_string()
            .contains("not valid JSON")
    );
    assert!(
        FilterModel::load(&dir.path().join("none.json"))
            .unwrap_err()
            .to_string()
            .contains("cannot read")
    );
}
