//! The renderer's labels against OpenCV, its visibility rules, its pixels,
//! and its determinism.

use std::path::{Path, PathBuf};

use itertag_core::pose::rvec_tvec;
use itertag_core::{Appearance, Constellation, Dataset};
use itertag_synth::{DatasetRequest, RenderedImage, Renderer, SceneOptions, write_dataset};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use opencv::core::{Mat, Point2d, Point3d, Vector};
use opencv::prelude::*;

/// Labels must agree with `cv::projectPoints` to this, pixels (the issue's bound).
const PROJECTION_AGREEMENT_PX: f64 = 0.01;

const USE_CASES: [&str; 3] = ["knuckle", "pipe_flange", "bridging_link"];

fn config_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(format!("{name}.json"))
}

fn load(name: &str) -> Constellation {
    Constellation::load(config_path(name)).expect("shipped config")
}

fn cv_project(c: &Constellation, pose: &Isometry3<f64>) -> Vec<Point2d> {
    let (rvec, tvec) = rvec_tvec(pose);
    let object: Vector<Point3d> = c
        .markers
        .iter()
        .map(|m| Point3d::new(m.position_mm.x, m.position_mm.y, m.position_mm.z))
        .collect();
    let cam = &c.camera;
    let k = Mat::from_slice_2d(&[
        [cam.fx, 0.0, cam.cx],
        [0.0, cam.fy, cam.cy],
        [0.0, 0.0, 1.0],
    ])
    .expect("K");
    let dist = Mat::from_slice(&cam.distortion).expect("dist");
    let r = Mat::from_slice(&rvec).expect("r");
    let t = Mat::from_slice(&tvec).expect("t");
    let mut out = Vector::<Point2d>::new();
    opencv::calib3d::project_points_def(&object, &r, &t, &k, &dist, &mut out).expect("project");
    out.to_vec()
}

#[test]
fn labels_agree_with_cv_project_points() {
    for name in USE_CASES {
        let c = load(name);
        let renderer = Renderer::new(&c, 3);
        let mut worst = 0.0f64;
        for group in 0..200 {
            let pose = renderer.group_pose(group);
            let labels = itertag_core::dataset::project_markers(&c, &pose);
            for (label, cv) in labels.iter().zip(cv_project(&c, &pose)) {
                let label = label.expect("all marks are in front of the camera");
                worst = worst.max((label.x - cv.x).hypot(label.y - cv.y));
            }
        }
        assert!(worst < PROJECTION_AGREEMENT_PX, "{name}: {worst} px");
        // And the rendered labels are exactly these projections.
        let image = renderer.render(5, 5, &SceneOptions::default());
        for (m, cv) in image
            .markers
            .iter()
            .zip(cv_project(&c, &image.object_to_camera))
        {
            let p = m.centre_px.expect("projected");
            assert!((p.x - cv.x).hypot(p.y - cv.y) < PROJECTION_AGREEMENT_PX);
        }
    }
}

/// Mean grey level over pixels within `r0..r1` pixels of `(x, y)`; the median
/// when `median` (robust against a neighbouring feature in a ring).
fn grey_stat(img: &RenderedImage, x: f64, y: f64, r0: f64, r1: f64, median: bool) -> Option<f64> {
    let mut values = Vec::new();
    let reach = r1.ceil() as i64 + 1;
    for dy in -reach..=reach {
        for dx in -reach..=reach {
            let (px, py) = (x.round() as i64 + dx, y.round() as i64 + dy);
            if px < 0 || py < 0 || px >= img.width as i64 || py >= img.height as i64 {
                continue;
            }
            let d = (px as f64 - x).hypot(py as f64 - y);
            if d >= r0 && d <= r1 {
                values.push(f64::from(img.pixels[py as usize * img.width + px as usize]));
            }
        }
    }
    if values.is_empty() {
        return None;
    }
    if median {
        values.sort_by(f64::total_cmp);
        Some(values[values.len() / 2])
    } else {
        Some(values.iter().sum::<f64>() / values.len() as f64)
    }
}

/// Local contrast of a mark: centre minus surrounding ring, in grey levels,
/// signed so that positive means "looks like a mark of this appearance".
fn mark_contrast(c: &Constellation, img: &RenderedImage, id: u32) -> Option<f64> {
    let label = img.markers.iter().find(|m| m.id == id)?;
    let p = label.centre_px?;
    let marker = c.marker(id)?;
    let z = (img.object_to_camera * marker.position_mm).z;
    let r = c.camera.fx * c.marker.diameter_mm / 2.0 / z;
    let centre = grey_stat(img, p.x, p.y, 0.0, (0.35 * r).max(0.75), false)?;
    let ring = grey_stat(img, p.x, p.y, 1.8 * r + 2.0, 1.8 * r + 5.0, true)?;
    Some(match c.marker.appearance {
        Appearance::Bright => centre - ring,
        Appearance::Dark => ring - centre,
    })
}

/// Contrast a visible mark must have in the pixels, grey levels: bright
/// marks are saturated or nearly so on an underexposed scene; engravings are
/// soft and low-contrast, but still clearly darker than their ring.
fn min_contrast(appearance: Appearance) -> f64 {
    match appearance {
        Appearance::Bright => 40.0,
        Appearance::Dark => 4.0,
    }
}

#[test]
fn every_visible_mark_is_visible_in_the_pixels() {
    for name in USE_CASES {
        let c = load(name);
        let renderer = Renderer::new(&c, 7);
        let options = SceneOptions {
            occlusion_probability: 0.3,
            no_marks: false,
        };
        let (mut checked, mut passed) = (0, 0);
        let mut contrasts = Vec::new();
        for i in 0..30u64 {
            let img = renderer.render(i, i, &options);
            for m in img.markers.iter().filter(|m| m.visible) {
                let Some(k) = mark_contrast(&c, &img, m.id) else {
                    continue;
                };
                checked += 1;
                contrasts.push(k);
                if k >= min_contrast(c.marker.appearance) {
                    passed += 1;
                }
            }
        }
        contrasts.sort_by(f64::total_cmp);
        let rate = f64::from(passed) / f64::from(checked);
        println!(
            "{name}: {passed}/{checked} visible marks with contrast >= {} (min {:.1}, median {:.1})",
            min_contrast(c.marker.appearance),
            contrasts[0],
            contrasts[contrasts.len() / 2]
        );
        assert!(checked > 100, "{name}: too few visible marks ({checked})");
        assert!(
            rate >= 0.97,
            "{name}: only {passed}/{checked} visible marks show contrast"
        );
    }
}

#[test]
fn marks_facing_away_or_out_of_frame_are_not_visible() {
    for name in USE_CASES {
        let c = load(name);
        let renderer = Renderer::new(&c, 1);
        let pose = renderer.group_pose(0);
        // Turned round: the camera sees the back of the part.
        let back = pose * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
        let img = renderer.render_at(back, 0, 0, &SceneOptions::default());
        assert!(img.markers.iter().all(|m| !m.visible), "{name}: back side");
        // Moved far out of the frame: labels still give the projection.
        let away = Translation3::new(3.0 * pose.translation.z, 0.0, 0.0) * pose;
        let img = renderer.render_at(away, 0, 0, &SceneOptions::default());
        for m in &img.markers {
            assert!(!m.visible, "{name}: out of frame");
            let p = m.centre_px.expect("in front, so projected");
            assert!(!c.camera.contains(&p));
        }
        // The untouched pose shows marks (so the two checks above mean something).
        let img = renderer.render_at(pose, 0, 0, &SceneOptions::default());
        assert!(
            img.markers.iter().filter(|m| m.visible).count() >= 3,
            "{name}"
        );
    }
}

#[test]
fn occluded_marks_are_labelled_not_visible_and_hidden_in_pixels() {
    let c = load("knuckle");
    let renderer = Renderer::new(&c, 5);
    let options = SceneOptions {
        occlusion_probability: 1.0,
        no_marks: false,
    };
    let plain = SceneOptions::default();
    let mut occluded = 0;
    for i in 0..40u64 {
        let with = renderer.render(i, i, &options);
        let without = renderer.render(i, i, &plain);
        for (a, b) in with.markers.iter().zip(&without.markers) {
            assert_eq!(a.centre_px, b.centre_px);
            if b.visible && !a.visible {
                occluded += 1;
                // The occluder is drawn over the mark's centre or most of it.
                let k = mark_contrast(&c, &with, a.id).unwrap_or(0.0);
                let k0 = mark_contrast(&c, &without, a.id).unwrap_or(0.0);
                assert!(k < k0, "mark {} of image {i} occluded but unchanged", a.id);
            }
            assert!(!a.visible || b.visible, "an occluder cannot reveal a mark");
        }
    }
    assert!(
        occluded >= 10,
        "only {occluded} marks occluded in 40 fully occluded scenes"
    );
}

fn request(out: &Path, threads: usize) -> DatasetRequest {
    DatasetRequest {
        config_path: config_path("pipe_flange"),
        out: out.to_path_buf(),
        images: 8,
        train: 4,
        seed: 42,
        scene: SceneOptions {
            occlusion_probability: 0.5,
            no_marks: false,
        },
        repeats: 2,
        threads,
        force: false,
        impostor: None,
    }
}

fn folder_bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).expect("read_dir") {
            let path = entry.expect("entry").path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path
                    .strip_prefix(dir)
                    .expect("prefix")
                    .display()
                    .to_string();
                files.push((rel, std::fs::read(&path).expect("read")));
            }
        }
    }
    files.sort();
    files
}

#[test]
fn same_seed_same_bytes_whatever_the_threads() {
    let tmp = tempfile::tempdir().expect("tmp");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    write_dataset(&request(&a, 1), &|| {}).expect("render a");
    write_dataset(&request(&b, 2), &|| {}).expect("render b");
    let (fa, fb) = (folder_bytes(&a), folder_bytes(&b));
    assert_eq!(fa.len(), 8 + 2, "8 images, labels.json, constellation.json");
    assert!(fa == fb, "datasets differ between 1 and 2 threads");
    // Another seed gives other images.
    let mut other = request(&tmp.path().join("c"), 2);
    other.seed = 43;
    write_dataset(&other, &|| {}).expect("render c");
    assert_ne!(folder_bytes(&other.out)[3], fa[3]);

    // The dataset is valid, carries a byte copy of the config, splits and groups.
    let ds = Dataset::load(&a).expect("valid dataset");
    assert_eq!(
        std::fs::read(a.join("constellation.json")).expect("copy"),
        std::fs::read(config_path("pipe_flange")).expect("config")
    );
    let train = ds
        .images
        .iter()
        .filter(|i| i.split == itertag_core::Split::Train)
        .count();
    assert_eq!(train, 4);
    let groups: Vec<_> = ds.images.iter().map(|i| i.pose_group).collect();
    assert_eq!(groups, [0, 0, 1, 1, 2, 2, 3, 3].map(Some).to_vec());
    // Repeats share the pose and labels but not the pixels.
    assert_eq!(ds.images[0].object_to_camera, ds.images[1].object_to_camera);
    assert_eq!(ds.images[0].markers, ds.images[1].markers);
    assert_ne!(fa[0].1, fa[1].1, "repeats have fresh noise");
    assert_eq!(ds.images[0].file, "images/000001.png");
}

#[test]
fn bad_requests_fail_without_leaving_output() {
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("ds");
    type Mutation = Box<dyn Fn(&mut DatasetRequest)>;
    let cases: Vec<(Mutation, &str)> = vec![
        (Box::new(|r| r.train = 9), "--train"),
        (Box::new(|r| r.repeats = 3), "--repeats"),
        (Box::new(|r| r.images = 0), "--images"),
        (
            Box::new(|r| r.scene.occlusion_probability = 1.5),
            "--occlusion",
        ),
        (
            Box::new(|r| r.config_path = PathBuf::from("/nonexistent/c.json")),
            "/nonexistent/c.json",
        ),
    ];
    for (mutate, expected) in cases {
        let mut r = request(&out, 1);
        mutate(&mut r);
        let err = write_dataset(&r, &|| {}).expect_err(expected).to_string();
        assert!(err.contains(expected), "{err}");
        assert_eq!(
            std::fs::read_dir(tmp.path()).expect("ls").count(),
            0,
            "left output"
        );
    }
    // A folder of other files is never replaced, not even with force.
    std::fs::create_dir(&out).expect("mkdir");
    std::fs::write(out.join("keep"), b"x").expect("write");
    for force in [false, true] {
        let mut r = request(&out, 1);
        r.force = force;
        let err = write_dataset(&r, &|| {}).unwrap_err().to_string();
        assert!(err.contains("never replaced"), "{err}");
        assert!(out.join("keep").exists());
    }
    // An earlier dataset is replaced only with force.
    std::fs::remove_dir_all(&out).expect("rm");
    write_dataset(&request(&out, 1), &|| {}).expect("new");
    let err = write_dataset(&request(&out, 1), &|| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("--force"), "{err}");
    let mut r = request(&out, 1);
    r.force = true;
    write_dataset(&r, &|| {}).expect("forced");
    assert!(out.join("labels.json").exists());
    assert_eq!(
        std::fs::read_dir(tmp.path()).expect("ls").count(),
        1,
        "no temporary left"
    );
}
