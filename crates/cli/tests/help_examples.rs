//! The examples of every `--help` text work from a fresh clone (issue 31).
//!
//! The README says the examples work from the repository root. Each help
//! text is read from the binary (`itertag --help`, `itertag <command>
//! --help` for every command and sub-command), its commands are taken out
//! in the order they appear, and every path a command reads must be a
//! file or folder of the repository, or be made by an earlier command of
//! the same help text. A user who runs them top to bottom then never meets
//! a file that is not there.
//!
//! What counts as a command of a help text:
//! - a line that starts with `itertag ` (an example; `\`-continued lines
//!   joined, a trailing `  # comment` dropped);
//! - a line that starts with `printf ` (a file written by hand first: its
//!   `> FILE` is what it makes);
//! - a code span in the prose that starts with `itertag ` (a setup step,
//!   "Example setup: ... `itertag train ...`", or a reference), which may
//!   wrap onto the next line.
//!
//! What a command reads: every word that looks like a path (has a `/` or
//! ends in a file extension), except the value of an output flag
//! ([`OUTPUT_FLAGS`]), the target of `>`, and placeholders in capitals
//! (`DIR`, `FILE`, `VIDEO`: the user's own). What it makes: the value of
//! each output flag and the target of `>`; a path inside a folder made
//! earlier counts as made.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

fn itertag() -> Command {
    Command::new(env!("CARGO_BIN_EXE_itertag"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Flags whose value is a file or folder the command writes.
const OUTPUT_FLAGS: &[&str] = &["--out", "--annotate", "--detections"];

/// Shell commands an example may use to write an input by hand first.
const SHELL_STEPS: &[&str] = &["printf"];

/// One command of a help text.
#[derive(Debug)]
struct Step {
    /// The command as written (continuations joined, comment dropped).
    text: String,
    /// Its words (see [`words`]).
    words: Vec<String>,
}

impl Step {
    /// The command on one line, for messages.
    fn line(&self) -> String {
        self.words.join(" ")
    }

    /// The paths the command writes.
    fn outputs(&self) -> Vec<String> {
        let mut out = Vec::new();
        for pair in self.words.windows(2) {
            if OUTPUT_FLAGS.contains(&pair[0].as_str()) || pair[0] == ">" {
                out.push(pair[1].clone());
            }
        }
        out
    }

    /// The path-looking words the command reads (itertag commands only:
    /// a shell step's arguments are the text it writes).
    fn inputs(&self) -> Vec<String> {
        if self.words.first().map(String::as_str) != Some("itertag") {
            return Vec::new();
        }
        let mut inputs = Vec::new();
        let mut skip_next = false;
        for word in &self.words[1..] {
            if std::mem::take(&mut skip_next) {
                continue;
            }
            if OUTPUT_FLAGS.contains(&word.as_str()) || word == ">" {
                skip_next = true;
            } else if looks_like_path(word) {
                inputs.push(word.clone());
            }
        }
        inputs
    }
}

/// A word naming a file or folder: not a flag, a number or a placeholder
/// in capitals, and with a `/` or a file extension.
fn looks_like_path(word: &str) -> bool {
    if word.starts_with('-') || word.starts_with('<') || word.parse::<f64>().is_ok() {
        return false;
    }
    let stem = word.split('.').next().unwrap_or(word);
    if !stem.is_empty()
        && stem
            .chars()
            .all(|c| c.is_ascii_uppercase() || c == '_' || c.is_ascii_digit())
    {
        return false;
    }
    let extension = Path::new(word)
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| {
            (2..=5).contains(&e.len()) && e.chars().all(|c| c.is_ascii_alphanumeric())
        });
    word.contains('/') || extension
}

/// The words of a command line: whitespace-separated, single-quoted
/// arguments kept whole, a trailing `  # comment` dropped.
fn words(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut word = String::new();
    let mut quoted = false;
    for c in line.chars() {
        match c {
            '\'' => quoted = !quoted,
            c if c.is_whitespace() && !quoted => {
                if !word.is_empty() {
                    out.push(std::mem::take(&mut word));
                }
            }
            c => word.push(c),
        }
    }
    if !word.is_empty() {
        out.push(word);
    }
    out
}

/// One command line: its text without a trailing `  # comment`.
fn step(line: &str) -> Step {
    let text = line.split("  #").next().unwrap_or(line).trim().to_string();
    Step {
        words: words(&text),
        text,
    }
}

/// The commands of a help text, in order (see the module docs).
fn steps(text: &str) -> Vec<Step> {
    let joined = text.replace("\\\n", " ");
    let mut steps = Vec::new();
    let mut prose = String::new();
    let flush = |prose: &mut String, steps: &mut Vec<Step>| {
        // Code spans are between pairs of backticks, and may wrap.
        for (i, span) in prose.split('`').enumerate() {
            let span = span.replace('\n', " ");
            if i % 2 == 1 && span.starts_with("itertag ") {
                steps.push(step(&span));
            }
        }
        prose.clear();
    };
    for line in joined.lines() {
        let trimmed = line.trim();
        let first = trimmed.split_whitespace().next().unwrap_or("");
        if first == "itertag" || SHELL_STEPS.contains(&first) {
            flush(&mut prose, &mut steps);
            steps.push(step(trimmed));
        } else {
            prose.push_str(line);
            prose.push('\n');
        }
    }
    flush(&mut prose, &mut steps);
    steps
}

/// Runs `itertag ARGS --help` and returns its standard output.
fn help(args: &[String]) -> String {
    let out = itertag()
        .args(args)
        .arg("--help")
        .output()
        .expect("run itertag");
    assert!(
        out.status.success(),
        "itertag {} --help exited with {:?}",
        args.join(" "),
        out.status.code()
    );
    String::from_utf8(out.stdout).expect("help is UTF-8")
}

/// The commands a help text lists (`  name  what it does`, before the
/// options), `help` left out.
fn listed_commands(text: &str) -> Vec<String> {
    let head = text.split("\nOptions:").next().unwrap_or(text);
    head.lines()
        .filter_map(|l| {
            let rest = l.strip_prefix("  ")?;
            let (name, about) = rest.split_once("  ")?;
            let is_name = !name.is_empty()
                && name
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c == '-' || c.is_ascii_digit());
            (is_name && !about.trim().is_empty() && name != "help").then(|| name.to_string())
        })
        .collect()
}

/// Every help text: the top level's, then each command's and each
/// sub-command's, with the words that ask for it (read once per run).
fn help_texts() -> &'static [(Vec<String>, String)] {
    static TEXTS: std::sync::OnceLock<Vec<(Vec<String>, String)>> = std::sync::OnceLock::new();
    TEXTS.get_or_init(read_help_texts)
}

fn read_help_texts() -> Vec<(Vec<String>, String)> {
    let mut texts = Vec::new();
    let mut todo = vec![Vec::<String>::new()];
    while let Some(path) = todo.pop() {
        let text = help(&path);
        for name in listed_commands(&text).into_iter().rev() {
            let mut sub = path.clone();
            sub.push(name);
            todo.push(sub);
        }
        texts.push((path, text));
    }
    texts
}

/// The files and folders of a fresh clone: what git tracks, and every
/// folder holding some of it. `None` outside a git checkout.
fn tracked() -> Option<BTreeSet<String>> {
    let out = Command::new("git")
        .arg("-C")
        .arg(repo())
        .args(["ls-files", "-z"])
        .output()
        .ok()?;
    if !out.status.success() || out.stdout.is_empty() {
        return None;
    }
    let mut set = BTreeSet::new();
    for file in String::from_utf8_lossy(&out.stdout).split('\0') {
        let mut path = file;
        while !path.is_empty() {
            set.insert(path.to_string());
            path = path.rsplit_once('/').map_or("", |(dir, _)| dir);
        }
    }
    Some(set)
}

/// Whether `path` is in a fresh clone (the file system when not a git
/// checkout).
fn in_repository(path: &str, tracked: Option<&BTreeSet<String>>) -> bool {
    let clean = path.trim_end_matches('/').trim_start_matches("./");
    match tracked {
        Some(set) => set.contains(clean),
        None => repo().join(clean).exists(),
    }
}

/// Whether `path` is one of `made`, or inside one of them.
fn made_earlier(path: &str, made: &[String]) -> bool {
    let clean = path.trim_end_matches('/');
    made.iter().any(|m| {
        let m = m.trim_end_matches('/');
        clean == m || clean.starts_with(&format!("{m}/"))
    })
}

/// The problems of one help text: each input that is neither in the
/// repository nor made by an earlier command of the text.
fn unresolved(steps: &[Step], tracked: Option<&BTreeSet<String>>) -> Vec<String> {
    let mut made: Vec<String> = Vec::new();
    let mut problems = Vec::new();
    for step in steps {
        for input in step.inputs() {
            if !in_repository(&input, tracked) && !made_earlier(&input, &made) {
                problems.push(format!(
                    "`{}`: {input} is not in the repository and no earlier command of the help makes it",
                    step.line()
                ));
            }
        }
        made.extend(step.outputs());
    }
    problems
}

#[test]
fn every_help_example_names_files_that_exist_or_are_made_first() {
    let tracked = tracked();
    let texts = help_texts();
    let names: Vec<String> = texts.iter().map(|(p, _)| p.join(" ")).collect();
    for expected in ["", "camera", "camera show", "detect", "track", "evaluate"] {
        assert!(
            names.iter().any(|n| n == expected),
            "help of `itertag {expected}` not reached; reached {names:?}"
        );
    }
    let mut problems = Vec::new();
    let mut examples = 0;
    for (path, text) in texts {
        let steps = steps(text);
        examples += steps.iter().filter(|s| !s.inputs().is_empty()).count();
        for p in unresolved(&steps, tracked.as_ref()) {
            let asked: Vec<&str> = std::iter::once("itertag")
                .chain(path.iter().map(String::as_str))
                .chain(std::iter::once("--help"))
                .collect();
            problems.push(format!("{}: {p}", asked.join(" ")));
        }
    }
    assert!(examples >= 15, "only {examples} examples with inputs found");
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn every_command_help_has_an_example_of_the_command() {
    for (path, text) in help_texts() {
        if path.is_empty() {
            continue;
        }
        let own = steps(text)
            .iter()
            .filter(|s| s.words.len() > path.len() && s.words[1..=path.len()] == path[..])
            .count();
        assert!(
            own > 0,
            "itertag {} --help: no example of it",
            path.join(" ")
        );
    }
}

#[test]
fn the_checker_finds_an_input_nobody_makes() {
    let tracked = tracked();
    let text = "Example setup: first `itertag train --dataset tests/fixtures/four_dots_video\n\
                --out models/four_dots`.\n\n\
                Example:\n  itertag detect --model models/four_dots calib/ost.yaml \\\n      --out r.jsonl\n\
                  itertag track --model models/four_dots run.avi --out t.jsonl  # a video\n\
                See `itertag label --dataset DIR --config FILE`.\n";
    let steps = steps(text);
    assert_eq!(steps.len(), 4, "{steps:?}");
    assert_eq!(steps[0].outputs(), ["models/four_dots"]);
    let problems = unresolved(&steps, tracked.as_ref());
    assert_eq!(problems.len(), 2, "{problems:?}");
    assert!(problems[0].contains("calib/ost.yaml"), "{problems:?}");
    assert!(
        problems[0].contains("itertag detect --model"),
        "{problems:?}"
    );
    assert!(problems[1].contains("run.avi"), "{problems:?}");
    // The same inputs without the setup step: the model is missing too.
    let problems = unresolved(&steps[1..], tracked.as_ref());
    let model_missing = problems
        .iter()
        .filter(|p| p.contains(": models/four_dots is not"))
        .count();
    assert_eq!(model_missing, 2, "{problems:?}");
    // A file written by hand first, then read.
    let steps = self::steps(
        "  printf '%s\\n' 'a: 1' \\\n      'b: {c: 2}' > ost.yaml\n  itertag camera show ost.yaml\n",
    );
    assert_eq!(steps[0].outputs(), ["ost.yaml"]);
    assert!(unresolved(&steps, tracked.as_ref()).is_empty());
    assert!(!unresolved(&steps[1..], tracked.as_ref()).is_empty());
}

/// The GitHub anchor of a Markdown heading: lower case, spaces to `-`,
/// punctuation other than `-` and `_` dropped.
fn anchor(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// The targets of the Markdown links `[text](target)` of a text.
fn link_targets(text: &str) -> Vec<String> {
    let mut targets = Vec::new();
    let mut rest = text;
    while let Some(at) = rest.find("](") {
        rest = &rest[at + 2..];
        if let Some(end) = rest.find(')') {
            targets.push(rest[..end].to_string());
            rest = &rest[end..];
        }
    }
    targets
}

#[test]
fn every_relative_link_of_the_docs_resolves_in_the_repository() {
    let tracked = tracked();
    let root = repo();
    let mut files = vec![PathBuf::from("README.md"), PathBuf::from("CHANGELOG.md")];
    let docs = std::fs::read_dir(root.join("docs")).expect("docs/");
    for entry in docs.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.ends_with(".md") {
            files.push(Path::new("docs").join(name));
        }
    }
    assert!(files.iter().any(|f| f.ends_with("formats.md")), "{files:?}");
    let mut problems = Vec::new();
    let mut links = 0;
    for file in &files {
        let text = std::fs::read_to_string(root.join(file)).expect("read doc");
        assert!(
            !text.contains("shared/spec/formats.md"),
            "{}: points at shared/spec/formats.md, which is not in the repository",
            file.display()
        );
        for target in link_targets(&text) {
            if target.contains("://") || target.starts_with("mailto:") {
                continue;
            }
            links += 1;
            let (path, fragment) = target.split_once('#').unwrap_or((&target, ""));
            let dir = file.parent().unwrap_or(Path::new(""));
            let resolved = if path.is_empty() {
                file.clone()
            } else {
                dir.join(path)
            };
            let resolved = resolved.to_string_lossy().replace('\\', "/");
            if !in_repository(&resolved, tracked.as_ref()) {
                problems.push(format!(
                    "{}: link ({target}) names {resolved}, not in the repository",
                    file.display()
                ));
                continue;
            }
            if !fragment.is_empty() && resolved.ends_with(".md") {
                let target_text = std::fs::read_to_string(root.join(&resolved)).unwrap_or_default();
                let found = target_text
                    .lines()
                    .filter_map(|l| l.strip_prefix('#'))
                    .map(|l| anchor(l.trim_start_matches('#')))
                    .any(|a| a == fragment);
                if !found {
                    problems.push(format!(
                        "{}: link ({target}): {resolved} has no heading #{fragment}",
                        file.display()
                    ));
                }
            }
        }
    }
    assert!(links >= 5, "only {links} relative links found in {files:?}");
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// Commands quick enough to run in a test; the others (`train`,
/// `train-identifier`: tens of seconds of training each; `label`: a
/// server; and those that need their models) are checked by path only.
const QUICK_COMMANDS: &[&str] = &[
    "camera",
    "lint",
    "synth",
    "candidates",
    "train-filter",
    "candidate-report",
];

/// Most images an example renders here (`--images` is cut to it).
const QUICK_IMAGES: &str = "4";

/// Copies the repository's configs and fixtures (what the examples read)
/// into `dir`.
fn copy_inputs(dir: &Path) {
    std::fs::create_dir_all(dir.join("tests")).expect("mkdir tests");
    for sub in ["configs", "tests/fixtures"] {
        let status = Command::new("cp")
            .arg("-r")
            .arg(repo().join(sub))
            .arg(dir.join(sub))
            .status()
            .expect("run cp");
        assert!(status.success(), "cp {sub}");
    }
}

/// Runs one step in `dir`: a shell step through `sh -c`, an itertag
/// command through the binary (its `> FILE` into the file).
fn run_step(step: &Step, dir: &Path) -> Result<(), String> {
    let line = step.line();
    if step.words[0] != "itertag" {
        let out = Command::new("sh")
            .arg("-c")
            .arg(&step.text)
            .current_dir(dir)
            .output()
            .map_err(|e| format!("`{line}`: {e}"))?;
        return if out.status.success() {
            Ok(())
        } else {
            Err(format!("`{line}` exited with {:?}", out.status.code()))
        };
    }
    let mut args: Vec<String> = Vec::new();
    let mut stdout_to = None;
    let mut words = step.words[1..].iter();
    while let Some(w) = words.next() {
        if w == ">" {
            stdout_to = words.next().cloned();
        } else if w == "--images" {
            words.next();
            args.extend(["--images".to_string(), QUICK_IMAGES.to_string()]);
        } else {
            args.push(w.clone());
        }
    }
    let out = itertag()
        .args(&args)
        .current_dir(dir)
        .output()
        .map_err(|e| format!("`{line}`: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "`{line}` exited with {:?}: {}",
            out.status.code(),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    if let Some(file) = stdout_to {
        std::fs::write(dir.join(&file), &out.stdout).map_err(|e| format!("{file}: {e}"))?;
    }
    for made in step.outputs() {
        if !dir.join(&made).exists() {
            return Err(format!("`{line}` exited 0 but did not make {made}"));
        }
    }
    Ok(())
}

#[test]
fn the_quick_examples_run_top_to_bottom_in_a_copy_of_the_repository() {
    let mut ran = Vec::new();
    let mut problems = Vec::new();
    for (path, text) in help_texts() {
        let steps = steps(text);
        let runnable: Vec<&Step> = steps
            .iter()
            .filter(|s| {
                s.words[0] != "itertag" || !s.inputs().is_empty() || !s.outputs().is_empty()
            })
            .collect();
        let quick = runnable.iter().all(|s| {
            s.words[0] != "itertag"
                || s.words
                    .get(1)
                    .is_some_and(|c| QUICK_COMMANDS.contains(&c.as_str()))
        });
        if runnable.is_empty() || !quick {
            continue;
        }
        let dir = tempfile::tempdir().expect("tmp");
        copy_inputs(dir.path());
        for step in runnable {
            if let Err(e) = run_step(step, dir.path()) {
                problems.push(format!("itertag {} --help: {e}", path.join(" ")));
                break;
            }
        }
        ran.push(path.join(" "));
    }
    for expected in ["camera", "camera show", "lint", "candidate-report"] {
        assert!(
            ran.iter().any(|r| r == expected),
            "{expected} not run; ran {ran:?}"
        );
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// The fenced blocks of a Markdown text in language `lang`.
fn fenced(text: &str, lang: &str) -> Vec<String> {
    let open = format!("```{lang}\n");
    text.split(&open)
        .skip(1)
        .filter_map(|rest| rest.split_once("\n```").map(|(block, _)| block.to_string()))
        .collect()
}

/// A JSON example with its cuts (`...` lines, `[ ... ]`) taken out and the
/// commas they leave behind removed.
fn uncut(block: &str) -> String {
    let kept: Vec<&str> = block.lines().filter(|l| l.trim() != "...").collect();
    let mut text = kept.join("\n").replace("[ ... ]", "[]");
    for close in ["]", "}"] {
        loop {
            let before = text.clone();
            for indent in 0..16 {
                let pad = " ".repeat(indent);
                text = text.replace(&format!(",\n{pad}{close}"), &format!("\n{pad}{close}"));
            }
            if text == before {
                break;
            }
        }
    }
    text
}

#[test]
fn every_json_example_of_the_formats_page_is_valid_json() {
    let root = repo();
    let page = std::fs::read_to_string(root.join("docs/formats.md")).expect("docs/formats.md");
    let blocks = fenced(&page, "json");
    assert!(blocks.len() >= 12, "only {} JSON examples", blocks.len());
    for block in &blocks {
        let text = uncut(block);
        let whole = serde_json::from_str::<serde_json::Value>(&text);
        if whole.is_err() {
            // JSON Lines: one object per line.
            for line in text.lines() {
                if let Err(e) = serde_json::from_str::<serde_json::Value>(line) {
                    panic!("docs/formats.md: an example is not JSON ({e}):\n{block}");
                }
            }
        }
    }
    // The config example is the committed file, byte for byte.
    let knuckle = std::fs::read_to_string(root.join("configs/knuckle.json")).expect("config");
    assert!(
        blocks.iter().any(|b| b.trim_end() == knuckle.trim_end()),
        "docs/formats.md: the config example is not configs/knuckle.json as committed"
    );
    // Every status of the contract is shown in a detection line.
    for status in ["identified", "rejected", "not_found", "error"] {
        let shown = blocks
            .iter()
            .flat_map(|b| b.lines())
            .any(|l| l.starts_with("{\"file\"") && l.contains(&format!("\"status\":\"{status}\"")));
        assert!(
            shown,
            "docs/formats.md: no detection line with status {status}"
        );
    }
}
