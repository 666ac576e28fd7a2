//! `itertag`: the command-line front end of the itertag framework.
//!
//! Exit codes: 0 success; 1 the work failed (bad config, bad dataset,
//! unwritable output, unreadable images: the message names the file and
//! the field); 2 the command line itself is wrong (clap's usage errors, and
//! arguments that name nothing to work on: see [`UsageError`]).

mod bundle;
mod candidates;
mod detect;
mod evaluate;
mod identify;
mod inputs;
mod label;
mod output;
mod progress;
mod synth;

use clap::{Parser, Subcommand};

/// Exit code when the work failed because of its input or output.
const EXIT_FAILURE: i32 = 1;

/// Exit code when the command line is wrong (clap's own usage errors exit
/// with it too).
const EXIT_USAGE: i32 = 2;

#[derive(Parser)]
#[command(
    name = "itertag",
    version,
    about = "Find uncoded circular fiducial marks, identify them from geometry, estimate the pose.",
    long_about = "itertag finds uncoded circular fiducial marks (retro-reflective dots or laser \
engravings) in greyscale images, works out which mark is which from the constellation's \
geometry alone, and estimates the 6-DoF pose of the part they sit on.\n\n\
Every use case is described by one constellation config (configs/*.json, format \
itertag-constellation/1): the marks' positions, the camera and the working range."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Synth(synth::SynthArgs),
    Candidates(candidates::CandidatesArgs),
    CandidateReport(candidates::CandidateReportArgs),
    TrainFilter(candidates::TrainFilterArgs),
    TrainIdentifier(identify::TrainIdentifierArgs),
    IdentificationReport(identify::IdentificationReportArgs),
    Lint(identify::LintArgs),
    Train(detect::TrainArgs),
    Detect(detect::DetectArgs),
    Evaluate(evaluate::EvaluateArgs),
    Label(label::LabelArgs),
}

/// An error in the arguments that clap cannot see (a folder without
/// images, two inputs whose annotated copies would collide): exit code 2.
#[derive(Debug)]
pub(crate) struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// Returns early with a [`UsageError`] (exit code 2).
macro_rules! usage_error {
    ($($arg:tt)*) => {
        return Err(anyhow::Error::new($crate::UsageError(format!($($arg)*))))
    };
}
pub(crate) use usage_error;

/// An error and its causes on one line, each cause once: library errors
/// often include their source in their own message as well.
pub(crate) fn render_error(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if parts.iter().any(|p| p.contains(&text)) {
            continue;
        }
        // A cause that restates its context (`path` then `path: reason`)
        // replaces it.
        match parts.last_mut() {
            Some(last) if text.starts_with(last.as_str()) => *last = text,
            _ => parts.push(text),
        }
    }
    parts.join(": ")
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Synth(args) => synth::run(&args),
        Command::Candidates(args) => candidates::run(&args),
        Command::CandidateReport(args) => candidates::run_report(&args),
        Command::TrainFilter(args) => candidates::run_train_filter(&args),
        Command::TrainIdentifier(args) => identify::run_train(&args),
        Command::IdentificationReport(args) => identify::run_report(&args),
        Command::Lint(args) => identify::run_lint(&args),
        Command::Train(args) => detect::run_train(&args),
        Command::Detect(args) => detect::run_detect(&args),
        Command::Evaluate(args) => evaluate::run(&args),
        Command::Label(args) => label::run(&args),
    };
    if let Err(e) = result {
        eprintln!("error: {}", render_error(&e));
        let code = if e.downcast_ref::<UsageError>().is_some() {
            EXIT_USAGE
        } else {
            EXIT_FAILURE
        };
        std::process::exit(code);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn old_spellings_still_parse() {
        for line in [
            "itertag lint configs/knuckle.json --tolerance 1.5",
            "itertag train --dataset d --out m --identifier paper",
            "itertag evaluate --model m --dataset d --report r",
            "itertag identification-report --config c.json --identifier a.json --json t.json",
        ] {
            let words: Vec<&str> = line.split_whitespace().collect();
            if let Err(e) = Cli::try_parse_from(&words) {
                panic!("{line}: {e}");
            }
        }
    }

    #[test]
    fn each_cause_is_rendered_once() {
        let io = std::io::Error::from(std::io::ErrorKind::NotFound);
        let text = io.to_string();
        #[derive(Debug)]
        struct Wrapper(std::io::Error);
        impl std::fmt::Display for Wrapper {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "a.json: cannot read: {}", self.0)
            }
        }
        impl std::error::Error for Wrapper {
            fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
                Some(&self.0)
            }
        }
        let e = anyhow::Error::new(Wrapper(io)).context("a.json");
        let rendered = render_error(&e);
        assert_eq!(rendered, format!("a.json: cannot read: {text}"));
        let plain = anyhow::anyhow!("outer").context("context");
        assert_eq!(render_error(&plain), "context: outer");
    }
}
