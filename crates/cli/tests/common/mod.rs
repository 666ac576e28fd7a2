//! Helpers shared by the CLI test files: the binary, the repository root,
//! a run's stderr, and a snapshot of every file under a folder.

#![allow(dead_code, reason = "each test file uses a part of these")]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `itertag` binary under test.
pub fn itertag() -> Command {
    Command::new(env!("CARGO_BIN_EXE_itertag"))
}

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A run's standard error, as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Runs `cmd` and asserts that it succeeded (its stderr in the message).
pub fn run(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("run");
    assert!(out.status.success(), "{}", stderr(&out));
    out
}

/// Every file under `dir` with its bytes (a symbolic link: its target's
/// name), to show that a run left them alone.
pub fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).expect("list") {
            let path = entry.expect("entry").path();
            let meta = std::fs::symlink_metadata(&path).expect("stat");
            if meta.is_dir() {
                stack.push(path);
            } else if meta.is_file() {
                let bytes = std::fs::read(&path).expect("read");
                files.insert(path, bytes);
            } else {
                let target = std::fs::read_link(&path)
                    .map_or_else(|_| Vec::new(), |t| t.display().to_string().into_bytes());
                files.insert(path, target);
            }
        }
    }
    files
}
