//! The frames a tracker is fed: a dataset's images, image files, or a
//! video, read one at a time.

use std::path::{Path, PathBuf};
use std::time::Duration;

use nalgebra::Isometry3;

use itertag_candidates::{VideoReader, read_image};
use itertag_core::inputs::Input;
use itertag_core::{Dataset, GrayImage};

/// One frame file: its path, its annotated copy's name, its labelled
/// pose (a dataset's frame).
pub struct FrameFile {
    /// The file.
    pub path: PathBuf,
    /// What the result's `file` says: the path as given, or a dataset's
    /// `file` (relative to its labels.json, so scorers can match it).
    pub name: String,
    /// Its annotated copy's name in an annotation folder.
    pub annotated: PathBuf,
    /// Its labelled pose (a dataset's frame).
    pub pose: Option<Isometry3<f64>>,
}

/// One frame, read.
pub struct Frame {
    /// What its result's `file` says.
    pub name: String,
    /// Its annotated copy's name in the --annotate folder.
    pub annotated: PathBuf,
    /// Its labelled pose (a dataset's frame).
    pub pose: Option<Isometry3<f64>>,
    /// The decoded frame, or why it could not be.
    pub decoded: std::result::Result<GrayImage, String>,
    /// Reading and decoding it.
    pub decode: Duration,
}

/// Where the frames come from.
pub enum Frames {
    /// Image files, in order.
    Files(Vec<FrameFile>),
    /// A video file.
    Video(VideoReader),
}

impl Frames {
    /// A dataset's images, in labels.json order, named by their `file`
    /// (so that scorers can match the results), with their labelled poses.
    pub fn from_dataset(dataset: &Dataset) -> Self {
        Frames::Files(
            dataset
                .images
                .iter()
                .map(|l| FrameFile {
                    path: dataset.image_path(l),
                    name: l.file.clone(),
                    annotated: Path::new(&l.file).with_extension("png"),
                    pose: l.object_to_camera,
                })
                .collect(),
        )
    }

    /// Image files found by [`itertag_core::inputs::expand`], in order,
    /// named by their paths.
    pub fn from_inputs(files: Vec<Input>) -> Self {
        Frames::Files(
            files
                .into_iter()
                .map(|f| FrameFile {
                    name: f.path.display().to_string(),
                    annotated: f.relative.with_extension("png"),
                    path: f.path,
                    pose: None,
                })
                .collect(),
        )
    }

    /// Frame `index` (the next one), read and decoded; `None` after the
    /// last.
    pub fn next(&mut self, index: u64) -> Option<Frame> {
        let t0 = std::time::Instant::now();
        match self {
            Frames::Files(files) => {
                let file = files.get(usize::try_from(index).ok()?)?;
                let decoded = read_image(&file.path).map_err(|e| e.to_string());
                Some(Frame {
                    name: file.name.clone(),
                    annotated: file.annotated.clone(),
                    pose: file.pose,
                    decoded,
                    decode: t0.elapsed(),
                })
            }
            Frames::Video(video) => {
                let decoded = video.next_frame()?.map_err(|e| e.to_string());
                Some(Frame {
                    name: format!("{}#{index}", video.path().display()),
                    annotated: PathBuf::from(format!("frame_{index:06}.png")),
                    pose: None,
                    decoded,
                    decode: t0.elapsed(),
                })
            }
        }
    }

    /// How many frames there are, when known (a video may not say).
    pub fn count(&self) -> Option<usize> {
        match self {
            Frames::Files(f) => Some(f.len()),
            Frames::Video(v) => v.frame_count(),
        }
    }
}
