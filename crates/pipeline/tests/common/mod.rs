//! What the pipeline's integration tests share: a bundle trained through
//! the library, as `itertag train` trains one (the filter's bootstrap by
//! training image), with a smaller identifier training to keep tests fast.

use itertag_candidates::{CandidateDetector, CandidateParams, read_image};
use itertag_core::metrics::training_labels;
use itertag_core::{Dataset, FeatureSet, Split};
use itertag_filtering::{FilterModel, ForestParams};
use itertag_identification::{TrainingOptions, train};
use itertag_pipeline::ModelBundle;
use itertag_pipeline::verify::{VerifyParams, null_admissible_rate};

/// Trees of the test forests (the default is more; 30 decide as well on
/// these small sets and train in a fraction of the time).
const TREES: usize = 30;

/// A bundle from the dataset's train split and its constellation.
pub fn train_bundle(dataset: &Dataset) -> ModelBundle {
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
    let forest = ForestParams {
        trees: TREES,
        ..ForestParams::default()
    };
    let filter = FilterModel::train_grouped(
        &samples,
        &groups,
        FeatureSet::Extended,
        c.marker.appearance,
        &forest,
    )
    .expect("filter");
    let options = TrainingOptions {
        views: 2000,
        max_iterations: 150,
        ..TrainingOptions::improved()
    };
    let identifier = train(&c, &options, |_, _| {}).expect("identifier");
    ModelBundle {
        verification: {
            let mut p = VerifyParams::default();
            p.gates.null_admissible_rate = Some(null_admissible_rate(&c, 4000, 1));
            p.gates.confident_score = filter.decision_threshold();
            p
        },
        constellation: c,
        candidates: params,
        filter,
        identifier,
        format: itertag_pipeline::bundle::BUNDLE_FORMAT,
        assumed: Vec::new(),
        camera_file: None,
        augment: None,
    }
}
