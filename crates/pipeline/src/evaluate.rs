//! `itertag evaluate`: every figure of the paper's Tables II-V from a model
//! bundle and a labelled dataset, computed by one piece of code that the
//! tests use too. Definitions (test split):
//!
//! - Table II candidate and filter rows: [`itertag_core::metrics`];
//! - identification rate = marks given the right id / marks, over test
//!   images where every mark is visible, detected and kept;
//! - full pipeline detection rate = images with status identified, >= 4
//!   marks reported and every reported id right / test images;
//! - wrong identification rate = images identified with any reported mark
//!   wrong (not within the match tolerance of the visible mark of that id)
//!   / test images;
//! - rejection rate = images rejected or not found / test images;
//! - occlusion (Table III) = per mark, over test images where every mark is
//!   visible and detected by a candidate, the share where the verified
//!   pipeline, run without that mark's candidate, identifies every other
//!   mark rightly; indistinguishable cases are named
//!   ([`crate::occlusion`]);
//! - pose (Tables IV, V): accuracy over right identifications with a known
//!   pose, precision over `pose_group`s of at least two right ones
//!   ([`itertag_pose::errors`]).

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point2};
use serde_json::{Value, json};

use itertag_core::metrics::{CandidateCounts, Judgement, detected_marks, judge_identification};
use itertag_core::pose::object_to_camera_from_rvec_tvec;
use itertag_core::{Dataset, ImageLabel, ScoredCandidate, Split};
use itertag_pose::Correspondence;
use itertag_pose::errors::{PoseErrors, accuracy, mean_max, precision};

use crate::detect::Pipeline;
use crate::occlusion::{Answer, OcclusionTable, answer_from_ids, occlusion_table};
use crate::parallel;
use crate::result::{DetectionResult, Status};

/// Evaluation settings.
#[derive(Clone, Debug)]
pub struct EvaluationOptions {
    /// Match tolerance override, pixels (default: the contract's).
    pub tolerance_override_px: Option<f64>,
    /// Margin below which a one-missing case is indistinguishable, pixels.
    pub ambiguity_tolerance_px: f64,
    /// Worker threads (0: all cores).
    pub threads: usize,
    /// Compute Table III (costly: the pipeline runs `N + 1` more times per
    /// complete image). Without it the `occlusion` figures are `null`.
    pub table3: bool,
}

impl Default for EvaluationOptions {
    fn default() -> Self {
        EvaluationOptions {
            tolerance_override_px: None,
            ambiguity_tolerance_px: 1.0,
            threads: 0,
            table3: true,
        }
    }
}

/// One evaluated test image.
#[derive(Clone, Debug)]
pub struct ImageRecord {
    /// Index into the dataset's images.
    pub index: usize,
    /// The pipeline's result.
    pub result: DetectionResult,
    /// How the result was judged.
    pub judgement: Judgement,
    /// Pose accuracy, for right identifications with a known pose.
    pub pose_errors: Option<PoseErrors>,
}

/// Everything an evaluation measured.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// The machine-readable report (`report.json`, every key of the spec).
    pub report: Value,
    /// Per test image.
    pub images: Vec<ImageRecord>,
    /// Table III with the verified pipeline.
    pub occlusion_pipeline: OcclusionTable,
    /// Table III with the bundle's identifier alone (no verification).
    pub occlusion_identifier: OcclusionTable,
    /// Candidate and filter counts.
    pub counts: CandidateCounts,
    /// Pose accuracy of each right identification with a known pose.
    pub accuracy: Vec<PoseErrors>,
    /// Pose precision of each pose group.
    pub precision: Vec<PoseErrors>,
}

fn ratio(num: usize, den: usize) -> Value {
    if den == 0 {
        Value::Null
    } else {
        json!(num as f64 / den as f64)
    }
}

fn stats(values: &[PoseErrors]) -> Value {
    let names = PoseErrors::default().named().map(|(n, _)| n);
    let mut out = serde_json::Map::new();
    for (k, name) in names.iter().enumerate() {
        let v: Vec<f64> = values.iter().map(|e| e.named()[k].1).collect();
        out.insert(
            (*name).to_string(),
            match mean_max(&v) {
                Some(m) => json!({ "mean": m.mean, "max": m.max }),
                None => json!({ "mean": null, "max": null }),
            },
        );
    }
    Value::Object(out)
}

fn percentile(sorted: &[f64], q: f64) -> Value {
    if sorted.is_empty() {
        return Value::Null;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    json!(sorted[i])
}

/// Runs the evaluation on the dataset's test split. `dataset_name` is what
/// the report's `dataset` field says; `progress` is called once per unit of
/// work (images, then Table III views).
pub fn evaluate(
    pipeline: &Pipeline,
    dataset: &Dataset,
    dataset_name: &str,
    options: &EvaluationOptions,
    progress: &(dyn Fn() + Sync),
) -> Evaluation {
    let c = &pipeline.bundle().constellation;
    let tol = options.tolerance_override_px;
    let test: Vec<(usize, &ImageLabel)> = dataset
        .images
        .iter()
        .enumerate()
        .filter(|(_, l)| l.split == Split::Test && l.labelled)
        .collect();
    let runs: Vec<(DetectionResult, Vec<ScoredCandidate>)> =
        parallel::map(&test, options.threads, |(_, label)| {
            let path = dataset.image_path(label);
            let r = pipeline.detect_file_scored(&path, &label.file);
            progress();
            r
        });

    let mut counts = CandidateCounts::default();
    let mut records = Vec::with_capacity(test.len());
    let (mut id_right, mut id_marks) = (0usize, 0usize);
    // Marks reported by identified frames: right and wrong (the candidate
    // selection after verification, beside the filter's).
    let (mut reported_right, mut reported_wrong) = (0usize, 0usize);
    let mut views: Vec<Vec<Correspondence>> = Vec::new();
    let mut view_candidates: Vec<(usize, Vec<usize>)> = Vec::new(); // (run, candidate per marker)
    for (run, ((index, label), (result, scored))) in test.iter().zip(&runs).enumerate() {
        if result.status != Status::Error {
            counts.add_image(c, label, scored, tol);
        }
        let reported: Vec<(u32, Point2<f64>)> = result
            .markers
            .iter()
            .map(|m| (m.id, Point2::new(m.x, m.y)))
            .collect();
        let judgement = judge_identification(
            c,
            label,
            result.status == Status::Identified,
            &reported,
            tol,
        );
        if result.status == Status::Identified {
            for (id, p) in &reported {
                if itertag_core::metrics::reported_marker_is_right(c, label, *id, p, tol) {
                    reported_right += 1;
                } else {
                    reported_wrong += 1;
                }
            }
        }
        let pose_errors = match (judgement, &label.object_to_camera, &result.pose) {
            (Judgement::Right, Some(truth), Some(p)) => Some(accuracy(
                truth,
                &object_to_camera_from_rvec_tvec(p.rvec, p.tvec),
            )),
            _ => None,
        };
        // Identification rate: every mark visible, detected and kept.
        let all_visible = label.markers.iter().all(|m| m.visible);
        if all_visible && result.status != Status::Error {
            let kept: Vec<usize> = (0..scored.len()).filter(|&i| scored[i].kept).collect();
            let kept_centres: Vec<Point2<f64>> = kept
                .iter()
                .map(|&i| scored[i].candidate.centre_px)
                .collect();
            if detected_marks(c, label, &kept_centres, tol)
                .iter()
                .all(Option::is_some)
            {
                id_marks += c.markers.len();
                if result.status == Status::Identified {
                    id_right += reported
                        .iter()
                        .filter(|(id, p)| {
                            itertag_core::metrics::reported_marker_is_right(c, label, *id, p, tol)
                        })
                        .count();
                }
            }
            let centres: Vec<Point2<f64>> = scored.iter().map(|s| s.candidate.centre_px).collect();
            let det = detected_marks(c, label, &centres, tol);
            if det.iter().all(Option::is_some) {
                let per_marker: Vec<usize> = det.iter().flatten().copied().collect();
                views.push(
                    per_marker
                        .iter()
                        .enumerate()
                        .map(|(m, &k)| Correspondence {
                            marker: m,
                            pixel: centres[k],
                        })
                        .collect(),
                );
                view_candidates.push((run, per_marker));
            }
        }
        records.push(ImageRecord {
            index: *index,
            result: result.clone(),
            judgement,
            pose_errors,
        });
    }

    // Table III, verified pipeline and identifier alone.
    let pipeline_answer = |v: usize, observed: &[Correspondence]| -> Answer {
        progress();
        let (run, per_marker) = &view_candidates[v];
        let scored = &runs[*run].1;
        let dropped: Vec<usize> = (0..c.markers.len())
            .filter(|m| !observed.iter().any(|o| o.marker == *m))
            .map(|m| per_marker[m])
            .collect();
        let keep: Vec<usize> = (0..scored.len()).filter(|i| !dropped.contains(i)).collect();
        let subset: Vec<ScoredCandidate> = keep.iter().map(|&i| scored[i].clone()).collect();
        let outcome = pipeline.identify(&subset);
        if std::env::var_os("ITERTAG_DEBUG").is_some() && outcome.status != Status::Identified {
            eprintln!(
                "table3 view {v} dropped {:?}: {:?}",
                dropped, outcome.reason
            );
        }
        let verified = outcome
            .verified
            .filter(|_| outcome.status == Status::Identified)?;
        Some(
            observed
                .iter()
                .map(|o| {
                    let original = per_marker[o.marker];
                    let new = keep.iter().position(|&i| i == original)?;
                    verified
                        .matches
                        .iter()
                        .find(|(k, _)| *k == new)
                        .map(|(_, m)| *m)
                })
                .collect(),
        )
    };
    if !options.table3 {
        views.clear();
    }
    let occlusion_pipeline = occlusion_table(
        c,
        &views,
        pipeline_answer,
        options.ambiguity_tolerance_px,
        options.threads,
    );
    let identifier = &pipeline.bundle().identifier;
    let occlusion_identifier = occlusion_table(
        c,
        &views,
        |_, observed| {
            let pts: Vec<Point2<f64>> = observed.iter().map(|o| o.pixel).collect();
            let id = identifier.identify(&pts).ok()?;
            answer_from_ids(c, &id.ids)
        },
        options.ambiguity_tolerance_px,
        options.threads,
    );

    // Pose accuracy and precision.
    let accuracy_list: Vec<PoseErrors> = records.iter().filter_map(|r| r.pose_errors).collect();
    let mut groups: BTreeMap<i64, Vec<Isometry3<f64>>> = BTreeMap::new();
    for r in &records {
        let label = &dataset.images[r.index];
        if let (Judgement::Right, Some(g), Some(p)) =
            (r.judgement, label.pose_group, &r.result.pose)
        {
            groups
                .entry(g)
                .or_default()
                .push(object_to_camera_from_rvec_tvec(p.rvec, p.tvec));
        }
    }
    let precision_list: Vec<PoseErrors> = groups.values().filter_map(|g| precision(g)).collect();

    let n_test = test.len();
    let count = |j: Judgement| records.iter().filter(|r| r.judgement == j).count();
    let rejected = records
        .iter()
        .filter(|r| matches!(r.result.status, Status::Rejected | Status::NotFound))
        .count();
    let errors = records
        .iter()
        .filter(|r| r.result.status == Status::Error)
        .count();
    let rates = counts.rates();
    let opt = |v: Option<f64>| v.map_or(Value::Null, |v| json!(v));
    let mut occlusion = serde_json::Map::new();
    for (id, cell) in &occlusion_pipeline.missing {
        occlusion.insert(id.to_string(), opt(cell.rate()));
    }
    let mut totals: Vec<f64> = records.iter().map(|r| r.result.timing_ms.total).collect();
    totals.sort_by(f64::total_cmp);
    let report = json!({
        "use_case": c.name,
        "dataset": dataset_name,
        "images": dataset.images.len(),
        "test_images": n_test,
        "candidate_detection_rate": opt(rates.candidate_detection_rate),
        "false_candidate_rate": opt(rates.false_candidate_rate),
        "filter_true_positive_rate": opt(rates.filter_true_positive_rate),
        "filter_false_positive_rate": opt(rates.filter_false_positive_rate),
        "identification_rate": ratio(id_right, id_marks),
        "full_pipeline_detection_rate": ratio(count(Judgement::Right), n_test),
        "wrong_identification_rate": ratio(count(Judgement::Wrong), n_test),
        "rejection_rate": ratio(rejected, n_test),
        "occlusion": Value::Object(occlusion),
        "pose": {
            "accuracy": stats(&accuracy_list),
            "precision": stats(&precision_list),
        },
        "centre_error_px": { "mean": opt(rates.centre_error_mean_px), "max": opt(rates.centre_error_max_px) },
        "timing_ms": { "median_total": percentile(&totals, 0.5), "p95_total": percentile(&totals, 0.95) },
        // Optional extras (the contract allows added fields).
        "error_images": errors,
        // After verification: reported marks that are right / visible
        // marks some candidate detected, and wrong / reported.
        "verified_mark_true_positive_rate": ratio(reported_right, counts.detected_marks),
        "verified_mark_false_positive_rate": ratio(reported_wrong, reported_right + reported_wrong),
        "identified_with_too_few_marks": count(Judgement::TooFew),
        "identification_images": id_marks / c.markers.len().max(1),
        "occlusion_views": views.len(),
        "occlusion_indistinguishable": occlusion_pipeline.missing.iter().map(|(id, cell)| (id.to_string(), json!(cell.indistinguishable))).collect::<serde_json::Map<_, _>>(),
        "occlusion_all_present": opt(occlusion_pipeline.all_present.rate()),
        "occlusion_identifier_alone": occlusion_identifier.missing.iter().map(|(id, cell)| (id.to_string(), opt(cell.rate()))).collect::<serde_json::Map<_, _>>(),
        "pose_groups": precision_list.len(),
        "paper": {
            "note": "the paper's figures (real images; synthetic for the bridging link), for comparison",
            "table2": crate::paper::table2(&c.name).map(|t| json!({
                "candidate_detection_rate": t[0], "false_candidate_rate": t[1],
                "filter_true_positive_rate": t[2], "filter_false_positive_rate": t[3],
                "identification_rate": t[4], "full_pipeline_detection_rate": t[5],
            })),
            "occlusion": c.markers.iter().map(|m| (m.id.to_string(), crate::paper::table3(&c.name, m.id).map_or(Value::Null, |v| json!(v)))).collect::<serde_json::Map<_, _>>(),
        },
    });
    Evaluation {
        report,
        images: records,
        occlusion_pipeline,
        occlusion_identifier,
        counts,
        accuracy: accuracy_list,
        precision: precision_list,
    }
}
