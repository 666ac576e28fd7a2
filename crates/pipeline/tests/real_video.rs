//! The real 4-dot video (the committed handful of its frames, see
//! `tests/fixtures/four_dots_video/SOURCE.md`): a bundle trained on its 8
//! train frames identifies its 8 test frames rightly, and never wrongly.

use std::path::Path;

use itertag_candidates::{CandidateDetector, CandidateParams, read_image};
use itertag_core::metrics::training_labels;
use itertag_core::{Dataset, FeatureSet, Split};
use itertag_filtering::{FilterModel, ForestParams};
use itertag_identification::{TrainingOptions, train};
use itertag_pipeline::verify::{VerifyParams, null_admissible_rate};
use itertag_pipeline::{ModelBundle, Pipeline, Status};

/// The contract's match tolerance floor, pixels (the dots are 20-30 px
/// across, so `0.5 d` is larger; the floor is the stricter test).
const TOLERANCE_PX: f64 = 2.0;

#[test]
fn identifies_real_frames_and_never_lies() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/four_dots_video");
    let dataset = Dataset::load(&root).expect("the committed video frames");
    let c = dataset.constellation.clone();
    let params = CandidateParams::default();
    let detector = CandidateDetector::new(&c, params);
    let (mut samples, mut groups) = (Vec::new(), Vec::new());
    for (i, label) in dataset
        .images
        .iter()
        .filter(|i| i.split == Split::Train)
        .enumerate()
    {
        let image = read_image(&dataset.image_path(label)).expect("image");
        let candidates = detector.detect(&image).expect("detect");
        let labels = training_labels(&c, label, &candidates);
        for (cand, l) in candidates.into_iter().zip(labels) {
            if let Some(l) = l {
                samples.push((cand, l));
                groups.push(i);
            }
        }
    }
    // As `itertag train` does: the forest's bootstrap draws whole images.
    let filter = FilterModel::train_grouped(
        &samples,
        &groups,
        FeatureSet::Extended,
        c.marker.appearance,
        &ForestParams::default(),
    )
    .expect("filter");
    let options = TrainingOptions {
        views: 2000,
        max_iterations: 150,
        ..TrainingOptions::improved()
    };
    let identifier = train(&c, &options, |_, _| {}).expect("identifier");
    let pipeline = Pipeline::new(ModelBundle {
        verification: VerifyParams {
            null_admissible_rate: Some(null_admissible_rate(&c, 4000, 1)),
            ..VerifyParams::default()
        },
        constellation: c.clone(),
        candidates: params,
        filter,
        identifier,
    });
    let (mut right, mut tests) = (0, 0);
    for label in dataset.images.iter().filter(|i| i.split == Split::Test) {
        tests += 1;
        let r = pipeline.detect_file(&dataset.image_path(label), &label.file);
        if r.status != Status::Identified {
            continue;
        }
        for m in &r.markers {
            let truth = label
                .markers
                .iter()
                .find(|t| t.id == m.id)
                .expect("every id is labelled");
            let centre = truth.centre_px.expect("labelled centre");
            let (x, y) = (centre.x, centre.y);
            assert!(
                truth.visible && (m.x - x).hypot(m.y - y) <= TOLERANCE_PX,
                "{}: id {} reported at ({:.1}, {:.1}), labelled at ({x:.1}, {y:.1})",
                label.file,
                m.id,
                m.x,
                m.y
            );
        }
        right += usize::from(r.markers.len() == 4);
    }
    assert_eq!(tests, 8);
    assert!(right >= 7, "{right} of {tests} real test frames identified");
}
