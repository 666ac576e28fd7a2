//! The pipeline end to end on rendered images: a bundle trained from a
//! small dataset identifies most test images and never reports a wrong
//! identification; target-free images give no identification; the report
//! has every key of the data contract; bad bundles and bad images give
//! clear errors.

use std::path::Path;

use itertag_candidates::{CandidateDetector, CandidateParams, NestChoice, read_image};
use itertag_core::metrics::training_labels;
use itertag_core::{Constellation, Dataset, FeatureSet, Split};
use itertag_eval::evaluate::{EvaluationOptions, evaluate};
use itertag_filtering::{FilterModel, ForestParams};
use itertag_identification::{TrainingOptions, train};
use itertag_pipeline::verify::{VerifyParams, null_admissible_rate};
use itertag_pipeline::{ModelBundle, Pipeline, Status};
use itertag_synth::{DatasetRequest, SceneOptions, write_dataset};

fn config_path(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../configs/{name}.json"))
}

fn render(
    dir: &Path,
    name: &str,
    images: usize,
    train: usize,
    seed: u64,
    no_marks: bool,
) -> Dataset {
    let request = DatasetRequest {
        config_path: config_path(name),
        out: dir.to_path_buf(),
        images,
        train,
        seed,
        scene: SceneOptions {
            occlusion_probability: 0.2,
            no_marks,
        },
        repeats: 1,
        threads: 0,
        force: false,
        impostor: None,
    };
    write_dataset(&request, &|| {}).expect("render");
    Dataset::load(dir).expect("dataset")
}

fn train_bundle(dataset: &Dataset) -> ModelBundle {
    let c = dataset.constellation.clone();
    let params = CandidateParams::default();
    let detector = CandidateDetector::new(&c, params);
    let mut samples = Vec::new();
    for label in dataset.images.iter().filter(|i| i.split == Split::Train) {
        let img = read_image(&dataset.image_path(label)).expect("image");
        let cands = detector.detect(&img).expect("detect");
        let labels = training_labels(&c, label, &cands);
        for (cand, l) in cands.into_iter().zip(labels) {
            if let Some(l) = l {
                samples.push((cand, l));
            }
        }
    }
    let forest = ForestParams {
        trees: 30,
        ..ForestParams::default()
    };
    let filter = FilterModel::train(&samples, FeatureSet::Extended, c.marker.appearance, &forest)
        .expect("filter");
    let options = TrainingOptions {
        views: 2000,
        max_iterations: 200,
        ..TrainingOptions::improved()
    };
    let identifier = train(&c, &options, |_, _| {}).expect("identifier");
    ModelBundle {
        verification: {
            let mut p = VerifyParams::default();
            p.gates.null_admissible_rate = Some(null_admissible_rate(&c, 4000, 1));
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

#[test]
fn identifies_rendered_images_and_never_lies() {
    let tmp = tempfile::tempdir().expect("tmp");
    let dataset = render(&tmp.path().join("ds"), "bridging_link", 60, 20, 5, false);
    let bundle = train_bundle(&dataset);
    bundle.save(tmp.path().join("model"), false).expect("save");
    let pipeline = Pipeline::new(ModelBundle::load(tmp.path().join("model")).expect("load"));

    let e = evaluate(
        &pipeline,
        &dataset,
        "ds",
        &EvaluationOptions::default(),
        &|| {},
    );
    let r = &e.report.to_json();
    assert_eq!(r["use_case"], "bridging_link");
    assert!(r["dataset"].is_string() && r["images"].is_u64(), "{r}");
    // Rates are numbers in [0, 1] (on this dataset every one is defined).
    for key in [
        "candidate_detection_rate",
        "false_candidate_rate",
        "filter_true_positive_rate",
        "filter_false_positive_rate",
        "identification_rate",
        "full_pipeline_detection_rate",
        "wrong_identification_rate",
        "rejection_rate",
    ] {
        let v = r[key].as_f64().unwrap_or(f64::NAN);
        assert!((0.0..=1.0).contains(&v), "{key}: {}", r[key]);
    }
    assert!(
        r["centre_error_px"].is_object() && r["timing_ms"].is_object(),
        "{r}"
    );
    // Table III: a rate (or null, when no view is identifiable) per mark.
    for id in ["1", "2", "3", "4", "5", "6"] {
        let cell = &r["occlusion"][id];
        assert!(
            cell.is_null() || cell.as_f64().is_some_and(|v| (0.0..=1.0).contains(&v)),
            "occlusion {id}: {cell}"
        );
    }
    assert!(
        r["occlusion"]["1"].is_number(),
        "mark 1 missing is identifiable on rendered bridging links: {}",
        r["occlusion"]
    );
    // Accuracy over the identified frames is measured; precision needs pose
    // groups, which this dataset has not.
    for k in ["e_t", "e_x", "e_y", "e_z", "e_R", "e_a", "e_b", "e_c"] {
        assert!(r["pose"]["accuracy"][k]["mean"].is_number(), "accuracy {k}");
        assert!(r["pose"]["precision"][k]["max"].is_null(), "precision {k}");
    }
    assert_eq!(r["test_images"], 40);
    // No pose groups in this dataset: precision cannot be computed.
    assert!(r["pose"]["precision"]["e_t"]["mean"].is_null());
    let full = r["full_pipeline_detection_rate"].as_f64().expect("rate");
    assert!(full >= 0.8, "full pipeline detection rate {full}");
    assert_eq!(r["wrong_identification_rate"].as_f64(), Some(0.0));
    // After verification: no reported mark wrong, most detected marks reported.
    assert_eq!(r["verified_mark_false_positive_rate"].as_f64(), Some(0.0));
    let tpr = r["verified_mark_true_positive_rate"]
        .as_f64()
        .expect("rate");
    assert!(tpr >= 0.8 * full, "verified mark TPR {tpr}");
    let e_t = r["pose"]["accuracy"]["e_t"]["mean"].as_f64().expect("e_t");
    assert!(e_t < 5.0, "mean translation error {e_t} mm");

    // Target-free images (same kind of scenes, no marks): nothing identified.
    let empty = render(&tmp.path().join("empty"), "bridging_link", 20, 0, 9, true);
    for label in &empty.images {
        let r = pipeline.detect_file(&empty.image_path(label), &label.file);
        assert_ne!(
            r.status,
            Status::Identified,
            "{}: identified on a target-free image",
            label.file
        );
        assert!(r.markers.is_empty() && r.pose.is_none());
    }

    // Bad images: a clear error status, never a panic.
    let junk = tmp.path().join("junk.png");
    std::fs::write(&junk, b"not a png").expect("write");
    let r = pipeline.detect_file(&junk, "junk.png");
    assert_eq!(r.status, Status::Error);
    assert!(r.error.as_deref().is_some_and(|e| e.contains("junk.png")));
    let v = serde_json::to_value(itertag_pipeline::wire::DetectionJson::from(&r)).expect("json");
    assert_eq!(v["status"], "error");
    assert!(v.get("pose").is_none() && v["markers"].as_array().is_some_and(Vec::is_empty));
    let small = itertag_core::GrayImage::new(10, 10, vec![0; 100]).expect("image");
    let r = pipeline.detect_image(&small, "small");
    assert_eq!(r.status, Status::Error);
    assert!(r.error.as_deref().is_some_and(|e| e.contains("10x10")));
}

#[test]
fn bad_bundles_are_refused_naming_the_file() {
    let tmp = tempfile::tempdir().expect("tmp");
    let err = ModelBundle::load(tmp.path().join("nothing")).expect_err("missing");
    assert!(err.to_string().contains("nothing"), "{err}");

    let dataset = render(&tmp.path().join("ds"), "knuckle", 12, 12, 3, false);
    let bundle = train_bundle(&dataset);
    let dir = tmp.path().join("model");
    bundle.save(&dir, false).expect("save");
    assert!(
        bundle.save(&dir, false).is_err(),
        "refuses to overwrite without force"
    );
    bundle.save(&dir, true).expect("force");
    let loaded = ModelBundle::load(&dir).expect("loads");
    assert_eq!(loaded.candidates.nest_choice, NestChoice::HighestContrast);

    assert_eq!(loaded.format, itertag_pipeline::bundle::BUNDLE_FORMAT);
    assert!(loaded.assumed.is_empty());

    // The current format spells every setting out: one missing is an
    // error naming it.
    let index_path = dir.join("model.json");
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&index_path).expect("read")).expect("json");
    let mut missing = index.clone();
    missing["verification"]["gates"]
        .as_object_mut()
        .expect("gates")
        .remove("max_false_alarms");
    std::fs::write(&index_path, missing.to_string()).expect("write");
    let err = ModelBundle::load(&dir)
        .expect_err("missing field")
        .to_string();
    assert!(
        err.contains("model.json") && err.contains("max_false_alarms"),
        "{err}"
    );
    // A candidate setting too (its struct would quietly default it).
    let mut missing = index.clone();
    missing["candidates"]
        .as_object_mut()
        .expect("candidates")
        .remove("nest_choice");
    std::fs::write(&index_path, missing.to_string()).expect("write");
    let err = ModelBundle::load(&dir)
        .expect_err("missing candidate field")
        .to_string();
    assert!(err.contains("candidates.nest_choice"), "{err}");

    // An `itertag-model/1` bundle (flat settings) written before
    // `nest_choice` and `null_part_sized` existed, its `f` measured on
    // whole-image clutter: read by that format's reader, which keeps the
    // rule its filter was trained on and measures `f` again.
    let mut v1 = index.clone();
    v1["format"] = "itertag-model/1".into();
    let mut flat = serde_json::Map::new();
    for part in ["search", "gates"] {
        for (k, v) in index["verification"][part].as_object().expect("part") {
            flat.insert(k.clone(), v.clone());
        }
    }
    flat.insert("null_admissible_rate".into(), 0.0022.into());
    flat.remove("shape_evidence");
    v1["verification"] = flat.into();
    v1["candidates"]
        .as_object_mut()
        .expect("candidates")
        .remove("nest_choice");
    std::fs::write(&index_path, v1.to_string()).expect("write");
    let old = ModelBundle::load(&dir).expect("a v1 bundle loads");
    assert_eq!(old.format, "itertag-model/1");
    assert_eq!(old.candidates.nest_choice, NestChoice::Smallest);
    let c = Constellation::load(config_path("knuckle")).expect("config");
    let f = itertag_pipeline::verify::null_admissible_rate(&c, 20_000, 1);
    assert_eq!(old.verification.gates.null_admissible_rate, Some(f));
    assert!(f > 0.0022);
    assert!(
        old.assumed.iter().any(|a| a.contains("nest_choice"))
            && old.assumed.iter().any(|a| a.contains("measured again"))
            && old.assumed.iter().any(|a| a.contains("shape_evidence")),
        "{:?}",
        old.assumed
    );
    // The other settings carried over field for field; what v1 lacked took
    // v1's defaults (shape evidence off).
    let mut expected = bundle.verification.clone();
    expected.gates.null_admissible_rate = Some(f);
    expected.gates.shape_evidence = false;
    assert_eq!(old.verification, expected);

    // Another constellation's config in the bundle: the identifier refuses.
    let other = Constellation::load(config_path("bridging_link")).expect("config");
    std::fs::write(
        dir.join("constellation.json"),
        other.to_json_value().to_string(),
    )
    .expect("write");
    let err = ModelBundle::load(&dir).expect_err("mismatch").to_string();
    assert!(err.contains("identifier.json"), "{err}");

    // Bad index.
    std::fs::write(dir.join("model.json"), r#"{"format": "itertag-model/9"}"#).expect("write");
    let err = ModelBundle::load(&dir).expect_err("format").to_string();
    assert!(
        err.contains("model.json") && err.contains("format"),
        "{err}"
    );
    std::fs::write(dir.join("model.json"), "{").expect("write");
    assert!(ModelBundle::load(&dir).is_err());
}
