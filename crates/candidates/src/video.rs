//! Reading video files frame by frame into [`GrayImage`]s (OpenCV's
//! videoio, with the codecs Debian's OpenCV is built with: FFmpeg's, and
//! OpenCV's own MJPEG AVI).

use std::path::{Path, PathBuf};

use itertag_core::GrayImage;
use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};

use crate::decode::{decode_mat, mat_to_gray};
use crate::error::{CandidateError, Result};

/// Consecutive frames that fail to decode after which a video is taken to
/// have ended (a damaged tail).
pub const MAX_FAILED_FRAMES: usize = 25;

/// A video file opened for reading, one frame at a time.
pub struct VideoReader {
    capture: VideoCapture,
    path: PathBuf,
    /// Frames the container says it holds (0 when it does not say).
    count: usize,
    /// Frames read or failed so far.
    next: usize,
    failed_in_a_row: usize,
}

impl std::fmt::Debug for VideoReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoReader")
            .field("path", &self.path)
            .field("count", &self.count)
            .field("next", &self.next)
            .finish()
    }
}

impl VideoReader {
    /// Opens a video file; an error naming the file when it is missing or
    /// no backend can read it.
    pub fn open(path: &Path) -> Result<Self> {
        let not_video = |reason: String| CandidateError::NotAVideo {
            path: path.to_path_buf(),
            reason,
        };
        if !path.is_file() {
            return Err(not_video("no such file".into()));
        }
        let name = path
            .to_str()
            .ok_or_else(|| not_video("the path is not valid UTF-8".into()))?;
        let capture = VideoCapture::from_file(name, videoio::CAP_ANY)
            .map_err(|e| not_video(e.message.clone()))?;
        if !capture.is_opened().unwrap_or(false) {
            return Err(not_video(
                "no video backend can open it (unknown container or codec)".into(),
            ));
        }
        let count = capture
            .get(videoio::CAP_PROP_FRAME_COUNT)
            .ok()
            .filter(|n| n.is_finite() && *n > 0.0)
            .map_or(0, |n| n as usize);
        Ok(VideoReader {
            capture,
            path: path.to_path_buf(),
            count,
            next: 0,
            failed_in_a_row: 0,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Frames the container says it holds, when it says.
    pub fn frame_count(&self) -> Option<usize> {
        (self.count > 0).then_some(self.count)
    }

    /// The next frame as 8-bit greyscale: `None` at the end; `Some(Err)`
    /// for a frame that failed to decode inside the video (the next call
    /// goes on after it). The end is the container's frame count when it
    /// gives one, else the first failure; [`MAX_FAILED_FRAMES`] failures
    /// in a row end it too.
    pub fn next_frame(&mut self) -> Option<Result<GrayImage>> {
        if self.failed_in_a_row >= MAX_FAILED_FRAMES || (self.count > 0 && self.next >= self.count)
        {
            return None;
        }
        let index = self.next;
        self.next += 1;
        let mut mat = Mat::default();
        let read = self.capture.read(&mut mat).unwrap_or(false);
        if read && !mat.empty() {
            self.failed_in_a_row = 0;
            return Some(decode_mat(mat, &self.path).and_then(|m| mat_to_gray(&m)));
        }
        if self.count == 0 {
            return None;
        }
        self.failed_in_a_row += 1;
        Some(Err(CandidateError::NotAVideo {
            path: self.path.clone(),
            reason: format!("frame {index} (0-based) could not be decoded"),
        }))
    }
}
