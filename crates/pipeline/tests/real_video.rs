//! The real 4-dot video (the committed handful of its frames, see
//! `tests/fixtures/four_dots_video/SOURCE.md`): a bundle trained on its 8
//! train frames identifies its 8 test frames rightly, and never wrongly.

use std::path::Path;

use itertag_core::{Dataset, Split};
use itertag_pipeline::{Pipeline, Status};

mod common;

/// The contract's match tolerance floor, pixels (the dots are 20-30 px
/// across, so `0.5 d` is larger; the floor is the stricter test).
const TOLERANCE_PX: f64 = 2.0;

/// The committed frames and a bundle trained on their train split.
fn video() -> (Dataset, Pipeline) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/four_dots_video");
    let dataset = Dataset::load(&root).expect("the committed video frames");
    let pipeline = Pipeline::new(common::train_bundle(&dataset));
    (dataset, pipeline)
}

#[test]
fn identifies_real_frames_and_never_lies() {
    let (dataset, pipeline) = video();
    let (mut right, mut tests) = (0, 0);
    for label in dataset.images.iter().filter(|i| i.split == Split::Test) {
        tests += 1;
        let r = pipeline.detect_file(&dataset.image_path(label), &label.file);
        if r.status != Status::Identified {
            continue;
        }
        for m in &r.markers {
            let truth = label
                .markers
                .iter()
                .find(|t| t.id == m.id)
                .expect("every id is labelled");
            let centre = truth.centre_px.expect("labelled centre");
            let (x, y) = (centre.x, centre.y);
            assert!(
                truth.visible && (m.x - x).hypot(m.y - y) <= TOLERANCE_PX,
                "{}: id {} reported at ({:.1}, {:.1}), labelled at ({x:.1}, {y:.1})",
                label.file,
                m.id,
                m.x,
                m.y
            );
        }
        right += usize::from(r.markers.len() == 4);
    }
    assert_eq!(tests, 8);
    assert!(right >= 7, "{right} of {tests} real test frames identified");
}

/// The time budget inside the search: with the deadline already passed
/// when the search starts (the candidates scored), every frame the search
/// would identify is rejected for time instead; without one it is
/// identified. So no search cut short reports an identification.
#[test]
fn a_search_out_of_time_is_rejected_never_identified() {
    let (dataset, pipeline) = video();
    let b = pipeline.bundle();
    let mut identified = 0;
    for label in dataset.images.iter().filter(|i| i.split == Split::Test) {
        let image = itertag_candidates::read_image(&dataset.image_path(label)).expect("frame");
        let (scored, _, _) = pipeline.score(&image, 1).expect("scored");
        let free = itertag_pipeline::search::identify(
            &b.constellation,
            &b.verification,
            &b.identifier,
            &scored,
            None,
        );
        let late = itertag_pipeline::search::identify(
            &b.constellation,
            &b.verification,
            &b.identifier,
            &scored,
            Some(std::time::Instant::now()),
        );
        if free.status == Status::Identified {
            identified += 1;
            assert_eq!(late.status, Status::Rejected, "{}", label.file);
            assert_eq!(
                late.reason.as_deref(),
                Some(itertag_pipeline::result::TIME_BUDGET)
            );
            assert!(late.verified.is_none());
        }
    }
    assert!(
        identified >= 7,
        "{identified} frames identified without a budget"
    );
}

/// The family `T` at two score levels: candidates the filter doubts,
/// kept as well, must not weaken the bound of an answer made of marks it
/// scored high. Each frame identified is identified again with only the
/// answer's marks kept (scored at least the filter's decision threshold),
/// then with every other candidate below it kept too (they enter the
/// identifier's pool): the same answer both times, its family at most
/// twice as large (the union bound over the two levels), where counting
/// the doubted candidates' subsets with the confident ones would multiply
/// it many times.
#[test]
fn doubted_candidates_kept_cost_a_confident_answer_at_most_a_factor_two() {
    use itertag_core::ScoredCandidate;
    use itertag_pipeline::verify::Verified;
    let (dataset, pipeline) = video();
    let b = pipeline.bundle();
    let identify = |scored: &[ScoredCandidate]| {
        let o = itertag_pipeline::search::identify(
            &b.constellation,
            &b.verification,
            &b.identifier,
            scored,
            None,
        );
        o.verified.filter(|_| o.status == Status::Identified)
    };
    let pairs = |v: &Verified| {
        let mut m: Vec<_> = v.matches.iter().map(|x| (x.candidate, x.marker)).collect();
        m.sort();
        m
    };
    let keep =
        |scored: &[ScoredCandidate], which: &dyn Fn(usize) -> bool| -> Vec<ScoredCandidate> {
            (0..scored.len())
                .map(|i| ScoredCandidate {
                    kept: which(i),
                    ..scored[i].clone()
                })
                .collect()
        };
    let mut compared = 0;
    for label in dataset.images.iter().filter(|i| i.split == Split::Test) {
        let image = itertag_candidates::read_image(&dataset.image_path(label)).expect("frame");
        let (scored, _, _) = pipeline.score(&image, 1).expect("scored");
        let Some(v) = identify(&scored) else { continue };
        let confident = b
            .verification
            .gates
            .confident_score
            .expect("train records the decision threshold");
        let marks_confident = v
            .matches
            .iter()
            .all(|x| scored[x.candidate].score >= confident);
        let doubted = (0..scored.len())
            .filter(|&i| !v.uses_candidate(i) && scored[i].score < confident)
            .count();
        if !marks_confident || doubted < 2 {
            continue;
        }
        let confident_only = identify(&keep(&scored, &|i| v.uses_candidate(i)))
            .unwrap_or_else(|| panic!("{}: not identified from its marks alone", label.file));
        let with_doubted = identify(&keep(&scored, &|i| {
            v.uses_candidate(i) || scored[i].score < confident
        }))
        .unwrap_or_else(|| {
            panic!(
                "{}: not identified with doubted candidates kept",
                label.file
            )
        });
        assert_eq!(pairs(&confident_only), pairs(&v), "{}", label.file);
        // A bundle that does not record the decision threshold counts one
        // level: with every kept candidate confident, the same family.
        let mut one_level = b.verification.clone();
        one_level.gates.confident_score = None;
        let o = itertag_pipeline::search::identify(
            &b.constellation,
            &one_level,
            &b.identifier,
            &keep(&scored, &|i| v.uses_candidate(i)),
            None,
        );
        let u = o.verified.expect("identified with one level");
        assert_eq!(u.family, confident_only.family, "{}", label.file);
        assert_eq!(pairs(&with_doubted), pairs(&v), "{}", label.file);
        let (a, b) = (confident_only.family, with_doubted.family);
        assert!(
            b > a && b <= 2.0 * a * (1.0 + 1e-12),
            "{}: family {b} with {doubted} doubted candidates kept, {a} without",
            label.file
        );
        compared += 1;
    }
    assert!(compared >= 5, "{compared} frames compared");
}
