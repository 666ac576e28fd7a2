//! `itertag camera show`, and the `--camera FILE` of train, detect,
//! track and evaluate (the rules are [`itertag_pipeline::camera_file`]'s).

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::{Args, Subcommand};
use itertag_calibration::Calibration;
use itertag_core::{Camera, Dataset};
use itertag_pipeline::{ModelBundle, camera_file};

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

/// `--camera` of detect and track: the file's camera must be the model's
/// (see [`itertag_pipeline::camera_file`]).
pub(crate) fn check_model_camera(
    path: Option<&Path>,
    bundle: &ModelBundle,
    model: &Path,
) -> Result<()> {
    if let Some(path) = path {
        camera_file::check_model_camera(&read(path)?, path, bundle, model)?;
    }
    Ok(())
}

/// `--camera` of train: the file's camera replaces the dataset config's
/// (the change is said on stderr).
pub(crate) fn apply_to_training(path: &Path, dataset: &mut Dataset) -> Result<Calibration> {
    let cal = read(path)?;
    let changed = camera_file::apply_to_training(&cal, path, dataset)?;
    let config = dataset.root.join(&dataset.constellation_file);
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
    Ok(cal)
}

/// `--camera` of evaluate: the file must be the model's camera, and it
/// replaces the dataset config's for scoring (said on stderr).
pub(crate) fn apply_to_evaluation(
    path: Option<&Path>,
    bundle: &ModelBundle,
    model: &Path,
    dataset: &mut Dataset,
) -> Result<()> {
    let cal = path.map(read).transpose()?;
    let changed = camera_file::apply_to_evaluation(cal.as_ref().zip(path), bundle, model, dataset)?;
    if !changed.is_empty() {
        eprintln!(
            "camera: {} replaces the camera of {} for scoring ({})",
            path.map_or_else(String::new, |p| p.display().to_string()),
            dataset.root.join(&dataset.constellation_file).display(),
            changed.join(", ")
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
}
