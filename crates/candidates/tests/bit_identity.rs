//! Bit-identity of the candidate stage across refactorings.
//!
//! Speed work on the stage must not change a single bit of its output.
//! This test describes a fixed image set (the 16 committed video frames,
//! 30 rendered knuckle and 30 rendered pipe-flange frames with occluders,
//! busy and noisy synthetic images, both nest choices, windowed detection)
//! and compares every candidate, as its `Debug` text and as the bit
//! pattern of every number in it, with a reference written earlier:
//!
//! ```text
//! ITERTAG_CANDIDATE_REF=/tmp/cand-ref ITERTAG_CANDIDATE_REF_WRITE=1 \
//!     cargo test --release -p itertag-candidates --test bit_identity -- --ignored
//! # ... change the code ...
//! ITERTAG_CANDIDATE_REF=/tmp/cand-ref \
//!     cargo test --release -p itertag-candidates --test bit_identity -- --ignored
//! ```
//!
//! Ignored by default: it needs a reference from the code before the
//! change, which is not committed (the output legitimately changes when
//! the method does).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use itertag_candidates::{
    Candidate, CandidateDetector, CandidateParams, NestChoice, Roi, read_image,
};
use itertag_core::{CandidateFeatures, Constellation, Cut, GrayImage, HalfMaxBlob, Rng};
use itertag_synth::{Renderer, SceneOptions};

/// Rendered frames per use case.
const RENDERED: u64 = 30;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn config(path: &Path) -> Constellation {
    Constellation::load(path).expect("config")
}

/// Every number of a candidate as its bit pattern (exhaustive
/// destructuring: a new field fails to compile here, not silently).
fn bits(c: &Candidate) -> String {
    let Candidate {
        centre_px,
        area_px,
        bbox_px,
        features,
        half_max_blob,
        cut,
    } = c;
    let CandidateFeatures {
        normalized_area,
        circularity,
        solidity,
        extent,
        mean_intensity,
        centroid_x,
        centroid_y,
        contrast,
        peak_contrast,
        axis_ratio,
        inside_std,
        ring_std,
        saturated_fraction,
        outer_contrast,
        profile_flatness,
        half_max_area,
        half_max_axis_ratio,
        area_outside_range,
        half_max_area_outside_range,
    } = features;
    let mut s = format!(
        "{:x} {:x} {area_px} {bbox_px:?}",
        centre_px.x.to_bits(),
        centre_px.y.to_bits()
    );
    for v in [
        normalized_area,
        circularity,
        solidity,
        extent,
        mean_intensity,
        centroid_x,
        centroid_y,
        contrast,
        peak_contrast,
        axis_ratio,
        inside_std,
        ring_std,
        saturated_fraction,
        outer_contrast,
        profile_flatness,
        half_max_area,
        half_max_axis_ratio,
        area_outside_range,
        half_max_area_outside_range,
    ] {
        write!(s, " {:x}", v.to_bits()).expect("string");
    }
    match half_max_blob {
        Some(HalfMaxBlob {
            axis_ratio,
            area_px,
            major_axis_rad,
        }) => write!(
            s,
            " blob {:x} {:x} {:?}",
            axis_ratio.to_bits(),
            area_px.to_bits(),
            major_axis_rad.map(f64::to_bits)
        ),
        None => write!(s, " no blob"),
    }
    .expect("string");
    match cut {
        Some(Cut {
            point_px,
            normal,
            axis_ratio,
        }) => write!(
            s,
            " cut {:x} {:x} {:x} {:x} {:?}",
            point_px.x.to_bits(),
            point_px.y.to_bits(),
            normal[0].to_bits(),
            normal[1].to_bits(),
            axis_ratio.map(f64::to_bits)
        ),
        None => write!(s, " no cut"),
    }
    .expect("string");
    s
}

/// The text compared: per candidate its `Debug` line and its bits line.
fn dump(candidates: &[Candidate]) -> String {
    let mut s = format!("{} candidates\n", candidates.len());
    for c in candidates {
        writeln!(s, "{c:?}\n{}", bits(c)).expect("string");
    }
    s
}

/// A busy synthetic frame: hundreds of blobs of either polarity and many
/// sizes, a texture and Gaussian-ish noise.
fn busy(width: usize, height: usize, seed: u64, noise: f64) -> GrayImage {
    let mut rng = Rng::new(seed);
    let mut v = vec![128.0f64; width * height];
    let (fx, fy) = (rng.range(0.05, 0.3), rng.range(0.05, 0.3));
    for y in 0..height {
        for x in 0..width {
            v[y * width + x] += 25.0 * (fx * x as f64).sin() * (fy * y as f64).cos();
        }
    }
    for _ in 0..(width * height / 900) {
        let (cx, cy) = (rng.range(0.0, width as f64), rng.range(0.0, height as f64));
        let r = rng.range(1.5, 14.0);
        let level = rng.range(-110.0, 110.0);
        let reach = (r + 2.0).ceil() as i64;
        for y in (cy as i64 - reach).max(0)..(cy as i64 + reach).min(height as i64) {
            for x in (cx as i64 - reach).max(0)..(cx as i64 + reach).min(width as i64) {
                let d = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
                let cover = (r + 0.5 - d).clamp(0.0, 1.0);
                v[y as usize * width + x as usize] += level * cover;
            }
        }
    }
    let pixels = v
        .into_iter()
        .map(|p| {
            // Sum of uniforms: roughly Gaussian noise of `noise` grey levels.
            let n: f64 = (0..4).map(|_| rng.uniform() - 0.5).sum::<f64>() * noise * 1.732;
            (p + n).round().clamp(0.0, 255.0) as u8
        })
        .collect();
    GrayImage::new(width, height, pixels).expect("image")
}

/// Every (name, candidates dump) of the fixed set.
fn cases() -> Vec<(String, String)> {
    let mut out = Vec::new();
    // The committed video frames, whole and in windows around a few
    // candidates.
    let video = root().join("tests/fixtures/four_dots_video");
    let constellation = config(&video.join("constellation.json"));
    let detector = CandidateDetector::new(&constellation, CandidateParams::default());
    let mut frames: Vec<PathBuf> = std::fs::read_dir(video.join("frames"))
        .expect("frames")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    frames.sort();
    assert_eq!(frames.len(), 16, "the committed video frames");
    for path in &frames {
        let file = path.file_name().expect("name").to_string_lossy();
        let image = read_image(path).expect("frame");
        let found = detector.detect(&image).expect("detect");
        out.push((format!("video {file}"), dump(&found)));
        let windows: Vec<Roi> = found
            .iter()
            .step_by(7)
            .take(6)
            .map(|c| {
                let [x, y, w, h] = c.bbox_px;
                Roi {
                    x0: (x - 10).max(0) as usize,
                    y0: (y - 10).max(0) as usize,
                    x1: (x + w + 10) as usize,
                    y1: (y + h + 10) as usize,
                }
            })
            .collect();
        let (windowed, searched) = detector
            .detect_in_windows(&image, &windows, None)
            .expect("windows")
            .expect("no deadline");
        out.push((
            format!("video {file} windows {searched:?}"),
            dump(&windowed),
        ));
    }
    // Rendered frames with occluders, both polarities (pipe flange: dark).
    let options = SceneOptions {
        occlusion_probability: 0.3,
        no_marks: false,
    };
    for name in ["knuckle", "pipe_flange"] {
        let constellation = config(&root().join(format!("configs/{name}.json")));
        let renderer = Renderer::new(&constellation, 1);
        let detector = CandidateDetector::new(&constellation, CandidateParams::default());
        let smallest = CandidateDetector::new(
            &constellation,
            CandidateParams {
                nest_choice: NestChoice::Smallest,
                ..CandidateParams::default()
            },
        );
        for i in 0..RENDERED {
            let r = renderer.render(i, i, &options);
            let image = GrayImage::new(r.width, r.height, r.pixels).expect("image");
            out.push((
                format!("{name} {i}"),
                dump(&detector.detect(&image).expect("detect")),
            ));
            if i < 4 {
                out.push((
                    format!("{name} {i} smallest"),
                    dump(&smallest.detect(&image).expect("detect")),
                ));
                out.push((
                    format!("{name} {i} two threads"),
                    dump(&detector.detect_threads(&image, 2).expect("detect")),
                ));
            }
        }
        // Busy and noisy frames (hundreds to thousands of regions).
        for (seed, noise) in [(1, 3.0), (2, 12.0), (3, 30.0)] {
            let image = busy(720, 576, seed, noise);
            out.push((
                format!("{name} busy {seed} noise {noise}"),
                dump(&detector.detect(&image).expect("detect")),
            ));
        }
        let flat = busy(320, 240, 9, 0.0);
        out.push((
            format!("{name} busy 320x240 no noise"),
            dump(&detector.detect(&flat).expect("detect")),
        ));
    }
    out
}

#[test]
#[ignore = "needs ITERTAG_CANDIDATE_REF: a reference written by the code before a change"]
fn candidates_are_bit_identical_to_the_reference() {
    let Some(dir) = std::env::var_os("ITERTAG_CANDIDATE_REF").map(PathBuf::from) else {
        panic!("set ITERTAG_CANDIDATE_REF to the reference directory");
    };
    let write = std::env::var_os("ITERTAG_CANDIDATE_REF_WRITE").is_some();
    std::fs::create_dir_all(&dir).expect("reference directory");
    let (mut compared, mut candidates, mut differ) = (0, 0, Vec::new());
    for (k, (name, text)) in cases().into_iter().enumerate() {
        let file = dir.join(format!("{k:03}.txt"));
        let text = format!("{name}\n{text}");
        candidates += text
            .lines()
            .nth(1)
            .and_then(|l| l.split(' ').next())
            .and_then(|n| n.parse::<usize>().ok())
            .expect("count line");
        if write {
            std::fs::write(&file, &text).expect("write reference");
        } else {
            let reference = std::fs::read_to_string(&file).expect("read reference");
            if reference != text {
                differ.push(name);
            }
        }
        compared += 1;
    }
    println!("{compared} cases, {candidates} candidates");
    assert!(differ.is_empty(), "differ from the reference: {differ:?}");
}
