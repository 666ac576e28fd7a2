//! Training a bundle through the library (`itertag train`'s call) on the
//! committed frames of the real 4-dot video: every stage reports, the
//! bundle round-trips through its folder in the current format and
//! detects on the test frames; a dataset without labelled train images is
//! refused naming its labels file; the camera-chain augmentation teaches
//! the filter dimmer, compressed frames, byte-reproducibly.

use std::path::Path;
use std::sync::Mutex;

use itertag_candidates::{CandidateDetector, CandidateParams, read_image};
use itertag_chain::{Augmentation, Chain};
use itertag_core::{Dataset, Split};
use itertag_filtering::FilterModel;
use itertag_pipeline::train::{
    Augment, TrainEvent, TrainOptions, train_bundle, train_filter, train_images,
};
use itertag_pipeline::{ModelBundle, Pipeline, PipelineError, Status};

fn fixture() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/four_dots_video")
}

#[test]
fn a_bundle_trained_by_the_library_detects_and_round_trips() {
    let dataset = Dataset::load(fixture()).expect("fixture dataset");
    let events = Mutex::new(Vec::new());
    let report = |e: TrainEvent| events.lock().expect("lock").push(e);
    let bundle = train_bundle(&dataset, &TrainOptions::new(1), &report).expect("trained");
    let events = events.into_inner().expect("events");
    let train = dataset
        .images
        .iter()
        .filter(|l| l.split == Split::Train)
        .count();
    let done = events
        .iter()
        .filter(|e| matches!(e, TrainEvent::ImageDone { .. }))
        .count();
    assert_eq!(done, train, "one ImageDone per train frame");
    assert!(events.iter().any(
        |e| matches!(e, TrainEvent::Filter { images, unreadable: 0, .. } if *images == train)
    ));
    assert!(
        events
            .iter()
            .any(|e| matches!(e, TrainEvent::Identifier { .. }))
    );
    let f = events
        .iter()
        .find_map(|e| match e {
            TrainEvent::NullRate(f) => Some(*f),
            _ => None,
        })
        .expect("f measured");
    assert_eq!(bundle.verification.gates.null_admissible_rate, Some(f));

    let tmp = tempfile::tempdir().expect("tmp");
    bundle.save(tmp.path().join("model"), false).expect("save");
    let loaded = ModelBundle::load(tmp.path().join("model")).expect("load");
    assert_eq!(loaded.format, itertag_pipeline::bundle::BUNDLE_FORMAT);
    assert_eq!(loaded.verification, bundle.verification);
    assert_eq!(loaded.candidates, bundle.candidates);
    assert_eq!(loaded.camera_file, None);
    let index = std::fs::read_to_string(tmp.path().join("model/model.json")).expect("index");
    assert!(
        !index.contains("camera_file") && !index.contains("augment"),
        "no calibration file and no augmentation, no keys (bundles stay as before): {index}"
    );
    let mut recorded = ModelBundle::load(tmp.path().join("model")).expect("load");
    recorded.camera_file = Some("calib/cam0.yaml".into());
    let augment = Augment {
        copies: 2,
        draws: Augmentation {
            gain: [0.3, 1.0],
            ..Augmentation::default()
        },
    };
    recorded.augment = Some(augment.clone());
    recorded
        .save(tmp.path().join("recorded"), false)
        .expect("save");
    let back = ModelBundle::load(tmp.path().join("recorded")).expect("load");
    assert_eq!(back.camera_file.as_deref(), Some("calib/cam0.yaml"));
    assert_eq!(back.augment, Some(augment));

    let pipeline = Pipeline::new(loaded);
    let tests: Vec<_> = dataset
        .images
        .iter()
        .filter(|l| l.split == Split::Test)
        .collect();
    let identified = tests
        .iter()
        .filter(|l| {
            pipeline.detect_file(&dataset.image_path(l), &l.file).status == Status::Identified
        })
        .count();
    assert!(
        2 * identified >= tests.len(),
        "identified {identified} of {} test frames",
        tests.len()
    );
}

#[test]
fn a_dataset_without_labelled_train_images_is_refused_naming_its_labels() {
    let tmp = tempfile::tempdir().expect("tmp");
    let src = fixture();
    let mut labels: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(src.join("labels.json")).expect("labels"))
            .expect("json");
    for image in labels["images"].as_array_mut().expect("images") {
        image["split"] = "test".into();
        let file = image["file"].as_str().expect("file").to_string();
        image["file"] = src.join(file).display().to_string().into();
    }
    std::fs::write(tmp.path().join("labels.json"), labels.to_string()).expect("write");
    std::fs::copy(
        src.join("constellation.json"),
        tmp.path().join("constellation.json"),
    )
    .expect("copy");
    let dataset = Dataset::load(tmp.path()).expect("dataset");
    let err = train_bundle(&dataset, &TrainOptions::new(1), &|_| {}).expect_err("refused");
    assert!(
        matches!(err, PipelineError::NoTrainImages { train: 0, .. })
            && err.to_string().contains("labels.json"),
        "{err}"
    );
}

/// The filter trained with `--augment`'s copies, and without, both on the
/// fixture's train frames.
fn filters(copies: usize, threads: usize) -> (FilterModel, FilterModel) {
    let dataset = Dataset::load(fixture()).expect("fixture dataset");
    let images = train_images(&dataset, &|_| {}).expect("train images");
    let mut options = TrainOptions::new(1);
    options.threads = threads;
    let detector = CandidateDetector::new(&dataset.constellation, options.candidates);
    let (plain, _) = train_filter(&dataset, &images, &detector, &options, &|_| {}).expect("plain");
    options.augment = Some(Augment {
        copies,
        draws: Augmentation::default(),
    });
    let (augmented, _) =
        train_filter(&dataset, &images, &detector, &options, &|_| {}).expect("augmented");
    (plain, augmented)
}

/// Marks of the fixture's test frames, degraded by `chain`, that `filter`
/// keeps (a kept candidate within 1.5 px of a visible labelled centre).
fn marks_kept(filter: &FilterModel, chain: &Chain) -> (usize, usize) {
    let dataset = Dataset::load(fixture()).expect("fixture dataset");
    let detector = CandidateDetector::new(&dataset.constellation, CandidateParams::default());
    let (mut kept, mut marks) = (0, 0);
    for (i, label) in dataset
        .images
        .iter()
        .filter(|l| l.split == Split::Test)
        .enumerate()
    {
        let image = read_image(&dataset.image_path(label)).expect("image");
        let degraded = chain.apply(&image, i as u64).expect("degraded");
        let scored = filter
            .score(detector.detect(&degraded).expect("candidates"))
            .expect("scored");
        for centre in label
            .markers
            .iter()
            .filter(|m| m.visible)
            .filter_map(|m| m.centre_px)
        {
            marks += 1;
            kept += usize::from(
                scored
                    .iter()
                    .any(|s| s.kept && (s.candidate.centre_px - centre).norm() <= 1.5),
            );
        }
    }
    (kept, marks)
}

#[test]
fn augmentation_teaches_the_filter_dim_and_compressed_frames_and_is_deterministic() {
    let (plain, augmented) = filters(3, 0);
    assert!(
        augmented.training().positives >= 3 * plain.training().positives,
        "3 copies of each train frame: {} marks learnt against {} without",
        augmented.training().positives,
        plain.training().positives
    );
    // Invalid draws are refused before any work, naming the field.
    let dataset = Dataset::load(fixture()).expect("fixture dataset");
    let images = train_images(&dataset, &|_| {}).expect("train images");
    let mut options = TrainOptions::new(1);
    options.augment = Some(Augment {
        copies: 1,
        draws: Augmentation {
            gain: [2.0, 1.0],
            ..Augmentation::default()
        },
    });
    let detector = CandidateDetector::new(&dataset.constellation, options.candidates);
    let err = train_filter(&dataset, &images, &detector, &options, &|_| {})
        .expect_err("reversed gain range");
    assert!(
        matches!(err, PipelineError::Augment(_)) && err.to_string().contains("gain"),
        "{err}"
    );
    // Whatever the threads, the same bytes.
    let (_, again) = filters(3, 1);
    let tmp = tempfile::tempdir().expect("tmp");
    augmented.save(&tmp.path().join("a.json")).expect("save");
    again.save(&tmp.path().join("b.json")).expect("save");
    assert_eq!(
        std::fs::read(tmp.path().join("a.json")).expect("a"),
        std::fs::read(tmp.path().join("b.json")).expect("b"),
        "augmented training on 1 thread and on all must give the same filter"
    );
    // Clean frames: nothing lost.
    let clean = Chain::default();
    let (plain_clean, marks) = marks_kept(&plain, &clean);
    let (augmented_clean, _) = marks_kept(&augmented, &clean);
    assert!(
        augmented_clean + 1 >= plain_clean,
        "clean test frames: {augmented_clean} of {marks} marks kept with augmentation, {plain_clean} without"
    );
    // A dimmer, compressed camera: the plain filter goes blind, the
    // augmented one must not.
    let dim = Chain::parse("gain=0.45,jpeg=35").expect("chain");
    let (plain_dim, marks) = marks_kept(&plain, &dim);
    let (augmented_dim, _) = marks_kept(&augmented, &dim);
    println!(
        "marks kept on {marks} test marks: clean {plain_clean} / {augmented_clean}, gain 0.45 + JPEG 35 {plain_dim} / {augmented_dim} (plain / augmented)"
    );
    assert!(
        augmented_dim * 4 >= marks * 3 && augmented_dim > plain_dim,
        "gain 0.45 and JPEG 35: {augmented_dim} of {marks} marks kept with augmentation, {plain_dim} without"
    );
}
