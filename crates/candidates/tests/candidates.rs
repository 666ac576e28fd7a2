//! The candidate stage on rendered images, and on bad input.

use std::path::{Path, PathBuf};

use itertag_candidates::{
    CandidateDetector, CandidateParams, NestChoice, Roi, decode_image, read_image,
};
use itertag_core::{Constellation, GrayImage};
use itertag_synth::{Renderer, SceneOptions};

fn config(name: &str) -> Constellation {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(format!("{name}.json"));
    Constellation::load(p).expect("config")
}

fn png_bytes(image: &itertag_synth::RenderedImage) -> Vec<u8> {
    Renderer::encode_png(image).expect("png")
}

#[test]
fn finds_the_visible_marks_of_bright_scenes_with_subpixel_centres() {
    for name in ["knuckle", "bridging_link"] {
        let c = config(name);
        let renderer = Renderer::new(&c, 11);
        let detector = CandidateDetector::new(&c, CandidateParams::default());
        let (mut visible, mut found, mut err_sum) = (0, 0, 0.0);
        for i in 0..12u64 {
            let img = renderer.render(i, i, &SceneOptions::default());
            let grey = decode_image(&png_bytes(&img), Path::new("x.png")).expect("decode");
            let candidates = detector.detect(&grey).expect("detect");
            for m in img.markers.iter().filter(|m| m.visible) {
                visible += 1;
                let truth = m.centre_px.expect("centre");
                let best = candidates
                    .iter()
                    .map(|k| (k.centre_px - truth).norm())
                    .fold(f64::INFINITY, f64::min);
                if best < 2.0 {
                    found += 1;
                    err_sum += best;
                }
            }
        }
        let rate = f64::from(found) / f64::from(visible);
        let mean_err = err_sum / f64::from(found);
        assert!(rate >= 0.97, "{name}: found {found}/{visible}");
        assert!(mean_err < 0.35, "{name}: mean centre error {mean_err} px");
    }
}

#[test]
fn polarity_follows_the_config() {
    // A bright and a dark disc on grey: each appearance finds only its own.
    let (w, h) = (120usize, 80usize);
    let mut pixels = vec![128u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let d1 = ((x as f64 - 30.0).powi(2) + (y as f64 - 40.0).powi(2)).sqrt();
            let d2 = ((x as f64 - 90.0).powi(2) + (y as f64 - 40.0).powi(2)).sqrt();
            if d1 < 6.0 {
                pixels[y * w + x] = 230;
            }
            if d2 < 6.0 {
                pixels[y * w + x] = 40;
            }
        }
    }
    let img = GrayImage::new(w, h, pixels).expect("img");
    let bright = config("knuckle");
    let mut dark = bright.clone();
    dark.marker.appearance = itertag_core::Appearance::Dark;
    for (c, x) in [(bright, 30.0), (dark, 90.0)] {
        let found = CandidateDetector::new(&c, CandidateParams::default())
            .detect(&img)
            .expect("detect");
        assert!(!found.is_empty());
        assert!(
            found.iter().all(|k| (k.centre_px.x - x).abs() < 1.0),
            "{found:?}"
        );
    }
}

#[test]
fn bad_files_are_clear_errors_and_odd_images_convert() {
    let dir = tempfile::tempdir().expect("tmp");
    let write = |name: &str, bytes: &[u8]| -> PathBuf {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).expect("write");
        p
    };
    let empty = write("empty.png", b"");
    assert!(
        read_image(&empty)
            .unwrap_err()
            .to_string()
            .contains("empty.png: not a readable image (empty file)")
    );
    let text = write("notes.png", b"this is not an image at all");
    assert!(
        read_image(&text)
            .unwrap_err()
            .to_string()
            .contains("not a readable image")
    );
    let c = config("knuckle");
    let img = Renderer::new(&c, 1).render(0, 0, &SceneOptions::default());
    let png = png_bytes(&img);
    let truncated = write("truncated.png", &png[..png.len() / 3]);
    // OpenCV may decode a truncated PNG partly or not at all; never a panic.
    let _ = read_image(&truncated);
    assert!(
        read_image(Path::new("/nonexistent.png"))
            .unwrap_err()
            .to_string()
            .contains("cannot read")
    );

    // 16-bit, colour and 1x1 images convert; a tiny image has no candidates.
    use opencv::core::{CV_8UC3, CV_16UC1, Mat, Scalar, Vector};
    use opencv::imgcodecs;
    for (typ, value, expected) in [(CV_16UC1, 51400.0, 200u8), (CV_8UC3, 90.0, 90u8)] {
        let mat = Mat::new_rows_cols_with_default(20, 30, typ, Scalar::all(value)).expect("mat");
        let mut buf = Vector::<u8>::new();
        imgcodecs::imencode_def(".png", &mat, &mut buf).expect("encode");
        let grey = decode_image(buf.as_slice(), Path::new("x.png")).expect("converts");
        assert_eq!((grey.width(), grey.height()), (30, 20));
        assert_eq!(grey.pixels()[0], expected);
    }
    let one = GrayImage::new(1, 1, vec![7]).expect("1x1");
    let d = CandidateDetector::new(&c, CandidateParams::default());
    assert!(d.detect(&one).expect("no error").is_empty());
    let flat = GrayImage::new(64, 64, vec![0; 64 * 64]).expect("flat");
    assert!(d.detect(&flat).expect("no error").is_empty());
}

#[test]
fn area_limits_follow_the_expected_mark_size() {
    let k = CandidateDetector::new(&config("knuckle"), CandidateParams::default());
    let f = CandidateDetector::new(&config("pipe_flange"), CandidateParams::default());
    let e = k.expected();
    assert!(e.min_diameter_px < e.typical_diameter_px && e.typical_diameter_px < e.max_diameter_px);
    // 8 mm marks at 0.5-1 m with f = 1150 px are 9-18 px face-on.
    assert!((e.typical_diameter_px - 1150.0 * 8.0 / 750.0).abs() < 1e-9);
    assert!(
        f.area_limits_px().1 < k.area_limits_px().1,
        "smaller marks, smaller limit"
    );
}

#[test]
fn large_noise_frames_stay_bounded_and_annotation_writes_a_png() {
    // 4096 x 4096 of pure noise: MSER's region lists are bounded by the
    // config-derived area limits, so this finishes with a modest list.
    let (w, h) = (4096usize, 4096usize);
    let mut rng = itertag_core::Rng::new(9);
    let pixels: Vec<u8> = (0..w * h)
        .map(|_| (rng.gaussian(128.0, 20.0).clamp(0.0, 255.0)) as u8)
        .collect();
    let noise = GrayImage::new(w, h, pixels).expect("img");
    let c = config("knuckle");
    let detector = CandidateDetector::new(&c, CandidateParams::default());
    let found = detector.detect(&noise).expect("detect");
    assert!(found.len() < 200_000, "{} candidates on noise", found.len());
    assert!(
        detector.smoothing_sigma_px(&noise) > 0.5,
        "noise is smoothed"
    );

    let img = Renderer::new(&c, 2).render(1, 1, &SceneOptions::default());
    let grey = GrayImage::new(img.width, img.height, img.pixels.clone()).expect("img");
    let scored: Vec<_> = detector
        .detect(&grey)
        .expect("detect")
        .into_iter()
        .map(|candidate| itertag_core::ScoredCandidate {
            candidate,
            score: 0.7,
            kept: true,
        })
        .collect();
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("annotated.png");
    itertag_candidates::write_annotated(&out, &grey, &scored, true).expect("annotate");
    let back = read_image(&out).expect("a readable PNG");
    assert_eq!((back.width(), back.height()), (img.width, img.height));
    assert_ne!(back.pixels(), grey.pixels(), "circles were drawn");
}

#[test]
fn a_strided_view_gives_the_same_candidates_as_the_image() {
    // Bright (one MSER pass on the image) and dark (on its inverse) marks.
    for name in ["knuckle", "pipe_flange"] {
        let c = config(name);
        let img = Renderer::new(&c, 4).render(3, 3, &SceneOptions::default());
        let grey = GrayImage::new(img.width, img.height, img.pixels.clone()).expect("img");
        let stride = img.width + 29;
        // Padding bytes that would change the result if they were read;
        // the last row is left unpadded, as in a region of a larger buffer.
        let mut buffer = vec![255u8; stride * (img.height - 1) + img.width];
        for (y, row) in img.pixels.chunks_exact(img.width).enumerate() {
            buffer[y * stride..y * stride + img.width].copy_from_slice(row);
        }
        let view = itertag_core::GrayView::new(img.width, img.height, stride, &buffer)
            .expect("valid view");
        let detector = CandidateDetector::new(&c, CandidateParams::default());
        let from_image = detector.detect(&grey).expect("detect");
        let from_view = detector.detect(view).expect("detect");
        assert!(!from_image.is_empty());
        assert_eq!(from_image, from_view, "{name}");
    }
}

/// A `w` x `h` image of `value(x, y)` plus uniform integer noise in
/// `-amplitude..=amplitude` (a fixed LCG from `seed`).
fn noisy_image(
    w: usize,
    h: usize,
    seed: u64,
    amplitude: u64,
    value: impl Fn(f64, f64) -> f64,
) -> GrayImage {
    let mut state = seed;
    let mut pixels = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let noise = ((state >> 33) % (2 * amplitude + 1)) as f64 - amplitude as f64;
            pixels[y * w + x] = (value(x as f64, y as f64) + noise).clamp(0.0, 255.0) as u8;
        }
    }
    GrayImage::new(w, h, pixels).expect("img")
}

/// Detectors with MSER on the whole frame and on the default two bands.
fn one_and_two_bands(c: &Constellation) -> (CandidateDetector, CandidateDetector) {
    let one = CandidateParams {
        mser_bands: 1,
        ..CandidateParams::default()
    };
    (
        CandidateDetector::new(c, one),
        CandidateDetector::new(c, CandidateParams::default()),
    )
}

#[test]
fn mser_bands_find_marks_across_the_cut_once_and_threads_do_not_matter() {
    // Bright discs on a noisy grey field, some straddling the cut between
    // the two bands (row h / 2) and the overlap's edges: each must give
    // exactly one candidate, as with one band.
    let c = config("knuckle");
    let (w, h) = (720usize, 576usize);
    let (one, two) = one_and_two_bands(&c);
    let ov = two.band_overlap_px() as f64;
    let cut = (h / 2) as f64;
    let rows = [
        cut,
        cut - 0.5,
        cut + 3.0,
        cut - ov,
        cut + ov,
        cut - ov + 4.0,
        20.0,
    ];
    let discs: Vec<(f64, f64)> = rows
        .iter()
        .enumerate()
        .map(|(i, &y)| (60.0 + 90.0 * i as f64, y))
        .collect();
    let grey = noisy_image(w, h, 7, 3, |x, y| {
        let inside = discs
            .iter()
            .map(|&(cx, cy)| ((x - cx).powi(2) + (y - cy).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min);
        if inside < 6.0 { 230.0 } else { 60.0 }
    });
    let a = one.detect(&grey).expect("one band");
    let b = two.detect(&grey).expect("two bands");
    let b2 = two
        .detect_threads(&grey, 2)
        .expect("two bands, two threads");
    assert_eq!(b, b2, "threads change nothing");
    for &(cx, cy) in &discs {
        let near = |v: &Vec<itertag_candidates::Candidate>| {
            v.iter()
                .filter(|k| (k.centre_px.x - cx).abs() < 4.0 && (k.centre_px.y - cy).abs() < 4.0)
                .count()
        };
        assert_eq!(near(&a), 1, "one band, disc at ({cx}, {cy})");
        assert_eq!(near(&b), 1, "two bands, disc at ({cx}, {cy})");
    }
    // Rendered scenes: the same candidates on every thread count, and the
    // marks' candidates of one band all present with two.
    for name in ["knuckle", "pipe_flange"] {
        let c = config(name);
        let renderer = Renderer::new(&c, 5);
        let (one, two) = one_and_two_bands(&c);
        let options = SceneOptions {
            occlusion_probability: 0.3,
            no_marks: false,
        };
        for i in 0..6u64 {
            let img = renderer.render(i, i, &options);
            let grey = GrayImage::new(img.width, img.height, img.pixels.clone()).expect("img");
            let a = one.detect(&grey).expect("one band");
            let b = two.detect(&grey).expect("two bands");
            assert_eq!(
                b,
                two.detect_threads(&grey, 0).expect("all cores"),
                "{name} {i}"
            );
            for m in img.markers.iter().filter(|m| m.visible) {
                let truth = m.centre_px.expect("centre");
                let at = |v: &Vec<itertag_candidates::Candidate>| {
                    v.iter()
                        .filter(|k| (k.centre_px - truth).norm() < 2.0)
                        .map(|k| k.centre_px)
                        .collect::<Vec<_>>()
                };
                assert_eq!(at(&a), at(&b), "{name} image {i} mark {}", m.id);
            }
        }
    }
}

#[test]
fn the_highest_contrast_region_of_a_nest_is_the_whole_mark_not_a_speck() {
    // A bright disc (radius 6) with a brighter speck inside it: the
    // smallest region of the nest is the speck (the paper's choice), the
    // highest-contrast one the disc.
    let c = config("knuckle");
    let (w, h) = (200usize, 160usize);
    let grey = noisy_image(w, h, 11, 2, |x, y| {
        let d = ((x - 100.0).powi(2) + (y - 80.0).powi(2)).sqrt();
        let s = ((x - 102.0).powi(2) + (y - 79.0).powi(2)).sqrt();
        if s < 1.6 {
            250.0
        } else if d < 6.0 {
            170.0
        } else {
            40.0
        }
    });
    let detect = |choice| {
        let params = CandidateParams {
            nest_choice: choice,
            ..CandidateParams::default()
        };
        let found = CandidateDetector::new(&c, params)
            .detect(&grey)
            .expect("detect");
        // One candidate for the mark's nest (the noise makes a few more
        // far from it).
        let at: Vec<_> = found
            .into_iter()
            .filter(|k| (k.centre_px.x - 100.0).abs() < 7.0 && (k.centre_px.y - 80.0).abs() < 7.0)
            .collect();
        assert_eq!(at.len(), 1, "{choice:?}: one candidate per nest: {at:?}");
        at[0].clone()
    };
    let speck = detect(NestChoice::Smallest);
    let disc = detect(NestChoice::HighestContrast);
    assert!(speck.area_px < 20, "smallest: {} px", speck.area_px);
    assert!(disc.area_px > 90, "highest contrast: {} px", disc.area_px);
    assert!(
        (disc.centre_px.x - 100.0).abs() < 0.3 && (disc.centre_px.y - 80.0).abs() < 0.3,
        "{:?}",
        disc.centre_px
    );
}

#[test]
fn specks_inside_one_mark_make_one_candidate_but_two_near_marks_make_two() {
    let c = config("knuckle");
    let detector = CandidateDetector::new(&c, CandidateParams::default());
    let (w, h) = (240usize, 160usize);
    // A disc (radius 6) holding two brighter specks 5 px apart: each speck
    // is a nest of its own until the disc's region spans both; the disc
    // must be the candidate (it used to be refused as spanning two nests,
    // leaving two specks 1.3-2.4 px off the mark's centre).
    let grey = noisy_image(w, h, 5, 2, |x, y| {
        let d = ((x - 80.0).powi(2) + (y - 80.0).powi(2)).sqrt();
        let s1 = ((x - 77.5).powi(2) + (y - 80.0).powi(2)).sqrt();
        let s2 = ((x - 82.5).powi(2) + (y - 80.0).powi(2)).sqrt();
        if s1 < 1.3 || s2 < 1.3 {
            250.0
        } else if d < 6.0 {
            170.0
        } else {
            40.0
        }
    });
    let at = |found: &[itertag_core::Candidate], x: f64, y: f64| -> Vec<itertag_core::Candidate> {
        found
            .iter()
            .filter(|k| (k.centre_px.x - x).abs() < 7.0 && (k.centre_px.y - y).abs() < 7.0)
            .cloned()
            .collect()
    };
    let found = detector.detect(&grey).expect("detect");
    let mark = at(&found, 80.0, 80.0);
    assert_eq!(mark.len(), 1, "one candidate for the mark: {mark:?}");
    assert!(
        mark[0].area_px > 90,
        "the disc, not a speck: {} px",
        mark[0].area_px
    );
    assert!(
        (mark[0].centre_px.x - 80.0).abs() < 0.3 && (mark[0].centre_px.y - 80.0).abs() < 0.3,
        "{:?}",
        mark[0].centre_px
    );
    // Two discs 3 px apart (edge to edge) on a shared dim halo: a region
    // spanning both is no candidate, each disc is one.
    let grey = noisy_image(w, h, 6, 2, |x, y| {
        let a = ((x - 100.0).powi(2) + (y - 80.0).powi(2)).sqrt();
        let b = ((x - 115.0).powi(2) + (y - 80.0).powi(2)).sqrt();
        if a < 6.0 {
            200.0
        } else if b < 6.0 {
            185.0
        } else if (x - 107.5).abs() < 16.0 && (y - 80.0).abs() < 9.0 {
            80.0
        } else {
            40.0
        }
    });
    let found = detector.detect(&grey).expect("detect");
    for x in [100.0, 115.0] {
        let near = at(&found, x, 80.0);
        let disc: Vec<_> = near
            .iter()
            .filter(|k| (k.centre_px.x - x).abs() < 0.5 && (k.centre_px.y - 80.0).abs() < 0.5)
            .collect();
        assert_eq!(disc.len(), 1, "disc at {x}: {near:?} of {found:?}");
    }
}

/// The committed real video frames (tests/fixtures/four_dots_video).
fn video_frames() -> (Constellation, Vec<GrayImage>) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/four_dots_video");
    let c = Constellation::load(dir.join("constellation.json")).expect("config");
    let mut names: Vec<PathBuf> = std::fs::read_dir(dir.join("frames"))
        .expect("frames")
        .map(|e| e.expect("entry").path())
        .collect();
    names.sort();
    (
        c,
        names
            .iter()
            .map(|p| read_image(p).expect("frame"))
            .collect(),
    )
}

#[test]
fn candidates_in_windows_are_the_full_frames_candidates_there() {
    // Windows around every mark-sized candidate of the full frame (as a
    // tracker puts them around predicted marks), some overlapping, some
    // cut by the frame's edge: each window must give the full frame's
    // candidates whose centres lie in it, with the same features.
    let (video, frames) = video_frames();
    let knuckle = config("knuckle");
    let rendered = Renderer::new(&knuckle, 5).render(2, 2, &SceneOptions::default());
    let mut cases: Vec<(Constellation, GrayImage)> =
        frames.into_iter().map(|f| (video.clone(), f)).collect();
    cases.push((
        knuckle.clone(),
        GrayImage::new(rendered.width, rendered.height, rendered.pixels.clone()).expect("img"),
    ));
    let (mut same, mut total) = (0usize, 0usize);
    for (case, (c, image)) in cases.iter().enumerate() {
        let detector = CandidateDetector::new(c, CandidateParams::default());
        let full = detector.detect(image).expect("detect");
        let half = 2.0 * detector.expected().max_diameter_px;
        let windows: Vec<Roi> = full
            .iter()
            .step_by(3)
            .map(|k| {
                let (x, y) = (k.centre_px.x, k.centre_px.y);
                Roi::around(
                    x - half,
                    y - half,
                    x + half,
                    y + half,
                    image.width(),
                    image.height(),
                )
            })
            .collect();
        let (found, searched) = detector
            .detect_in_windows(image, &windows, None)
            .expect("detect")
            .expect("no deadline");
        let inside = |k: &itertag_core::Candidate| {
            searched
                .iter()
                .any(|r| r.contains(k.centre_px.x, k.centre_px.y))
        };
        let expected: Vec<_> = full.iter().filter(|k| inside(k)).cloned().collect();
        assert!(
            found.iter().all(inside),
            "case {case}: a candidate outside the windows"
        );
        total += expected.len();
        same += expected.iter().filter(|k| found.contains(k)).count();
        assert!(
            found.len() <= expected.len() + expected.len() / 10 + 1,
            "case {case}: {} found in windows, {} in the full frame",
            found.len(),
            expected.len()
        );
    }
    // MSER's stability may see a region's surroundings differently beyond
    // the widened window: allow a few differences, not more.
    assert!(total > 100, "{total} candidates in the windows");
    assert!(
        same as f64 >= 0.99 * total as f64,
        "{same} of {total} full-frame candidates found the same in windows"
    );
}

/// A real video frame (or a crop of one) through a degraded camera chain
/// (`tests/fixtures/camera_chain`, see its `SOURCE.md`) and the video's
/// constellation.
fn chain_crop(name: &str) -> (Constellation, GrayImage) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures");
    let c = Constellation::load(root.join("four_dots_video/constellation.json")).expect("config");
    let grey = read_image(&root.join("camera_chain").join(name)).expect("crop");
    (c, grey)
}

/// The candidates of `grey` within 2 px of `(x, y)` larger than `min_px`.
fn mark_at(
    c: &Constellation,
    grey: &GrayImage,
    (x, y): (f64, f64),
    min_px: usize,
) -> Vec<itertag_core::Candidate> {
    CandidateDetector::new(c, CandidateParams::default())
        .detect(grey)
        .expect("detect")
        .into_iter()
        .filter(|k| (k.centre_px - nalgebra::Point2::new(x, y)).norm() < 2.0 && k.area_px > min_px)
        .collect()
}

#[test]
fn a_plateau_broken_up_by_compression_is_one_mark() {
    // A saturated real mark under JPEG quality 35: its plateau ripples
    // into three pieces of 12-14 px, each over half the smallest mark
    // area, so the mark's region spans several sizeable nests and used
    // to be refused as spanning marks, leaving only specks. The valley
    // between the pieces is 2 % of the mark's contrast: one blob.
    let (c, grey) = chain_crop("jpeg35_0003.png");
    let mark = mark_at(&c, &grey, (244.6, 228.9), 80);
    assert_eq!(mark.len(), 1, "the whole mark is a candidate: {mark:?}");
}

#[test]
fn a_brighter_speckle_beside_a_mark_does_not_replace_it() {
    // A real mark with a 2x2 speckle at 255 3 px above its edge: the
    // mark's halo reaches it, so the speckle joins the mark's nest, and
    // it stands out more from its ring than the mark does. A speck is
    // never a mark (below half the smallest mark area): the mark stays
    // the candidate.
    let (c, grey) = chain_crop("speckle_0002.png");
    let mark = mark_at(&c, &grey, (96.8, 256.8), 80);
    assert_eq!(mark.len(), 1, "the mark is a candidate: {mark:?}");
}

#[test]
fn a_whole_mark_through_a_noisy_compressing_chain_is_not_cut() {
    // A real mark through gain, noise, speckle, defocus, interlace and
    // JPEG 40: its outline wanders enough that an ellipse through all of
    // it misses the tight fit, and leaving out a straight-looking run of
    // it fitted the rest only 1.2 times better. That was taken for a cut,
    // and verification then held the mark to a clipped mark's stricter
    // test and refused the frame.
    let (c, grey) = chain_crop("false_cut_0006.png");
    let mark = mark_at(&c, &grey, (24.0, 24.3), 40);
    assert_eq!(mark.len(), 1, "{mark:?}");
    assert!(
        mark[0].cut.is_none(),
        "a whole mark taken for a cut one: {:?}",
        mark[0].cut
    );
}

#[test]
fn a_speckle_on_a_mark_does_not_replace_it() {
    // A real mark through gain, noise, speckle, defocus, interlace and
    // JPEG 40, with a 2x2 speckle on its plateau: blurred by the chain to
    // a 12 px region at 200-240 on the mark's 130, it stands out more from
    // the plateau than the mark from the background, and it is just over
    // half the smallest mark area, so the speck rule let it stand in for
    // the mark, 2.7 px off its centre. A region smaller than a whole mark
    // inside a nest region at least 4 times its size that a whole mark
    // could be is a fleck on that mark.
    let (c, grey) = chain_crop("fleck_0016.png");
    let mark = mark_at(&c, &grey, (24.2, 24.1), 40);
    assert_eq!(mark.len(), 1, "the whole mark is the candidate: {mark:?}");
    let off = (mark[0].centre_px - nalgebra::Point2::new(24.2, 24.1)).norm();
    assert!(off < 1.0, "{off:.2} px off the label");
}
