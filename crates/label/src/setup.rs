//! Starting a dataset from bare images: `labels.json` is created when
//! missing (poses `null`, every entry `"labelled": false`), and images
//! added to the folder later are appended.

use std::path::Path;

use itertag_core::dataset::{LABELS_FILE, labels_json};
use itertag_core::io::write_json_atomic;
use itertag_core::{Constellation, Dataset, ImageLabel, MarkerLabel, Split};

use crate::error::{LabelError, Result};

/// Where a dataset started by `itertag label` keeps its copy of the config.
pub const CONSTELLATION_COPY: &str = "constellation.json";

const IMAGE_EXTENSIONS: [&str; 5] = ["png", "jpg", "jpeg", "tif", "tiff"];

fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

/// Image files in the folder and its sub-folders (two levels, hidden
/// entries skipped), as `/`-separated paths relative to it, sorted.
pub fn find_images(root: &Path) -> Result<Vec<String>> {
    let mut out = Vec::new();
    let mut stack = vec![(root.to_path_buf(), 0usize)];
    while let Some((dir, depth)) = stack.pop() {
        let entries = std::fs::read_dir(&dir).map_err(|source| LabelError::Io {
            path: dir.clone(),
            action: "cannot list",
            source,
        })?;
        for entry in entries.flatten() {
            let path = entry.path();
            let hidden = entry.file_name().to_string_lossy().starts_with('.');
            if hidden {
                continue;
            }
            if path.is_dir() && depth < 2 {
                stack.push((path, depth + 1));
            } else if path.is_file() && is_image(&path) {
                if let Ok(rel) = path.strip_prefix(root) {
                    let parts: Vec<String> = rel
                        .components()
                        .map(|c| c.as_os_str().to_string_lossy().into_owned())
                        .collect();
                    out.push(parts.join("/"));
                }
            }
        }
    }
    out.sort();
    Ok(out)
}

fn unlabelled(file: String, constellation: &Constellation) -> ImageLabel {
    ImageLabel {
        file,
        split: Split::Train,
        object_to_camera: None,
        pose_group: None,
        markers: constellation
            .markers
            .iter()
            .map(|m| MarkerLabel::unseen(m.id))
            .collect(),
        labelled: false,
    }
}

/// Opens the dataset at `root`, creating `labels.json` from the images in
/// the folder when it is missing (then `config` is required and copied to
/// `constellation.json`), and appending images not yet listed. With an
/// existing dataset, `config` must be the same constellation. Returns the
/// dataset, the number of images added, and what was cleaned up of an
/// interrupted earlier server (see [`itertag_core::outputs::Checked`]).
pub fn prepare(root: &Path, config: Option<&Path>) -> Result<(Dataset, usize, Vec<String>)> {
    if !root.is_dir() {
        return Err(LabelError::Usage(format!(
            "{}: not a folder; --dataset takes a folder of images (with or without labels.json)",
            root.display()
        )));
    }
    let labels = root.join(LABELS_FILE);
    // The check every command makes: the labels (written on every save)
    // never replace the config or a file of another kind, and what a
    // killed server left half-written is cleaned up.
    let mut plan = itertag_core::outputs::Plan::new();
    plan.inputs(config).file(
        &labels,
        "--dataset",
        itertag_core::outputs::FileKind::JsonWithKey("images"),
    );
    let copy = root.join(CONSTELLATION_COPY);
    if !copy.exists() {
        plan.file(
            &copy,
            "--dataset",
            itertag_core::outputs::FileKind::JsonWithKey("markers"),
        );
    }
    let cleaned = plan.check()?.cleaned;
    let given = config.map(Constellation::load).transpose()?;
    if !labels.exists() {
        let (Some(constellation), Some(config)) = (given, config) else {
            return Err(LabelError::Usage(format!(
                "{}: no {LABELS_FILE} yet; pass --config CONFIG.json to start labelling this folder",
                root.display()
            )));
        };
        let images: Vec<ImageLabel> = find_images(root)?
            .into_iter()
            .map(|f| unlabelled(f, &constellation))
            .collect();
        if images.is_empty() {
            return Err(LabelError::Usage(format!(
                "{}: no PNG, JPEG or TIFF images in this folder or its sub-folders",
                root.display()
            )));
        }
        if copy.exists() {
            let existing = Constellation::load(&copy)?;
            if existing.fingerprint() != constellation.fingerprint() {
                return Err(LabelError::Usage(format!(
                    "{}: holds another constellation than {}; remove it or pass that config",
                    copy.display(),
                    config.display()
                )));
            }
        } else {
            let text = std::fs::read(config).map_err(|source| LabelError::Io {
                path: config.to_path_buf(),
                action: "cannot read",
                source,
            })?;
            itertag_core::io::write_atomic(&copy, &text)?;
        }
        write_json_atomic(&labels, &labels_json(CONSTELLATION_COPY, &images))?;
    }
    let mut dataset = Dataset::load(root)?;
    if let Some(c) = config.map(Constellation::load).transpose()? {
        if c.fingerprint() != dataset.constellation.fingerprint() {
            return Err(LabelError::Usage(format!(
                "{}: the dataset's constellation ({}) is not the one given with --config ({})",
                labels.display(),
                dataset.constellation.name,
                c.name
            )));
        }
    }
    let known: std::collections::HashSet<String> =
        dataset.images.iter().map(|i| i.file.clone()).collect();
    let added: Vec<ImageLabel> = find_images(root)?
        .into_iter()
        .filter(|f| !known.contains(f))
        .map(|f| unlabelled(f, &dataset.constellation))
        .collect();
    let count = added.len();
    if count > 0 {
        dataset.images.extend(added);
        dataset.save()?;
    }
    Ok((dataset, count, cleaned))
}
