//! Image arguments, as [`itertag_core::inputs`] finds and checks them:
//! its notes go to stderr and its usage errors exit with code 2.

use std::path::{Path, PathBuf};

use anyhow::Result;
use itertag_core::CoreError;
use itertag_core::inputs as core_inputs;
pub(crate) use itertag_core::inputs::Input;

/// A core usage error as the CLI's (exit code 2); any other as it is.
fn usage(e: CoreError) -> anyhow::Error {
    match e {
        CoreError::Usage(m) => anyhow::Error::new(crate::UsageError(m)),
        e => e.into(),
    }
}

/// [`core_inputs::expand`], its notes on stderr.
pub(crate) fn expand(inputs: &[PathBuf], skip: Option<&Path>) -> Result<Vec<Input>> {
    expand_leaving_out(inputs, skip, "--annotate", "annotated")
}

/// [`core_inputs::expand_leaving_out`], its notes on stderr.
pub(crate) fn expand_leaving_out(
    inputs: &[PathBuf],
    skip: Option<&Path>,
    flag: &str,
    what: &str,
) -> Result<Vec<Input>> {
    let found = core_inputs::expand_leaving_out(inputs, skip, flag, what).map_err(usage)?;
    for note in &found.notes {
        eprintln!("note: {note}");
    }
    Ok(found.inputs)
}

/// [`core_inputs::check_annotated_names`].
pub(crate) fn check_annotated_names(inputs: &[Input], dir: &Path) -> Result<()> {
    core_inputs::check_annotated_names(inputs, dir).map_err(usage)
}

/// [`core_inputs::check_annotate_folder`].
pub(crate) fn check_annotate_folder(dir: &Path, inputs: &[PathBuf]) -> Result<()> {
    core_inputs::check_annotate_folder(dir, inputs).map_err(usage)
}

/// [`core_inputs::check_copies_folder`].
pub(crate) fn check_copies_folder(
    dir: &Path,
    inputs: &[PathBuf],
    flag: &str,
    what: &str,
) -> Result<()> {
    core_inputs::check_copies_folder(dir, inputs, flag, what).map_err(usage)
}

/// Image arguments with an optional `--annotate` folder: the folder
/// checked (a folder, not one of the inputs), the images found, and where
/// each one's annotated copy goes (refused when two would collide).
pub(crate) fn with_annotations(
    inputs: &[PathBuf],
    annotate: Option<&Path>,
) -> Result<(Vec<Input>, Option<Vec<PathBuf>>)> {
    if let Some(dir) = annotate {
        check_annotate_folder(dir, inputs)?;
    }
    let found = expand(inputs, annotate)?;
    let targets = match annotate {
        Some(dir) => {
            check_annotated_names(&found, dir)?;
            Some(found.iter().map(|f| f.annotated_path(dir)).collect())
        }
        None => None,
    };
    Ok((found, targets))
}
