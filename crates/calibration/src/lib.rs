//! `itertag-calibration`: the camera calibration files users already have,
//! read into itertag's [`Camera`].
//!
//! Input: one file, in one of the layouts below, recognised from its
//! content (not its name). Output: a [`Calibration`], whose camera keeps
//! [`Camera::check`]'s rules (those of the constellation config's
//! `camera`), so it can replace a config's camera as it is.
//!
//! - **OpenCV FileStorage** YAML (`%YAML:1.0` first), XML (`<?xml` first)
//!   or JSON (`{` first), as `calibrateCamera`'s samples write it
//!   (`samples/cpp/calibration.cpp`, the camera calibration tutorial):
//!   `image_width`, `image_height` (integers), `camera_matrix` (a 3x3
//!   `opencv-matrix`), `distortion_coefficients` (an `opencv-matrix` of
//!   one row or one column); every other key is ignored. Read with
//!   `cv::FileStorage` itself.
//! - **ROS `camera_info` YAML**, as `camera_calibration` and
//!   `camera_calibration_parsers` write it (no `%YAML` header):
//!   `image_width`, `image_height`, `camera_matrix` and
//!   `distortion_coefficients` as `{rows, cols, data}`, `distortion_model`;
//!   `camera_name` is kept for display; `rectification_matrix` and
//!   `projection_matrix` describe the rectified image and are ignored (the
//!   raw image's `K` and `D` are what detection needs). Read with
//!   `cv::FileStorage` after a `%YAML:1.0` line is put in front, in memory.
//!
//! **Distortion.** itertag's camera has OpenCV's 5-coefficient model
//! `[k1, k2, p1, p2, k3]` (ROS `plumb_bob`). A file may hold 4 (`k3` = 0),
//! 5, 8, 12 or 14 coefficients (OpenCV's layouts); coefficients beyond
//! the fifth must be zero (`calibrateCamera` writes 8 with `k4`-`k6` zero
//! unless asked for the rational model). A non-zero rational (`k4`-`k6`),
//! thin-prism (`s1`-`s4`) or tilt (`tau_x`, `tau_y`) coefficient, ROS
//! `rational_polynomial` with non-zero `k4`-`k6`, ROS `equidistant` and
//! OpenCV's fisheye model (the tutorial's `fisheye_model: 1`) are refused
//! with [`CalibrationError::UnsupportedModel`].
//!
//! **Camera matrix.** `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]` exactly: no
//! skew (OpenCV never estimates one). The image size is the size the
//! camera was calibrated at; this crate does not rescale `K` to another
//! size (detection refuses frames of another size).
//!
//! Every error names the file, the key and what was expected; nothing a
//! file holds makes this crate panic.

mod error;
mod filestorage;

use std::path::Path;

use itertag_core::{Camera, CameraFault};

pub use error::{CalibrationError, Result, SUPPORTED_MODEL};
use filestorage::{Document, Syntax, Value};

/// The layout a calibration file was read as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibrationFormat {
    /// OpenCV FileStorage YAML.
    OpenCvYaml,
    /// OpenCV FileStorage XML.
    OpenCvXml,
    /// OpenCV FileStorage JSON.
    OpenCvJson,
    /// ROS `camera_info` YAML.
    RosCameraInfo,
}

impl CalibrationFormat {
    /// A name for messages, e.g. `ROS camera_info YAML`.
    pub fn as_str(self) -> &'static str {
        match self {
            CalibrationFormat::OpenCvYaml => "OpenCV FileStorage YAML",
            CalibrationFormat::OpenCvXml => "OpenCV FileStorage XML",
            CalibrationFormat::OpenCvJson => "OpenCV FileStorage JSON",
            CalibrationFormat::RosCameraInfo => "ROS camera_info YAML",
        }
    }
}

impl std::fmt::Display for CalibrationFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A camera read from a calibration file.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The camera; it passes [`Camera::check`].
    pub camera: Camera,
    /// The layout the file was read as.
    pub format: CalibrationFormat,
    /// The ROS `camera_name`, when the file has one.
    pub camera_name: Option<String>,
    /// How many distortion coefficients the file holds (4, 5, 8, 12 or 14;
    /// those beyond the fifth are zero).
    pub coefficients_in_file: usize,
}

/// Names of the coefficients beyond `[k1, k2, p1, p2, k3]`, in OpenCV's
/// order, with the model each belongs to.
const EXTRA_COEFFICIENTS: [(&str, &str); 9] = [
    ("k4", RATIONAL),
    ("k5", RATIONAL),
    ("k6", RATIONAL),
    ("s1", THIN_PRISM),
    ("s2", THIN_PRISM),
    ("s3", THIN_PRISM),
    ("s4", THIN_PRISM),
    ("tau_x", TILTED),
    ("tau_y", TILTED),
];
const RATIONAL: &str = "OpenCV's rational model (CALIB_RATIONAL_MODEL)";
const THIN_PRISM: &str = "OpenCV's thin prism model (CALIB_THIN_PRISM_MODEL)";
const TILTED: &str = "OpenCV's tilted model (CALIB_TILTED_MODEL)";

/// Deepest bracket (or XML element) nesting handed to OpenCV, whose
/// recursive parsers overflow the stack some thousands of levels down;
/// calibration files nest two levels.
const MAX_NESTING: usize = 256;

/// Largest indentation of a YAML line handed to OpenCV, characters (block
/// nesting recurses as flow nesting does; 3000 levels were measured safe
/// on a 2 MiB thread stack).
const MAX_INDENT: usize = 1024;

/// Coefficient counts of OpenCV's distortion layouts.
const COEFFICIENT_COUNTS: [usize; 5] = [4, 5, 8, 12, 14];

/// Reads a calibration file (see the crate docs for the layouts).
pub fn read(path: impl AsRef<Path>) -> Result<Calibration> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| CalibrationError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let text = String::from_utf8(bytes).map_err(|_| CalibrationError::NotCalibration {
        path: path.to_path_buf(),
        reason: "not text (binary data)".into(),
    })?;
    parse(&text, path)
}

/// Reads calibration file text; `path` only names the file in errors.
///
/// ```
/// use std::path::Path;
/// let ros = "image_width: 640\nimage_height: 480\ncamera_name: cam0\n\
///     camera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 319.5, 0, 500, 239.5, 0, 0, 1]\n\
///     distortion_model: plumb_bob\n\
///     distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.1, 0.01, 0, 0, 0]\n";
/// let c = itertag_calibration::parse(ros, Path::new("cam0.yaml"))?;
/// assert_eq!((c.camera.width, c.camera.fx, c.camera.distortion[0]), (640, 500.0, -0.1));
/// assert_eq!(c.format.as_str(), "ROS camera_info YAML");
/// # Ok::<(), itertag_calibration::CalibrationError>(())
/// ```
pub fn parse(text: &str, path: &Path) -> Result<Calibration> {
    let not = |reason: &str| CalibrationError::NotCalibration {
        path: path.to_path_buf(),
        reason: reason.into(),
    };
    if text.contains('\0') {
        return Err(not("not text (it contains NUL bytes)"));
    }
    let unmarked = text.trim_start_matches('\u{feff}');
    let body = unmarked.trim_start();
    // Lines trimmed off the front, for the line numbers of parse errors.
    let trimmed_lines = unmarked[..unmarked.len() - body.len()]
        .matches('\n')
        .count() as i64;
    let (syntax, headerless) = if body.starts_with("%YAML") {
        (Syntax::Yaml, false)
    } else if body.starts_with("<?xml") {
        (Syntax::Xml, false)
    } else if body.starts_with('{') {
        (Syntax::Json, false)
    } else if body.lines().any(|l| l.starts_with("camera_matrix:")) {
        (Syntax::Yaml, true)
    } else if body.is_empty() {
        return Err(not("the file is empty"));
    } else {
        return Err(not(
            "no `%YAML`, `<?xml` or `{` first, and no `camera_matrix` key",
        ));
    };
    let unsafe_for_opencv = match syntax {
        Syntax::Xml => incomplete_xml(body),
        _ => too_deep(body, syntax),
    };
    if let Some(what) = unsafe_for_opencv {
        return Err(CalibrationError::Syntax {
            path: path.to_path_buf(),
            syntax: syntax_name(syntax),
            message: what,
        });
    }
    let document = if headerless {
        Document::parse(&format!("%YAML:1.0\n{body}"), syntax, 1 - trimmed_lines)
    } else {
        Document::parse(body, syntax, -trimmed_lines)
    }
    .map_err(|message| CalibrationError::Syntax {
        path: path.to_path_buf(),
        syntax: syntax_name(syntax),
        message,
    })?;
    Reader { path, document }.calibration(syntax)
}

fn syntax_name(syntax: Syntax) -> &'static str {
    match syntax {
        Syntax::Yaml => "YAML",
        Syntax::Xml => "XML",
        Syntax::Json => "JSON",
    }
}

/// Why `text` nests deeper than OpenCV's parsers can safely go, counted
/// conservatively (brackets inside strings count too).
fn too_deep(text: &str, syntax: Syntax) -> Option<String> {
    let (mut depth, mut deepest) = (0usize, 0usize);
    let bytes = text.as_bytes();
    for (i, &b) in bytes.iter().enumerate() {
        let next = bytes.get(i + 1).copied();
        match (syntax, b) {
            (Syntax::Xml, b'<') if !matches!(next, Some(b'/' | b'?' | b'!')) => depth += 1,
            (Syntax::Xml, b'<') if next == Some(b'/') => depth = depth.saturating_sub(1),
            (Syntax::Xml, b'/') if next == Some(b'>') => depth = depth.saturating_sub(1),
            (Syntax::Yaml | Syntax::Json, b'[' | b'{') => depth += 1,
            (Syntax::Yaml | Syntax::Json, b']' | b'}') => depth = depth.saturating_sub(1),
            _ => {}
        }
        deepest = deepest.max(depth);
    }
    if deepest > MAX_NESTING {
        return Some(format!(
            "nested more than {MAX_NESTING} levels deep (calibration files nest two)"
        ));
    }
    let indent = text
        .lines()
        .map(|l| l.len() - l.trim_start().len())
        .max()
        .unwrap_or(0);
    (syntax == Syntax::Yaml && indent > MAX_INDENT)
        .then(|| format!("a line indented by more than {MAX_INDENT} characters (calibration files nest two levels)"))
}

/// Why `text` is not complete, well-formed XML, checked before OpenCV's
/// XML parser sees it: that parser reads past the end of a file cut short
/// inside a tag (a segmentation fault, not an error). Checks that every
/// tag, attribute value, comment and declaration is closed, that elements
/// nest properly and not too deep ([`MAX_NESTING`]), and that nothing but
/// space follows the root element.
fn incomplete_xml(text: &str) -> Option<String> {
    let mut open: Vec<&str> = Vec::new();
    let mut rest = text;
    let mut root_closed = false;
    while let Some(at) = rest.find('<') {
        if root_closed && !rest[..at].trim().is_empty() {
            return Some("text after the root element".into());
        }
        rest = &rest[at..];
        let (end, what) = if rest.starts_with("<!--") {
            (rest.find("-->").map(|e| e + 3), "a comment")
        } else if rest.starts_with("<?") {
            (rest.find("?>").map(|e| e + 2), "a declaration")
        } else {
            let mut quote = None;
            let end = rest.char_indices().skip(1).find_map(|(i, c)| {
                match (quote, c) {
                    (None, '"' | '\'') => quote = Some(c),
                    (Some(q), c) if c == q => quote = None,
                    (None, '>') => return Some(i + 1),
                    (None, '<') => return Some(usize::MAX),
                    _ => {}
                }
                None
            });
            (end.filter(|&e| e != usize::MAX), "a tag")
        };
        let Some(end) = end else {
            return Some(format!(
                "{what} is not closed (the file ends inside it, or a quote is missing)"
            ));
        };
        let tag = &rest[..end];
        rest = &rest[end..];
        if tag.starts_with("<!--") || tag.starts_with("<?") {
            continue;
        }
        if root_closed {
            return Some("an element after the root element".into());
        }
        let name_of = |t: &'_ str| -> String {
            t.chars()
                .take_while(|c| c.is_alphanumeric() || matches!(c, '_' | '-' | ':' | '.'))
                .collect()
        };
        if let Some(closing) = tag.strip_prefix("</") {
            let name = name_of(closing);
            match open.pop() {
                Some(o) if name_of(o) == name => {}
                _ => {
                    return Some(format!(
                        "the closing tag </{name}> does not match an open element"
                    ));
                }
            }
            root_closed = open.is_empty();
        } else if !tag.ends_with("/>") {
            open.push(&tag[1..]);
            if open.len() > MAX_NESTING {
                return Some(format!("nested more than {MAX_NESTING} levels deep"));
            }
        }
    }
    if let Some(o) = open.last() {
        return Some(format!(
            "the element <{}> is not closed (the file ends inside it)",
            o.split(|c: char| c.is_whitespace() || c == '>')
                .next()
                .unwrap_or("")
        ));
    }
    if !root_closed {
        return Some("no root element".into());
    }
    None
}

/// Describes a value briefly for an error message.
fn describe(value: &Value) -> String {
    match value {
        Value::Missing => "nothing".into(),
        Value::Int(i) => format!("{i}"),
        Value::Real(r) => format!("{r}"),
        Value::Str(s) if s.len() <= 40 => format!("the string \"{s}\""),
        Value::Str(_) => "a long string".into(),
        Value::Seq(items) => format!("a sequence of {} items", items.len()),
        Value::Map(_) => "a map".into(),
        Value::Matrix { rows, cols, .. } => format!("a {rows}x{cols} matrix"),
    }
}

/// A matrix as the file gives it (OpenCV typed, or ROS `{rows, cols, data}`).
struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
    /// Read from a ROS `{rows, cols, data}` map.
    ros: bool,
}

struct Reader<'a> {
    path: &'a Path,
    document: Document,
}

impl Reader<'_> {
    fn invalid(&self, key: &str, expected: impl Into<String>) -> CalibrationError {
        CalibrationError::Invalid {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            expected: expected.into(),
        }
    }

    fn unsupported(&self, key: &str, model: impl Into<String>) -> CalibrationError {
        CalibrationError::UnsupportedModel {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            model: model.into(),
        }
    }

    fn get(&self, key: &str) -> Result<Value> {
        self.document
            .get(key)
            .map_err(|m| self.invalid(key, format!("a value OpenCV can read ({m})")))
    }

    /// The image size key `key`: an integer from 1 to the largest size.
    fn side(&self, key: &str, what: &str) -> Result<u32> {
        let expected =
            format!("the image {what} the camera was calibrated at (an integer, pixels)");
        match self.get(key)? {
            Value::Missing => Err(self.invalid(key, format!("{expected}, but the key is missing"))),
            Value::Int(v) => u32::try_from(v)
                .ok()
                .filter(|&v| v > 0)
                .ok_or_else(|| self.invalid(key, format!("{expected} greater than 0, found {v}"))),
            other => Err(self.invalid(key, format!("{expected}, found {}", describe(&other)))),
        }
    }

    /// The matrix key `key`, typed (OpenCV) or `{rows, cols, data}` (ROS).
    fn matrix(&self, key: &str, expected: &str) -> Result<Matrix> {
        let value = self.get(key)?;
        match value {
            Value::Missing => Err(self.invalid(key, format!("{expected}, but the key is missing"))),
            Value::Matrix { rows, cols, data } => Ok(Matrix {
                rows,
                cols,
                data,
                ros: false,
            }),
            Value::Map(entries) => {
                let field = |name: &str| {
                    entries
                        .iter()
                        .find(|(k, _)| k == name)
                        .map_or(&Value::Missing, |(_, v)| v)
                };
                let count = |name: &str| match field(name) {
                    Value::Int(v) if *v >= 0 => Ok(*v as usize),
                    other => Err(self.invalid(
                        &format!("{key}.{name}"),
                        format!(
                            "a count (an integer of at least 0), found {}",
                            describe(other)
                        ),
                    )),
                };
                let (rows, cols) = (count("rows")?, count("cols")?);
                let data_key = format!("{key}.data");
                let data = match field("data") {
                    Value::Seq(items) => items
                        .iter()
                        .map(|item| match item {
                            Value::Int(v) => Ok(*v as f64),
                            Value::Real(v) => Ok(*v),
                            other => Err(self.invalid(
                                &data_key,
                                format!("a sequence of numbers, found {}", describe(other)),
                            )),
                        })
                        .collect::<Result<Vec<f64>>>()?,
                    other => {
                        return Err(self.invalid(
                            &data_key,
                            format!("a sequence of numbers, found {}", describe(other)),
                        ));
                    }
                };
                if data.len() != rows * cols {
                    return Err(self.invalid(
                        &data_key,
                        format!(
                            "rows x cols = {rows} x {cols} = {} numbers, found {}",
                            rows * cols,
                            data.len()
                        ),
                    ));
                }
                Ok(Matrix {
                    rows,
                    cols,
                    data,
                    ros: true,
                })
            }
            other => Err(self.invalid(key, format!("{expected}, found {}", describe(&other)))),
        }
    }

    fn calibration(&self, syntax: Syntax) -> Result<Calibration> {
        let k = self.matrix(
            "camera_matrix",
            "the 3x3 camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]",
        )?;
        let format = match (syntax, k.ros) {
            (Syntax::Yaml, true) => CalibrationFormat::RosCameraInfo,
            (Syntax::Yaml, false) => CalibrationFormat::OpenCvYaml,
            (Syntax::Xml, _) => CalibrationFormat::OpenCvXml,
            (Syntax::Json, _) => CalibrationFormat::OpenCvJson,
        };
        let width = self.side("image_width", "width")?;
        let height = self.side("image_height", "height")?;
        let k_key = if k.ros {
            "camera_matrix.data"
        } else {
            "camera_matrix"
        };
        if (k.rows, k.cols) != (3, 3) {
            return Err(self.invalid(
                "camera_matrix",
                format!(
                    "a 3x3 camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], found {}x{}",
                    k.rows, k.cols
                ),
            ));
        }
        for (i, want) in [(1, 0.0), (3, 0.0), (6, 0.0), (7, 0.0), (8, 1.0)] {
            let v = k.data[i];
            if v != want {
                let what = if i == 1 {
                    " (skew is not modelled)"
                } else {
                    ""
                };
                return Err(self.invalid(
                    k_key,
                    format!(
                        "{want} at row {}, column {}{what} of [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], found {v}",
                        i / 3,
                        i % 3
                    ),
                ));
            }
        }
        self.fisheye_flag()?;
        let (distortion, coefficients_in_file) = self.distortion()?;
        let camera = Camera {
            width,
            height,
            fx: k.data[0],
            fy: k.data[4],
            cx: k.data[2],
            cy: k.data[5],
            distortion,
        };
        if let Err(fault) = camera.check() {
            return Err(self.fault(&camera, fault, k_key));
        }
        let camera_name = match self.get("camera_name")? {
            Value::Str(s) => Some(s),
            _ => None,
        };
        Ok(Calibration {
            camera,
            format,
            camera_name,
            coefficients_in_file,
        })
    }

    /// The error for a camera that breaks [`Camera::check`], named by the
    /// file's key.
    fn fault(&self, camera: &Camera, fault: CameraFault, k_key: &str) -> CalibrationError {
        let (key, place, value) = match fault.field {
            "width" => (
                "image_width".to_string(),
                String::new(),
                f64::from(camera.width),
            ),
            "height" => (
                "image_height".to_string(),
                String::new(),
                f64::from(camera.height),
            ),
            "fx" => (
                k_key.to_string(),
                " as fx (row 0, column 0)".into(),
                camera.fx,
            ),
            "fy" => (
                k_key.to_string(),
                " as fy (row 1, column 1)".into(),
                camera.fy,
            ),
            "cx" => (
                k_key.to_string(),
                " as cx (row 0, column 2)".into(),
                camera.cx,
            ),
            "cy" => (
                k_key.to_string(),
                " as cy (row 1, column 2)".into(),
                camera.cy,
            ),
            _ => {
                let bad = camera
                    .distortion
                    .iter()
                    .copied()
                    .find(|k| !k.is_finite())
                    .unwrap_or(f64::NAN);
                ("distortion_coefficients".to_string(), String::new(), bad)
            }
        };
        self.invalid(&key, format!("{}{place}, found {value}", fault.expected))
    }

    /// Refuses the camera calibration tutorial's fisheye files.
    fn fisheye_flag(&self) -> Result<()> {
        match self.get("fisheye_model")? {
            Value::Int(0) | Value::Missing => Ok(()),
            Value::Int(_) => Err(self.unsupported(
                "fisheye_model",
                "OpenCV's fisheye model (cv::fisheye::calibrate)",
            )),
            other => Err(self.invalid(
                "fisheye_model",
                format!("0 or 1, found {}", describe(&other)),
            )),
        }
    }

    /// `[k1, k2, p1, p2, k3]` and the number of coefficients in the file.
    fn distortion(&self) -> Result<([f64; 5], usize)> {
        let key = "distortion_coefficients";
        let model = match self.get("distortion_model")? {
            Value::Missing => None,
            Value::Str(s) => Some(s),
            other => {
                return Err(self.invalid(
                    "distortion_model",
                    format!(
                        "plumb_bob, rational_polynomial or equidistant, found {}",
                        describe(&other)
                    ),
                ));
            }
        };
        match model.as_deref() {
            None | Some("plumb_bob") | Some("rational_polynomial") => {}
            Some("equidistant") | Some("fisheye") => {
                return Err(self.unsupported("distortion_model", "the equidistant (fisheye) model"));
            }
            Some(other) => {
                return Err(self.unsupported(
                    "distortion_model",
                    format!("distortion model \"{other}\" (ROS knows plumb_bob, rational_polynomial and equidistant)"),
                ));
            }
        }
        let d = self.matrix(
            key,
            "the distortion coefficients (one row or one column: k1 k2 p1 p2 [k3 ...])",
        )?;
        let data_key = if d.ros {
            format!("{key}.data")
        } else {
            key.to_string()
        };
        let n = d.data.len();
        if (d.rows != 1 && d.cols != 1) || !COEFFICIENT_COUNTS.contains(&n) {
            return Err(self.invalid(
                key,
                format!(
                    "one row or one column of 4, 5, 8, 12 or 14 coefficients (OpenCV's layouts), found {}x{}",
                    d.rows, d.cols
                ),
            ));
        }
        if let Some(i) = d.data.iter().position(|k| !k.is_finite()) {
            return Err(self.invalid(
                &data_key,
                format!("finite coefficients, found {} at element {i}", d.data[i]),
            ));
        }
        if let Some(i) = (5..n).find(|&i| d.data[i] != 0.0) {
            let (name, family) = EXTRA_COEFFICIENTS[i - 5];
            let family = if model.as_deref() == Some("rational_polynomial") && i < 8 {
                "ROS rational_polynomial"
            } else {
                family
            };
            return Err(self.unsupported(
                &data_key,
                format!("{family} ({name}, element {i}, is {}, not 0)", d.data[i]),
            ));
        }
        let mut out = [0.0; 5];
        for (slot, k) in out.iter_mut().zip(&d.data) {
            *slot = *k;
        }
        Ok((out, n))
    }
}
