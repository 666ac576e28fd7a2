//! Image arguments: files as given, folders searched with their
//! sub-folders, and the checks on the folders their copies go to, for
//! every front end (the command line, the C ABI, scripts).

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use crate::error::CoreError;

type Result<T> = std::result::Result<T, CoreError>;

/// Returns early with a [`CoreError::Usage`].
macro_rules! usage_error {
    ($($arg:tt)*) => {
        return Err(CoreError::Usage(format!($($arg)*)))
    };
}

/// The image file extensions a folder is searched for (any case).
const IMAGE_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg", "tif", "tiff"];

/// One image to process.
#[derive(Debug)]
pub struct Input {
    /// The file, as given or as found in a folder argument.
    pub path: PathBuf,
    /// Its path relative to the argument it came from (the file name for a
    /// file argument): the name of its annotated copy.
    pub relative: PathBuf,
}

impl Input {
    /// Where its annotated copy goes in the folder `dir`: the relative
    /// path, as PNG.
    pub fn annotated_path(&self, dir: &Path) -> PathBuf {
        dir.join(self.relative.with_extension("png"))
    }
}

fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

fn is_hidden(path: &Path) -> bool {
    path.file_name()
        .is_some_and(|n| n.to_string_lossy().starts_with('.'))
}

/// Expands folders into their image files (with sub-folders; names
/// starting with '.', the --annotate folder `skip` and folders an earlier
/// --annotate made (they hold [`crate::outputs::ANNOTATIONS_STAMP`],
/// named in the [`Expansion`]'s notes) left out), sorted by
/// their path relative to the folder; files are kept as given (one that
/// cannot be read is the pipeline's to report, as is a symbolic link to
/// nothing found in a folder: an unreadable image, named on stderr). A
/// folder without any image is a usage error naming it, and naming the
/// --annotate folder when that is where its images are.
pub fn expand(inputs: &[PathBuf], skip: Option<&Path>) -> Result<Expansion> {
    expand_leaving_out(inputs, skip, "--annotate", "annotated")
}

/// The images an [`expand`] found, and the notes on what it left out.
#[derive(Debug, Default)]
pub struct Expansion {
    /// The images, in order.
    pub inputs: Vec<Input>,
    /// One line per folder left out because an earlier `--annotate` made
    /// it ("DIR: left out, annotated copies of an earlier run ...").
    pub notes: Vec<String>,
}

/// [`expand`], where `skip` is the output folder of `flag` holding the
/// `what` copies (such as `--out` and "degraded"), named so in the message
/// when the inputs' only images are there.
pub fn expand_leaving_out(
    inputs: &[PathBuf],
    skip: Option<&Path>,
    flag: &str,
    what: &str,
) -> Result<Expansion> {
    let mut notes = Vec::new();
    let skip = skip.and_then(|s| Some((s, s.canonicalize().ok()?)));
    let mut out = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let mut walk = Walk {
                root: input,
                skip: skip.as_ref().map(|(_, real)| real.as_path()),
                skipped: false,
                visited: HashSet::new(),
                found: Vec::new(),
                annotations: Vec::new(),
            };
            walk.folder(Path::new(""))?;
            let Walk {
                mut found,
                skipped,
                annotations,
                ..
            } = walk;
            for dir in annotations {
                notes.push(format!(
                    "{}: left out, annotated copies of an earlier run (it holds {})",
                    dir.display(),
                    crate::outputs::ANNOTATIONS_STAMP
                ));
            }
            if found.is_empty() {
                if let (true, Some((dir, _))) = (skipped, &skip) {
                    let mut inside = Walk {
                        root: dir,
                        skip: None,
                        skipped: false,
                        visited: HashSet::new(),
                        found: Vec::new(),
                        annotations: Vec::new(),
                    };
                    inside.folder(Path::new(""))?;
                    usage_error!(
                        "{}: no images (PNG, JPEG or TIFF) outside the {flag} folder {}, which holds {} and is left out (it is where the {what} copies go); give the images' folder itself, or write the {what} copies to a folder outside the inputs",
                        input.display(),
                        dir.display(),
                        match inside.found.len() {
                            1 => "1 image".to_string(),
                            n => format!("{n} images"),
                        }
                    );
                }
                usage_error!(
                    "{}: no images (PNG, JPEG or TIFF) in this folder or its sub-folders",
                    input.display()
                );
            }
            found.sort();
            out.extend(found.into_iter().map(|relative| Input {
                path: input.join(&relative),
                relative,
            }));
        } else {
            out.push(Input {
                path: input.clone(),
                relative: input
                    .file_name()
                    .map_or_else(|| PathBuf::from("image"), PathBuf::from),
            });
        }
    }
    Ok(Expansion { inputs: out, notes })
}

/// A search of one folder argument for images.
struct Walk<'a> {
    root: &'a Path,
    /// The real path of the folder left out.
    skip: Option<&'a Path>,
    /// Whether the folder left out was met.
    skipped: bool,
    /// The real folders entered (symbolic links cannot loop).
    visited: HashSet<PathBuf>,
    /// The images, relative to `root`.
    found: Vec<PathBuf>,
    /// Sub-folders left out because an earlier `--annotate` made them.
    annotations: Vec<PathBuf>,
}

impl Walk<'_> {
    /// Collects the images under `root.join(relative)`; each real folder
    /// is entered once. A symbolic link to nothing with an image's name is
    /// kept, so that it is reported as unreadable rather than left out
    /// without a word.
    fn folder(&mut self, relative: &Path) -> Result<()> {
        let dir = self.root.join(relative);
        let real = dir.canonicalize().unwrap_or_else(|_| dir.clone());
        if Some(real.as_path()) == self.skip {
            self.skipped = true;
            return Ok(());
        }
        if !self.visited.insert(real) {
            return Ok(());
        }
        if !relative.as_os_str().is_empty() && dir.join(crate::outputs::ANNOTATIONS_STAMP).is_file()
        {
            // Annotated copies of an earlier run are not input images.
            self.annotations.push(dir);
            return Ok(());
        }
        let listing = |source| CoreError::Io {
            path: dir.clone(),
            action: "cannot list folder",
            source,
        };
        let entries = std::fs::read_dir(&dir).map_err(listing)?;
        for entry in entries {
            let entry = entry.map_err(listing)?;
            let path = entry.path();
            if is_hidden(&path) {
                continue;
            }
            let rel = relative.join(entry.file_name());
            if path.is_dir() {
                self.folder(&rel)?;
            } else if is_image(&path) && (path.is_file() || is_dangling_link(&path)) {
                self.found.push(rel);
            }
        }
        Ok(())
    }
}

/// A symbolic link whose target does not exist.
fn is_dangling_link(path: &Path) -> bool {
    path.symlink_metadata()
        .is_ok_and(|m| m.file_type().is_symlink())
        && !path.exists()
}

/// Refuses inputs whose annotated copies in `dir` would overwrite each
/// other (the same relative name from two arguments, or `a.png` beside
/// `a.jpg`), before any work.
pub fn check_annotated_names(inputs: &[Input], dir: &Path) -> Result<()> {
    let mut seen: BTreeMap<PathBuf, &Path> = BTreeMap::new();
    for input in inputs {
        let target = input.annotated_path(dir);
        if let Some(first) = seen.insert(target.clone(), &input.path) {
            usage_error!(
                "--annotate: {} and {} would both be written to {}; annotate them in separate runs (each with its own --annotate folder)",
                first.display(),
                input.path.display(),
                target.display()
            );
        }
    }
    Ok(())
}

/// Refuses an --annotate value that names a file (an image or an existing
/// file) rather than a folder.
pub fn check_annotate_folder(dir: &Path, inputs: &[PathBuf]) -> Result<()> {
    check_copies_folder(dir, inputs, "--annotate", "annotated")
}

/// [`check_annotate_folder`] for the folder of `flag` that the `what`
/// copies of the images go to (such as `--out` and "degraded").
pub fn check_copies_folder(dir: &Path, inputs: &[PathBuf], flag: &str, what: &str) -> Result<()> {
    if dir.is_file() || (!dir.exists() && is_image(dir)) {
        usage_error!(
            "{flag} {}: a folder is expected (the {what} copies are written into it, named as their images)",
            dir.display()
        );
    }
    let canonical = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let target = canonical(dir);
    if let Some(input) = inputs
        .iter()
        .filter(|i| i.is_dir())
        .find(|i| canonical(i) == target)
    {
        usage_error!(
            "{flag} {}: it is the input folder {}; write the {what} copies to a folder of their own (outside the inputs, or the next run reads them as images)",
            dir.display(),
            input.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The inputs' paths relative to their arguments.
    fn names(found: &[Input]) -> Vec<String> {
        found
            .iter()
            .map(|i| i.relative.display().to_string())
            .collect()
    }

    fn touch(path: &Path) {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).expect("mkdir");
        }
        std::fs::write(path, b"x").expect("write");
    }

    #[test]
    fn folders_are_searched_with_sub_folders_and_sorted() {
        let tmp = tempfile::tempdir().expect("tmp");
        let root = tmp.path().join("in");
        for f in ["b.png", "a/z.JPG", "a/y.txt", ".hidden/c.png", "c.tif"] {
            touch(&root.join(f));
        }
        touch(&root.join("out/annotated.png"));
        let found = expand(std::slice::from_ref(&root), Some(&root.join("out")))
            .expect("expand")
            .inputs;
        let names = names(&found);
        assert_eq!(names, ["a/z.JPG", "b.png", "c.tif"]);
        assert_eq!(found[1].path, root.join("b.png"));
    }

    #[test]
    fn folders_an_earlier_annotate_made_are_left_out() {
        let tmp = tempfile::tempdir().expect("tmp");
        let root = tmp.path().join("in");
        for f in ["a.png", "ann/a.png", "other/b.png"] {
            touch(&root.join(f));
        }
        touch(&root.join("ann").join(crate::outputs::ANNOTATIONS_STAMP));
        let found = expand(std::slice::from_ref(&root), None)
            .expect("expand")
            .inputs;
        let names = names(&found);
        assert_eq!(names, ["a.png", "other/b.png"]);
        let notes = expand(std::slice::from_ref(&root), None)
            .expect("expand")
            .notes;
        assert_eq!(notes.len(), 1);
        assert!(notes[0].contains("left out, annotated copies"), "{notes:?}");
        // Given itself, such a folder is searched.
        let found = expand(&[root.join("ann")], None).expect("expand");
        assert_eq!(found.inputs.len(), 1);
    }

    #[test]
    fn an_empty_folder_is_a_usage_error_naming_it() {
        let tmp = tempfile::tempdir().expect("tmp");
        touch(&tmp.path().join("notes.txt"));
        let e = expand(&[tmp.path().to_path_buf()], None).expect_err("refused");
        assert!(matches!(e, CoreError::Usage(_)), "{e}");
        assert!(e.to_string().contains(&tmp.path().display().to_string()));
    }

    #[test]
    fn images_only_in_the_annotate_folder_are_named_as_the_cause() {
        let tmp = tempfile::tempdir().expect("tmp");
        let root = tmp.path().join("ds");
        for f in ["images/a.png", "images/b.png", "labels.json"] {
            touch(&root.join(f));
        }
        let annotate = root.join("images");
        let e = expand(std::slice::from_ref(&root), Some(&annotate)).expect_err("refused");
        assert!(matches!(e, CoreError::Usage(_)), "{e}");
        let text = e.to_string();
        assert!(
            text.contains(&format!(
                "outside the --annotate folder {}, which holds 2 images",
                annotate.display()
            )),
            "{text}"
        );
        // Another, empty folder is named as empty, not blamed on --annotate.
        let e = expand(
            std::slice::from_ref(&root),
            Some(&tmp.path().join("elsewhere")),
        )
        .map(|found| found.inputs.len());
        assert_eq!(e.expect("found in images/"), 2);
    }

    #[test]
    fn a_dangling_link_with_an_image_name_is_kept_to_be_reported() {
        let tmp = tempfile::tempdir().expect("tmp");
        let root = tmp.path().join("in");
        touch(&root.join("a.png"));
        std::os::unix::fs::symlink(root.join("gone.png"), root.join("b.png")).expect("link");
        std::os::unix::fs::symlink(root.join("gone.txt"), root.join("c.txt")).expect("link");
        let found = expand(std::slice::from_ref(&root), None)
            .expect("expand")
            .inputs;
        let names = names(&found);
        assert_eq!(names, ["a.png", "b.png"]);
    }

    #[test]
    fn colliding_annotated_names_are_refused() {
        let inputs = [
            Input {
                path: "x/a.png".into(),
                relative: "a.png".into(),
            },
            Input {
                path: "y/a.jpg".into(),
                relative: "a.jpg".into(),
            },
        ];
        let e = check_annotated_names(&inputs, Path::new("ann")).expect_err("refused");
        let text = e.to_string();
        assert!(
            text.contains("x/a.png") && text.contains("y/a.jpg"),
            "{text}"
        );
        assert!(check_annotated_names(&inputs[..1], Path::new("ann")).is_ok());
    }
}
