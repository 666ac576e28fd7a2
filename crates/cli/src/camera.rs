//! `itertag camera show`, and the `--camera FILE` of train, detect and
//! evaluate.
//!
//! The rules: `train --camera` replaces the dataset config's camera (the
//! file must be for the train images' size) and the bundle records the
//! file. A bundle is made for one camera (its identifier is trained on
//! views projected through it, its filter on images of it, its `f` is
//! measured with it), so `detect --camera` and `evaluate --camera` do not
//! swap it: they check that the file's camera is the bundle's, value for
//! value, and refuse another, saying what differs and to retrain. Frames of
//! another size than the camera's are refused by detection itself: `K` is
//! never rescaled.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::{Args, Subcommand};
use itertag_calibration::Calibration;
use itertag_core::{Camera, Dataset, Split};
use itertag_pipeline::ModelBundle;

/// Read camera calibration files (OpenCV FileStorage, ROS camera_info).
#[derive(Args)]
#[command(
    after_help = "Example, with a calibration file written first by hand (a ROS camera_info file of a\n720 x 576 camera without distortion, as camera_calibration writes one as ost.yaml):\n  printf '%s\\n' 'image_width: 720' 'image_height: 576' \\\n      'camera_matrix: {rows: 3, cols: 3, data: [1150, 0, 359.5, 0, 1150, 287.5, 0, 0, 1]}' \\\n      'distortion_model: plumb_bob' \\\n      'distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}' > ost.yaml\n  itertag camera show ost.yaml\n\nThe file can also be given as --camera to `itertag train`, `itertag detect`\nand `itertag evaluate`."
)]
pub(crate) struct CameraArgs {
    #[command(subcommand)]
    command: CameraCommand,
}

#[derive(Subcommand)]
enum CameraCommand {
    Show(ShowArgs),
}

/// Print a calibration file's camera as a constellation config's "camera".
///
/// Reads OpenCV FileStorage YAML, XML or JSON as calibrateCamera's samples
/// write it (image_width, image_height, camera_matrix,
/// distortion_coefficients) or a ROS camera_info YAML (as camera_calibration
/// writes it; its raw-image K and D are used, rectification_matrix and
/// projection_matrix are not), recognised from the content, not the name.
/// Prints the camera on standard output as the constellation config's
/// "camera" object, to paste into a config, and a summary on standard
/// error.
///
/// itertag's camera has OpenCV's 5-coefficient distortion (k1 k2 p1 p2 k3;
/// ROS plumb_bob). Files with 4 coefficients (k3 = 0) are read; files with
/// 8, 12 or 14 when every coefficient beyond the fifth is zero. The
/// rational, thin prism and tilted models (a non-zero k4-k6, s1-s4,
/// tau_x/tau_y), ROS equidistant and OpenCV's fisheye model are refused,
/// as are a missing key, a focal length that is not positive, a camera
/// matrix with skew, and NaN: exit code 1, naming the file and the key.
/// The image size is the size the camera was calibrated at: detection
/// takes frames of exactly that size (K is not rescaled).
#[derive(Args)]
#[command(
    after_help = "Example, with a calibration file written first by hand (a ROS camera_info file of a\n720 x 576 camera without distortion, as camera_calibration writes one as ost.yaml):\n  printf '%s\\n' 'image_width: 720' 'image_height: 576' \\\n      'camera_matrix: {rows: 3, cols: 3, data: [1150, 0, 359.5, 0, 1150, 287.5, 0, 0, 1]}' \\\n      'distortion_model: plumb_bob' \\\n      'distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}' > ost.yaml\n  itertag camera show ost.yaml > camera.json\n\nThe printed object is the \"camera\" of a constellation config (docs/formats.md)."
)]
struct ShowArgs {
    /// The calibration file.
    #[arg(value_name = "FILE")]
    file: PathBuf,
}

pub(crate) fn run(args: &CameraArgs) -> Result<()> {
    match &args.command {
        CameraCommand::Show(show) => run_show(show),
    }
}

/// A number as the JSON files write it (shortest round-trip form).
fn number(v: f64) -> String {
    serde_json::to_string(&v).unwrap_or_else(|_| "null".into())
}

/// The camera as the config's `camera` object, in the contract's key order.
fn camera_json(c: &Camera) -> String {
    let d: Vec<String> = c.distortion.iter().map(|&k| number(k)).collect();
    format!(
        "{{\n  \"width\": {}, \"height\": {},\n  \"fx\": {}, \"fy\": {}, \"cx\": {}, \"cy\": {},\n  \"distortion\": [{}]\n}}\n",
        c.width,
        c.height,
        number(c.fx),
        number(c.fy),
        number(c.cx),
        number(c.cy),
        d.join(", ")
    )
}

fn run_show(args: &ShowArgs) -> Result<()> {
    let cal = read(&args.file)?;
    let c = &cal.camera;
    print!("{}", camera_json(c));
    let name = cal
        .camera_name
        .as_ref()
        .map_or_else(String::new, |n| format!(", camera \"{n}\""));
    let n = cal.coefficients_in_file;
    let in_file = match n {
        4 => "4 in the file: k3 = 0".to_string(),
        5 => "5 in the file".to_string(),
        _ => format!("{n} in the file; the {} beyond k3 are zero", n - 5),
    };
    let [k1, k2, p1, p2, k3] = c.distortion;
    eprintln!(
        "{}: {}{name}\n  image       {} x {} px (the size frames must have)\n  K           fx {}  fy {}  cx {}  cy {} (px)\n  distortion  k1 {}  k2 {}  p1 {}  p2 {}  k3 {} ({in_file})\nPaste the object above as \"camera\" into a constellation config, or give the file\nas --camera to `itertag train`.",
        args.file.display(),
        cal.format,
        c.width,
        c.height,
        number(c.fx),
        number(c.fy),
        number(c.cx),
        number(c.cy),
        number(k1),
        number(k2),
        number(p1),
        number(p2),
        number(k3),
    );
    Ok(())
}

/// Reads a calibration file given on the command line.
pub(crate) fn read(path: &Path) -> Result<Calibration> {
    Ok(itertag_calibration::read(path)?)
}

/// What differs between the file's camera and `other`, named `whose`.
fn differences(file: &Camera, other: &Camera, whose: &str) -> Vec<String> {
    let mut out = Vec::new();
    if (file.width, file.height) != (other.width, other.height) {
        out.push(format!(
            "image size {}x{} in the file, {}x{} {whose}",
            file.width, file.height, other.width, other.height
        ));
    }
    for (name, a, b) in [
        ("fx", file.fx, other.fx),
        ("fy", file.fy, other.fy),
        ("cx", file.cx, other.cx),
        ("cy", file.cy, other.cy),
    ] {
        if a != b {
            out.push(format!(
                "{name} {} in the file, {} {whose}",
                number(a),
                number(b)
            ));
        }
    }
    let names = ["k1", "k2", "p1", "p2", "k3"];
    for ((name, a), b) in names.iter().zip(file.distortion).zip(other.distortion) {
        if a != b {
            out.push(format!(
                "{name} {} in the file, {} {whose}",
                number(a),
                number(b)
            ));
        }
    }
    out
}

/// `--camera` of detect and evaluate: the file's camera must be the
/// model's (see the module docs). Returns the calibration when given.
pub(crate) fn check_model_camera(
    path: Option<&Path>,
    bundle: &ModelBundle,
    model: &Path,
) -> Result<Option<Calibration>> {
    let Some(path) = path else {
        return Ok(None);
    };
    let cal = read(path)?;
    let camera = &bundle.constellation.camera;
    if cal.camera == *camera {
        return Ok(Some(cal));
    }
    let made_for = match &bundle.camera_file {
        Some(f) => format!("trained with --camera {f}"),
        None => "the camera of its dataset's config".into(),
    };
    anyhow::bail!(
        "{}: not the camera the model at {} was made for ({made_for}): {}. A model cannot take another camera (its identifier, filter and f were made for its own); train one for this camera: `itertag train --dataset DIR --camera {} --out DIR`",
        path.display(),
        model.display(),
        differences(&cal.camera, camera, "in the model").join(", "),
        path.display()
    )
}

/// `--camera` of train: the file's camera replaces the dataset config's.
/// Refused when the train images are not the size it was calibrated at
/// (the first readable labelled train image is checked).
pub(crate) fn apply_to_training(path: &Path, dataset: &mut Dataset) -> Result<Calibration> {
    let cal = read(path)?;
    let c = &cal.camera;
    let first = dataset
        .images
        .iter()
        .filter(|i| i.split == Split::Train && i.labelled)
        .find_map(|i| {
            let file = dataset.image_path(i);
            itertag_candidates::read_image(&file)
                .ok()
                .map(|img| (file, img))
        });
    if let Some((file, image)) = first {
        if (image.width(), image.height()) != (c.width as usize, c.height as usize) {
            anyhow::bail!(
                "{}: calibrated at {}x{}, but the train images are {}x{} ({}): a calibration holds for the image size it was made at (K is not rescaled); give the file made for these images",
                path.display(),
                c.width,
                c.height,
                image.width(),
                image.height(),
                file.display()
            );
        }
    }
    let config = dataset.root.join(&dataset.constellation_file);
    let changed = differences(c, &dataset.constellation.camera, "in the config");
    if changed.is_empty() {
        eprintln!(
            "camera: {} ({}) is the camera of {} already",
            path.display(),
            cal.format,
            config.display()
        );
    } else {
        eprintln!(
            "camera: {} ({}) replaces the camera of {} ({})",
            path.display(),
            cal.format,
            config.display(),
            changed.join(", ")
        );
    }
    dataset.constellation.camera = cal.camera.clone();
    Ok(cal)
}

/// `--camera` of evaluate: the file must be the model's camera, and it
/// replaces the dataset config's for scoring. Without `--camera`, a model
/// trained with one on a dataset whose config has another camera is
/// refused with the flag to pass.
pub(crate) fn apply_to_evaluation(
    path: Option<&Path>,
    bundle: &ModelBundle,
    model: &Path,
    dataset: &mut Dataset,
) -> Result<()> {
    if let Some(cal) = check_model_camera(path, bundle, model)? {
        let changed = differences(&cal.camera, &dataset.constellation.camera, "in the config");
        if !changed.is_empty() {
            eprintln!(
                "camera: {} replaces the camera of {} for scoring ({})",
                path.map_or_else(String::new, |p| p.display().to_string()),
                dataset.root.join(&dataset.constellation_file).display(),
                changed.join(", ")
            );
        }
        dataset.constellation.camera = cal.camera;
        return Ok(());
    }
    let (Some(file), ours) = (&bundle.camera_file, &dataset.constellation.camera) else {
        return Ok(());
    };
    if *ours == bundle.constellation.camera {
        return Ok(());
    }
    let mut with_models = dataset.constellation.clone();
    with_models.camera = bundle.constellation.camera.clone();
    if with_models.fingerprint() == bundle.constellation.fingerprint() {
        anyhow::bail!(
            "{}: its config's camera is not the one the model at {} was trained with (--camera {file}): {}; pass the calibration file to evaluate too (--camera {file})",
            dataset.labels_path().display(),
            model.display(),
            differences(
                &bundle.constellation.camera,
                ours,
                "in the dataset's config"
            )
            .join(", ")
            .replace("in the file", "in the model")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> Camera {
        Camera {
            width: 720,
            height: 576,
            fx: 1043.5182731,
            fy: 1041.0701944,
            cx: 362.147823,
            cy: 285.902114,
            distortion: [-0.08312, 0.1417, 0.000912, -0.000433, 0.0],
        }
    }

    #[test]
    fn the_printed_object_is_the_configs_camera_exactly() {
        let c = cam();
        let text = camera_json(&c);
        let value: serde_json::Value = serde_json::from_str(&text).expect("json");
        assert_eq!(value, c.to_json_value());
        assert!(
            text.starts_with("{\n  \"width\": 720, \"height\": 576,"),
            "{text}"
        );
    }

    #[test]
    fn differences_name_every_value_that_differs() {
        let a = cam();
        let mut b = cam();
        assert!(differences(&a, &b, "there").is_empty());
        b.width = 1280;
        b.fy = 1000.0;
        b.distortion[4] = 0.01;
        assert_eq!(
            differences(&a, &b, "there"),
            [
                "image size 720x576 in the file, 1280x576 there",
                "fy 1041.0701944 in the file, 1000.0 there",
                "k3 0.0 in the file, 0.01 there",
            ]
        );
    }
}
