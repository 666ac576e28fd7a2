//! Writing a whole dataset folder, in parallel, atomically.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use itertag_core::dataset::{LABELS_FILE, labels_json};
use itertag_core::io::write_json_atomic;
use itertag_core::outputs::FolderKind;
use itertag_core::{Constellation, GrayImage, ImageLabel, MarkerLabel, Split};

use crate::error::{Result, SynthError};
use crate::impostor::{self, Impostor};
use crate::{RenderedImage, Renderer, SceneOptions, Sequence};

/// Name of the config copy inside a rendered dataset.
pub const CONSTELLATION_COPY: &str = "constellation.json";

/// What to render.
#[derive(Debug, Clone)]
pub struct DatasetRequest {
    /// The config file (copied byte for byte into the dataset).
    pub config_path: PathBuf,
    /// The dataset folder to create.
    pub out: PathBuf,
    /// Total number of images.
    pub images: usize,
    /// How many of them (the first ones) form the `train` split.
    pub train: usize,
    /// Seed of everything random.
    pub seed: u64,
    /// Scene options (occlusion).
    pub scene: SceneOptions,
    /// Renders per pose (fresh noise and defocus each); >= 1.
    pub repeats: usize,
    /// Worker threads; 0 means all cores.
    pub threads: usize,
    /// Replace an earlier dataset (a folder with labels.json) at `out`; a
    /// folder of other files is never replaced.
    pub force: bool,
    /// Render impostor scenes of this kind instead of the part (see
    /// [`Impostor`]); `None`, the part itself.
    pub impostor: Option<Impostor>,
}

/// Most spots an impostor field may have.
pub const MAX_SPOTS: usize = 2000;

/// How the images of a dataset relate to each other.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    /// Independent scenes, one per pose group.
    PoseGroups,
    /// Consecutive frames of one sequence.
    Sequence,
}

impl DatasetRequest {
    fn validate(&self, layout: Layout) -> Result<()> {
        let bad = |option, expected: String| Err(SynthError::Option { option, expected });
        if layout == Layout::Sequence && self.repeats != 1 {
            return bad(
                "--repeats",
                format!(
                    "1 with --trajectory (every frame of a sequence has its own pose), got {}",
                    self.repeats
                ),
            );
        }
        if self.images == 0 {
            return bad("--images", "at least 1 image".into());
        }
        if self.repeats == 0 {
            return bad("--repeats", "at least 1".into());
        }
        if self.train > self.images {
            return bad(
                "--train",
                format!("at most --images ({}), got {}", self.images, self.train),
            );
        }
        if self.images % self.repeats != 0 || self.train % self.repeats != 0 {
            return bad(
                "--repeats",
                format!(
                    "a divisor of --images ({}) and --train ({}), so that no pose is split, got {}",
                    self.images, self.train, self.repeats
                ),
            );
        }
        if let Some(kind) = self.impostor {
            if layout == Layout::Sequence {
                return bad(
                    "--impostor",
                    "no --trajectory (impostor scenes are independent images)".into(),
                );
            }
            if self.scene.no_marks {
                return bad(
                    "--impostor",
                    "no --no-marks (an impostor scene is made of marks)".into(),
                );
            }
            if let Impostor::Spots { count } = kind
                && !(1..=MAX_SPOTS).contains(&count)
            {
                return bad("--spots", format!("1 to {MAX_SPOTS} spots, got {count}"));
            }
        }
        let p = self.scene.occlusion_probability;
        if !(0.0..=1.0).contains(&p) {
            return bad("--occlusion", format!("a probability in [0, 1], got {p}"));
        }
        Ok(())
    }
}

fn write_err(path: &Path) -> impl FnOnce(std::io::Error) -> SynthError + '_ {
    move |source| SynthError::Write {
        path: path.to_path_buf(),
        source,
    }
}

/// File name of image `index` (0-based).
fn image_file(index: usize) -> String {
    format!("images/{:06}.png", index + 1)
}

/// Renders the dataset into a temporary sibling folder and renames it to
/// `out` only when complete, so an interrupted run never leaves a folder
/// that looks like a dataset. `progress` is called once per finished image.
pub fn write_dataset(request: &DatasetRequest, progress: &(dyn Fn() + Sync)) -> Result<()> {
    write(request, Layout::PoseGroups, &unchanged, progress)
}

/// A change made to every rendered image before it is encoded (a camera
/// chain, say): called with the image's 0-based index and its pixels,
/// returns the pixels to write (of the same size) or why not. It must be a
/// function of its arguments for the dataset to stay reproducible.
pub type Finish<'a> =
    &'a (dyn Fn(usize, GrayImage) -> std::result::Result<GrayImage, String> + Sync);

/// The [`Finish`] that changes nothing.
fn unchanged(_: usize, image: GrayImage) -> std::result::Result<GrayImage, String> {
    Ok(image)
}

/// Like [`write_dataset`] (or [`write_sequence`] when `sequence`), with
/// `finish` applied to every image before it is written; the labels are
/// those of the rendered images.
pub fn write_dataset_finished(
    request: &DatasetRequest,
    sequence: bool,
    finish: Finish<'_>,
    progress: &(dyn Fn() + Sync),
) -> Result<()> {
    let layout = if sequence {
        Layout::Sequence
    } else {
        Layout::PoseGroups
    };
    write(request, layout, finish, progress)
}

/// Like [`write_dataset`], but the images are the consecutive frames of one
/// [`Sequence`] (`images/000001.png` is the first): one scene, the part
/// moving smoothly. Each frame is its own `pose_group` (its 0-based index);
/// the first `train` frames form the `train` split. `repeats` must be 1.
pub fn write_sequence(request: &DatasetRequest, progress: &(dyn Fn() + Sync)) -> Result<()> {
    write(request, Layout::Sequence, &unchanged, progress)
}

fn write(
    request: &DatasetRequest,
    layout: Layout,
    finish: Finish<'_>,
    progress: &(dyn Fn() + Sync),
) -> Result<()> {
    request.validate(layout)?;
    let constellation = Constellation::load(&request.config_path)?;
    crate::check_renderable(&constellation, &request.config_path)?;
    let config_bytes = std::fs::read(&request.config_path).map_err(|source| {
        SynthError::Core(itertag_core::CoreError::Io {
            path: request.config_path.clone(),
            action: "cannot read",
            source,
        })
    })?;
    let out = &request.out;
    let mut plan = itertag_core::outputs::Plan::new();
    plan.input(&request.config_path)
        .folder(out, "--out", FolderKind::Dataset, request.force);
    plan.check()?;
    let partial = itertag_core::io::temporary_sibling(out);
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(write_err(&partial))?;
    }
    let result = render_into(
        request,
        layout,
        &constellation,
        &config_bytes,
        &partial,
        finish,
        progress,
    )
    .and_then(|()| {
        itertag_core::outputs::publish_folder(&partial, out, FolderKind::Dataset, request.force)
            .map_err(SynthError::from)
    });
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&partial);
    }
    result
}

fn render_into(
    request: &DatasetRequest,
    layout: Layout,
    constellation: &Constellation,
    config_bytes: &[u8],
    dir: &Path,
    finish: Finish<'_>,
    progress: &(dyn Fn() + Sync),
) -> Result<()> {
    let images_dir = dir.join("images");
    std::fs::create_dir_all(&images_dir).map_err(write_err(&images_dir))?;
    let config_copy = dir.join(CONSTELLATION_COPY);
    itertag_core::io::write_atomic(&config_copy, config_bytes)?;

    let renderer = Renderer::new(constellation, request.seed);
    let sequence =
        (layout == Layout::Sequence).then(|| renderer.sequence(request.images, &request.scene));
    let labels: Mutex<Vec<Option<ImageLabel>>> = Mutex::new(vec![None; request.images]);
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let first_error: Mutex<Option<SynthError>> = Mutex::new(None);
    let threads = if request.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        request.threads
    };
    std::thread::scope(|s| {
        for _ in 0..threads.min(request.images) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= request.images || failed.load(Ordering::Relaxed) {
                        break;
                    }
                    match render_one(&renderer, sequence.as_ref(), request, dir, finish, i) {
                        Ok(label) => {
                            if let Ok(mut l) = labels.lock() {
                                l[i] = Some(label);
                            }
                            progress();
                        }
                        Err(e) => {
                            failed.store(true, Ordering::Relaxed);
                            if let Ok(mut slot) = first_error.lock() {
                                slot.get_or_insert(e);
                            }
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().ok().flatten() {
        return Err(e);
    }
    let labels: Vec<ImageLabel> = labels
        .into_inner()
        .unwrap_or_default()
        .into_iter()
        .flatten()
        .collect();
    debug_assert_eq!(labels.len(), request.images);
    // The seed travels with the data (an optional field of the contract),
    // so that every report can say what it was measured on.
    let mut document = labels_json(CONSTELLATION_COPY, &labels);
    document["seed"] = serde_json::json!(request.seed);
    write_json_atomic(&dir.join(LABELS_FILE), &document)?;
    Ok(())
}

/// Renders pose group `group` of an impostor set: the scene's own marks
/// through the part's camera, labelled for the part (see [`Impostor`]).
fn render_impostor(
    renderer: &Renderer,
    request: &DatasetRequest,
    kind: Impostor,
    group: u64,
    index: u64,
) -> RenderedImage {
    let part = renderer.constellation();
    let layout = impostor::layout(part, kind, request.seed, group);
    let seed = itertag_core::Rng::for_stream(request.seed ^ SCENE_SEED_SALT, group).next_u64();
    let scene = renderer.sibling(&layout.scene, seed);
    let mut image = scene.render(group, index, &request.scene);
    if kind.shows_part() {
        // A moved mark is not where the part's mark is: hidden, at the
        // projection of its true position.
        for (label, (m, &moved)) in image
            .markers
            .iter_mut()
            .zip(part.markers.iter().zip(&layout.moved))
        {
            if moved {
                let p_cam = image.object_to_camera * m.position_mm;
                label.centre_px = part.camera.project(&p_cam);
                label.visible = false;
                label.difficult = false;
            }
        }
    } else {
        image.markers = part
            .markers
            .iter()
            .map(|m| MarkerLabel::unseen(m.id))
            .collect();
    }
    image
}

/// Salt of an impostor scene's own renderer seed (its body and scene).
const SCENE_SEED_SALT: u64 = 0x5ce7_e5ee_d5ce_7e5e;

fn render_one(
    renderer: &Renderer,
    sequence: Option<&Sequence>,
    request: &DatasetRequest,
    dir: &Path,
    finish: Finish<'_>,
    index: usize,
) -> Result<ImageLabel> {
    let group = index / request.repeats;
    let (mut image, pose_group) = match sequence {
        Some(sequence) => (
            renderer
                .render_frame(sequence, index)
                .ok_or_else(|| SynthError::Option {
                    option: "--images",
                    expected: format!("at most the sequence's {} frames", sequence.len()),
                })?,
            Some(index as i64),
        ),
        None => match request.impostor {
            Some(kind) => (
                render_impostor(renderer, request, kind, group as u64, index as u64),
                (request.repeats > 1).then_some(group as i64),
            ),
            None => (
                renderer.render(group as u64, index as u64, &request.scene),
                (request.repeats > 1).then_some(group as i64),
            ),
        },
    };
    let shows_part = request.impostor.is_none_or(Impostor::shows_part);
    let file = image_file(index);
    let path = dir.join(&file);
    let (width, height) = (image.width, image.height);
    let rendered =
        GrayImage::new(width, height, std::mem::take(&mut image.pixels)).ok_or_else(|| {
            SynthError::Finish {
                path: path.clone(),
                message: "the renderer gave a wrong number of pixels".into(),
            }
        })?;
    let finished = finish(index, rendered).map_err(|message| SynthError::Finish {
        path: path.clone(),
        message,
    })?;
    if (finished.width(), finished.height()) != (width, height) {
        return Err(SynthError::Finish {
            path,
            message: format!(
                "expected the rendered size {width}x{height}, got {}x{}",
                finished.width(),
                finished.height()
            ),
        });
    }
    image.pixels = finished.pixels().to_vec();
    let png = Renderer::encode_png(&image).map_err(|source| SynthError::Encode {
        path: path.clone(),
        source,
    })?;
    std::fs::write(&path, png).map_err(write_err(&path))?;
    Ok(ImageLabel {
        file,
        split: if index < request.train {
            Split::Train
        } else {
            Split::Test
        },
        object_to_camera: shows_part.then_some(image.object_to_camera),
        pose_group,
        markers: image.markers,
        labelled: true,
    })
}
