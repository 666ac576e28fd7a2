//! Training a model bundle from a labelled dataset, as one library call:
//! `itertag train`, the labelling tool and any other front end share it.
//!
//! Steps: refuse a layout whose ids no image can reveal (an exact symmetry
//! the working range admits); detect the candidates of every labelled
//! `train` image (on all cores) and label them from the dataset's marks;
//! with [`TrainOptions::augment`], detect and label the candidates of
//! degraded copies of every train image too (camera chains drawn at random,
//! [`Augment`]); train the candidate filter (random forest, grouped by
//! image, a copy in its image's group); train the identifier from the
//! constellation alone (random views of its working range); measure `f` of
//! the acceptance test
//! ([`null_admissible_rate`]). What happens is reported to a callback as
//! [`TrainEvent`]s; nothing is printed or written.

use std::path::PathBuf;

use itertag_candidates::{CandidateDetector, CandidateParams, read_image};
use itertag_chain::Augmentation;
use itertag_core::{Candidate, Dataset, FeatureSet, GrayImage, ImageLabel, Rng, Split};
use itertag_filtering::{FilterModel, ForestParams};
use itertag_identification::TrainingOptions;
use serde::{Deserialize, Serialize};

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
    /// Degraded copies of the train images the filter also learns from
    /// (`None`: the images alone).
    pub augment: Option<Augment>,
}

/// Filter training on camera-chain copies (`itertag train --augment`):
/// each train image also gives `copies` degraded copies, each through a
/// chain drawn from `draws` ([`Augmentation::draw`]). A copy's candidates
/// are labelled from the image's marks as the image's own are (no effect of
/// a chain moves a mark's centre by more than the labels' tolerance: the
/// downscale the draws leave out would), and stay in the image's group, so
/// that the out-of-bag scores which set the threshold never come from a
/// copy of an image a tree saw. Recorded in the bundle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Augment {
    /// Degraded copies per train image; at least 1.
    pub copies: usize,
    /// The distributions the chains are drawn from.
    pub draws: Augmentation,
}

/// Stream of the augmentation's chain draws in [`Rng::for_stream`].
const AUGMENT_STREAM: u64 = 0x6175_6700;

impl Augment {
    /// Checks the draws' ranges and that there is at least one copy.
    pub fn check(&self) -> Result<()> {
        if self.copies == 0 {
            return Err(PipelineError::Augment(
                "copies: expected at least 1 degraded copy per train image, got 0".into(),
            ));
        }
        self.draws
            .validate()
            .map_err(|e| PipelineError::Augment(e.to_string()))
    }

    /// The chain of copy `copy` of train image `image` (its index among
    /// the train images) and the seed it is applied with: one function of
    /// the training seed, so that the same inputs give the same bundle
    /// whatever the threads.
    fn chain(&self, seed: u64, image: usize, copy: usize) -> (itertag_chain::Chain, u64) {
        let index = (image * self.copies + copy) as u64;
        let mut rng = Rng::for_stream(
            seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15),
            AUGMENT_STREAM,
        );
        let chain = self.draws.draw(&mut rng);
        (chain, rng.next_u64())
    }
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
            augment: None,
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
        /// Degraded copies learnt from besides the images (0 without
        /// augmentation).
        copies: usize,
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
    let copies = options.augment.as_ref().map_or(0, |a| a.copies);
    report(TrainEvent::Filter {
        images: images.len(),
        unreadable,
        copies: copies * (images.len() - unreadable),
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
    verification.gates.confident_score = filter.decision_threshold();
    Ok(ModelBundle {
        constellation: c.clone(),
        candidates: options.candidates,
        filter,
        identifier,
        verification,
        format: BUNDLE_FORMAT,
        assumed: Vec::new(),
        camera_file: None,
        augment: options.augment.clone(),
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

/// The candidates of one train image, then of each of its degraded copies
/// ([`TrainOptions::augment`]); an error names the image.
fn image_candidates(
    image: &GrayImage,
    index: usize,
    detector: &CandidateDetector,
    options: &TrainOptions,
) -> std::result::Result<Vec<Vec<Candidate>>, String> {
    let mut all = vec![detector.detect(image).map_err(|e| e.to_string())?];
    if let Some(augment) = &options.augment {
        for copy in 0..augment.copies {
            let (chain, seed) = augment.chain(options.seed, index, copy);
            let degraded = chain
                .apply(image, seed)
                .map_err(|e| format!("degraded copy {copy} ({chain}): {e}"))?;
            let candidates = detector
                .detect(&degraded)
                .map_err(|e| format!("degraded copy {copy} ({chain}): {e}"))?;
            all.push(candidates);
        }
    }
    Ok(all)
}

/// Trains a filter on the candidates of `images` and of their degraded
/// copies when [`TrainOptions::augment`] asks for them (training labels
/// from the dataset's marks; a copy in its image's group); returns it and
/// the number of unreadable images.
pub fn train_filter(
    dataset: &Dataset,
    images: &[&ImageLabel],
    detector: &CandidateDetector,
    options: &TrainOptions,
    report: &(dyn Fn(TrainEvent) + Sync),
) -> Result<(FilterModel, usize)> {
    if let Some(augment) = &options.augment {
        augment.check()?;
    }
    let c = &dataset.constellation;
    let total = images.len();
    let indexed: Vec<(usize, &ImageLabel)> = images.iter().copied().enumerate().collect();
    let results = crate::parallel::map(&indexed, options.threads, |&(index, label)| {
        let path = dataset.image_path(label);
        let r = read_image(&path)
            .map_err(|e| e.to_string())
            .and_then(|img| image_candidates(&img, index, detector, options))
            .map_err(|e| (path, e));
        report(TrainEvent::ImageDone { total });
        r
    });
    let mut samples = Vec::new();
    let mut groups = Vec::new();
    let mut unreadable = 0;
    for (image, (label, result)) in images.iter().zip(results).enumerate() {
        match result {
            Ok(copies) => {
                for candidates in copies {
                    let labels = itertag_core::metrics::training_labels(c, label, &candidates);
                    for (cand, is_mark) in candidates.into_iter().zip(labels) {
                        if let Some(is_mark) = is_mark {
                            samples.push((cand, is_mark));
                            groups.push(image);
                        }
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
