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

/// Reads tried after a failed one before the video is taken to have
/// ended there.
pub const MAX_FAILED_FRAMES: usize = 25;

/// A video file opened for reading, one frame at a time.
pub struct VideoReader {
    capture: VideoCapture,
    path: PathBuf,
    /// Frames the container says it holds (0 when it does not say).
    count: usize,
    /// Frames read or failed so far.
    next: usize,
    /// Results read ahead (past failed frames), to give out first.
    pending: std::collections::VecDeque<Result<GrayImage>>,
    /// No frame came after the last failures.
    ended: bool,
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
            pending: std::collections::VecDeque::new(),
            ended: false,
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
    /// goes on after it). A failed read is followed by up to
    /// [`MAX_FAILED_FRAMES`] more: when one of them succeeds, each failed
    /// frame is an error and reading goes on; when none does, the video
    /// has ended there. Ending more than a couple of frames (and 1%) short
    /// of the frame count its container gives is one error (a cut or
    /// damaged file); shorter, it is taken as the container's estimate
    /// being off (FFmpeg estimates some containers' counts).
    pub fn next_frame(&mut self) -> Option<Result<GrayImage>> {
        if let Some(item) = self.pending.pop_front() {
            return Some(item);
        }
        if self.ended {
            return None;
        }
        let index = self.next;
        match self.read() {
            Some(frame) => Some(frame),
            None => {
                let mut failed = vec![index];
                for _ in 0..MAX_FAILED_FRAMES {
                    let at = self.next;
                    match self.read() {
                        Some(frame) => {
                            let errors: Vec<_> =
                                failed.iter().map(|&k| Err(self.failed(k))).collect();
                            self.pending.extend(errors);
                            self.pending.push_back(frame);
                            return self.pending.pop_front();
                        }
                        None => failed.push(at),
                    }
                }
                self.ended = true;
                let short = self.count.saturating_sub(index);
                (short > 2.max(self.count / 100)).then(|| {
                    Err(CandidateError::NotAVideo {
                        path: self.path.clone(),
                        reason: format!(
                            "it ends at frame {index} (0-based), though its container lists {} frames: cut or damaged",
                            self.count
                        ),
                    })
                })
            }
        }
    }

    /// Reads the next frame: `None` when the read fails.
    fn read(&mut self) -> Option<Result<GrayImage>> {
        self.next += 1;
        let mut mat = Mat::default();
        let read = self.capture.read(&mut mat).unwrap_or(false);
        (read && !mat.empty()).then(|| decode_mat(mat, &self.path).and_then(|m| mat_to_gray(&m)))
    }

    /// The error of frame `index`, which failed to decode.
    fn failed(&self, index: usize) -> CandidateError {
        CandidateError::NotAVideo {
            path: self.path.clone(),
            reason: format!("frame {index} (0-based) could not be decoded"),
        }
    }
}
