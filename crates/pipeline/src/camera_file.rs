//! The `--camera FILE` rules of training, detection and evaluation, the
//! same for every front end.
//!
//! Training with a calibration file replaces the dataset config's camera
//! (the file must be for the train images' size) and the bundle records
//! the file. A bundle is made for one camera (its identifier is trained on
//! views projected through it, its filter on images of it, its `f` is
//! measured with it), so detection and evaluation do not swap it: they
//! check that the file's camera is the bundle's, value for value, and
//! refuse another, saying what differs and to retrain. Frames of another
//! size than the camera's are refused by detection itself: `K` is never
//! rescaled.

use std::path::Path;

use itertag_calibration::Calibration;
use itertag_core::{Dataset, Split};

use crate::bundle::ModelBundle;
use crate::error::{PipelineError, Result};

/// Detection and evaluation with `cal` (read from `file`): its camera
/// must be the bundle's (`model`: the bundle's folder, for the message).
pub fn check_model_camera(
    cal: &Calibration,
    file: &Path,
    bundle: &ModelBundle,
    model: &Path,
) -> Result<()> {
    let camera = &bundle.constellation.camera;
    if cal.camera == *camera {
        return Ok(());
    }
    let made_for = match &bundle.camera_file {
        Some(f) => format!("trained with --camera {f}"),
        None => "the camera of its dataset's config".into(),
    };
    Err(PipelineError::Camera(format!(
        "{}: not the camera the model at {} was made for ({made_for}): {}. A model cannot take another camera (its identifier, filter and f were made for its own); train one for this camera: `itertag train --dataset DIR --camera {} --out DIR`",
        file.display(),
        model.display(),
        cal.camera
            .differences(camera, "in the file", "in the model")
            .join(", "),
        file.display()
    )))
}

/// Training with `cal` (read from `file`): its camera replaces the
/// dataset config's. Refused when the train images are not the size it
/// was calibrated at (the first readable labelled train image is
/// checked). Returns what changed in the config's camera (empty when it
/// was the file's already).
pub fn apply_to_training(
    cal: &Calibration,
    file: &Path,
    dataset: &mut Dataset,
) -> Result<Vec<String>> {
    let c = &cal.camera;
    let first = dataset
        .images
        .iter()
        .filter(|i| i.split == Split::Train && i.labelled)
        .find_map(|i| {
            let image_file = dataset.image_path(i);
            itertag_candidates::read_image(&image_file)
                .ok()
                .map(|img| (image_file, img))
        });
    if let Some((image_file, image)) = first {
        if (image.width(), image.height()) != (c.width as usize, c.height as usize) {
            return Err(PipelineError::Camera(format!(
                "{}: calibrated at {}x{}, but the train images are {}x{} ({}): a calibration holds for the image size it was made at (K is not rescaled); give the file made for these images",
                file.display(),
                c.width,
                c.height,
                image.width(),
                image.height(),
                image_file.display()
            )));
        }
    }
    let changed = c.differences(
        &dataset.constellation.camera,
        "in the file",
        "in the config",
    );
    dataset.constellation.camera = c.clone();
    Ok(changed)
}

/// Evaluation: with `cal` (read from `file`), the file must be the
/// model's camera, and it replaces the dataset config's for scoring (the
/// values that changed are returned). Without one, a model trained with a
/// calibration file on a dataset whose config has another camera is
/// refused with the flag to pass.
pub fn apply_to_evaluation(
    cal: Option<(&Calibration, &Path)>,
    bundle: &ModelBundle,
    model: &Path,
    dataset: &mut Dataset,
) -> Result<Vec<String>> {
    if let Some((cal, file)) = cal {
        check_model_camera(cal, file, bundle, model)?;
        let changed = cal.camera.differences(
            &dataset.constellation.camera,
            "in the file",
            "in the config",
        );
        dataset.constellation.camera = cal.camera.clone();
        return Ok(changed);
    }
    let (Some(file), ours) = (&bundle.camera_file, &dataset.constellation.camera) else {
        return Ok(Vec::new());
    };
    if *ours == bundle.constellation.camera {
        return Ok(Vec::new());
    }
    let mut with_models = dataset.constellation.clone();
    with_models.camera = bundle.constellation.camera.clone();
    if with_models.fingerprint() == bundle.constellation.fingerprint() {
        return Err(PipelineError::Camera(format!(
            "{}: its config's camera is not the one the model at {} was trained with (--camera {file}): {}; pass the calibration file to evaluate too (--camera {file})",
            dataset.labels_path().display(),
            model.display(),
            bundle
                .constellation
                .camera
                .differences(ours, "in the model", "in the dataset's config")
                .join(", ")
        )));
    }
    Ok(Vec::new())
}
