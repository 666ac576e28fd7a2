//! The outputs of a run, checked against its inputs before any work starts.
//!
//! Every command, the C ABI and the label tool describe their run as a
//! [`Plan`]: the files and folders it reads ([`Plan::input`]) and the ones it
//! will write ([`Plan::file`], [`Plan::folder`], [`Plan::into_folder`]).
//! [`Plan::check`] then refuses, before anything is read or written:
//!
//! - an output that is an input of the same run, or a file inside an input
//!   folder (an image, `labels.json`, a config, a bundle file), or a folder
//!   that holds an input;
//! - an output file that exists and is not of the kind the command writes
//!   (a PNG, a dataset's `labels.json` or a bundle's `model.json` given as
//!   `--out` of a detection);
//! - an output folder that exists, is not empty and was not made by the same
//!   kind of command (`--force` replaces only an earlier dataset or bundle,
//!   never a folder of other files);
//! - two outputs of one run that would overwrite each other;
//! - a place where nothing can be written (the folder is a file, the disk
//!   is read-only), found by creating and removing the temporary sibling the
//!   output will be written to.
//!
//! It also cleans up after interrupted runs: the hidden temporary siblings
//! (`.NAME.partial-PID`, `.NAME.old-PID`) that a killed process left beside
//! an output are removed, or restored when the output itself is missing,
//! and reported in [`Checked::cleaned`].
//!
//! The rules compare paths after resolving symbolic links and `..`, so
//! `ds/images/../labels.json` is `ds/labels.json`.

use std::path::{Component, Path, PathBuf};

use crate::error::{CoreError, Result};

/// Name of the stamp file in a folder of annotated images, so that a later
/// run knows it may write there again.
pub const ANNOTATIONS_STAMP: &str = ".itertag-annotations";

/// What an output file holds; an existing file is replaced only if it holds
/// the same kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    /// JSON Lines of detection results (`detect`, `track`, `evaluate
    /// --detections`): an empty file, or one whose first line is a JSON
    /// object with a `status` field.
    DetectionLines,
    /// A JSON object whose `format` field is this value (a trained filter
    /// `itertag-filter/1`, an identifier `itertag-identifier/1`).
    Format(&'static str),
    /// A JSON object with this top-level key (a report of ours).
    JsonWithKey(&'static str),
}

impl FileKind {
    fn describe(self) -> String {
        match self {
            FileKind::DetectionLines => "detection results (JSON Lines with \"status\")".into(),
            FileKind::Format(f) => format!("a {f} file"),
            FileKind::JsonWithKey(k) => format!("a JSON report with \"{k}\""),
        }
    }

    /// Whether the existing file `path` holds this kind (only its first
    /// 64 KiB are read).
    fn holds(self, path: &Path) -> bool {
        let Some(head) = read_head(path, 64 * 1024) else {
            return false;
        };
        let text = String::from_utf8_lossy(&head);
        match self {
            FileKind::DetectionLines => {
                let first = text.lines().find(|l| !l.trim().is_empty());
                match first {
                    None => head.iter().all(u8::is_ascii_whitespace),
                    Some(line) => serde_json::from_str::<serde_json::Value>(line)
                        .ok()
                        .is_some_and(|v| v.get("status").is_some()),
                }
            }
            FileKind::Format(format) => {
                // These files are small (a forest, a few weights).
                let value: Option<serde_json::Value> = std::fs::read(path)
                    .ok()
                    .and_then(|b| serde_json::from_slice(&b).ok());
                value.is_some_and(|v| v.get("format").and_then(|f| f.as_str()) == Some(format))
            }
            FileKind::JsonWithKey(key) => {
                let value: Option<serde_json::Value> = std::fs::read(path)
                    .ok()
                    .and_then(|b| serde_json::from_slice(&b).ok());
                value.is_some_and(|v| v.get(key).is_some())
            }
        }
    }
}

/// What an output folder holds, known by the file each kind always has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FolderKind {
    /// A rendered or labelled dataset (`labels.json`): `synth --out`.
    Dataset,
    /// A model bundle (`model.json`): `train --out`.
    Bundle,
    /// An evaluation report (`report.json`): `evaluate --out`, which
    /// replaces its own earlier report without `--force`.
    Report,
}

impl FolderKind {
    /// The file that marks a folder of this kind.
    pub fn marker(self) -> &'static str {
        match self {
            FolderKind::Dataset => "labels.json",
            FolderKind::Bundle => "model.json",
            FolderKind::Report => "report.json",
        }
    }

    fn name(self) -> &'static str {
        match self {
            FolderKind::Dataset => "dataset",
            FolderKind::Bundle => "model bundle",
            FolderKind::Report => "evaluation report",
        }
    }

    /// Whether an earlier folder of this kind is replaced without `--force`.
    fn replaced_without_force(self) -> bool {
        self == FolderKind::Report
    }

    /// Whether the existing folder `dir` is one of this kind.
    pub fn holds(self, dir: &Path) -> bool {
        dir.join(self.marker()).is_file()
    }
}

#[derive(Debug, Clone)]
enum Target {
    File(FileKind),
    Folder { kind: FolderKind, force: bool },
    Into { files: Vec<PathBuf> },
}

#[derive(Debug, Clone)]
struct Output {
    given: PathBuf,
    resolved: PathBuf,
    flag: String,
    target: Target,
}

#[derive(Debug, Clone)]
struct Input {
    given: PathBuf,
    resolved: PathBuf,
    is_dir: bool,
}

/// The inputs and outputs of one run; see the [module docs](self).
#[derive(Debug, Default, Clone)]
pub struct Plan {
    inputs: Vec<Input>,
    outputs: Vec<Output>,
}

/// What [`Plan::check`] did besides checking.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Checked {
    /// Leftovers of interrupted runs: what was found, and what was done
    /// with it (one sentence each, for the user).
    pub cleaned: Vec<String>,
}

impl Plan {
    /// An empty plan.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records an input file or folder (a folder's whole contents are
    /// inputs). A missing path is recorded too: it may be created later by
    /// the same run's reader and must not be an output either.
    pub fn input(&mut self, path: impl AsRef<Path>) -> &mut Self {
        let path = path.as_ref();
        self.inputs.push(Input {
            given: path.to_path_buf(),
            resolved: resolve(path),
            is_dir: path.is_dir(),
        });
        self
    }

    /// Records every path of `paths` as an input.
    pub fn inputs<P: AsRef<Path>>(&mut self, paths: impl IntoIterator<Item = P>) -> &mut Self {
        for p in paths {
            self.input(p);
        }
        self
    }

    /// Records an output file of `kind`, named with `flag`.
    pub fn file(&mut self, path: impl AsRef<Path>, flag: &str, kind: FileKind) -> &mut Self {
        self.push(path.as_ref(), flag, Target::File(kind))
    }

    /// Records an output folder of `kind` that the run builds aside and
    /// moves into place whole; `force` allows replacing an earlier folder of
    /// the same kind.
    pub fn folder(
        &mut self,
        path: impl AsRef<Path>,
        flag: &str,
        kind: FolderKind,
        force: bool,
    ) -> &mut Self {
        self.push(path.as_ref(), flag, Target::Folder { kind, force })
    }

    /// Records a folder that the run writes `files` into (paths inside
    /// `dir`), such as the annotated copies of `--annotate`. Existing files
    /// there are replaced only in a folder an earlier such run made (it holds
    /// [`ANNOTATIONS_STAMP`]). No `files` means the names are not known
    /// before the run (a video's frames): the folder must then be new,
    /// empty or such an earlier folder.
    pub fn into_folder(
        &mut self,
        dir: impl AsRef<Path>,
        flag: &str,
        files: &[PathBuf],
    ) -> &mut Self {
        self.push(
            dir.as_ref(),
            flag,
            Target::Into {
                files: files.to_vec(),
            },
        )
    }

    fn push(&mut self, path: &Path, flag: &str, target: Target) -> &mut Self {
        self.outputs.push(Output {
            given: path.to_path_buf(),
            resolved: resolve(path),
            flag: flag.to_string(),
            target,
        });
        self
    }

    /// Applies every rule of the [module docs](self); on success the
    /// outputs' folders exist and a file could be created in each.
    pub fn check(&self) -> Result<Checked> {
        for out in &self.outputs {
            self.check_against_inputs(out)?;
            check_existing(out)?;
        }
        self.check_pairwise()?;
        let mut checked = Checked::default();
        for out in &self.outputs {
            checked.cleaned.extend(clean_leftovers(&out.given));
            probe(out)?;
        }
        Ok(checked)
    }

    fn check_against_inputs(&self, out: &Output) -> Result<()> {
        let err = |rule: String| refuse(out, rule);
        for input in &self.inputs {
            let shown = input.given.display();
            if out.resolved == input.resolved {
                return Err(err(format!(
                    "is an input of this run ({shown}); it would be overwritten: write the output elsewhere"
                )));
            }
            let inside_input = input.is_dir && out.resolved.starts_with(&input.resolved);
            match &out.target {
                Target::File(_) => {
                    if inside_input && out.resolved.exists() {
                        return Err(err(format!(
                            "is a file of the input folder {shown}; it would be overwritten: write the output elsewhere"
                        )));
                    }
                }
                Target::Folder { .. } | Target::Into { .. } => {
                    if input.resolved.starts_with(&out.resolved) {
                        return Err(err(format!(
                            "holds the input {shown}; it would be {}: write the output elsewhere",
                            if matches!(out.target, Target::Into { .. }) {
                                "mixed with the output (and read as input next time)"
                            } else {
                                "deleted"
                            }
                        )));
                    }
                    if inside_input && out.resolved.exists() {
                        return Err(err(format!(
                            "is a part of the input folder {shown}; write the output elsewhere"
                        )));
                    }
                    if let Target::Into { files } = &out.target {
                        for f in files {
                            let r = resolve(f);
                            if r == input.resolved
                                || (input.is_dir && r.starts_with(&input.resolved) && r.exists())
                            {
                                return Err(refuse_path(
                                    f,
                                    &out.flag,
                                    format!(
                                        "is an input of this run (in {shown}); it would be overwritten: write the output elsewhere"
                                    ),
                                ));
                            }
                        }
                    }
                }
            }
        }
        Ok(())
    }

    fn check_pairwise(&self) -> Result<()> {
        for (i, a) in self.outputs.iter().enumerate() {
            for b in &self.outputs[i + 1..] {
                let clash = a.resolved == b.resolved
                    || (is_folder(a) && b.resolved.starts_with(&a.resolved))
                    || (is_folder(b) && a.resolved.starts_with(&b.resolved))
                    || planned(a).any(|f| f == b.resolved)
                    || planned(b).any(|f| f == a.resolved);
                if clash {
                    let (inner, outer) = if b.resolved.starts_with(&a.resolved) {
                        (b, a)
                    } else {
                        (a, b)
                    };
                    return Err(refuse(
                        inner,
                        format!(
                            "would overwrite the {} output {} of the same run (or be overwritten by it): give the two outputs separate places",
                            outer.flag,
                            outer.given.display()
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Whether `out` is a folder the run replaces whole (whatever else is
/// inside would be lost).
fn is_folder(out: &Output) -> bool {
    matches!(out.target, Target::Folder { .. })
}

/// The files an `into_folder` output will write, resolved.
fn planned(out: &Output) -> impl Iterator<Item = PathBuf> + '_ {
    let files: &[PathBuf] = match &out.target {
        Target::Into { files } => files,
        _ => &[],
    };
    files.iter().map(|f| resolve(f))
}

fn unwritable(out: &Output, reason: String) -> CoreError {
    CoreError::Unwritable {
        path: out.given.clone(),
        flag: out.flag.clone(),
        reason,
    }
}

fn refuse(out: &Output, rule: String) -> CoreError {
    refuse_path(&out.given, &out.flag, rule)
}

fn refuse_path(path: &Path, flag: &str, rule: String) -> CoreError {
    CoreError::Output {
        path: path.to_path_buf(),
        flag: flag.to_string(),
        rule,
    }
}

/// The rules about what already exists at an output.
fn check_existing(out: &Output) -> Result<()> {
    let path = &out.given;
    match &out.target {
        Target::File(kind) => {
            if path.is_dir() {
                return Err(unwritable(
                    out,
                    "it is a folder; a file is expected here".into(),
                ));
            }
            if path.exists() && !kind.holds(path) {
                return Err(refuse(
                    out,
                    format!(
                        "exists and does not hold {}; it would be replaced: remove it first or choose another name",
                        kind.describe()
                    ),
                ));
            }
        }
        Target::Folder { kind, force } => {
            if path.exists() && !path.is_dir() {
                return Err(unwritable(
                    out,
                    "it is a file; a folder is expected here".into(),
                ));
            }
            if path.is_dir() && !is_empty_dir(path) {
                if !kind.holds(path) {
                    return Err(refuse(
                        out,
                        format!(
                            "is a folder of other files (no {}), not an earlier {}; it is never replaced, not even with --force: choose a new or empty folder",
                            kind.marker(),
                            kind.name()
                        ),
                    ));
                }
                if !force && !kind.replaced_without_force() {
                    return Err(refuse(
                        out,
                        format!(
                            "holds an earlier {}; pass --force to replace it",
                            kind.name()
                        ),
                    ));
                }
            }
        }
        Target::Into { files } => {
            if path.exists() && !path.is_dir() {
                return Err(unwritable(
                    out,
                    "it is a file; a folder is expected here".into(),
                ));
            }
            if path.is_dir() && !path.join(ANNOTATIONS_STAMP).is_file() {
                if files.is_empty() && !is_empty_dir(path) {
                    return Err(refuse(
                        out,
                        format!(
                            "is a folder of other files that no earlier {} run made (no {ANNOTATIONS_STAMP}), and the names written are known only while running: choose a new or empty folder",
                            out.flag
                        ),
                    ));
                }
                if let Some(f) = files.iter().find(|f| f.exists()) {
                    return Err(refuse_path(
                        f,
                        &out.flag,
                        format!(
                            "exists in {}, a folder that no earlier {} run made (no {ANNOTATIONS_STAMP}); it would be overwritten: choose a new or empty folder",
                            path.display(),
                            out.flag
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Creates the folders an output needs and checks that a file can be
/// created where it goes; for an `into_folder` output, stamps a folder it
/// creates (or finds empty).
fn probe(out: &Output) -> Result<()> {
    let io_err = |path: &Path, action: &'static str| {
        let path = path.to_path_buf();
        move |source| CoreError::Io {
            path,
            action,
            source,
        }
    };
    let parent = parent(&out.given);
    if let Some(file) = parent.ancestors().find(|a| a.is_file()) {
        return Err(unwritable(
            out,
            format!("{} is not a folder", file.display()),
        ));
    }
    std::fs::create_dir_all(&parent).map_err(|e| {
        unwritable(
            out,
            format!("cannot create the folder {}: {e}", parent.display()),
        )
    })?;
    let where_ = match &out.target {
        Target::Into { files } => {
            let fresh = !out.given.exists() || is_empty_dir(&out.given);
            std::fs::create_dir_all(&out.given)
                .map_err(io_err(&out.given, "cannot create the folder"))?;
            if fresh {
                std::fs::write(out.given.join(ANNOTATIONS_STAMP), b"")
                    .map_err(io_err(&out.given, "cannot write"))?;
            }
            for f in files {
                let dir = parent_of(f);
                std::fs::create_dir_all(&dir).map_err(io_err(&dir, "cannot create the folder"))?;
            }
            out.given.join("probe")
        }
        _ => out.given.clone(),
    };
    let tmp = sibling(&where_, "probe");
    std::fs::File::create(&tmp).map_err(|e| unwritable(out, e.to_string()))?;
    std::fs::remove_file(&tmp).map_err(io_err(&tmp, "cannot remove"))?;
    Ok(())
}

/// Moves the finished folder `partial` to `out`. Without `force` it never
/// replaces a folder that is not empty, even one that appeared while the
/// run worked; with `force` it replaces only an empty folder or an earlier
/// one of `kind` (the old one is renamed aside first, then deleted).
pub fn publish_folder(partial: &Path, out: &Path, kind: FolderKind, force: bool) -> Result<()> {
    let io_err = |path: &Path, action: &'static str| {
        let path = path.to_path_buf();
        move |source| CoreError::Io {
            path,
            action,
            source,
        }
    };
    let appeared = || CoreError::Output {
        path: out.to_path_buf(),
        flag: "--out".into(),
        rule: format!(
            "a folder of other files appeared here while this run worked; it was left alone and the result discarded: run again with a new folder (kept result: none, {} removed)",
            partial.display()
        ),
    };
    let occupied = out.is_dir() && !is_empty_dir(out);
    if occupied && !(force && kind.holds(out)) {
        let _ = std::fs::remove_dir_all(partial);
        return Err(if force || !kind.holds(out) {
            appeared()
        } else {
            CoreError::Output {
                path: out.to_path_buf(),
                flag: "--out".into(),
                rule: format!(
                    "an earlier {} appeared here while this run worked (another run with the same --out?); it was left alone and this result discarded",
                    kind.name()
                ),
            }
        });
    }
    if occupied {
        let old = sibling(out, "old");
        std::fs::rename(out, &old).map_err(io_err(out, "cannot move the earlier folder aside"))?;
        if let Err(e) = std::fs::rename(partial, out) {
            let _ = std::fs::rename(&old, out);
            return Err(io_err(out, "cannot move into place")(e));
        }
        std::fs::remove_dir_all(&old).map_err(io_err(&old, "cannot remove"))?;
        return Ok(());
    }
    // An empty folder (or none): rename() replaces an empty folder and fails
    // on one that filled meanwhile, so a racing run cannot be overwritten.
    if let Err(e) = std::fs::rename(partial, out) {
        let _ = std::fs::remove_dir_all(partial);
        if out.is_dir() && !is_empty_dir(out) {
            return Err(appeared());
        }
        return Err(io_err(out, "cannot move into place")(e));
    }
    Ok(())
}

/// The hidden sibling `.NAME.WHAT-PID` of `path`.
pub fn sibling(path: &Path, what: &str) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{what}-{}", std::process::id()))
}

/// Removes the `.NAME.partial-PID` and `.NAME.old-PID` siblings of `path`
/// whose process is gone; an `.old` one is moved back when `path` itself is
/// missing (the run died between moving the earlier output aside and moving
/// the new one in). Returns one sentence per leftover.
fn clean_leftovers(path: &Path) -> Vec<String> {
    let Some(name) = path.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return Vec::new();
    };
    let dir = parent(path);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut found: Vec<(PathBuf, bool)> = Vec::new();
    for entry in entries.flatten() {
        let entry_name = entry.file_name().to_string_lossy().into_owned();
        for (what, old) in [("partial", false), ("old", true)] {
            let prefix = format!(".{name}.{what}-");
            if let Some(pid) = entry_name.strip_prefix(&prefix) {
                if pid.parse::<u32>().is_ok_and(|p| !process_alive(p)) {
                    found.push((entry.path(), old));
                }
            }
        }
    }
    found.sort();
    let mut said = Vec::new();
    for (leftover, old) in found {
        if old && !path.exists() && std::fs::rename(&leftover, path).is_ok() {
            said.push(format!(
                "{}: restored from {}, left by an interrupted run",
                path.display(),
                leftover.display()
            ));
            continue;
        }
        let removed = if leftover.is_dir() {
            std::fs::remove_dir_all(&leftover)
        } else {
            std::fs::remove_file(&leftover)
        };
        said.push(match removed {
            Ok(()) => format!(
                "{}: removed, the leftover of an interrupted run",
                leftover.display()
            ),
            Err(e) => format!(
                "{}: the leftover of an interrupted run; cannot remove it: {e}",
                leftover.display()
            ),
        });
    }
    said
}

/// Whether process `pid` still runs (on systems without `/proc`, every
/// process counts as running, so nothing is removed).
fn process_alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    let proc_root = Path::new("/proc");
    if !proc_root.join("self").exists() {
        return true;
    }
    proc_root.join(pid.to_string()).exists()
}

fn is_empty_dir(path: &Path) -> bool {
    std::fs::read_dir(path).is_ok_and(|mut d| d.next().is_none())
}

fn read_head(path: &Path, limit: u64) -> Option<Vec<u8>> {
    use std::io::Read;
    let file = std::fs::File::open(path).ok()?;
    let mut head = Vec::new();
    file.take(limit).read_to_end(&mut head).ok()?;
    Some(head)
}

/// The folder `path` is written in (`.` for a bare name).
fn parent(path: &Path) -> PathBuf {
    parent_of(path)
}

fn parent_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// `path` made absolute with symbolic links resolved as far as it exists,
/// and `.`/`..` removed from the part that does not exist yet.
pub fn resolve(path: &Path) -> PathBuf {
    if let Ok(p) = std::fs::canonicalize(path) {
        return p;
    }
    let absolute = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .unwrap_or_else(|_| PathBuf::from("/"))
            .join(path)
    };
    // Find the longest existing prefix, canonicalise it, append the rest.
    let mut existing = absolute.clone();
    let mut rest: Vec<std::ffi::OsString> = Vec::new();
    loop {
        if let Ok(c) = std::fs::canonicalize(&existing) {
            let mut out = c;
            for part in rest.iter().rev() {
                match Path::new(part).components().next() {
                    Some(Component::ParentDir) => {
                        out.pop();
                    }
                    Some(Component::CurDir) | None => {}
                    _ => out.push(part),
                }
            }
            return out;
        }
        match (existing.file_name(), existing.parent()) {
            (Some(name), Some(up)) => {
                rest.push(name.to_os_string());
                existing = up.to_path_buf();
            }
            _ => {
                // `..` or root: fall back to lexical normalisation.
                let mut out = PathBuf::new();
                for c in absolute.components() {
                    match c {
                        Component::ParentDir => {
                            out.pop();
                        }
                        Component::CurDir => {}
                        other => out.push(other),
                    }
                }
                return out;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(path: &Path, bytes: &[u8]) {
        if let Some(p) = path.parent() {
            std::fs::create_dir_all(p).expect("mkdir");
        }
        std::fs::write(path, bytes).expect("write");
    }

    /// A dataset `ds` (labels.json, two images) and a bundle `m`.
    fn setup() -> tempfile::TempDir {
        let t = tempfile::tempdir().expect("tmp");
        touch(&t.path().join("ds/labels.json"), b"{\"images\": []}");
        touch(&t.path().join("ds/images/000001.png"), b"\x89PNG");
        touch(&t.path().join("ds/images/000002.png"), b"\x89PNG");
        touch(
            &t.path().join("m/model.json"),
            b"{\"format\": \"itertag-model/2\"}",
        );
        t
    }

    fn rule(plan: &Plan) -> String {
        plan.check().expect_err("refused").to_string()
    }

    #[test]
    fn an_output_never_replaces_an_input() {
        let t = setup();
        let p = t.path();
        let ds = p.join("ds");
        for out in ["ds/images/000001.png", "ds/labels.json", "m/model.json"] {
            let mut plan = Plan::new();
            plan.input(&ds).input(p.join("m"));
            plan.file(p.join(out), "--out", FileKind::DetectionLines);
            let e = rule(&plan);
            assert!(e.contains(out) && e.contains("--out"), "{e}");
            assert!(e.contains("input"), "{e}");
        }
        // Given as files (a glob), through `..`, and through a symlink.
        let mut plan = Plan::new();
        plan.input(p.join("ds/images/000001.png"));
        plan.file(
            p.join("ds/images/../images/000001.png"),
            "--out",
            FileKind::DetectionLines,
        );
        assert!(rule(&plan).contains("is an input of this run"));
        std::os::unix::fs::symlink(p.join("ds/labels.json"), p.join("link.jsonl")).expect("ln");
        let mut plan = Plan::new();
        plan.input(&ds);
        plan.file(p.join("link.jsonl"), "--out", FileKind::DetectionLines);
        assert!(rule(&plan).contains("input"));
        // A new file beside the inputs is fine.
        let mut plan = Plan::new();
        plan.input(&ds);
        plan.file(ds.join("results.jsonl"), "--out", FileKind::DetectionLines);
        plan.check().expect("a new file");
        assert_eq!(
            std::fs::read(p.join("ds/labels.json")).expect("read"),
            b"{\"images\": []}"
        );
    }

    #[test]
    fn folders_holding_inputs_are_refused_even_with_force() {
        let t = setup();
        let p = t.path();
        for out in ["ds", ".", "ds/images"] {
            let mut plan = Plan::new();
            plan.input(p.join("ds"));
            plan.folder(p.join(out), "--out", FolderKind::Bundle, true);
            let e = rule(&plan);
            assert!(e.contains("--out"), "{out}: {e}");
        }
        let mut plan = Plan::new();
        plan.inputs([p.join("ds/images/000001.png")]);
        plan.into_folder(
            p.join("ds/images"),
            "--annotate",
            &[p.join("ds/images/000001.png")],
        );
        let e = rule(&plan);
        assert!(e.contains("--annotate") && e.contains("input"), "{e}");
    }

    #[test]
    fn existing_files_of_another_kind_are_kept() {
        let t = setup();
        let p = t.path();
        touch(&p.join("notes.txt"), b"my notes");
        touch(&p.join("old.jsonl"), b"{\"status\": \"identified\"}\n");
        touch(&p.join("empty.jsonl"), b"");
        let mut plan = Plan::new();
        plan.file(p.join("notes.txt"), "--out", FileKind::DetectionLines);
        assert!(rule(&plan).contains("does not hold detection results"));
        for ok in ["old.jsonl", "empty.jsonl", "new.jsonl"] {
            let mut plan = Plan::new();
            plan.file(p.join(ok), "--out", FileKind::DetectionLines);
            plan.check().expect(ok);
        }
        touch(&p.join("f.json"), b"{\"format\": \"itertag-filter/1\"}");
        let mut plan = Plan::new();
        plan.file(
            p.join("f.json"),
            "--out",
            FileKind::Format("itertag-filter/1"),
        );
        plan.check().expect("same kind");
        let mut plan = Plan::new();
        plan.file(
            p.join("f.json"),
            "--out",
            FileKind::Format("itertag-identifier/1"),
        );
        assert!(rule(&plan).contains("itertag-identifier/1"));
        let mut plan = Plan::new();
        plan.file(p.join("ds"), "--out", FileKind::DetectionLines);
        assert!(rule(&plan).contains("is a folder"));
    }

    #[test]
    fn folders_are_replaced_only_when_of_the_same_kind() {
        let t = setup();
        let p = t.path();
        touch(&p.join("photos/a.jpg"), b"jpg");
        std::fs::create_dir_all(p.join("empty")).expect("mkdir");
        let mut plan = Plan::new();
        plan.folder(p.join("photos"), "--out", FolderKind::Bundle, true);
        assert!(rule(&plan).contains("never replaced"));
        let mut plan = Plan::new();
        plan.folder(p.join("m"), "--out", FolderKind::Bundle, false);
        assert!(rule(&plan).contains("--force"));
        let mut plan = Plan::new();
        plan.folder(p.join("m"), "--out", FolderKind::Bundle, true);
        plan.check().expect("forced");
        let mut plan = Plan::new();
        plan.folder(p.join("m"), "--out", FolderKind::Dataset, true);
        assert!(rule(&plan).contains("labels.json"));
        let mut plan = Plan::new();
        plan.folder(p.join("empty"), "--out", FolderKind::Dataset, false);
        plan.check().expect("empty");
        touch(&p.join("rep/report.json"), b"{}");
        let mut plan = Plan::new();
        plan.folder(p.join("rep"), "--out", FolderKind::Report, false);
        plan.check().expect("an earlier report");
        assert!(p.join("photos/a.jpg").is_file());
    }

    #[test]
    fn outputs_of_one_run_do_not_collide() {
        let t = setup();
        let p = t.path();
        let ann = p.join("ann");
        let files = [ann.join("000001.png"), ann.join("000002.png")];
        let mut plan = Plan::new();
        plan.into_folder(&ann, "--annotate", &files);
        plan.file(ann.join("000002.png"), "--out", FileKind::DetectionLines);
        let e = rule(&plan);
        assert!(e.contains("--annotate") && e.contains("000002.png"), "{e}");
        let mut plan = Plan::new();
        plan.folder(p.join("rep"), "--out", FolderKind::Report, false);
        plan.file(
            p.join("rep/d.jsonl"),
            "--detections",
            FileKind::DetectionLines,
        );
        assert!(rule(&plan).contains("--detections"));
        // Beside each other: fine; the annotate folder is stamped.
        let mut plan = Plan::new();
        plan.into_folder(&ann, "--annotate", &files);
        plan.file(ann.join("results.jsonl"), "--out", FileKind::DetectionLines);
        plan.check().expect("distinct");
        assert!(ann.join(ANNOTATIONS_STAMP).is_file());
    }

    #[test]
    fn annotations_overwrite_only_in_their_own_folder() {
        let t = setup();
        let p = t.path();
        touch(&p.join("mine/000001.png"), b"my picture");
        let files = [p.join("mine/000001.png")];
        let mut plan = Plan::new();
        plan.into_folder(p.join("mine"), "--annotate", &files);
        assert!(rule(&plan).contains(ANNOTATIONS_STAMP));
        touch(&p.join("mine").join(ANNOTATIONS_STAMP), b"");
        plan.check().expect("an earlier annotation folder");
        // New names into a folder of other files are fine (nothing lost).
        let mut plan = Plan::new();
        plan.into_folder(p.join("ds"), "--annotate", &[p.join("ds/new.png")]);
        plan.check().expect("new name");
        assert!(!p.join("ds").join(ANNOTATIONS_STAMP).exists());
    }

    #[test]
    fn leftovers_of_dead_runs_are_cleaned_or_restored() {
        let t = setup();
        let p = t.path();
        // PID 4194304 is above Linux's pid_max: never alive.
        let dead = 4_194_304u32;
        touch(&p.join(format!(".out.partial-{dead}/labels.json")), b"{}");
        touch(&p.join(format!(".gone.old-{dead}/labels.json")), b"old");
        let mine = p.join(format!(".out.partial-{}", std::process::id()));
        std::fs::create_dir_all(&mine).expect("mkdir");
        let mut plan = Plan::new();
        plan.folder(p.join("out"), "--out", FolderKind::Dataset, false);
        plan.folder(p.join("gone"), "--out2", FolderKind::Dataset, false);
        let checked = plan.check().expect("checked");
        assert_eq!(checked.cleaned.len(), 2, "{:?}", checked.cleaned);
        assert!(!p.join(format!(".out.partial-{dead}")).exists());
        assert!(mine.exists(), "a live process' folder is left alone");
        assert_eq!(
            std::fs::read(p.join("gone/labels.json")).expect("restored"),
            b"old"
        );
    }

    #[test]
    fn publishing_never_replaces_a_folder_that_appeared() {
        let t = setup();
        let p = t.path();
        let partial = p.join(".out.partial");
        touch(&partial.join("labels.json"), b"new");
        touch(&p.join("out/mine.txt"), b"mine");
        let e =
            publish_folder(&partial, &p.join("out"), FolderKind::Dataset, true).expect_err("kept");
        assert!(e.to_string().contains("appeared"), "{e}");
        assert_eq!(
            std::fs::read(p.join("out/mine.txt")).expect("kept"),
            b"mine"
        );
        assert!(!partial.exists());
        // An earlier dataset: only with force.
        touch(&partial.join("labels.json"), b"new");
        touch(&p.join("ds2/labels.json"), b"old");
        assert!(publish_folder(&partial, &p.join("ds2"), FolderKind::Dataset, false).is_err());
        touch(&partial.join("labels.json"), b"new");
        publish_folder(&partial, &p.join("ds2"), FolderKind::Dataset, true).expect("forced");
        assert_eq!(
            std::fs::read(p.join("ds2/labels.json")).expect("new"),
            b"new"
        );
        // An empty folder is taken.
        std::fs::create_dir_all(p.join("e")).expect("mkdir");
        touch(&partial.join("labels.json"), b"new");
        publish_folder(&partial, &p.join("e"), FolderKind::Dataset, false).expect("empty");
        let left: Vec<_> = std::fs::read_dir(p)
            .expect("ls")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.'))
            .collect();
        assert!(left.is_empty(), "{left:?}");
    }

    #[test]
    fn resolve_handles_missing_tails() {
        let t = setup();
        let p = std::fs::canonicalize(t.path()).expect("canon");
        assert_eq!(
            resolve(&p.join("ds/new/../labels.json")),
            p.join("ds/labels.json")
        );
        assert_eq!(resolve(&p.join("no/such/../x")), p.join("no/x"));
    }
}
