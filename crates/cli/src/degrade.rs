//! `itertag degrade`: a copy of a dataset or of images, as a real camera
//! chain would have delivered them (see [`itertag_chain`]).

use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use clap::Args;
use itertag_chain::{Chain, VideoCodec, VideoRecorder, encode_image};
use itertag_core::outputs::publish_folder;
use itertag_core::{Dataset, GrayImage};

use crate::output::{FolderKind, Plan};
use crate::usage_error;

/// Reads `--chain SPEC` (a usage error naming the key, exit code 2).
pub(crate) fn parse_chain(text: &str) -> std::result::Result<Chain, String> {
    Chain::parse(text).map_err(|e| e.to_string())
}

/// Reads `--video CODEC` (a usage error naming what is accepted).
fn parse_video(text: &str) -> std::result::Result<VideoCodec, String> {
    text.parse::<VideoCodec>().map_err(|e| match e {
        itertag_chain::ChainError::Spec { problem, .. } => problem,
        other => other.to_string(),
    })
}

/// The help's list of the spec keys, one a line.
pub(crate) fn chain_keys_help() -> String {
    let width = itertag_chain::spec::KEYS
        .iter()
        .map(|(k, _)| k.len())
        .max()
        .unwrap_or(0);
    itertag_chain::spec::KEYS
        .iter()
        .map(|(key, meaning)| format!("  {key:width$}  {meaning}\n"))
        .collect()
}

fn after_help() -> String {
    format!(
        "Example:\n  itertag degrade --dataset tests/fixtures/four_dots_video --out datasets/four_dots_degraded \\\n      \
         --chain defocus=1.5,gain=0.45,offset=5,noise=3,hot=2e-4,speckle=1e-4,interlace=1.5,jpeg=35\n  \
         itertag degrade tests/fixtures/four_dots_video/frames --out degraded_frames --chain noise=4,jpeg=30\n\n\
         The chain SPEC is key=value items separated by commas (no spaces), applied in\nthis order (optics, sensor, analogue link, recorder); a key left out has no\neffect:\n{}\nThe sensor clips to 0..255 after the speckles. With --dataset the copy has the\nsame labels.json and other files (video files left out: they hold the frames\nundegraded), and every image listed in labels.json is\ndegraded under its own name (PNG stays PNG; a JPEG is written again at quality\n95); an image that cannot be read fails the run (the copy would be\nincomplete). With image arguments each image is written to DIR under its name\nrelative to the argument; an image that cannot be read is reported and\nskipped. Image k (0-based, in labels.json or argument order) gets noise and\nspeckles of its own, from --seed and k. See docs/camera-chain.md.",
        chain_keys_help()
    )
}

/// Write a copy of a dataset (or of images) degraded by a camera chain.
///
/// The chain models a radiation-tolerant camera chain: defocus, gain and
/// offset, sensor noise, hot pixels and radiation speckles, interlace,
/// a low-resolution link and JPEG recording. The same input, chain and
/// seed always give the same bytes.
#[derive(Args)]
#[command(after_help = after_help())]
pub(crate) struct DegradeArgs {
    /// Dataset folder (itertag-dataset/1) to copy with its images degraded.
    #[arg(long, value_name = "DIR", conflicts_with = "images")]
    dataset: Option<PathBuf>,
    /// Image files or folders (searched with their sub-folders) to degrade
    /// instead of a dataset.
    #[arg(value_name = "IMAGES")]
    images: Vec<PathBuf>,
    /// Output folder: with --dataset a new dataset (new or empty; an
    /// earlier dataset is replaced only with --force, a folder of other
    /// files never); with images a folder the degraded images are written
    /// into.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// The camera chain, e.g. gain=0.45,noise=3,jpeg=35 (keys below).
    #[arg(long, value_name = "SPEC", value_parser = parse_chain)]
    chain: Chain,
    /// Seed of the random effects (noise, speckles); each image gets its
    /// own seed from it.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also record the degraded frames, in the order labels.json lists
    /// them, as one video in the copy: `video.avi` for `mjpg:Q` (Motion
    /// JPEG at quality Q, 1-100, OpenCV's own encoder, whose scale is
    /// milder than `jpeg=Q`'s) or `video.mp4` for `mp4v` (MPEG-4, FFmpeg's
    /// encoder, motion between frames). The copy's frames are then the
    /// video's, decoded again, so `itertag track` on the video and on the
    /// copy see the same pixels, and the copy scores what tracking the
    /// video gives. Only with --dataset, with frames of one size stored
    /// losslessly (.png, .tif). Video files already in the dataset (a
    /// copy recorded before) are left out of the copy, with or without
    /// --video: they hold the frames undegraded.
    #[arg(long, value_name = "CODEC", requires = "dataset", value_parser = parse_video)]
    video: Option<VideoCodec>,
    /// Replace an earlier dataset at --out (only once the new one is
    /// complete).
    #[arg(long)]
    force: bool,
}

/// The name of the video `--video` writes in the copy.
fn video_name(codec: VideoCodec) -> String {
    format!("video.{}", codec.extension())
}

pub(crate) fn run(args: &DegradeArgs) -> Result<()> {
    match &args.dataset {
        Some(dataset) => run_dataset(args, dataset),
        None if args.images.is_empty() => usage_error!(
            "nothing to degrade: give --dataset DIR or image files or folders (IMAGES)"
        ),
        None => run_images(args),
    }
}

/// The image's degraded copy, encoded in the format of its file name.
fn degrade_file(chain: &Chain, path: &Path, seed: u64) -> Result<Vec<u8>> {
    let image: GrayImage = itertag_candidates::read_image(path)?;
    let degraded = chain
        .apply(&image, seed)
        .with_context(|| format!("{}: degrading", path.display()))?;
    let extension = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    encode_image(&degraded, extension).with_context(|| format!("{}", path.display()))
}

/// `file` (a labels.json entry) as a path inside the dataset, or why not.
fn inside_dataset(file: &str) -> Option<PathBuf> {
    let path = Path::new(file);
    path.components()
        .all(|c| matches!(c, Component::Normal(_)))
        .then(|| path.to_path_buf())
}

/// File name extensions of videos (lower case). A video in a dataset holds
/// its frames undegraded, so the copy leaves it out: beside the degraded
/// frames it would be a record of other pixels (`--video` records the
/// copy's own).
const VIDEO_EXTENSIONS: [&str; 13] = [
    "avi", "mp4", "mkv", "mov", "m4v", "webm", "mpg", "mpeg", "wmv", "ts", "flv", "ogv", "3gp",
];

/// Whether `path` names a video file, by its extension.
fn is_video(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| VIDEO_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

/// Copies every file under `from` to `to` except `skip` (paths relative
/// to `from`), hidden names (leftovers, stamps) and videos
/// ([`VIDEO_EXTENSIONS`]), whose paths (relative to `from`) it adds to
/// `left_out`.
fn copy_tree(
    from: &Path,
    to: &Path,
    relative: &Path,
    skip: &BTreeMap<PathBuf, usize>,
    left_out: &mut Vec<PathBuf>,
) -> Result<()> {
    let dir = from.join(relative);
    let entries = std::fs::read_dir(&dir)
        .with_context(|| format!("{}: cannot list folder", dir.display()))?;
    std::fs::create_dir_all(to.join(relative))
        .with_context(|| format!("{}: cannot create folder", to.join(relative).display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("{}: cannot list folder", dir.display()))?;
        let name = entry.file_name();
        if name.to_string_lossy().starts_with('.') {
            continue;
        }
        let rel = relative.join(&name);
        let path = from.join(&rel);
        if path.is_dir() {
            copy_tree(from, to, &rel, skip, left_out)?;
        } else if skip.contains_key(&rel) {
            continue;
        } else if is_video(&rel) {
            left_out.push(rel);
        } else {
            std::fs::copy(&path, to.join(&rel)).with_context(|| {
                format!(
                    "{}: cannot copy to {}",
                    path.display(),
                    to.join(&rel).display()
                )
            })?;
        }
    }
    Ok(())
}

fn run_dataset(args: &DegradeArgs, dir: &Path) -> Result<()> {
    let dataset = Dataset::load(dir)?;
    let mut plan = Plan::new();
    plan.input(dir)
        .folder(&args.out, "--out", FolderKind::Dataset, args.force);
    crate::output::check(&plan)?;
    // Each file once, with the index of its first entry.
    let mut files: BTreeMap<PathBuf, usize> = BTreeMap::new();
    for (index, image) in dataset.images.iter().enumerate() {
        let Some(rel) = inside_dataset(&image.file) else {
            bail!(
                "{}: image {} (`{}`): expected a path inside the dataset folder (no `..`, not absolute) to copy it",
                dataset.labels_path().display(),
                index + 1,
                image.file
            );
        };
        files.entry(rel).or_insert(index);
    }
    if let Some(codec) = args.video {
        check_video_frames(&dataset, &files, codec)?;
    }
    let partial = itertag_core::io::temporary_sibling(&args.out);
    if partial.exists() {
        std::fs::remove_dir_all(&partial)
            .with_context(|| format!("{}: cannot remove", partial.display()))?;
    }
    let started = std::time::Instant::now();
    let result = build_dataset(args, &dataset, &files, &partial).and_then(|()| {
        publish_folder(&partial, &args.out, FolderKind::Dataset, args.force).map_err(Into::into)
    });
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&partial);
    }
    result?;
    eprintln!(
        "wrote {} degraded images (chain {}) of {} to {}{} in {:.1} s",
        files.len(),
        args.chain,
        dir.display(),
        args.out.display(),
        args.video.map_or(String::new(), |codec| format!(
            ", recorded as {} ({codec}; the frames are the video's)",
            args.out.join(video_name(codec)).display()
        )),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn build_dataset(
    args: &DegradeArgs,
    dataset: &Dataset,
    files: &BTreeMap<PathBuf, usize>,
    partial: &Path,
) -> Result<()> {
    let mut left_out = Vec::new();
    copy_tree(&dataset.root, partial, Path::new(""), files, &mut left_out)?;
    left_out.sort();
    for video in &left_out {
        eprintln!(
            "note: {}: left out, a video file (it would not show the degraded frames{})",
            dataset.root.join(video).display(),
            if args.video.is_some() {
                ""
            } else {
                "; --video CODEC records the copy's"
            }
        );
    }
    let jobs: Vec<(&PathBuf, usize)> = files.iter().map(|(p, &i)| (p, i)).collect();
    let bar = crate::progress::bar(jobs.len(), &format!("degrading {}", args.out.display()));
    let failed = AtomicBool::new(false);
    let results = crate::progress::parallel_map(&jobs, |&(rel, index)| -> Result<()> {
        if failed.load(Ordering::Relaxed) {
            return Ok(());
        }
        let source = dataset.root.join(rel);
        let result = degrade_file(&args.chain, &source, Chain::image_seed(args.seed, index))
            .and_then(|bytes| {
                let target = partial.join(rel);
                if let Some(parent) = target.parent() {
                    std::fs::create_dir_all(parent)
                        .with_context(|| format!("{}: cannot create folder", parent.display()))?;
                }
                std::fs::write(&target, bytes)
                    .with_context(|| format!("{}: cannot write", target.display()))
            });
        if result.is_err() {
            failed.store(true, Ordering::Relaxed);
        }
        bar.inc(1);
        result
    });
    bar.finish_and_clear();
    for result in results {
        result.context("the dataset copy would be incomplete: nothing written")?;
    }
    match args.video {
        // The video is made in the temporary folder, which is gone when
        // this fails: say which output it was for.
        Some(codec) => record_video(codec, files, partial).with_context(|| {
            format!(
                "--video {codec}: recording {} failed",
                args.out.join(video_name(codec)).display()
            )
        }),
        None => Ok(()),
    }
}

/// Why `--video` cannot record this dataset, before any work: a file
/// listed twice, a frame not stored losslessly, or a folder (or other
/// non-file) where the video would go (a file there, an earlier video, is
/// left out of the copy).
fn check_video_frames(
    dataset: &Dataset,
    files: &BTreeMap<PathBuf, usize>,
    codec: VideoCodec,
) -> Result<()> {
    let video = dataset.root.join(video_name(codec));
    if video.exists() && !video.is_file() {
        usage_error!(
            "--video: {}: expected a video file or nothing there, the name the video takes in the copy; it is not a file",
            video.display()
        );
    }
    if files.len() < dataset.images.len() {
        let mut seen: BTreeMap<&str, usize> = BTreeMap::new();
        for (index, image) in dataset.images.iter().enumerate() {
            if let Some(first) = seen.insert(&image.file, index) {
                usage_error!(
                    "--video: {}: images {} and {} are both `{}`; a video holds each frame once, so every entry must name its own file",
                    dataset.labels_path().display(),
                    first + 1,
                    index + 1,
                    image.file
                );
            }
        }
    }
    for (rel, &index) in files {
        let extension = rel
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        if !matches!(extension.as_str(), "png" | "tif" | "tiff") {
            usage_error!(
                "--video: {}: image {} (`{}`) is not stored losslessly; expected .png or .tif frames, so that the copy's frames hold exactly what the video holds",
                dataset.labels_path().display(),
                index + 1,
                rel.display()
            );
        }
    }
    Ok(())
}

/// Records the degraded frames under `partial` (in labels.json order) as
/// one video there, then replaces each frame with the video's, decoded
/// again.
fn record_video(codec: VideoCodec, files: &BTreeMap<PathBuf, usize>, partial: &Path) -> Result<()> {
    let mut order: Vec<(usize, &PathBuf)> = files.iter().map(|(p, &i)| (i, p)).collect();
    order.sort();
    let path = partial.join(video_name(codec));
    let bar = crate::progress::bar(2 * order.len(), &format!("recording {codec} video"));
    let mut recorder: Option<VideoRecorder> = None;
    for (_, rel) in &order {
        let frame = itertag_candidates::read_image(&partial.join(rel))?;
        let recorder = match recorder.as_mut() {
            Some(r) => r,
            None => recorder.insert(VideoRecorder::create(
                &path,
                codec,
                frame.width(),
                frame.height(),
            )?),
        };
        recorder
            .write(&frame)
            .with_context(|| format!("`{}`", rel.display()))?;
        bar.inc(1);
    }
    if let Some(recorder) = recorder {
        recorder.finish()?;
    }
    let mut reader = itertag_candidates::VideoReader::open(&path)?;
    for (index, rel) in &order {
        let frame = match reader.next_frame() {
            Some(frame) => frame?,
            None => bail!(
                "{}: the video just written ends before frame {} ({}): nothing written",
                path.display(),
                index + 1,
                rel.display()
            ),
        };
        let recorded = itertag_candidates::read_image(&partial.join(rel))?;
        if (frame.width(), frame.height()) != (recorded.width(), recorded.height()) {
            bail!(
                "image {} (`{}`): the video gives {}x{} frames for {}x{} (MPEG-4 needs an even width and height): nothing written",
                index + 1,
                rel.display(),
                frame.width(),
                frame.height(),
                recorded.width(),
                recorded.height()
            );
        }
        let extension = rel.extension().and_then(|e| e.to_str()).unwrap_or("");
        let bytes =
            encode_image(&frame, extension).with_context(|| format!("{}", rel.display()))?;
        std::fs::write(partial.join(rel), bytes)
            .with_context(|| format!("{}: cannot write", partial.join(rel).display()))?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(())
}

fn run_images(args: &DegradeArgs) -> Result<()> {
    crate::inputs::check_copies_folder(&args.out, &args.images, "--out", "degraded")?;
    let inputs =
        crate::inputs::expand_leaving_out(&args.images, Some(&args.out), "--out", "degraded")?;
    let mut targets: BTreeMap<PathBuf, &Path> = BTreeMap::new();
    for input in &inputs {
        let target = args.out.join(&input.relative);
        if let Some(first) = targets.insert(target.clone(), &input.path) {
            usage_error!(
                "--out: {} and {} would both be written to {}; degrade them in separate runs (each with its own --out folder)",
                first.display(),
                input.path.display(),
                target.display()
            );
        }
    }
    let files: Vec<PathBuf> = targets.keys().cloned().collect();
    let mut plan = Plan::new();
    plan.inputs(&args.images)
        .into_folder(&args.out, "--out", &files);
    crate::output::check(&plan)?;
    let started = std::time::Instant::now();
    let bar = crate::progress::bar(
        inputs.len(),
        &format!("degrading into {}", args.out.display()),
    );
    let indexed: Vec<(usize, &crate::inputs::Input)> = inputs.iter().enumerate().collect();
    let results = crate::progress::parallel_map(&indexed, |&(index, input)| {
        let target = args.out.join(&input.relative);
        let result = degrade_file(
            &args.chain,
            &input.path,
            Chain::image_seed(args.seed, index),
        )
        .and_then(|bytes| {
            if let Some(parent) = target.parent() {
                std::fs::create_dir_all(parent)
                    .with_context(|| format!("{}: cannot create folder", parent.display()))?;
            }
            itertag_core::io::write_atomic(&target, &bytes).map_err(anyhow::Error::from)
        });
        bar.inc(1);
        result
    });
    bar.finish_and_clear();
    let mut written = 0;
    let mut skipped = 0;
    for result in results {
        match result {
            Ok(()) => written += 1,
            Err(e) => {
                skipped += 1;
                eprintln!("warning: skipped: {}", crate::render_error(&e));
            }
        }
    }
    if written == 0 {
        bail!("no image could be degraded ({skipped} skipped)");
    }
    eprintln!(
        "wrote {written} degraded images (chain {}) to {} in {:.1} s{}",
        args.chain,
        args.out.display(),
        started.elapsed().as_secs_f64(),
        if skipped > 0 {
            format!("; {skipped} skipped")
        } else {
            String::new()
        }
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn videos_are_known_by_their_extension_in_any_case_and_folder() {
        assert!(is_video(Path::new("video.avi")));
        assert!(is_video(Path::new("sub/take 2/Recording.MP4")));
        assert!(is_video(Path::new("clip.Mkv")));
        assert!(!is_video(Path::new("images/000001.png")));
        assert!(!is_video(Path::new("labels.json")));
        assert!(!is_video(Path::new("avi")));
        assert!(!is_video(Path::new("notes.avi.txt")));
    }
}
