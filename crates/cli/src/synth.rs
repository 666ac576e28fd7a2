//! `itertag synth`: render a synthetic dataset.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use itertag_chain::Chain;
use itertag_synth::{
    DatasetRequest, Impostor, SceneOptions, write_dataset, write_dataset_finished, write_sequence,
};

/// Render a labelled synthetic dataset (itertag-dataset/1) of a constellation.
///
/// Poses are drawn uniformly from the config's working range. The output
/// folder holds a copy of the config (constellation.json), 8-bit greyscale
/// PNGs at the camera's size (images/NNNNNN.png) and labels.json with the
/// ground-truth pose and every marker's projected centre and visibility.
/// The same arguments and seed always give byte-identical files, whatever
/// the number of threads. The folder appears only when complete.
///
/// With --trajectory the images are instead the consecutive frames of one
/// video sequence (see --trajectory).
#[derive(Args)]
#[command(
    after_help = "Example:\n  itertag synth --config configs/knuckle.json --out datasets/knuckle --images 400\n  itertag synth --config configs/knuckle.json --out datasets/knuckle_occluded \\\n      --images 400 --seed 101 --occlusion 0.3\n  itertag synth --config configs/knuckle.json --out datasets/knuckle_video \\\n      --images 300 --train 0 --trajectory\n  itertag synth --config configs/knuckle.json --out datasets/knuckle_decoys \\\n      --images 1000 --train 0 --impostor decoys\n\nThe dataset is what `itertag train --dataset` and `itertag evaluate --dataset` take."
)]
pub(crate) struct SynthArgs {
    /// Constellation config (itertag-constellation/1) to render.
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Dataset folder to create: new or empty; an earlier dataset (a folder
    /// with labels.json) is replaced only with --force, a folder of other
    /// files never.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Total number of images to render.
    #[arg(long, default_value_t = 400, value_name = "N")]
    images: usize,
    /// How many of the images (the first ones) go to the "train" split; the rest are "test".
    /// Default: a fifth of --images, but at least 20 (at most half) in a set of 20 images or
    /// more, rounded down to a multiple of --repeats (80 of 400, 20 of 40, 10 of 20, 2 of 10).
    #[arg(long, value_name = "N")]
    train: Option<usize>,
    /// Seed of every random choice (poses, part, scenes, noise).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Probability per pose that 1-2 occluders (a tool, an arm) hide part of the scene.
    /// A mark whose centre or more than half of its disc is covered is labelled not visible.
    /// With --trajectory: the expected share of frames in which an arm is in view (it slides
    /// in from a border, follows the part for a while and slides out).
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    occlusion: f64,
    /// Render each pose R times with fresh defocus and sensor noise; the R images share a
    /// pose_group (for the precision columns of the pose tables). Must divide --images and --train.
    #[arg(long, default_value_t = 1, value_name = "R")]
    repeats: usize,
    /// Leave the marks out (part, holes, glints, stains and clutter stay): target-free
    /// images, every mark labelled not visible, for counting false identifications.
    #[arg(long)]
    no_marks: bool,
    /// Render a video sequence: images/000001.png, 000002.png, ... are consecutive frames of
    /// one scene (the same part, lighting, background and clutter throughout) in which the
    /// part moves smoothly through the working range, as seen from a slowly moving
    /// manipulator or a hand-held camera. Keyframe poses drawn from the working range are
    /// joined by a spline that stays inside it; no mark centre moves more than 16 px between
    /// frames, about 4-5 px on average, with occasional fast stretches of 10-16 px. Defocus
    /// drifts slowly, sensor noise is fresh every frame. Each frame has its own pose_group;
    /// the first --train frames are the "train" split (pass --train 0 for a pure test
    /// sequence). Refused with --repeats above 1.
    #[arg(long)]
    trajectory: bool,
    /// Render impostor scenes, null data where a lie could come from, instead of the part:
    /// "decoys" (a random layout of marks of the part's size and appearance, the part's
    /// count -1 to +2 of them, on a plane or on the part's faces, posed through the working
    /// range; no part), "near-misses" (the part with 1 or 2 marks moved by 1-3 diameters
    /// within their face; the moved marks are labelled not visible at their true place, so
    /// reporting one under its id is wrong) or "spots" (a field of --spots mark-sized spots
    /// over twice the part's extent; no part). Decoys and spots carry no pose and every
    /// marker is labelled not visible: any identification there is a false one.
    #[arg(long, value_name = "KIND", value_parser = ["decoys", "near-misses", "spots"])]
    impostor: Option<String>,
    /// Spots per image with --impostor spots.
    #[arg(long, default_value_t = 40, value_name = "N")]
    spots: usize,
    /// Degrade every rendered image by this camera chain (after the renderer's own defocus
    /// and noise), e.g. gain=0.6,noise=3,interlace=1,jpeg=40; each image gets its own noise
    /// and speckles from --seed. Keys: see `itertag degrade --help` or docs/camera-chain.md.
    /// Without it the images are the renderer's.
    #[arg(long, value_name = "SPEC", value_parser = crate::degrade::parse_chain)]
    chain: Option<Chain>,
    /// Worker threads (0 = all cores). The output does not depend on it.
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Replace an earlier dataset at --out (only once the new one is
    /// complete).
    #[arg(long)]
    force: bool,
}

/// Train images below which a rendered dataset trains a weak filter (a
/// filter trained on 2 images found 52% of the frames of an occluded set
/// where one trained on 12 found 90%, in a new user's trial).
pub(crate) const MIN_TRAIN_ADVISED: usize = 10;

/// Train images the default split gives a set of 40 images or more: a
/// fifth of a small set trains a weak model (a new user's 40-image set:
/// 36 of 40 frames identified with 8 train images, 40 of 40 with 20).
const DEFAULT_MIN_TRAIN: usize = 20;

/// The default size of the train split: a fifth of the images, but at
/// least [`DEFAULT_MIN_TRAIN`] (at most half) when half the images reach
/// [`MIN_TRAIN_ADVISED`]; whole pose groups only. A set too small for
/// that keeps a fifth, and synth's few-train-images warning says why.
fn default_train(images: usize, repeats: usize) -> usize {
    let repeats = repeats.max(1);
    let half = images / 2;
    let train = if half >= MIN_TRAIN_ADVISED {
        (images / 5).max(DEFAULT_MIN_TRAIN.min(half))
    } else {
        images / 5
    };
    train / repeats * repeats
}

pub(crate) fn run(args: &SynthArgs) -> Result<()> {
    let mut plan = crate::output::Plan::new();
    plan.input(&args.config).folder(
        &args.out,
        "--out",
        crate::output::FolderKind::Dataset,
        args.force,
    );
    crate::output::check(&plan)?;
    let request = DatasetRequest {
        config_path: args.config.clone(),
        out: args.out.clone(),
        images: args.images,
        train: args
            .train
            .unwrap_or_else(|| default_train(args.images, args.repeats)),
        seed: args.seed,
        scene: SceneOptions {
            occlusion_probability: args.occlusion,
            no_marks: args.no_marks,
        },
        repeats: args.repeats,
        threads: args.threads,
        force: args.force,
        impostor: match args.impostor.as_deref() {
            Some("decoys") => Some(Impostor::Decoys),
            Some("near-misses") => Some(Impostor::NearMisses),
            Some(_) => Some(Impostor::Spots { count: args.spots }),
            None => None,
        },
    };
    let bar = ProgressBar::new(args.images as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} images, {per_sec}, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message(format!("rendering {}", args.out.display()));
    let started = std::time::Instant::now();
    let result = match &args.chain {
        Some(chain) => {
            let finish = |index: usize, image: itertag_core::GrayImage| {
                chain
                    .apply(&image, itertag_chain::Chain::image_seed(args.seed, index))
                    .map_err(|e| format!("--chain: {e}"))
            };
            write_dataset_finished(&request, args.trajectory, &finish, &|| bar.inc(1))
        }
        None if args.trajectory => write_sequence(&request, &|| bar.inc(1)),
        None => write_dataset(&request, &|| bar.inc(1)),
    };
    bar.finish_and_clear();
    result?;
    eprintln!(
        "wrote {} {} ({} train, {} test) to {} in {:.1} s",
        args.images,
        if args.trajectory {
            "frames of one sequence"
        } else {
            "images"
        },
        request.train,
        args.images - request.train,
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    if request.train < MIN_TRAIN_ADVISED && !args.no_marks && args.train != Some(0) {
        eprintln!(
            "warning: {} train images: `itertag train` needs at least 1 and does well with {MIN_TRAIN_ADVISED} or more; pass --train N (or more --images)",
            request.train
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::default_train;

    #[test]
    fn the_trajectory_help_states_the_renderers_motion_bound() {
        // `--trajectory`'s help says "no mark centre moves more than 16 px".
        assert_eq!(itertag_synth::MAX_MARK_MOTION_PX_PER_FRAME, 16.0);
        assert_eq!(itertag_synth::FAST_SPEED_PX, [10.0, 16.0]);
    }

    #[test]
    fn the_default_train_split_fits_any_image_count() {
        assert_eq!(default_train(400, 1), 80);
        assert_eq!(default_train(400, 5), 80);
        assert_eq!(default_train(100, 1), 20);
        assert_eq!(default_train(40, 1), 20);
        assert_eq!(default_train(41, 1), 20);
        assert_eq!(default_train(30, 1), 15);
        assert_eq!(default_train(20, 1), 10);
        assert_eq!(default_train(19, 1), 3);
        assert_eq!(default_train(2, 1), 0);
        assert_eq!(default_train(30, 4), 12);
        assert_eq!(default_train(10, 0), 2);
    }

    #[test]
    fn the_default_train_split_of_40_images_gives_no_few_train_warning() {
        // The set a new user tried: the default must train on enough images.
        assert!(default_train(40, 1) >= super::MIN_TRAIN_ADVISED);
        assert!(default_train(40, 1) >= super::DEFAULT_MIN_TRAIN);
    }
}
