//! Training a model bundle from a labelled dataset, as one library call:
//! `itertag train`, the labelling tool and any other front end share it.
//!
//! Steps: refuse a layout whose ids no image can reveal (an exact symmetry
//! the working range admits); detect the candidates of every labelled
//! `train` image (on all cores) and label them from the dataset's marks;
//! train the candidate filter (random forest, grouped by image); train the
//! identifier from the constellation alone (random views of its working
//! range); measure `f` of the acceptance test
//! ([`null_admissible_rate`]). What happens is reported to a callback as
//! [`TrainEvent`]s; nothing is printed or written.

use std::path::PathBuf;

use itertag_candidates::{CandidateDetector, CandidateParams, read_image};
use itertag_core::{Dataset, FeatureSet, ImageLabel, Split};
use itertag_filtering::{FilterModel, ForestParams};
use itertag_identification::TrainingOptions;

use crate::bundle::{BUNDLE_FORMAT, ModelBundle, NULL_TRIALS};
use crate::error::{PipelineError, Result};
use crate::verify::{VerifyParams, null_admissible_rate};

/// How to train a bundle.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Candidate detection settings (stored in the bundle).
    pub candidates: CandidateParams,
    /// The filter's features.
    pub features: FeatureSet,
    /// The random forest's settings (its seed included).
    pub forest: ForestParams,
    /// The identifier's training (its variant and seed included).
    pub identifier: TrainingOptions,
    /// Seed of the symmetry check's views and of `f`'s random hypotheses.
    pub seed: u64,
    /// Threads for the candidates of the train images (0: all cores).
    pub threads: usize,
}

impl TrainOptions {
    /// What `itertag train` uses: our extended features, our identifier,
    /// every seed `seed`.
    pub fn new(seed: u64) -> Self {
        let mut identifier = TrainingOptions::improved();
        identifier.seed = seed;
        TrainOptions {
            candidates: CandidateParams::default(),
            features: FeatureSet::Extended,
            forest: ForestParams {
                seed,
                ..ForestParams::default()
            },
            identifier,
            seed,
            threads: 0,
        }
    }
}

/// What training reports as it goes.
#[derive(Clone, Debug, PartialEq)]
pub enum TrainEvent {
    /// Train images in the dataset not labelled yet, skipped.
    Unlabelled {
        /// How many were skipped.
        skipped: usize,
        /// Of how many train images.
        of: usize,
    },
    /// The candidates of one more train image were detected.
    ImageDone {
        /// Train images in all.
        total: usize,
    },
    /// A train image could not be read or detected: skipped.
    ImageSkipped {
        /// The image file.
        file: PathBuf,
        /// Why.
        error: String,
    },
    /// The filter is trained.
    Filter {
        /// Train images used.
        images: usize,
        /// Train images skipped (unreadable).
        unreadable: usize,
        /// Its score threshold.
        threshold: f64,
        /// Out-of-bag true and false positive rates.
        oob_rates: (f64, f64),
    },
    /// One more iteration of the identifier's training.
    IdentifierIteration {
        /// Iterations done.
        done: usize,
        /// The most it may take.
        max: usize,
    },
    /// The identifier is trained.
    Identifier {
        /// Its input encoding's name.
        encoding: &'static str,
        /// Validation accuracy per row and per view, when measured.
        validation: Option<(f64, f64)>,
    },
    /// `f` of the acceptance test is measured.
    NullRate(f64),
}

/// Trains a bundle from `dataset`'s labelled train split (see the module
/// docs). `report` sees every [`TrainEvent`], possibly from several
/// threads at once.
pub fn train_bundle(
    dataset: &Dataset,
    options: &TrainOptions,
    report: &(dyn Fn(TrainEvent) + Sync),
) -> Result<ModelBundle> {
    let c = &dataset.constellation;
    let symmetries = itertag_pose::symmetry::symmetries(
        c,
        itertag_pose::ambiguity::SYMMETRY_VIEWS,
        options.seed,
    );
    if let Some(s) = symmetries.into_iter().find(|s| s.admitted_fraction > 0.0) {
        return Err(PipelineError::Symmetric {
            path: dataset.root.join(&dataset.constellation_file),
            constellation: c.name.clone(),
            symmetry: Box::new(s),
        });
    }
    let images = train_images(dataset, report)?;
    let detector = CandidateDetector::new(c, options.candidates);
    let (filter, unreadable) = train_filter(dataset, &images, &detector, options, report)?;
    let t = filter.training();
    report(TrainEvent::Filter {
        images: images.len(),
        unreadable,
        threshold: filter.threshold(),
        oob_rates: (t.oob_true_positive_rate, t.oob_false_positive_rate),
    });
    let max = options.identifier.max_iterations;
    let identifier = itertag_identification::train(c, &options.identifier, |done, _| {
        report(TrainEvent::IdentifierIteration { done, max });
    })?;
    report(TrainEvent::Identifier {
        encoding: options.identifier.encoding.as_str(),
        validation: identifier
            .training
            .as_ref()
            .map(|t| (t.validation_row_accuracy, t.validation_view_accuracy)),
    });
    let f = null_admissible_rate(c, NULL_TRIALS, options.seed);
    report(TrainEvent::NullRate(f));
    let mut verification = VerifyParams::default();
    verification.gates.null_admissible_rate = Some(f);
    Ok(ModelBundle {
        constellation: c.clone(),
        candidates: options.candidates,
        filter,
        identifier,
        verification,
        format: BUNDLE_FORMAT,
        assumed: Vec::new(),
        camera_file: None,
    })
}

/// The dataset's labelled `train` images; an error naming `labels.json`
/// when there are none.
pub fn train_images<'a>(
    dataset: &'a Dataset,
    report: &(dyn Fn(TrainEvent) + Sync),
) -> Result<Vec<&'a ImageLabel>> {
    let train: Vec<&ImageLabel> = dataset
        .images
        .iter()
        .filter(|i| i.split == Split::Train)
        .collect();
    let images: Vec<&ImageLabel> = train.iter().copied().filter(|i| i.labelled).collect();
    if images.is_empty() {
        return Err(PipelineError::NoTrainImages {
            path: dataset.labels_path(),
            train: train.len(),
        });
    }
    if images.len() < train.len() {
        report(TrainEvent::Unlabelled {
            skipped: train.len() - images.len(),
            of: train.len(),
        });
    }
    Ok(images)
}

/// Trains a filter on the candidates of `images` (training labels from the
/// dataset's marks); returns it and the number of unreadable images.
pub fn train_filter(
    dataset: &Dataset,
    images: &[&ImageLabel],
    detector: &CandidateDetector,
    options: &TrainOptions,
    report: &(dyn Fn(TrainEvent) + Sync),
) -> Result<(FilterModel, usize)> {
    let c = &dataset.constellation;
    let total = images.len();
    let results = crate::parallel::map(images, options.threads, |label| {
        let path = dataset.image_path(label);
        let r = read_image(&path)
            .and_then(|img| detector.detect(&img))
            .map_err(|e| (path, e.to_string()));
        report(TrainEvent::ImageDone { total });
        r
    });
    let mut samples = Vec::new();
    let mut groups = Vec::new();
    let mut unreadable = 0;
    for (image, (label, result)) in images.iter().zip(results).enumerate() {
        match result {
            Ok(candidates) => {
                let labels = itertag_core::metrics::training_labels(c, label, &candidates);
                for (cand, is_mark) in candidates.into_iter().zip(labels) {
                    if let Some(is_mark) = is_mark {
                        samples.push((cand, is_mark));
                        groups.push(image);
                    }
                }
            }
            Err((file, error)) => {
                unreadable += 1;
                report(TrainEvent::ImageSkipped { file, error });
            }
        }
    }
    let model = FilterModel::train_grouped(
        &samples,
        &groups,
        options.features,
        c.marker.appearance,
        &options.forest,
    )?;
    Ok((model, unreadable))
}
