//! `itertag-synth`: renders realistic synthetic datasets (`itertag-dataset/1`)
//! of a constellation, with exact labels.
//!
//! Input: a validated [`Constellation`] and a seed. Output: 8-bit greyscale
//! images at the camera's size and, for each, the ground-truth pose and one
//! [`MarkerLabel`] per constellation marker.
//!
//! What is rendered, so that the data are as hard as real ones:
//! - the marks as true 3D discs: each pixel is super-sampled and every
//!   sample's ray (through the distortion model) is intersected with the
//!   mark's plane, so ellipses, foreshortening and distortion are exact;
//!   marks facing away are not drawn;
//! - a target body built around the marks (see `body`): planar faces with
//!   brushed-metal texture, scratches, drilled holes, stains and specular
//!   glints of about a mark's size, all moving with the pose; self-occlusion
//!   between faces by ray casting;
//! - a cluttered background (panels, pipes, round bolts and lamp glints);
//! - optional occluders (tools, arm segments) in front of everything;
//! - `bright` scenes underexposed with partly saturated, haloed marks;
//!   `dark` scenes mid-grey with soft, low-contrast engravings;
//! - defocus blur, vignetting, Poisson-Gaussian sensor noise, gamma and
//!   8-bit quantisation.
//!
//! Labels: `x`, `y` are the projection of each mark's centre through the
//! camera ([`itertag_core::Camera::project`], equal to `cv::projectPoints`);
//! a mark is `visible` when it faces the camera, its centre is in the frame
//! and unobstructed, and more than half of its disc is seen.
//!
//! Sequences ([`Renderer::sequence`]): the frames of a video of one scene
//! in which the part moves smoothly through the working range, for testing
//! trackers; see [`Sequence`] for what moves and what stays.
//!
//! Determinism: every image is a pure function of (config, seed, index), so
//! the bytes do not depend on the number of threads.
//!
//! Not done here: candidate detection or any image analysis.

mod body;
mod error;
mod image;
mod impostor;
mod noise;
mod png;
mod render;
mod scene;
mod trajectory;
mod writer;

pub use error::{Result, SynthError};
pub use impostor::{Impostor, NEAR_MISS_MOVE_DIAMETERS};
pub use trajectory::{
    CRUISE_SPEED_PX, DEFOCUS_KNOT_FRAMES, FAST_SHARE, FAST_SPEED_PX, MAX_MARK_MOTION_PX_PER_FRAME,
    SPEED_KNOT_FRAMES,
};
pub use writer::{DatasetRequest, Finish, write_dataset, write_dataset_finished, write_sequence};

use itertag_core::{Constellation, MarkerLabel, Rng};
use std::sync::Arc;

use nalgebra::Isometry3;

use crate::body::Body;
use crate::render::RayMap;
use crate::scene::Scene;
use crate::trajectory::Frames;

/// Most pixels of an image the renderer draws (4096 x 4096): a render
/// holds about 30 bytes per pixel (rays, radiance, depth, blur, output), so
/// a camera of the contract's largest size (32768 a side) would need 30 GB
/// per image. See [`check_renderable`].
pub const MAX_RENDER_PIXELS: u64 = 1 << 24;

/// Checks that the renderer can draw images of the config's camera (at
/// most [`MAX_RENDER_PIXELS`]); `path` names the config in the error.
/// [`write_dataset`] and [`write_sequence`] check it before any work;
/// [`Renderer::new`] assumes it.
pub fn check_renderable(constellation: &Constellation, path: &std::path::Path) -> Result<()> {
    let cam = &constellation.camera;
    if u64::from(cam.width) * u64::from(cam.height) > MAX_RENDER_PIXELS {
        return Err(SynthError::ImageTooLarge {
            path: path.to_path_buf(),
            width: cam.width,
            height: cam.height,
            max_pixels: MAX_RENDER_PIXELS,
        });
    }
    Ok(())
}

/// Salt separating the body's random stream from the scenes'.
const BODY_SALT: u64 = 0x0b0d_7b0d_7b0d_7b0d;
/// Salt separating per-image noise from per-pose-group scenes.
const NOISE_SALT: u64 = 0x4e01_5e4e_015e_4e01;

/// Options of a scene that are not in the config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneOptions {
    /// Probability that an image has 1-2 occluders, in `[0, 1]`.
    pub occlusion_probability: f64,
    /// Render the scene without the marks (the part, its holes, glints
    /// and stains, the clutter all stay): target-free images on which any
    /// identification is a false one. Every mark is labelled not visible.
    pub no_marks: bool,
}

impl Default for SceneOptions {
    fn default() -> Self {
        SceneOptions {
            occlusion_probability: 0.0,
            no_marks: false,
        }
    }
}

/// One rendered image and its labels.
#[derive(Debug, Clone)]
pub struct RenderedImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major 8-bit greyscale pixels.
    pub pixels: Vec<u8>,
    /// The ground-truth pose.
    pub object_to_camera: Isometry3<f64>,
    /// One label per constellation marker, in config order.
    pub markers: Vec<MarkerLabel>,
    /// Row-major, `true` where a pixel's ray hits the part's body (before
    /// blur; occluders in front are ignored): tells part from background.
    pub part_mask: Vec<bool>,
}

/// A video sequence of one scene: the frames a camera sees while the part
/// (or the camera) moves smoothly through the working range.
///
/// What stays for the whole sequence: the part (body, holes, texture, stains,
/// glints), the lighting, the background and its clutter. What changes per
/// frame: the pose (keyframes drawn from the working range, joined by a
/// B-spline that stays inside it; no mark centre moves more than
/// [`MAX_MARK_MOTION_PX_PER_FRAME`] between frames, 4-5 px on average,
/// with fast stretches of [`FAST_SPEED_PX`]); the defocus (a slow drift in
/// the single-image range, small jitter per frame); the sensor noise (fresh
/// each frame); occluders (an arm that slides in from a border, follows the
/// part, and slides out, in about the asked share of the frames).
/// The first `k` frames of a sequence do not depend on its length.
#[derive(Debug, Clone)]
pub struct Sequence {
    scene: Scene,
    frames: Frames,
    no_marks: bool,
}

impl Sequence {
    /// The number of frames.
    pub fn len(&self) -> usize {
        self.frames.poses.len()
    }

    /// Whether the sequence has no frames.
    pub fn is_empty(&self) -> bool {
        self.frames.poses.is_empty()
    }

    /// The ground-truth pose of frame `index` (0-based), if there is one.
    pub fn object_to_camera(&self, index: usize) -> Option<Isometry3<f64>> {
        self.frames.poses.get(index).copied()
    }
}

/// A renderer for one constellation and seed: the body and the camera's ray
/// map are built once, then any image can be rendered independently.
pub struct Renderer {
    constellation: Constellation,
    body: Body,
    rays: Arc<RayMap>,
    seed: u64,
}

impl Renderer {
    /// Builds the renderer (the target body is a function of the seed).
    /// The camera must pass [`check_renderable`] (a larger one may not fit
    /// in memory).
    pub fn new(constellation: &Constellation, seed: u64) -> Self {
        let mut rng = Rng::new(seed ^ BODY_SALT);
        Renderer {
            body: Body::build(constellation, &mut rng),
            rays: Arc::new(RayMap::new(constellation)),
            constellation: constellation.clone(),
            seed,
        }
    }

    /// A renderer of another constellation seen through the same camera
    /// (an impostor scene's marks), sharing this one's ray map; its body
    /// is built around its own marks from `seed`.
    pub(crate) fn sibling(&self, constellation: &Constellation, seed: u64) -> Self {
        debug_assert_eq!(constellation.camera, self.constellation.camera);
        let mut rng = Rng::new(seed ^ BODY_SALT);
        Renderer {
            body: Body::build(constellation, &mut rng),
            rays: Arc::clone(&self.rays),
            constellation: constellation.clone(),
            seed,
        }
    }

    /// The constellation being rendered.
    pub fn constellation(&self) -> &Constellation {
        &self.constellation
    }

    /// The pose of pose group `group`, drawn from the working range.
    pub fn group_pose(&self, group: u64) -> Isometry3<f64> {
        let mut rng = Rng::for_stream(self.seed, group);
        self.constellation
            .working_range
            .sample_object_to_camera(&mut rng)
    }

    /// Renders image `index` of pose group `group`: the scene comes from the
    /// group (pose, lighting, clutter, occluders), defocus and noise from the image.
    pub fn render(&self, group: u64, index: u64, options: &SceneOptions) -> RenderedImage {
        let pose = self.group_pose(group);
        self.render_at(pose, group, index, options)
    }

    /// Like [`Renderer::render`] but at a given pose (for tests and tools).
    pub fn render_at(
        &self,
        object_to_camera: Isometry3<f64>,
        group: u64,
        index: u64,
        options: &SceneOptions,
    ) -> RenderedImage {
        let mut scene_rng = Rng::for_stream(self.seed, group);
        // Skip the pose draws so the scene stream is the same either way.
        let _ = self
            .constellation
            .working_range
            .sample_object_to_camera(&mut scene_rng);
        let scene = Scene::draw(
            &self.constellation,
            &self.body,
            object_to_camera,
            options.occlusion_probability,
            &mut scene_rng,
        );
        self.render_scene(&scene, options.no_marks, None, index)
    }

    /// Draws a sequence of `frames` frames (see [`Sequence`]): the scene and
    /// the motion, from the renderer's seed. Cheap next to rendering.
    pub fn sequence(&self, frames: usize, options: &SceneOptions) -> Sequence {
        let motion = Frames::draw(
            &self.constellation,
            self.seed,
            frames,
            options.occlusion_probability,
        );
        let first = motion
            .poses
            .first()
            .copied()
            .unwrap_or_else(|| self.group_pose(0));
        let mut scene_rng = Rng::for_stream(self.seed, 0);
        let _ = self
            .constellation
            .working_range
            .sample_object_to_camera(&mut scene_rng);
        // Occluders come from the sequence's own episodes, not the scene's.
        let scene = Scene::draw(&self.constellation, &self.body, first, 0.0, &mut scene_rng);
        Sequence {
            scene,
            frames: motion,
            no_marks: options.no_marks,
        }
    }

    /// Renders frame `index` (0-based) of a sequence drawn by this renderer;
    /// `None` past its end. Each frame is rendered independently.
    pub fn render_frame(&self, sequence: &Sequence, index: usize) -> Option<RenderedImage> {
        let mut scene = sequence.scene.clone();
        scene.object_to_camera = sequence.object_to_camera(index)?;
        scene.occluders = sequence.frames.occluders[index].clone();
        let defocus = sequence.frames.defocus_sigma_px[index];
        Some(self.render_scene(&scene, sequence.no_marks, Some(defocus), index as u64))
    }

    fn render_scene(
        &self,
        scene: &Scene,
        no_marks: bool,
        defocus_sigma_px: Option<f32>,
        index: u64,
    ) -> RenderedImage {
        let mut noise_rng = Rng::for_stream(self.seed ^ NOISE_SALT, index);
        let rendered = render::render(
            &self.constellation,
            &self.body,
            &self.rays,
            scene,
            no_marks,
            defocus_sigma_px,
            &mut noise_rng,
        );
        RenderedImage {
            width: self.constellation.camera.width as usize,
            height: self.constellation.camera.height as usize,
            pixels: rendered.pixels,
            object_to_camera: scene.object_to_camera,
            markers: rendered.labels,
            part_mask: rendered.part_mask,
        }
    }

    /// Encodes a rendered image as PNG bytes (OpenCV).
    pub fn encode_png(image: &RenderedImage) -> opencv::Result<Vec<u8>> {
        png::encode_png(&image.pixels, image.width, image.height)
    }
}
