//! `itertag`: the command-line front end of the itertag framework.
//!
//! Exit codes: 0 success; 1 the work failed (bad config, bad dataset,
//! unwritable output, an input file or folder that is missing or cannot
//! be read, unreadable images: the message names the file and the field);
//! 2 the command line itself is wrong (clap's usage errors, a bad flag
//! value, and arguments that name nothing to work on: see [`UsageError`]).
//! A missing input is a failure of the work (1) in every command, as a
//! missing config is: `detect missing.png` and `track missing.avi` alike.
//! `train` and `train-filter` skip an unreadable train image with a
//! warning naming it, and exit 0 when the model is written (the summary
//! counts the skipped images).

mod bundle;
mod camera;
mod candidates;
mod degrade;
mod detect;
mod evaluate;
mod identify;
mod inputs;
mod label;
mod lint;
mod numeric;
mod output;
mod progress;
mod synth;
mod track;
mod train;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

/// Exit code when the work failed because of its input or output.
const EXIT_FAILURE: i32 = 1;

/// Exit code when the command line is wrong (clap's own usage errors exit
/// with it too).
const EXIT_USAGE: i32 = 2;

/// The commands of the main workflow, in the order a new part goes through them.
const MAIN_WORKFLOW: &[&str] = &[
    "camera", "lint", "synth", "degrade", "label", "train", "detect", "track", "evaluate",
];

/// The commands that measure one stage alone (the paper's Tables II and III).
const PAPER_TABLES: &[&str] = &[
    "candidates",
    "candidate-report",
    "train-filter",
    "train-identifier",
    "identification-report",
];

/// The conventions every command follows, and the way from a config to
/// detections (the top-level help's closing section).
const CONVENTIONS: &str = "\
Every flag means the same in every command:
  --config FILE      a constellation config (itertag-constellation/1; configs/*.json)
  --dataset DIR      a dataset folder (itertag-dataset/1: labels.json and its images)
  --model DIR        a model bundle folder, from `itertag train`
  --filter FILE      a candidate filter, from `itertag train-filter`
  --identifier FILE  a mark identifier, from `itertag train-identifier`
  --camera FILE      a camera calibration file (OpenCV FileStorage YAML/XML/JSON, ROS
                     camera_info YAML): train uses its camera instead of the config's;
                     detect, track and evaluate check it is the model's (`itertag camera --help`)
  --out              the command's result: DIR where it is a set of files (synth: a
                     dataset, train: a model bundle, evaluate: a report), FILE where it
                     is one file (detect, track, train-filter, train-identifier,
                     identification-report); checked before the work starts
                     (missing parent folders are created)
  --annotate DIR     a folder for annotated copies of the images
  --json             print JSON instead of a table (a switch, never a file)
  --seed N           the seed of every random choice (same seed, same output)
Images may be given as files or as folders (searched with their sub-folders for
PNG, JPEG and TIFF files; names starting with '.' are left out).

A new part, from the repository root:
  itertag lint --config configs/knuckle.json
  itertag synth --config configs/knuckle.json --out datasets/knuckle --images 400
  itertag train --dataset datasets/knuckle --out models/knuckle
  itertag detect --model models/knuckle datasets/knuckle/images --out results.jsonl
  itertag evaluate --model models/knuckle --dataset datasets/knuckle --out reports/knuckle
Your camera's calibration file gives a config its camera (`itertag camera --help`).
For real images, label a folder of them in the browser first
(`itertag label --dataset DIR --config FILE`), then train on it.
`itertag <command> --help` explains a command and gives an example.

Exit codes: 0 success; 1 the work failed (bad config or dataset, unwritable
output, a missing or unreadable input: the message names the file; train only
warns of unreadable train images, and counts them); 2 the command line is
wrong (unknown flags, bad values such as `--views -5`, a folder without images,
annotated copies that would overwrite each other).";

#[derive(Parser)]
#[command(
    name = "itertag",
    version,
    about = "Find uncoded circular fiducial marks, identify them from geometry, estimate the pose.",
    long_about = "itertag finds uncoded circular fiducial marks (retro-reflective dots or laser \
engravings) in greyscale images, works out which mark is which from the constellation's \
geometry alone, and estimates the 6-DoF pose of the part they sit on.\n\n\
Every use case is described by one constellation config (configs/*.json, format \
itertag-constellation/1): the marks' positions, the camera and the working range.",
    after_help = CONVENTIONS
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The subcommands, main workflow first (see [`MAIN_WORKFLOW`]).
#[derive(Subcommand)]
enum Command {
    Camera(camera::CameraArgs),
    Lint(lint::LintArgs),
    Synth(synth::SynthArgs),
    Degrade(degrade::DegradeArgs),
    Label(label::LabelArgs),
    Train(train::TrainArgs),
    Detect(detect::DetectArgs),
    Track(track::TrackArgs),
    Evaluate(evaluate::EvaluateArgs),
    Candidates(candidates::CandidatesArgs),
    CandidateReport(candidates::CandidateReportArgs),
    TrainFilter(candidates::TrainFilterArgs),
    TrainIdentifier(identify::TrainIdentifierArgs),
    IdentificationReport(identify::IdentificationReportArgs),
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

/// The top-level command: clap's, with the subcommands listed in two
/// groups (main workflow, paper tables) instead of one flat list.
fn command() -> clap::Command {
    let cmd = numeric::numeric_flags(Cli::command());
    let groups = command_groups(&cmd);
    cmd.help_template(format!(
        "{{before-help}}{{about-with-newline}}\n{{usage-heading}} {{usage}}\n\n{groups}\nOptions:\n{{options}}{{after-help}}"
    ))
}

/// The subcommands with their one-line descriptions, in two groups.
fn command_groups(cmd: &clap::Command) -> String {
    let about = |name: &str| {
        cmd.find_subcommand(name)
            .and_then(|c| c.get_about())
            .map(ToString::to_string)
            .unwrap_or_default()
    };
    let width = MAIN_WORKFLOW
        .iter()
        .chain(PAPER_TABLES)
        .map(|n| n.len())
        .max()
        .unwrap_or(0);
    let mut s = String::new();
    for (heading, names) in [
        (
            "Main workflow (a new part goes through them in this order):",
            MAIN_WORKFLOW,
        ),
        (
            "Paper tables (one stage alone: the rows of Tables II and III):",
            PAPER_TABLES,
        ),
    ] {
        s.push_str(heading);
        s.push('\n');
        for name in names {
            s.push_str(&format!("  {name:width$}  {}\n", about(name)));
        }
        s.push('\n');
    }
    s.push_str(&format!(
        "  {:width$}  Print this message or the help of the given command\n",
        "help"
    ));
    s
}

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

/// Exit status when standard output is closed early (`itertag lint | head`):
/// 128 + SIGPIPE, as a process killed by the signal reports.
const EXIT_BROKEN_PIPE: i32 = 141;

/// Ends the process quietly when printing fails because the reader of
/// standard output went away (`println!` panics then); any other panic
/// keeps the default report.
fn quiet_on_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if message.contains("failed printing to stdout") && message.contains("Broken pipe") {
            std::process::exit(EXIT_BROKEN_PIPE);
        }
        default(info);
    }));
}

/// FFmpeg's log level as OpenCV reads it (`OPENCV_FFMPEG_LOGLEVEL`, at
/// its first use of FFmpeg): AV_LOG_QUIET. FFmpeg otherwise prints its
/// errors on a damaged or non-video file to stderr, before our own error
/// naming the file.
const FFMPEG_QUIET: &str = "-8";

/// Keeps FFmpeg (inside OpenCV's videoio) from printing on stderr, unless
/// the environment says otherwise. OpenCV's own log is silenced by the
/// candidates crate (`OPENCV_LOG_LEVEL` set by the user wins there too).
#[allow(unsafe_code)]
fn quiet_ffmpeg() {
    if std::env::var_os("OPENCV_FFMPEG_LOGLEVEL").is_none() {
        // SAFETY: called first thing in `main`, before any other thread
        // exists, so nothing reads the environment concurrently.
        unsafe {
            std::env::set_var("OPENCV_FFMPEG_LOGLEVEL", FFMPEG_QUIET);
        }
    }
}

fn main() {
    quiet_ffmpeg();
    quiet_on_broken_pipe();
    let matches = command().get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let result = match cli.command {
        Command::Camera(args) => camera::run(&args),
        Command::Synth(args) => synth::run(&args),
        Command::Degrade(args) => degrade::run(&args),
        Command::Candidates(args) => candidates::run(&args),
        Command::CandidateReport(args) => candidates::run_report(&args),
        Command::TrainFilter(args) => candidates::run_train_filter(&args),
        Command::TrainIdentifier(args) => identify::run_train(&args),
        Command::IdentificationReport(args) => identify::run_report(&args),
        Command::Lint(args) => lint::run_lint(&args),
        Command::Train(args) => train::run_train(&args),
        Command::Detect(args) => detect::run_detect(&args),
        Command::Track(args) => track::run(&args),
        Command::Evaluate(args) => evaluate::run(&args),
        Command::Label(args) => label::run(&args),
    };
    if let Err(e) = result {
        eprintln!("error: {}", render_error(&e));
        let bad_value = matches!(
            e.downcast_ref::<itertag_synth::SynthError>(),
            Some(itertag_synth::SynthError::Option { .. })
        );
        let code = if bad_value || e.downcast_ref::<UsageError>().is_some() {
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
    fn every_command_is_in_exactly_one_group() {
        let cmd = Cli::command();
        for sub in cmd.get_subcommands() {
            let name = sub.get_name();
            let n = MAIN_WORKFLOW
                .iter()
                .chain(PAPER_TABLES)
                .filter(|g| **g == name)
                .count();
            assert_eq!(n, 1, "{name} is in {n} groups");
        }
        for name in MAIN_WORKFLOW.iter().chain(PAPER_TABLES) {
            assert!(cmd.find_subcommand(name).is_some(), "no command {name}");
        }
    }

    /// The invocations an `Example:` section gives (continuation lines joined).
    fn examples(text: &str) -> Vec<Vec<String>> {
        let joined = text.replace("\\\n", " ");
        joined
            .lines()
            .map(str::trim)
            .filter(|l| l.starts_with("itertag "))
            .map(|l| {
                let l = l.split("  #").next().unwrap_or(l);
                l.split_whitespace().map(str::to_string).collect()
            })
            .collect()
    }

    #[test]
    fn every_command_has_an_example_that_parses() {
        let cmd = Cli::command();
        for sub in cmd.get_subcommands() {
            let name = sub.get_name();
            let after = sub
                .get_after_help()
                .map(ToString::to_string)
                .unwrap_or_default();
            assert!(after.starts_with("Example"), "{name}: no example");
            let runs = examples(&after);
            assert!(!runs.is_empty(), "{name}: no invocation in {after}");
            for words in runs {
                assert_eq!(words[1], name, "{name}: example of another command");
                if let Err(e) = Cli::try_parse_from(&words) {
                    panic!("{name}: example {words:?} does not parse: {e}");
                }
            }
        }
        for words in examples(CONVENTIONS) {
            if let Err(e) = Cli::try_parse_from(&words) {
                panic!("top-level example {words:?} does not parse: {e}");
            }
        }
    }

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
