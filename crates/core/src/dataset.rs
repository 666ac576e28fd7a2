//! Dataset labels (`itertag-dataset/1`): a folder holding `labels.json` and
//! the images it names, with ground-truth poses when known and one label per
//! constellation marker per image.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point2};
use serde_json::{Value, json};

use crate::config::Constellation;
use crate::error::{CoreError, Result};
use crate::io::write_json_atomic;
use crate::json::{self, Node};
use crate::pose::{object_to_camera_from_rvec_tvec, rvec_tvec};

/// The `format` string of a dataset's `labels.json`.
pub const DATASET_FORMAT: &str = "itertag-dataset/1";

/// Name of the labels file inside a dataset folder.
pub const LABELS_FILE: &str = "labels.json";

/// Smallest match tolerance, pixels (data contract).
pub const MIN_MATCH_TOLERANCE_PX: f64 = 2.0;

/// Match tolerance when the pose, hence the projected size, is unknown, pixels.
pub const UNKNOWN_POSE_MATCH_TOLERANCE_PX: f64 = 3.0;

/// Which part of a dataset an image belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Split {
    /// Used to train the candidate filter.
    Train,
    /// Used for evaluation only.
    Test,
}

impl Split {
    /// The name used in the JSON files.
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }

    /// The split a JSON file names (`"train"` or `"test"`), else `None`.
    pub fn parse(name: &str) -> Option<Split> {
        [Split::Train, Split::Test]
            .into_iter()
            .find(|s| s.as_str() == name)
    }
}

/// The label of one constellation marker in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerLabel {
    /// Constellation id.
    pub id: u32,
    /// Where the centre of the mark is in the image, pixels; `None` when unknown.
    pub centre_px: Option<Point2<f64>>,
    /// Whether the mark can be seen (false when occluded, facing away or out of frame).
    pub visible: bool,
    /// Whether the mark is seen but its centre cannot be told from the
    /// image alone (centre within 1.5 px of an occluding edge or of the
    /// frame border, or less than 60% of its disc seen): an evaluation
    /// neither requires nor penalises it. Only meaningful when `visible`;
    /// optional in the file, default false, written only when true.
    pub difficult: bool,
}

impl MarkerLabel {
    /// The label of marker `id` where the mark is not seen and its centre
    /// is unknown (an image without the part, or not yet labelled).
    pub fn unseen(id: u32) -> Self {
        MarkerLabel {
            id,
            centre_px: None,
            visible: false,
            difficult: false,
        }
    }

    /// Whether the mark is visible and not difficult: one a detector is
    /// required to find (the data contract's `identifiable` count).
    pub fn required(&self) -> bool {
        self.visible && !self.difficult
    }
}

/// The labels of one image.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageLabel {
    /// Path of the image relative to the dataset folder.
    pub file: String,
    /// Train or test.
    pub split: Split,
    /// Ground-truth pose, when known.
    pub object_to_camera: Option<Isometry3<f64>>,
    /// Images sharing a group were captured at the same pose.
    pub pose_group: Option<i64>,
    /// One label per constellation marker, in the constellation's order.
    pub markers: Vec<MarkerLabel>,
    /// Whether the marker labels have been given (an extension field,
    /// `"labelled": false`, written only when false): a dataset started
    /// from bare images (`itertag label`) holds unlabelled entries, whose
    /// markers say nothing yet and which training skips. Default true.
    pub labelled: bool,
}

impl ImageLabel {
    /// The label of marker `id`.
    pub fn marker(&self, id: u32) -> Option<&MarkerLabel> {
        self.markers.iter().find(|m| m.id == id)
    }

    /// The visible labelled marker that a detected centre matches: the
    /// nearest whose label lies within its match tolerance
    /// ([`ImageLabel::match_tolerance_px`], or `tolerance_override_px`).
    pub fn matching_marker(
        &self,
        constellation: &Constellation,
        centre_px: &Point2<f64>,
        tolerance_override_px: Option<f64>,
    ) -> Option<u32> {
        self.markers
            .iter()
            .filter(|m| m.visible)
            .filter_map(|m| {
                let c = m.centre_px?;
                let d = (c - centre_px).norm();
                let tol = tolerance_override_px
                    .unwrap_or_else(|| self.match_tolerance_px(constellation, m.id));
                (d <= tol).then_some((d, m.id))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, id)| id)
    }

    /// The match tolerance of marker `id` in this image, pixels: `max(2, 0.5 d)`
    /// with `d = fx * diameter_mm / z_cam` the mark's projected diameter when
    /// the pose is known, else 3 (data contract).
    pub fn match_tolerance_px(&self, constellation: &Constellation, id: u32) -> f64 {
        let m = constellation.markers.iter().position(|m| m.id == id);
        let (Some(pose), Some(m)) = (&self.object_to_camera, m) else {
            return UNKNOWN_POSE_MATCH_TOLERANCE_PX;
        };
        let expected = constellation.expected_mark(pose, m);
        let z = expected.camera_mm.z;
        if z.is_nan() || z <= 0.0 {
            return UNKNOWN_POSE_MATCH_TOLERANCE_PX;
        }
        MIN_MATCH_TOLERANCE_PX.max(0.5 * expected.diameter_px)
    }
}

/// A loaded, validated dataset.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The dataset folder (where `labels.json` lives).
    pub root: PathBuf,
    /// The `constellation` field: path of the config relative to `root`.
    pub constellation_file: String,
    /// The dataset's own constellation config.
    pub constellation: Constellation,
    /// Every image entry, in file order.
    pub images: Vec<ImageLabel>,
    /// The optional `seed` field: the seed a rendered dataset was drawn
    /// from (`itertag synth` writes it; `None` for captured images).
    pub seed: Option<u64>,
}

impl Dataset {
    /// Loads a dataset from its folder or its `labels.json`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let labels_path = if path.is_dir() {
            path.join(LABELS_FILE)
        } else {
            path.to_path_buf()
        };
        let root = labels_path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        let text = json::read_text(&labels_path)?;
        let value = json::parse(&labels_path, &text)?;
        let node = Node::root(&labels_path, &value);
        node.required("format", |n| {
            if n.str()? == DATASET_FORMAT {
                Ok(())
            } else {
                Err(n.error(&format!("\"{DATASET_FORMAT}\"")))
            }
        })?;
        let constellation_file = node.required("constellation", |n| {
            let s = n.str()?;
            if s.is_empty() {
                Err(n.error("the path of the constellation config"))
            } else {
                Ok(s.to_string())
            }
        })?;
        let constellation_path = root.join(&constellation_file);
        let constellation = Constellation::load(&constellation_path).map_err(|e| match e {
            CoreError::Io { source, .. } => CoreError::invalid(
                &labels_path,
                "constellation",
                format!(
                    "the path of a readable constellation config, but {} cannot be read: {source}",
                    constellation_path.display()
                ),
            ),
            other => other,
        })?;
        let images = node.required("images", |list| {
            list.each(|_, n| parse_image(n, &constellation))
        })?;
        let seed = match value.get("seed") {
            None | Some(Value::Null) => None,
            Some(v) => Some(v.as_u64().ok_or_else(|| {
                CoreError::invalid(&labels_path, "seed", "a non-negative integer")
            })?),
        };
        Ok(Dataset {
            root,
            constellation_file,
            constellation,
            images,
            seed,
        })
    }

    /// Path of the labels file.
    pub fn labels_path(&self) -> PathBuf {
        self.root.join(LABELS_FILE)
    }

    /// Absolute (or root-relative) path of an image entry's file.
    pub fn image_path(&self, image: &ImageLabel) -> PathBuf {
        self.root.join(&image.file)
    }

    /// The labels as a JSON value in the contract's layout.
    pub fn to_json_value(&self) -> Value {
        let mut value = labels_json(&self.constellation_file, &self.images);
        if let Some(seed) = self.seed {
            value["seed"] = json!(seed);
        }
        value
    }

    /// Writes `labels.json` atomically.
    pub fn save(&self) -> Result<()> {
        write_json_atomic(&self.labels_path(), &self.to_json_value())
    }
}

/// The `labels.json` document for these images.
pub fn labels_json(constellation_file: &str, images: &[ImageLabel]) -> Value {
    json!({
        "format": DATASET_FORMAT,
        "constellation": constellation_file,
        "images": images.iter().map(image_json).collect::<Vec<_>>(),
    })
}

fn image_json(image: &ImageLabel) -> Value {
    let mut v = json!({
        "file": image.file,
        "split": image.split.as_str(),
        "pose": image.object_to_camera.as_ref().map(|p| {
            let (rvec, tvec) = rvec_tvec(p);
            json!({ "rvec": rvec, "tvec": tvec })
        }),
        "markers": image.markers.iter().map(marker_json).collect::<Vec<_>>(),
    });
    if let (Some(group), Some(o)) = (image.pose_group, v.as_object_mut()) {
        o.insert("pose_group".into(), json!(group));
    }
    if let (false, Some(o)) = (image.labelled, v.as_object_mut()) {
        o.insert("labelled".into(), json!(false));
    }
    v
}

/// One marker label as the contract's object; `difficult` only when true
/// (its default), so datasets without difficult marks keep their bytes.
pub fn marker_json(m: &MarkerLabel) -> Value {
    let mut v = json!({
        "id": m.id,
        "x": m.centre_px.map(|c| c.x),
        "y": m.centre_px.map(|c| c.y),
        "visible": m.visible,
    });
    if let (true, Some(o)) = (m.difficult, v.as_object_mut()) {
        o.insert("difficult".into(), json!(true));
    }
    v
}

fn parse_image(node: Node<'_>, constellation: &Constellation) -> Result<ImageLabel> {
    let file = node.required("file", |n| {
        let s = n.str()?;
        if s.is_empty() {
            Err(n.error("a path relative to labels.json"))
        } else {
            Ok(s.to_string())
        }
    })?;
    let split = node
        .optional("split", |n| {
            Split::parse(n.str()?).ok_or_else(|| n.error("\"train\" or \"test\""))
        })?
        .unwrap_or(Split::Test);
    let object_to_camera = node.optional("pose", |n| {
        let rvec = n.required("rvec", |r| r.f64_array::<3>())?;
        let tvec = n.required("tvec", |t| t.f64_array::<3>())?;
        Ok(object_to_camera_from_rvec_tvec(rvec, tvec))
    })?;
    let pose_group = node.optional("pose_group", |n| n.i64())?;
    let labelled = node.optional("labelled", |n| n.bool())?.unwrap_or(true);
    let markers = node.required("markers", |list| {
        let markers = list.each(|_, m| {
            let id = m.required("id", |n| n.positive_u32())?;
            if constellation.marker(id).is_none() {
                return Err(m.error_msg(format!(
                    "an id of the constellation, but id {id} is not in it"
                )));
            }
            let x = m.optional("x", |n| n.f64())?;
            let y = m.optional("y", |n| n.f64())?;
            let centre_px = match (x, y) {
                (Some(x), Some(y)) => Some(Point2::new(x, y)),
                (None, None) => None,
                _ => return Err(m.error_msg("both x and y, or neither")),
            };
            let visible = m.required("visible", |n| n.bool())?;
            // Meaningless on a hidden mark (data contract): dropped there.
            let difficult = visible && m.optional("difficult", |n| n.bool())?.unwrap_or(false);
            Ok(MarkerLabel {
                id,
                centre_px,
                visible,
                difficult,
            })
        })?;
        let ids: BTreeSet<u32> = markers.iter().map(|m| m.id).collect();
        if ids.len() != markers.len() || ids.len() != constellation.markers.len() {
            return Err(list.error_msg(format!(
                "one entry per constellation marker ({} markers, each id once), found {} entries with {} distinct ids",
                constellation.markers.len(),
                markers.len(),
                ids.len()
            )));
        }
        Ok(markers)
    })?;
    Ok(ImageLabel {
        file,
        split,
        object_to_camera,
        pose_group,
        markers,
        labelled,
    })
}

/// Projects every constellation marker with a known pose, returning the
/// centre of each mark in the image (distortion included) in config order.
pub fn project_markers(
    constellation: &Constellation,
    object_to_camera: &Isometry3<f64>,
) -> Vec<Option<Point2<f64>>> {
    constellation
        .expected_marks(object_to_camera)
        .iter()
        .map(|e| e.centre_px)
        .collect()
}

/// Where each constellation marker should be seen from a known pose, in
/// config order: its projected centre when the mark is in front of the
/// camera, faces it (its outward normal points towards the camera) and its
/// centre lies on the image; else `None`. Occlusion by other objects or by
/// the part itself is not modelled here.
pub fn expected_visible_markers(
    constellation: &Constellation,
    object_to_camera: &Isometry3<f64>,
) -> Vec<Option<Point2<f64>>> {
    constellation
        .expected_marks(object_to_camera)
        .iter()
        .map(|e| e.visible_centre(constellation))
        .collect()
}
