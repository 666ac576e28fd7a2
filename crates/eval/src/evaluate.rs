//! `itertag evaluate`: every figure of the paper's Tables II-V from a model
//! bundle and a labelled dataset, computed by one piece of code that the
//! tests use too. The image-level figures follow the data contract's
//! Scoring section (`formats.md`, binding) over the test split:
//!
//! - each reported marker of an `identified` result is right, excused or
//!   wrong ([`itertag_core::metrics::judge_marker`]); an image is
//!   identified right with at least 4 right markers and no wrong one,
//!   identified wrong with any wrong one, else listed as
//!   `identified_with_too_few_marks` ([`judge_identification`]);
//! - full pipeline detection rate = right / test images; wrong
//!   identification rate = wrong / test images; rejection rate = rejected
//!   or not found / test images. Images that fail to decode (status
//!   `error`) count in every denominator and are listed (`error_images`);
//! - `identifiable_images` = test images with at least 4 visible,
//!   non-difficult marks; `full_pipeline_detection_rate_identifiable` =
//!   right / identifiable images;
//! - Table II candidate and filter rows: [`itertag_core::metrics`] (an
//!   undecodable image's visible marks count as not detected);
//!   identification rate = marks given the right id / marks, over test
//!   images whose every mark is visible, non-difficult, detected and kept;
//! - Table III (`occlusion`): over test images whose every mark is
//!   visible, non-difficult and matched by a candidate; for mark k every
//!   candidate within the match tolerance of k's label is removed
//!   ([`crate::occlusion::without_mark`]), identification and verification
//!   run on the rest, and the answer is judged by the same image rule over
//!   the whole frame ([`crate::occlusion::image_rule_table`]);
//!   `occlusion_all_present` is the frame's own result;
//! - pose (Tables IV, V): accuracy over images identified right with a
//!   known pose, precision over `pose_group`s of at least two right ones
//!   ([`itertag_pose::errors`]);
//! - `centre_error_px` over right reported markers; the candidate stage's
//!   figure (nearest candidate to each visible label) is
//!   `candidate_centre_error_px`;
//! - medians and percentiles by linear interpolation
//!   ([`itertag_core::metrics::percentile`]).

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point2};
use serde_json::{Value, json};

use itertag_core::metrics::{
    CandidateCounts, Judgement, MarkerTally, MarkerVerdict, detected_marks, identifiable,
    judge_identification, judge_marker, percentile, tally_markers,
};
use itertag_core::pose::object_to_camera_from_rvec_tvec;
use itertag_core::{Dataset, ImageLabel, ScoredCandidate, Split};
use itertag_pose::Correspondence;
use itertag_pose::errors::{PoseErrors, accuracy, mean_max, precision};

use crate::occlusion::{
    Answer, OcclusionTable, answer_from_ids, image_rule_table, judge_case, occlusion_table,
};
use itertag_pipeline::parallel;
use itertag_pipeline::{DetectOptions, Keep, Pipeline};
use itertag_pipeline::{DetectionResult, Status};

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
    /// Its reported markers, judged (all zero unless identified).
    pub markers: MarkerTally,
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

fn opt(v: Option<f64>) -> Value {
    v.map_or(Value::Null, |v| json!(v))
}

/// `{median, p95}` of `values` (linear interpolation), nulls when empty.
fn median_p95(values: impl IntoIterator<Item = f64>) -> Value {
    let mut v: Vec<f64> = values.into_iter().collect();
    v.sort_by(f64::total_cmp);
    json!({ "median": opt(percentile(&v, 0.5)), "p95": opt(percentile(&v, 0.95)) })
}

fn reported(result: &DetectionResult) -> Vec<(u32, Point2<f64>)> {
    result
        .markers
        .iter()
        .map(|m| (m.id, Point2::new(m.x, m.y)))
        .collect()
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
            // The frames fill the cores: each detection on one thread.
            let options = DetectOptions { threads: 1 };
            let mut keep = Keep::default();
            let r = pipeline.detect_file_with(&path, &label.file, &options, &mut keep);
            progress();
            (r, keep.scored)
        });

    let mut counts = CandidateCounts::default();
    let mut records = Vec::with_capacity(test.len());
    let (mut id_right, mut id_marks) = (0usize, 0usize);
    // Right reported markers' centre errors, pixels.
    let mut centre_errors: Vec<f64> = Vec::new();
    let mut views: Vec<Vec<Correspondence>> = Vec::new();
    let mut view_runs: Vec<usize> = Vec::new();
    for (run, ((index, label), (result, scored))) in test.iter().zip(&runs).enumerate() {
        // An undecodable image has no candidates: its marks count as missed.
        counts.add_image(c, label, scored, tol);
        let reported = reported(result);
        let identified = result.status == Status::Identified;
        let judgement = judge_identification(c, label, identified, &reported, tol);
        let markers = if identified {
            tally_markers(c, label, &reported, tol)
        } else {
            MarkerTally::default()
        };
        if identified {
            for (id, p) in &reported {
                if judge_marker(c, label, *id, p, tol) == MarkerVerdict::Right {
                    if let Some(truth) = label.marker(*id).and_then(|m| m.centre_px) {
                        centre_errors.push((p - truth).norm());
                    }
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
        // Identification rate and Table III: every mark visible and not
        // difficult.
        let all_required = label.markers.iter().all(|m| m.required());
        if all_required && result.status != Status::Error {
            let kept_centres: Vec<Point2<f64>> = scored
                .iter()
                .filter(|s| s.kept)
                .map(|s| s.candidate.centre_px)
                .collect();
            if detected_marks(c, label, &kept_centres, tol)
                .iter()
                .all(Option::is_some)
            {
                id_marks += c.markers.len();
                if identified {
                    id_right += markers.right;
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
                view_runs.push(run);
            }
        }
        records.push(ImageRecord {
            index: *index,
            result: result.clone(),
            judgement,
            markers,
            pose_errors,
        });
    }

    // Table III by the image rule, with the verified pipeline.
    if !options.table3 {
        views.clear();
    }
    let frame_judgement = |v: usize, removed: Option<usize>| -> Judgement {
        progress();
        let run = view_runs[v];
        let Some(k) = removed else {
            // Nothing removed: the frame's own result.
            return records[run].judgement;
        };
        let label = test[run].1;
        let scored = &runs[run].1;
        let centres: Vec<Point2<f64>> = scored.iter().map(|s| s.candidate.centre_px).collect();
        judge_case(c, label, &centres, c.markers[k].id, tol, |keep| {
            let subset: Vec<ScoredCandidate> = keep.iter().map(|&i| scored[i].clone()).collect();
            let outcome = pipeline.identify(&subset);
            let result = pipeline.result(&label.file, &subset, &outcome);
            (result.status == Status::Identified).then(|| reported(&result))
        })
    };
    let occlusion_pipeline = image_rule_table(
        c,
        &views,
        frame_judgement,
        options.ambiguity_tolerance_px,
        options.threads,
    );
    // The bundle's identifier alone (no verification), on the nearest
    // candidate of each mark: an extra beside the contract's Table III.
    let identifier = &pipeline.bundle().identifier;
    let occlusion_identifier = occlusion_table(
        c,
        &views,
        |_, observed| -> Answer {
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
    let files_where = |pick: &dyn Fn(&ImageRecord) -> bool| -> Vec<Value> {
        records
            .iter()
            .filter(|r| pick(r))
            .map(|r| json!(dataset.images[r.index].file))
            .collect()
    };
    let rejected = records
        .iter()
        .filter(|r| matches!(r.result.status, Status::Rejected | Status::NotFound))
        .count();
    let error_details: Vec<Value> = records
        .iter()
        .filter(|r| r.result.status == Status::Error)
        .map(|r| {
            json!({
                "file": dataset.images[r.index].file,
                "error": r.result.error.as_deref().unwrap_or("unreadable"),
            })
        })
        .collect();
    let identifiable_images = test.iter().filter(|(_, l)| identifiable(l)).count();
    let decoded: Vec<&ImageRecord> = records
        .iter()
        .filter(|r| r.result.status != Status::Error)
        .collect();
    let reported_right: usize = records.iter().map(|r| r.markers.right).sum();
    let reported_wrong: usize = records.iter().map(|r| r.markers.wrong).sum();
    let reported_excused: usize = records.iter().map(|r| r.markers.excused).sum();
    let rates = counts.rates();
    let mut occlusion = serde_json::Map::new();
    for (id, cell) in &occlusion_pipeline.missing {
        occlusion.insert(id.to_string(), opt(cell.rate()));
    }
    let per_mark =
        |f: &dyn Fn(&crate::occlusion::Cell) -> Value| -> serde_json::Map<String, Value> {
            occlusion_pipeline
                .missing
                .iter()
                .map(|(id, cell)| (id.to_string(), f(cell)))
                .collect()
        };
    let centre_error = mean_max(&centre_errors);
    let mut report = json!({
        "use_case": c.name,
        "dataset": dataset_name,
        "seed": dataset.seed,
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
        "centre_error_px": {
            "mean": opt(centre_error.map(|m| m.mean)),
            "max": opt(centre_error.map(|m| m.max)),
            "markers": centre_errors.len(),
        },
        "timing_ms": {
            "median_total": opt(percentile(&sorted(records.iter().map(|r| r.result.timing_ms.total)), 0.5)),
            "p95_total": opt(percentile(&sorted(records.iter().map(|r| r.result.timing_ms.total)), 0.95)),
        },
    });
    // Optional extras (the contract allows added fields).
    let extras = json!({
        "identifiable_images": identifiable_images,
        "full_pipeline_detection_rate_identifiable": ratio(count(Judgement::Right), identifiable_images),
        "identified_right": count(Judgement::Right),
        "identified_wrong": count(Judgement::Wrong),
        "identified_with_too_few_marks": files_where(&|r| r.judgement == Judgement::TooFew),
        "rejected_images": rejected,
        "error_images": files_where(&|r| r.result.status == Status::Error),
        "error_details": error_details,
        "candidate_centre_error_px": {
            "mean": opt(rates.centre_error_mean_px),
            "max": opt(rates.centre_error_max_px),
        },
        // After verification: reported markers right / visible marks some
        // candidate detected, and wrong / reported (excused ones included).
        "verified_mark_true_positive_rate": ratio(reported_right, counts.detected_marks),
        "verified_mark_false_positive_rate": ratio(reported_wrong, reported_right + reported_wrong + reported_excused),
        "reported_markers": { "right": reported_right, "excused": reported_excused, "wrong": reported_wrong },
        // The filter's selection per decoded test frame.
        "kept_per_frame": median_p95(decoded.iter().map(|r| r.result.kept as f64)),
        "hypotheses_per_frame": median_p95(decoded.iter().filter_map(|r| r.result.hypotheses).map(|h| h as f64)),
        "identification_images": id_marks / c.markers.len().max(1),
        "occlusion_views": views.len(),
        "occlusion_all_present": opt(occlusion_pipeline.all_present.rate()),
        "occlusion_wrong": per_mark(&|cell| json!(cell.wrong)),
        "occlusion_too_few": per_mark(&|cell| json!(cell.too_few)),
        "occlusion_indistinguishable": per_mark(&|cell| json!(cell.indistinguishable)),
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
    if let (Some(r), Value::Object(extras)) = (report.as_object_mut(), extras) {
        r.extend(extras);
    }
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

fn sorted(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v
}
