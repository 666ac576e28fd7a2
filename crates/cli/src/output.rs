//! Outputs checked before the work starts, so that an unwritable path
//! fails at once instead of after a whole batch.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// The folder `path` will be written in (`.` for a bare file name).
fn parent(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Creates the folder a result will be written in (and its missing
/// parents), then creates and removes a file there: the temporary sibling
/// the result is written to before being renamed into place.
fn probe(path: &Path, flag: &str) -> Result<()> {
    let dir = parent(path);
    if dir.exists() && !dir.is_dir() {
        anyhow::bail!(
            "{}: cannot write ({flag}): {} is not a folder",
            path.display(),
            dir.display()
        );
    }
    std::fs::create_dir_all(&dir).with_context(|| {
        format!(
            "{}: cannot write ({flag}): cannot create the folder {}",
            path.display(),
            dir.display()
        )
    })?;
    let tmp = itertag_core::io::temporary_sibling(path);
    std::fs::File::create(&tmp)
        .with_context(|| format!("{}: cannot write ({flag})", path.display()))?;
    std::fs::remove_file(&tmp).with_context(|| format!("{}: cannot remove", tmp.display()))?;
    Ok(())
}

/// Checks that the file `path` (given with `flag`) can be written: it is
/// not a folder and a file can be created beside it.
pub(crate) fn check_file(path: &Path, flag: &str) -> Result<()> {
    if path.is_dir() {
        anyhow::bail!("{}: is a folder; {flag} names a file here", path.display());
    }
    probe(path, flag)
}

/// Checks that the folder `path` (given with `flag`) can be written: it is
/// not a file and a folder can be created beside it (results are built
/// in a hidden sibling and renamed into place).
pub(crate) fn check_folder(path: &Path, flag: &str) -> Result<()> {
    if path.exists() && !path.is_dir() {
        anyhow::bail!("{}: is a file; {flag} names a folder here", path.display());
    }
    probe(path, flag)
}

/// Creates the folder `dir` (given with `flag`) and the sub-folders
/// `files` will be written in, and checks that a file can be written there.
pub(crate) fn create_folder_for(dir: &Path, flag: &str, files: &[PathBuf]) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        anyhow::bail!("{}: is a file; {flag} names a folder here", dir.display());
    }
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create ({flag})", dir.display()))?;
    let mut made = std::collections::HashSet::new();
    for file in files {
        let folder = parent(file);
        if made.insert(folder.clone()) {
            std::fs::create_dir_all(&folder)
                .with_context(|| format!("{}: cannot create ({flag})", folder.display()))?;
        }
    }
    probe(&dir.join("probe"), flag)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwritable_places_are_refused_and_nothing_is_left() {
        let tmp = tempfile::tempdir().expect("tmp");
        let file = tmp.path().join("plain");
        std::fs::write(&file, b"x").expect("write");
        let e = check_file(&file.join("out.jsonl"), "--out").expect_err("refused");
        assert!(e.to_string().contains("--out"), "{e}");
        assert!(check_file(tmp.path(), "--out").is_err());
        assert!(check_folder(&file, "--out").is_err());
        let deep = tmp.path().join("new/deeper/results.jsonl");
        check_file(&deep, "--out").expect("writable");
        assert!(deep.parent().is_some_and(Path::is_dir));
        check_folder(&tmp.path().join("bundle"), "--out").expect("writable");
        let left: Vec<_> = std::fs::read_dir(tmp.path())
            .expect("ls")
            .map(|e| e.expect("entry").file_name())
            .collect();
        assert_eq!(left.len(), 2, "{left:?}");
    }
}
