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

/// Bytes read from a video's start to tell what it is.
const HEAD_BYTES: usize = 512;

/// Why a file that starts with `head` is not a video, when it is plainly
/// something else: empty, an image, or text.
fn not_a_container(head: &[u8]) -> Option<String> {
    if head.is_empty() {
        return Some("empty file".into());
    }
    if let Some(format) = crate::decode::header::sniff(head) {
        return Some(format!(
            "it is a {} image; give a folder of frames instead",
            format.name()
        ));
    }
    // A character cut by the end of `head` still counts as text.
    let text = match std::str::from_utf8(head) {
        Ok(t) => Some(t),
        Err(e) if e.error_len().is_none() => std::str::from_utf8(&head[..e.valid_up_to()]).ok(),
        Err(_) => None,
    };
    let text = text.is_some_and(|t| {
        t.chars()
            .all(|c| !c.is_control() || c.is_ascii_whitespace())
    });
    text.then(|| "it is a text file, not a video such as AVI, MP4 or MKV".into())
}

/// Opens `name` with FFmpeg; only when this OpenCV has no FFmpeg, with
/// OpenCV's MJPEG reader for an AVI (`riff`, which prints its parsing
/// complaints on stderr), then any backend (GStreamer's probing prints
/// warnings). `None` when no backend opens it.
fn open_capture(name: &str, riff: bool) -> opencv::Result<Option<VideoCapture>> {
    let ffmpeg = videoio::has_backend(videoio::VideoCaptureAPIs::CAP_FFMPEG).unwrap_or(false);
    let backends = match (ffmpeg, riff) {
        (true, _) => vec![videoio::CAP_FFMPEG],
        (false, true) => vec![videoio::CAP_OPENCV_MJPEG, videoio::CAP_ANY],
        (false, false) => vec![videoio::CAP_ANY],
    };
    for backend in backends {
        let capture = VideoCapture::from_file(name, backend)?;
        if capture.is_opened().unwrap_or(false) {
            return Ok(Some(capture));
        }
    }
    Ok(None)
}

/// What an OpenCV error opening a video means, without its source
/// locations.
fn opencv_reason(e: &opencv::Error) -> String {
    let text = e.message.rsplit(") ").next().unwrap_or(&e.message).trim();
    format!("OpenCV cannot open it: {text}")
}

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
    /// Opens a video file; an error naming the file when it is missing,
    /// is an image or text rather than a video, or no backend can read it.
    /// The file is opened with FFmpeg when OpenCV has it (Debian's has),
    /// never GStreamer, whose probing of a non-video prints warnings no
    /// caller can catch; OpenCV's log is silenced as for images.
    pub fn open(path: &Path) -> Result<Self> {
        let not_video = |reason: String| CandidateError::NotAVideo {
            path: path.to_path_buf(),
            reason,
        };
        if !path.is_file() {
            let reason = match std::fs::symlink_metadata(path) {
                Ok(m) if m.is_dir() => "it is a folder".to_string(),
                Ok(_) => crate::decode::explain_missing(
                    path,
                    std::io::Error::from(std::io::ErrorKind::NotFound),
                )
                .to_string(),
                Err(_) => "no such file".to_string(),
            };
            return Err(not_video(reason));
        }
        let mut head = Vec::with_capacity(HEAD_BYTES);
        std::fs::File::open(path)
            .and_then(|f| {
                use std::io::Read;
                f.take(HEAD_BYTES as u64).read_to_end(&mut head)
            })
            .map_err(|source| CandidateError::Read {
                path: path.to_path_buf(),
                source,
            })?;
        if let Some(reason) = not_a_container(&head) {
            return Err(not_video(reason));
        }
        let name = path
            .to_str()
            .ok_or_else(|| not_video("the path is not valid UTF-8".into()))?;
        crate::decode::quiet_opencv_log();
        let capture = open_capture(name, head.starts_with(b"RIFF"))
            .map_err(|e| not_video(opencv_reason(&e)))?;
        let Some(capture) = capture else {
            return Err(not_video(
                "no video backend can open it (unknown container or codec, or a cut file)".into(),
            ));
        };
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_text_and_empty_files_are_not_videos() {
        assert_eq!(not_a_container(b"").as_deref(), Some("empty file"));
        let png = not_a_container(b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR").expect("an image");
        assert!(
            png.contains("PNG image") && png.contains("folder of frames"),
            "{png}"
        );
        let text = not_a_container("notes, caf\u{e9}\n\tend".as_bytes()).expect("text");
        assert!(text.contains("text file"), "{text}");
        // A character cut by the end of the head is still text.
        assert!(not_a_container(&"\u{e9}".as_bytes()[..1]).is_some());
        // Containers pass to the backends.
        assert!(not_a_container(b"RIFF\x10\0\0\0AVI LIST").is_none());
        assert!(not_a_container(b"\0\0\0\x18ftypmp42").is_none());
        assert!(not_a_container(&[0x1A, 0x45, 0xDF, 0xA3, 0x01]).is_none());
    }

    #[test]
    fn a_text_file_is_refused_before_any_backend() {
        let tmp = tempfile::tempdir().expect("tmp");
        let notes = tmp.path().join("notes.avi");
        std::fs::write(&notes, "plain text\n").expect("write");
        let text = VideoReader::open(&notes).expect_err("text").to_string();
        assert!(
            text.contains("notes.avi: not a readable video (it is a text file"),
            "{text}"
        );
        let missing = VideoReader::open(&tmp.path().join("missing.avi"))
            .expect_err("missing")
            .to_string();
        assert!(missing.contains("no such file"), "{missing}");
    }
}
