//! The recorder as a video file: frames written into one MJPEG or MPEG-4
//! video with OpenCV's videoio, as a recorder or streamer of the camera
//! chain would store them. Nothing of OpenCV leaves this module.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use itertag_core::GrayImage;
use opencv::core::{Mat, Size, Vector};
use opencv::prelude::*;
use opencv::{imgproc, videoio};

use crate::error::{ChainError, Result};

/// The frame rate written in the container. Nothing reads it back; the
/// MPEG-4 encoders' bit rate does not depend on it in OpenCV 4.6.
pub const VIDEO_FPS: f64 = 25.0;

/// A video codec, as `--video` names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VideoCodec {
    /// Motion JPEG in an AVI (OpenCV's own encoder): every frame a JPEG
    /// at this quality (1-100). OpenCV's quality scale is milder than
    /// libjpeg's (and than the chain's `jpeg` key): measured on a frame
    /// of the real 4-dot video, quality 35 gives 40.8 dB PSNR, where
    /// `jpeg=35` gives 33.2 dB.
    Mjpeg {
        /// The encoder's quality, 1-100.
        quality: u8,
    },
    /// MPEG-4 part 2 (`mp4v`) in an MP4 (FFmpeg's encoder), with motion
    /// between frames. OpenCV 4.6 sets its bit rate from the frame size
    /// and gives no quality setting.
    Mpeg4,
}

impl VideoCodec {
    /// The container's file extension (`avi`, `mp4`).
    pub fn extension(&self) -> &'static str {
        match self {
            VideoCodec::Mjpeg { .. } => "avi",
            VideoCodec::Mpeg4 => "mp4",
        }
    }
}

impl fmt::Display for VideoCodec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            VideoCodec::Mjpeg { quality } => write!(f, "mjpg:{quality}"),
            VideoCodec::Mpeg4 => write!(f, "mp4v"),
        }
    }
}

/// What `--video` accepts, for messages.
pub const VIDEO_CODECS: &str = "`mjpg:Q` (Motion JPEG at quality Q, 1-100) or `mp4v` (MPEG-4)";

impl FromStr for VideoCodec {
    type Err = ChainError;

    fn from_str(text: &str) -> Result<Self> {
        let wrong = |problem: String| ChainError::Spec {
            item: text.to_string(),
            problem,
        };
        let (name, quality) = match text.split_once(':') {
            Some((name, quality)) => (name, Some(quality)),
            None => (text, None),
        };
        match (name.to_ascii_lowercase().as_str(), quality) {
            ("mjpg", Some(q)) => match q.parse::<u8>() {
                Ok(quality @ 1..=100) => Ok(VideoCodec::Mjpeg { quality }),
                _ => Err(wrong(format!(
                    "expected a whole-number quality 1-100 after `mjpg:`, got `{q}`"
                ))),
            },
            ("mjpg", None) => Err(wrong(
                "expected `mjpg:Q` with the quality Q (1-100), e.g. `mjpg:35`".into(),
            )),
            ("mp4v", None) => Ok(VideoCodec::Mpeg4),
            ("mp4v", Some(_)) => Err(wrong(
                "`mp4v` takes no quality (OpenCV 4.6 gives none to set)".into(),
            )),
            _ => Err(wrong(format!(
                "unknown video codec; expected {VIDEO_CODECS}"
            ))),
        }
    }
}

fn cv(action: &'static str) -> impl FnOnce(opencv::Error) -> ChainError {
    move |source| ChainError::OpenCv { action, source }
}

/// A video file being written, frame by frame. Every frame must have the
/// first one's size.
pub struct VideoRecorder {
    writer: videoio::VideoWriter,
    path: PathBuf,
    size: (usize, usize),
    codec: VideoCodec,
    frames: usize,
}

impl fmt::Debug for VideoRecorder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("VideoRecorder")
            .field("path", &self.path)
            .field("codec", &self.codec)
            .field("frames", &self.frames)
            .finish()
    }
}

impl VideoRecorder {
    /// Starts `path` (its extension is not checked) for frames of
    /// `width x height`. An error when this OpenCV cannot write the codec
    /// (MPEG-4 needs OpenCV's FFmpeg backend) or the file cannot be made.
    pub fn create(path: &Path, codec: VideoCodec, width: usize, height: usize) -> Result<Self> {
        let unwritable = |problem: String| ChainError::Video {
            path: path.to_path_buf(),
            problem,
        };
        let name = path
            .to_str()
            .ok_or_else(|| unwritable("the path is not valid UTF-8".into()))?;
        let (w, h) = match (i32::try_from(width), i32::try_from(height)) {
            (Ok(w), Ok(h)) if w > 0 && h > 0 => (w, h),
            _ => {
                return Err(unwritable(format!(
                    "cannot hold frames of {width}x{height}"
                )));
            }
        };
        // Frames go in as BGR: OpenCV 4.6's MJPEG encoder garbles
        // single-channel frames (measured: 8 dB PSNR at quality 35, an
        // assertion failure at 90). A grey BGR frame decodes back grey.
        let (backend, fourcc, params) = match codec {
            VideoCodec::Mjpeg { quality } => (
                videoio::CAP_OPENCV_MJPEG,
                ['M', 'J', 'P', 'G'],
                vec![videoio::VIDEOWRITER_PROP_QUALITY, i32::from(quality)],
            ),
            VideoCodec::Mpeg4 => (videoio::CAP_FFMPEG, ['m', 'p', '4', 'v'], vec![]),
        };
        let fourcc = videoio::VideoWriter::fourcc(fourcc[0], fourcc[1], fourcc[2], fourcc[3])
            .map_err(cv("naming the codec"))?;
        let writer = videoio::VideoWriter::new_with_backend_params(
            name,
            backend,
            fourcc,
            VIDEO_FPS,
            Size::new(w, h),
            &Vector::<i32>::from_slice(&params),
        )
        .map_err(cv("opening a video writer"))?;
        if !writer.is_opened().unwrap_or(false) {
            return Err(unwritable(format!(
                "OpenCV cannot write {codec} here (no such encoder in this OpenCV, or the folder is not writable)"
            )));
        }
        Ok(VideoRecorder {
            writer,
            path: path.to_path_buf(),
            size: (width, height),
            codec,
            frames: 0,
        })
    }

    /// Appends a frame; an error when its size is not the video's.
    pub fn write(&mut self, image: &GrayImage) -> Result<()> {
        let (width, height) = (image.width(), image.height());
        if self.size != (width, height) {
            let (w, h) = self.size;
            return Err(ChainError::Image {
                width,
                height,
                problem: format!(
                    "frame {} (0-based) of {}: expected the video's {w}x{h} pixels",
                    self.frames,
                    self.path.display()
                ),
            });
        }
        let grey = Mat::new_rows_cols_with_data(height as i32, width as i32, image.pixels())
            .map_err(cv("wrapping a frame"))?;
        let mut bgr = Mat::default();
        imgproc::cvt_color_def(&grey, &mut bgr, imgproc::COLOR_GRAY2BGR)
            .map_err(cv("making a BGR frame"))?;
        self.writer.write(&bgr).map_err(cv("writing a frame"))?;
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Closes the file (its index written); the frame count.
    pub fn finish(mut self) -> Result<usize> {
        self.writer.release().map_err(cv("closing a video"))?;
        Ok(self.frames)
    }
}
