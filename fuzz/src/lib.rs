//! Fuzz target bodies. Each takes arbitrary bytes and must never panic:
//! bad input is an `Err`, never a crash. `cargo fuzz run <target>
//! --features libfuzzer` (nightly; see `scripts/fuzz`) drives them with
//! libFuzzer; `tests/smoke.rs` runs them on stable over seeded mutations
//! of real files, so they keep compiling and passing in every test run.
//!
//! - [`config_json`]: the constellation-config loader, then what a valid
//!   config feeds (candidate sizes, projections, the identifier's inputs).
//! - [`model_json`]: the filter model, identifier model and bundle-index
//!   loaders (the first byte picks one), around a real bundle.
//! - [`dataset_json`]: the dataset `labels.json` loader and the label
//!   metrics it feeds.
//! - [`identify_points`]: identification, pose estimation and the verified
//!   pipeline on arbitrary point sets (NaN, infinities, duplicates, huge
//!   or clustered coordinates, any count).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use itertag_candidates::{CandidateDetector, CandidateParams};
use itertag_core::{
    Appearance, Candidate, CandidateFeatures, Constellation, Dataset, FeatureSet, ScoredCandidate,
};
use itertag_filtering::{FilterModel, ForestParams};
use itertag_identification::{Identifier, TrainingOptions, train};
use itertag_pipeline::{ModelBundle, Pipeline};
use itertag_pose::{Correspondence, PoseOptions, estimate};
use nalgebra::Point2;

/// The knuckle config, as committed.
pub const KNUCKLE_JSON: &str = include_str!("../../configs/knuckle.json");

/// What the targets share: a real (small) model bundle on disk and a
/// dataset folder holding a config, built once per process.
pub struct Fixture {
    _dir: tempfile::TempDir,
    /// The bundle folder.
    pub bundle_dir: PathBuf,
    /// A dataset folder with `constellation.json` (labels written per run).
    pub dataset_dir: PathBuf,
    /// A scratch file for loaders that take a path.
    pub scratch: PathBuf,
    /// The knuckle constellation.
    pub constellation: Constellation,
    /// The pipeline over the bundle.
    pub pipeline: Pipeline,
}

fn feature(v: f64) -> CandidateFeatures {
    CandidateFeatures {
        normalized_area: v,
        circularity: v,
        solidity: v,
        extent: v,
        mean_intensity: v,
        centroid_x: v,
        centroid_y: v,
        contrast: v,
        peak_contrast: v,
        axis_ratio: v,
        inside_std: v,
        ring_std: v,
        saturated_fraction: v,
        outer_contrast: v,
        profile_flatness: v,
        half_max_area: v,
        half_max_axis_ratio: v,
        area_outside_range: v,
        half_max_area_outside_range: v,
    }
}

fn candidate(x: f64, y: f64, v: f64) -> Candidate {
    Candidate {
        centre_px: Point2::new(x, y),
        area_px: 40,
        bbox_px: [
            (x as i32).saturating_sub(3),
            (y as i32).saturating_sub(3),
            7,
            7,
        ],
        features: feature(v),
        half_max_blob: Some(itertag_core::HalfMaxBlob {
            axis_ratio: v,
            area_px: 40.0 * v,
            major_axis_rad: (v > 0.3).then_some(3.0 * v - 1.5),
        }),
        cut: (v > 0.5).then_some(itertag_core::Cut {
            point_px: nalgebra::Point2::new(3.0, 4.0),
            normal: [0.6, 0.8],
            axis_ratio: (v > 0.7).then_some(v),
        }),
    }
}

/// The shared fixture (trains a tiny filter and identifier the first time).
pub fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temporary folder");
        let constellation = Constellation::from_json_str(KNUCKLE_JSON, Path::new("knuckle.json"))
            .expect("the committed config is valid");
        // A filter that calls features near 1 marks: enough to exercise
        // the loaders and the pipeline's use of scores.
        let samples: Vec<(Candidate, bool)> = (0..200)
            .map(|i| {
                let mark = i % 2 == 0;
                let v = if mark { 1.0 } else { 0.0 } + (i as f64 * 0.618).fract() * 0.3;
                (candidate(10.0, 10.0, v), mark)
            })
            .collect();
        let forest = ForestParams {
            trees: 5,
            ..ForestParams::default()
        };
        let filter =
            FilterModel::train(&samples, FeatureSet::Extended, Appearance::Bright, &forest)
                .expect("filter");
        let options = TrainingOptions {
            views: 300,
            max_iterations: 20,
            ..TrainingOptions::improved()
        };
        let identifier = train(&constellation, &options, |_, _| {}).expect("identifier");
        let bundle = ModelBundle {
            constellation: constellation.clone(),
            candidates: CandidateParams::default(),
            filter,
            identifier,
            verification: Default::default(),
            format: itertag_pipeline::bundle::BUNDLE_FORMAT,
            assumed: Vec::new(),
            camera_file: None,
            augment: None,
        };
        let bundle_dir = dir.path().join("bundle");
        bundle.save(&bundle_dir, false).expect("bundle");
        let dataset_dir = dir.path().join("dataset");
        std::fs::create_dir_all(&dataset_dir).expect("dataset folder");
        std::fs::write(dataset_dir.join("constellation.json"), KNUCKLE_JSON).expect("config");
        let scratch = dir.path().join("scratch.json");
        let pipeline = Pipeline::new(bundle);
        Fixture {
            _dir: dir,
            bundle_dir,
            dataset_dir,
            scratch,
            constellation,
            pipeline,
        }
    })
}

/// Constellation config loader, then what a valid config feeds.
pub fn config_json(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let Ok(c) = Constellation::from_json_str(&text, Path::new("fuzz.json")) else {
        return;
    };
    let _ = c.fingerprint();
    let detector = CandidateDetector::new(&c, CandidateParams::default());
    let _ = detector.area_limits_px();
    for m in &c.markers {
        let _ = c.camera.project(&m.position_mm);
    }
    let _ = itertag_identification::features::normalise(
        &c.camera,
        &[Point2::new(1.0, 2.0), Point2::new(30.0, 40.0)],
    );
}

/// Filter model (first byte even), identifier model (odd, `% 4 == 1`) or
/// bundle index (`% 4 == 3`) from the remaining bytes.
pub fn model_json(data: &[u8]) {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    let f = fixture();
    match which % 4 {
        0 | 2 => {
            if std::fs::write(&f.scratch, rest).is_ok() {
                if let Ok(model) = FilterModel::load(&f.scratch) {
                    let _ = model.check_appearance(Appearance::Bright, &f.scratch);
                    let _ = model.score(vec![candidate(5.0, 5.0, 0.5), candidate(9.0, 9.0, 1.0)]);
                }
            }
        }
        1 => {
            if let Ok(value) = serde_json::from_slice::<serde_json::Value>(rest) {
                if let Ok(model) =
                    Identifier::from_json_value(&value, Path::new("fuzz.json"), &f.constellation)
                {
                    let _ = model.identify(&[
                        Point2::new(100.0, 100.0),
                        Point2::new(200.0, 120.0),
                        Point2::new(150.0, 300.0),
                        Point2::new(400.0, 250.0),
                    ]);
                }
            }
        }
        _ => {
            let index = f.bundle_dir.join("model.json");
            let original = std::fs::read(&index).unwrap_or_default();
            if std::fs::write(&index, rest).is_ok() {
                if let Ok(bundle) = ModelBundle::load(&f.bundle_dir) {
                    let pipeline = Pipeline::new(bundle);
                    let _ = pipeline.identify(&scored_from(&[0; 64]));
                }
            }
            let _ = std::fs::write(&index, original);
        }
    }
}

/// The dataset loader on arbitrary `labels.json` bytes, and the label
/// metrics of whatever loads.
pub fn dataset_json(data: &[u8]) {
    let f = fixture();
    let labels = f.dataset_dir.join("labels.json");
    if std::fs::write(&labels, data).is_err() {
        return;
    }
    let Ok(d) = Dataset::load(&f.dataset_dir) else {
        return;
    };
    for image in &d.images {
        for m in &d.constellation.markers {
            let _ = image.match_tolerance_px(&d.constellation, m.id);
            if let Some(pose) = &image.object_to_camera {
                let _ = itertag_core::dataset::expected_visible_markers(&d.constellation, pose);
            }
        }
        let _ = image.matching_marker(&d.constellation, &Point2::new(100.0, 100.0), None);
    }
    let _ = d.to_json_value();
}

/// Reads 8 bytes as an `f64`: raw bits (NaN, infinities, huge) when the
/// mode says so, else a coordinate inside a 720 x 576 frame.
fn number(bytes: &[u8], raw: bool, scale: f64) -> f64 {
    let mut b = [0u8; 8];
    b[..bytes.len().min(8)].copy_from_slice(&bytes[..bytes.len().min(8)]);
    if raw {
        f64::from_le_bytes(b)
    } else {
        (u64::from_le_bytes(b) % 1_000_000) as f64 / 1_000_000.0 * scale
    }
}

fn points_from(data: &[u8]) -> Vec<Point2<f64>> {
    let Some((&mode, rest)) = data.split_first() else {
        return Vec::new();
    };
    let raw = mode & 1 == 1;
    rest.chunks(16)
        .take(40)
        .map(|c| {
            let (a, b) = c.split_at(c.len().min(8));
            Point2::new(number(a, raw, 720.0), number(b, raw, 576.0))
        })
        .collect()
}

fn scored_from(data: &[u8]) -> Vec<ScoredCandidate> {
    points_from(data)
        .into_iter()
        .enumerate()
        .map(|(i, p)| {
            let score = ((i * 37 + data.len()) % 101) as f64 / 100.0;
            ScoredCandidate {
                candidate: candidate(p.x, p.y, score),
                score,
                kept: score > 0.2,
            }
        })
        .collect()
}

/// Identification, pose and the verified pipeline on arbitrary points.
pub fn identify_points(data: &[u8]) {
    let f = fixture();
    let points = points_from(data);
    let identifier = &f.pipeline.bundle().identifier;
    if let Ok(id) = identifier.identify(&points) {
        let correspondences: Vec<Correspondence> = id
            .ids
            .iter()
            .zip(&points)
            .filter_map(|(&marker_id, &pixel)| {
                let marker = f
                    .constellation
                    .markers
                    .iter()
                    .position(|m| m.id == marker_id)?;
                Some(Correspondence { marker, pixel })
            })
            .collect();
        let _ = estimate(&f.constellation, &correspondences, &PoseOptions::default());
    }
    let scored = scored_from(data);
    let outcome = f.pipeline.identify(&scored);
    let _ = f.pipeline.result("fuzz", &scored, &outcome);
}
