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

use itertag_core::metrics::{
    CandidateCounts, Judgement, MarkerTally, MarkerVerdict, detected_marks, identifiable,
    judge_identification, judge_marker, percentile, tally_markers,
};
use itertag_core::{Constellation, Dataset, ImageLabel, ScoredCandidate, Split};
use itertag_pose::Correspondence;
use itertag_pose::errors::{PoseErrors, accuracy, mean_max, precision};

use crate::occlusion::{
    Answer, OcclusionTable, answer_from_ids, image_rule_table, judge_case, occlusion_table,
};
use crate::report::{
    CentreError, ErrorDetail, MeanMax, MedianP95, PaperFigures, PaperTable2, PoseFigures, Report,
    ReportedMarkers, TimingFigures,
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
    pub report: Report,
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

fn ratio(num: usize, den: usize) -> Option<f64> {
    (den != 0).then(|| num as f64 / den as f64)
}

/// Mean and max of each pose error over `values`, by error name.
fn stats(values: &[PoseErrors]) -> BTreeMap<String, MeanMax> {
    let names = PoseErrors::default().named().map(|(n, _)| n);
    names
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let v: Vec<f64> = values.iter().map(|e| e.named()[k].1).collect();
            let m = mean_max(&v);
            (
                (*name).to_string(),
                MeanMax {
                    mean: m.map(|m| m.mean),
                    max: m.map(|m| m.max),
                },
            )
        })
        .collect()
}

/// `{median, p95}` of `values` (linear interpolation), `None`s when empty.
fn median_p95(values: impl IntoIterator<Item = f64>) -> MedianP95 {
    let v = sorted(values.into_iter());
    MedianP95 {
        median: percentile(&v, 0.5),
        p95: percentile(&v, 0.95),
    }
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
    let test: Vec<(usize, &ImageLabel)> = dataset
        .images
        .iter()
        .enumerate()
        .filter(|(_, l)| l.split == Split::Test && l.labelled)
        .collect();
    // Step 1: the pipeline on every test image.
    let runs = detect_all(pipeline, dataset, &test, options.threads, progress);
    // Step 2: each frame judged by the contract; Table II's counts and the
    // views Table III is over.
    let mut judged = judge_frames(
        &pipeline.bundle().constellation,
        &test,
        &runs,
        options.tolerance_override_px,
    );
    if !options.table3 {
        judged.views.clear();
    }
    // Step 3: Table III, by the image rule and with the identifier alone.
    let (occlusion_pipeline, occlusion_identifier) =
        table3(pipeline, &test, &runs, &judged, options, progress);
    // Step 4: pose accuracy and precision (Tables IV and V).
    let accuracy: Vec<PoseErrors> = judged
        .records
        .iter()
        .filter_map(|r| r.pose_errors)
        .collect();
    let precision = pose_precision(dataset, &judged.records);
    // Step 5: the report.
    let mut report = build_report(
        &pipeline.bundle().constellation,
        dataset,
        dataset_name,
        &judged,
        (&occlusion_pipeline, &occlusion_identifier),
        (&accuracy, &precision),
    );
    report.max_false_alarms = pipeline.max_false_alarms();
    Evaluation {
        report,
        images: judged.records,
        occlusion_pipeline,
        occlusion_identifier,
        counts: judged.counts,
        accuracy,
        precision,
    }
}

/// The pipeline on every test image (each frame on one thread, the frames
/// on `threads`): its result and scored candidates.
fn detect_all(
    pipeline: &Pipeline,
    dataset: &Dataset,
    test: &[(usize, &ImageLabel)],
    threads: usize,
    progress: &(dyn Fn() + Sync),
) -> Vec<(DetectionResult, Vec<ScoredCandidate>)> {
    parallel::map(test, threads, |(_, label)| {
        let path = dataset.image_path(label);
        let options = DetectOptions {
            threads: 1,
            ..DetectOptions::default()
        };
        let mut keep = Keep::default();
        let r = pipeline.detect_file_with(&path, &label.file, &options, &mut keep);
        progress();
        (r, keep.scored)
    })
}

/// What judging the frames found.
struct Judged {
    counts: CandidateCounts,
    records: Vec<ImageRecord>,
    /// Marks given the right id, and marks, over complete images.
    id_right: usize,
    id_marks: usize,
    /// Right reported markers' centre errors, pixels.
    centre_errors: Vec<f64>,
    /// Table III's views (every mark matched by a candidate), and the run
    /// each comes from.
    views: Vec<Vec<Correspondence>>,
    view_runs: Vec<usize>,
}

/// Step 2: each frame judged by the contract's scoring, with Table II's
/// candidate and identification counts and Table III's views.
fn judge_frames(
    c: &Constellation,
    test: &[(usize, &ImageLabel)],
    runs: &[(DetectionResult, Vec<ScoredCandidate>)],
    tol: Option<f64>,
) -> Judged {
    let mut j = Judged {
        counts: CandidateCounts::default(),
        records: Vec::with_capacity(test.len()),
        id_right: 0,
        id_marks: 0,
        centre_errors: Vec::new(),
        views: Vec::new(),
        view_runs: Vec::new(),
    };
    for (run, ((index, label), (result, scored))) in test.iter().zip(runs).enumerate() {
        // An undecodable image has no candidates: its marks count as missed.
        j.counts.add_image(c, label, scored, tol);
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
                        j.centre_errors.push((p - truth).norm());
                    }
                }
            }
        }
        let pose_errors = match (judgement, &label.object_to_camera, &result.pose) {
            (Judgement::Right, Some(truth), Some(p)) => Some(accuracy(truth, &p.object_to_camera)),
            _ => None,
        };
        // Identification rate and Table III: every mark visible and not
        // difficult.
        if label.markers.iter().all(|m| m.required()) && result.status != Status::Error {
            let kept_centres: Vec<Point2<f64>> = scored
                .iter()
                .filter(|s| s.kept)
                .map(|s| s.candidate.centre_px)
                .collect();
            if detected_marks(c, label, &kept_centres, tol)
                .iter()
                .all(Option::is_some)
            {
                j.id_marks += c.markers.len();
                if identified {
                    j.id_right += markers.right;
                }
            }
            let centres: Vec<Point2<f64>> = scored.iter().map(|s| s.candidate.centre_px).collect();
            let det = detected_marks(c, label, &centres, tol);
            if det.iter().all(Option::is_some) {
                j.views.push(
                    det.iter()
                        .flatten()
                        .enumerate()
                        .map(|(m, &k)| Correspondence {
                            marker: m,
                            pixel: centres[k],
                        })
                        .collect(),
                );
                j.view_runs.push(run);
            }
        }
        j.records.push(ImageRecord {
            index: *index,
            result: result.clone(),
            judgement,
            markers,
            pose_errors,
        });
    }
    j
}

/// Step 3: Table III by the image rule with the verified pipeline (every
/// candidate near mark k removed, the rest identified and verified, the
/// frame judged), and with the bundle's identifier alone on the nearest
/// candidate of each mark (an extra beside the contract's Table III).
fn table3(
    pipeline: &Pipeline,
    test: &[(usize, &ImageLabel)],
    runs: &[(DetectionResult, Vec<ScoredCandidate>)],
    judged: &Judged,
    options: &EvaluationOptions,
    progress: &(dyn Fn() + Sync),
) -> (OcclusionTable, OcclusionTable) {
    let c = &pipeline.bundle().constellation;
    let tol = options.tolerance_override_px;
    let frame_judgement = |v: usize, removed: Option<usize>| -> Judgement {
        progress();
        let run = judged.view_runs[v];
        let Some(k) = removed else {
            // Nothing removed: the frame's own result.
            return judged.records[run].judgement;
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
    let with_pipeline = image_rule_table(
        c,
        &judged.views,
        frame_judgement,
        options.ambiguity_tolerance_px,
        options.threads,
    );
    let identifier = &pipeline.bundle().identifier;
    let alone = occlusion_table(
        c,
        &judged.views,
        |_, observed| -> Answer {
            let pts: Vec<Point2<f64>> = observed.iter().map(|o| o.pixel).collect();
            let id = identifier.identify(&pts).ok()?;
            answer_from_ids(c, &id.ids)
        },
        options.ambiguity_tolerance_px,
        options.threads,
    );
    (with_pipeline, alone)
}

/// Step 4: pose precision over every pose group of right identifications.
fn pose_precision(dataset: &Dataset, records: &[ImageRecord]) -> Vec<PoseErrors> {
    let mut groups: BTreeMap<i64, Vec<Isometry3<f64>>> = BTreeMap::new();
    for r in records {
        let label = &dataset.images[r.index];
        if let (Judgement::Right, Some(g), Some(p)) =
            (r.judgement, label.pose_group, &r.result.pose)
        {
            groups.entry(g).or_default().push(p.object_to_camera);
        }
    }
    groups.values().filter_map(|g| precision(g)).collect()
}

/// Step 5: the report from everything measured.
fn build_report(
    c: &Constellation,
    dataset: &Dataset,
    dataset_name: &str,
    judged: &Judged,
    (occlusion_pipeline, occlusion_identifier): (&OcclusionTable, &OcclusionTable),
    (accuracy_list, precision_list): (&[PoseErrors], &[PoseErrors]),
) -> Report {
    let records = &judged.records;
    let n_test = records.len();
    let count = |j: Judgement| records.iter().filter(|r| r.judgement == j).count();
    let files_where = |pick: &dyn Fn(&ImageRecord) -> bool| -> Vec<String> {
        records
            .iter()
            .filter(|r| pick(r))
            .map(|r| dataset.images[r.index].file.clone())
            .collect()
    };
    let (rejected, identifiable_images) = rejected_and_identifiable(records, dataset);
    let tally = ReportedMarkers {
        right: records.iter().map(|r| r.markers.right).sum(),
        excused: records.iter().map(|r| r.markers.excused).sum(),
        wrong: records.iter().map(|r| r.markers.wrong).sum(),
    };
    let rates = judged.counts.rates();
    let centre_error = mean_max(&judged.centre_errors);
    let totals = sorted(records.iter().map(|r| r.result.timing_ms.total));
    let selection = selection_per_frame(records);
    Report {
        use_case: c.name.clone(),
        dataset: dataset_name.to_string(),
        seed: dataset.seed,
        max_false_alarms: itertag_pipeline::verify::VerifyParams::default()
            .gates
            .max_false_alarms,
        images: dataset.images.len(),
        test_images: n_test,
        candidate_detection_rate: rates.candidate_detection_rate,
        false_candidate_rate: rates.false_candidate_rate,
        filter_true_positive_rate: rates.filter_true_positive_rate,
        filter_false_positive_rate: rates.filter_false_positive_rate,
        identification_rate: ratio(judged.id_right, judged.id_marks),
        full_pipeline_detection_rate: ratio(count(Judgement::Right), n_test),
        wrong_identification_rate: ratio(count(Judgement::Wrong), n_test),
        rejection_rate: ratio(rejected, n_test),
        occlusion: rate_per_mark(occlusion_pipeline),
        pose: PoseFigures {
            accuracy: stats(accuracy_list),
            precision: stats(precision_list),
        },
        centre_error_px: CentreError {
            mean: centre_error.map(|m| m.mean),
            max: centre_error.map(|m| m.max),
            markers: judged.centre_errors.len(),
        },
        timing_ms: TimingFigures {
            median_total: percentile(&totals, 0.5),
            p95_total: percentile(&totals, 0.95),
        },
        identifiable_images,
        full_pipeline_detection_rate_identifiable: ratio(
            count(Judgement::Right),
            identifiable_images,
        ),
        identified_right: count(Judgement::Right),
        identified_wrong: count(Judgement::Wrong),
        identified_with_too_few_marks: files_where(&|r| r.judgement == Judgement::TooFew),
        rejected_images: rejected,
        error_images: files_where(&|r| r.result.status == Status::Error),
        error_details: error_details(records, dataset),
        candidate_centre_error_px: MeanMax {
            mean: rates.centre_error_mean_px,
            max: rates.centre_error_max_px,
        },
        // After verification: reported markers right / visible marks some
        // candidate detected, and wrong / reported (excused ones included).
        verified_mark_true_positive_rate: ratio(tally.right, judged.counts.detected_marks),
        verified_mark_false_positive_rate: ratio(
            tally.wrong,
            tally.right + tally.wrong + tally.excused,
        ),
        reported_markers: tally,
        kept_per_frame: selection.0,
        hypotheses_per_frame: selection.1,
        identification_images: judged.id_marks / c.markers.len().max(1),
        occlusion_views: judged.views.len(),
        occlusion_all_present: occlusion_pipeline.all_present.rate(),
        occlusion_wrong: per_mark(occlusion_pipeline, |cell| cell.wrong),
        occlusion_too_few: per_mark(occlusion_pipeline, |cell| cell.too_few),
        occlusion_indistinguishable: per_mark(occlusion_pipeline, |cell| cell.indistinguishable),
        occlusion_identifier_alone: rate_per_mark(occlusion_identifier),
        pose_groups: precision_list.len(),
        paper: paper_figures(c),
    }
}

/// A count per mark (by id) of a Table III table's one-missing cells.
fn per_mark(
    t: &OcclusionTable,
    f: impl Fn(&crate::occlusion::Cell) -> usize,
) -> BTreeMap<String, usize> {
    t.missing
        .iter()
        .map(|(id, cell)| (id.to_string(), f(cell)))
        .collect()
}

/// The rate per mark (by id) of a Table III table's one-missing cells.
fn rate_per_mark(t: &OcclusionTable) -> BTreeMap<String, Option<f64>> {
    t.missing
        .iter()
        .map(|(id, cell)| (id.to_string(), cell.rate()))
        .collect()
}

/// The test images rejected or with nothing found, and those identifiable
/// (at least 4 visible, non-difficult marks).
fn rejected_and_identifiable(records: &[ImageRecord], dataset: &Dataset) -> (usize, usize) {
    let rejected = records
        .iter()
        .filter(|r| matches!(r.result.status, Status::Rejected | Status::NotFound))
        .count();
    let identifiable_images = records
        .iter()
        .filter(|r| identifiable(&dataset.images[r.index]))
        .count();
    (rejected, identifiable_images)
}

/// The test images that could not be read, each with its error.
fn error_details(records: &[ImageRecord], dataset: &Dataset) -> Vec<ErrorDetail> {
    records
        .iter()
        .filter(|r| r.result.status == Status::Error)
        .map(|r| ErrorDetail {
            file: dataset.images[r.index].file.clone(),
            error: r
                .result
                .error
                .as_deref()
                .unwrap_or("unreadable")
                .to_string(),
        })
        .collect()
}

/// The filter's selection per decoded test frame: candidates kept, and
/// hypotheses verified.
fn selection_per_frame(records: &[ImageRecord]) -> (MedianP95, MedianP95) {
    let decoded: Vec<&ImageRecord> = records
        .iter()
        .filter(|r| r.result.status != Status::Error)
        .collect();
    (
        median_p95(decoded.iter().map(|r| r.result.kept as f64)),
        median_p95(
            decoded
                .iter()
                .filter_map(|r| r.result.hypotheses)
                .map(|h| h as f64),
        ),
    )
}

/// The paper's figures for `c`'s use case.
fn paper_figures(c: &Constellation) -> PaperFigures {
    PaperFigures {
        note: "the paper's figures (real images; synthetic for the bridging link), for comparison"
            .into(),
        table2: crate::paper::table2(&c.name).map(|t| PaperTable2 {
            candidate_detection_rate: t[0],
            false_candidate_rate: t[1],
            filter_true_positive_rate: t[2],
            filter_false_positive_rate: t[3],
            identification_rate: t[4],
            full_pipeline_detection_rate: t[5],
        }),
        occlusion: c
            .markers
            .iter()
            .map(|m| (m.id.to_string(), crate::paper::table3(&c.name, m.id)))
            .collect(),
    }
}

fn sorted(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v
}
