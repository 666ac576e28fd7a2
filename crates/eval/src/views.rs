//! The views Table III is measured over, away from a full evaluation:
//! views drawn from a config with centre noise, or the test images of a
//! dataset where the candidate stage found every mark.

use nalgebra::Point2;

use itertag_candidates::{CandidateDetector, CandidateError, CandidateParams, read_image};
use itertag_core::dataset::expected_visible_markers;
use itertag_core::{Constellation, Dataset, Rng, Split};
use itertag_pose::Correspondence;

/// `views` views of `c` from its working range in which every mark faces
/// the camera, each mark's pixel moved by Gaussian noise of `noise` px.
pub fn noisy_full_views(
    c: &Constellation,
    views: usize,
    noise: f64,
    seed: u64,
) -> Vec<Vec<Correspondence>> {
    let mut rng = Rng::new(seed);
    let n = c.markers.len();
    let mut out = Vec::new();
    while out.len() < views {
        let pose = c.working_range.sample_object_to_camera(&mut rng);
        let seen = expected_visible_markers(c, &pose);
        if seen.iter().any(Option::is_none) {
            continue;
        }
        let view: Vec<Correspondence> = seen
            .iter()
            .enumerate()
            .filter_map(|(i, p)| {
                let (a, b) = rng.normal_pair();
                p.map(|p| Correspondence {
                    marker: i,
                    pixel: nalgebra::Point2::new(p.x + noise * a, p.y + noise * b),
                })
            })
            .collect();
        debug_assert_eq!(view.len(), n);
        out.push(view);
    }
    out
}

/// The test images of `dataset` where every mark is visible and detected
/// by a candidate (the stage's default parameters), as correspondences
/// (marker index, candidate centre), in the dataset's order; `progress`
/// is called once per image looked at, with the count of images to look
/// at (test images with every mark visible).
pub fn dataset_views(
    dataset: &Dataset,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<Vec<Correspondence>>, CandidateError> {
    let c = &dataset.constellation;
    let detector = CandidateDetector::new(c, CandidateParams::default());
    let images: Vec<_> = dataset
        .images
        .iter()
        .filter(|i| i.split == Split::Test && i.labelled && i.markers.iter().all(|m| m.visible))
        .collect();
    let found = itertag_pipeline::parallel::map(&images, 0, |label| {
        let r = read_image(&dataset.image_path(label)).and_then(|img| detector.detect(&img));
        progress(images.len());
        r.map(|cands| {
            let centres: Vec<Point2<f64>> = cands.iter().map(|k| k.centre_px).collect();
            let det = itertag_core::metrics::detected_marks(c, label, &centres, None);
            det.iter()
                .enumerate()
                .map(|(i, d)| {
                    d.map(|d| Correspondence {
                        marker: i,
                        pixel: centres[d],
                    })
                })
                .collect::<Option<Vec<_>>>()
        })
    });
    let mut views = Vec::new();
    for r in found {
        if let Some(v) = r? {
            views.push(v);
        }
    }
    Ok(views)
}
