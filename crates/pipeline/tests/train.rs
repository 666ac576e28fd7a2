//! Training a bundle through the library (`itertag train`'s call) on the
//! committed frames of the real 4-dot video: every stage reports, the
//! bundle round-trips through its folder in the current format and
//! detects on the test frames; a dataset without labelled train images is
//! refused naming its labels file.

use std::path::Path;
use std::sync::Mutex;

use itertag_core::{Dataset, Split};
use itertag_pipeline::train::{TrainEvent, TrainOptions, train_bundle};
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
        !index.contains("camera_file"),
        "no calibration file, no key (bundles stay as before): {index}"
    );
    let mut recorded = ModelBundle::load(tmp.path().join("model")).expect("load");
    recorded.camera_file = Some("calib/cam0.yaml".into());
    recorded
        .save(tmp.path().join("recorded"), false)
        .expect("save");
    let back = ModelBundle::load(tmp.path().join("recorded")).expect("load");
    assert_eq!(back.camera_file.as_deref(), Some("calib/cam0.yaml"));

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
