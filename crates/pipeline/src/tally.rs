//! The counts of a batch of detections, and the lines that name a failed
//! file once, for every front end that prints them.

use std::path::Path;

use crate::result::{DetectionResult, Status};
use crate::verify::Method;

/// The counts of a run by status (the results themselves need not be
/// kept: a video may be long), with the failing frames' lines.
#[derive(Debug, Default)]
pub struct Tally {
    /// Results counted (frames, or attempts with several priors).
    pub lines: usize,
    /// Identified results.
    pub identified: usize,
    /// Identified results found by tracking (from a prior).
    pub tracked: usize,
    /// Rejected results.
    pub rejected: usize,
    /// Not-found results.
    pub not_found: usize,
    /// A [`failure_line`] for each result with status `error`.
    pub errors: Vec<String>,
    /// Whether [`summary`](Self::summary) says how many were tracked.
    pub counts_tracked: bool,
}

impl Tally {
    /// A tally of tracking, whose summary says how many were tracked.
    pub fn tracking() -> Self {
        Self {
            counts_tracked: true,
            ..Self::default()
        }
    }

    /// Counts one result.
    pub fn add(&mut self, r: &DetectionResult) {
        self.lines += 1;
        match r.status {
            Status::Identified => self.identified += 1,
            Status::Rejected => self.rejected += 1,
            Status::NotFound => self.not_found += 1,
            Status::Error => self.errors.push(failure_line(&r.file, r.error.as_deref())),
        }
        self.tracked += usize::from(r.method == Some(Method::Tracked));
    }

    /// The summary line ("16 frames: 15 identified (14 tracked), 1
    /// rejected, 0 not found, 0 errors"); `noun` names what was counted.
    pub fn summary(&self, noun: &str) -> String {
        let tracked = if self.counts_tracked {
            format!(" ({} tracked)", self.tracked)
        } else {
            String::new()
        };
        format!(
            "{} {noun}: {} identified{tracked}, {} rejected, {} not found, {} errors",
            self.lines,
            self.identified,
            self.rejected,
            self.not_found,
            self.errors.len()
        )
    }

    /// The run's failure when any result is an error ("2 of 16 frames
    /// could not be processed ..."), else `None`.
    pub fn failure(&self, noun: &str) -> Option<String> {
        (!self.errors.is_empty()).then(|| {
            format!(
                "{} of {} {noun} could not be processed (status \"error\", named above)",
                self.errors.len(),
                self.lines
            )
        })
    }
}

/// `file: error`, or `error` alone when it names the file already.
fn naming_once(file: &str, error: &str) -> String {
    // A video frame is named `VIDEO#INDEX`; its error names the video.
    let source = file.split_once('#').map_or(file, |(video, _)| video);
    if error.contains(source) {
        error.to_string()
    } else {
        format!("{file}: {error}")
    }
}

/// A failed image's message for stderr, naming the file once.
pub fn failure_line(file: &str, error: Option<&str>) -> String {
    format!(
        "error: {}",
        naming_once(file, error.unwrap_or("cannot be processed"))
    )
}

/// A skipped train image's message for stderr, naming the file once: a
/// warning, since training goes on without it.
pub fn skipped_line(file: &Path, error: &str) -> String {
    format!(
        "warning: {}; skipped",
        naming_once(&file.display().to_string(), error)
    )
}

/// The last line of a training run that skipped train images: how many
/// (the run still succeeds).
pub fn skipped_note(skipped: usize) -> Option<String> {
    let images = match skipped {
        0 => return None,
        1 => "1 unreadable train image".to_string(),
        n => format!("{n} unreadable train images"),
    };
    Some(format!(
        "warning: {images} skipped (named above); the model is trained without them"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_is_named_once_in_failure_and_skip_lines() {
        let path = std::path::Path::new("ds/images/000001.png");
        let error = "ds/images/000001.png: cannot read: No such file or directory";
        assert_eq!(
            skipped_line(path, error),
            format!("warning: {error}; skipped")
        );
        assert_eq!(
            skipped_line(path, "no candidates"),
            "warning: ds/images/000001.png: no candidates; skipped"
        );
        assert_eq!(
            failure_line("run.avi#3", Some("run.avi: not a readable video (frame 3)")),
            "error: run.avi: not a readable video (frame 3)"
        );
        assert_eq!(skipped_note(0), None);
        assert!(skipped_note(2).is_some_and(|n| n.contains("2 unreadable train images skipped")));
    }

    #[test]
    fn the_summary_counts_every_status_and_the_failure_names_the_errors() {
        let mut t = Tally::tracking();
        t.add(&DetectionResult::error(
            "a.png",
            "a.png: cannot read".into(),
            Default::default(),
        ));
        assert_eq!(
            t.summary("frames"),
            "1 frames: 0 identified (0 tracked), 0 rejected, 0 not found, 1 errors"
        );
        assert_eq!(t.errors, ["error: a.png: cannot read"]);
        assert_eq!(
            t.failure("frames").as_deref(),
            Some("1 of 1 frames could not be processed (status \"error\", named above)")
        );
        assert_eq!(Tally::default().failure("images"), None);
    }
}
