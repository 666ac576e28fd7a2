//! The constellation config (`itertag-constellation/1`): one JSON file per
//! use case holding the marks' geometry, the camera and the working range.
//!
//! [`Constellation::load`] reads and validates a file once; everything
//! downstream receives a [`Constellation`] that is known to be valid.
//!
//! Besides the contract's per-field rules, a config must describe something
//! a camera can see ([`MAX_SPREAD_DIAMETERS`], [`MIN_MARK_PX`],
//! [`MAX_PART_VIEWS`], and the nearest distance beyond most of the part),
//! so that no command renders, samples or searches a scene that cannot
//! exist. Unknown keys are allowed (the contract ignores them), but one
//! that is probably a mistake (a known key misspelt, or OpenCV's name for
//! one of ours) is reported as a [`ConfigWarning`] (see
//! [`set_warning_handler`]).

use std::collections::BTreeSet;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, RwLock};

use nalgebra::{Point3, Unit, Vector3};
use serde_json::{Value, json};

use crate::camera::{Camera, MAX_IMAGE_SIDE_PX};
use crate::error::{CoreError, Result};
use crate::json::{self, Node};

/// The `format` string of a constellation config.
pub const CONSTELLATION_FORMAT: &str = "itertag-constellation/1";

/// Smallest number of marks a constellation may have: a pose needs four.
pub const MIN_MARKERS: usize = 4;

/// Largest tilt or off-axis angle accepted, degrees: at 90 the target is edge-on.
const MAX_ANGLE_DEG: f64 = 89.0;

/// Farthest a mark may lie from the middle of the marks (their
/// component-wise median), in mark diameters. Marks a thousand diameters
/// apart are under a pixel whenever the part fits an image of a thousand
/// pixels; the shipped configs spread over at most 26 diameters.
pub const MAX_SPREAD_DIAMETERS: f64 = 1000.0;

/// Smallest diameter a mark may have at the nearest working distance, face
/// on, pixels: a smaller one is not seen by any detector. The shipped
/// configs' marks are 8 px or more there.
pub const MIN_MARK_PX: f64 = 0.5;

/// Largest span of the part (the farthest two marks apart) at the farthest
/// working distance, in image diagonals: a part that never fits the view is
/// never seen whole. Generous (the shipped configs' parts span at most 0.3
/// diagonals): close-ups of a part larger than the view are real.
pub const MAX_PART_VIEWS: f64 = 4.0;

/// How a mark differs from its surroundings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Appearance {
    /// Retro-reflective: brighter than its surroundings.
    Bright,
    /// Laser engraving: darker than its surroundings.
    Dark,
}

impl Appearance {
    /// The name used in the JSON files.
    pub fn as_str(self) -> &'static str {
        match self {
            Appearance::Bright => "bright",
            Appearance::Dark => "dark",
        }
    }
}

/// What every mark of a constellation looks like.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerStyle {
    /// Bright or dark.
    pub appearance: Appearance,
    /// Diameter of the circular mark, mm.
    pub diameter_mm: f64,
}

/// One mark of the constellation, in object coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Positive, unique id.
    pub id: u32,
    /// Centre of the circular mark on the object, mm.
    pub position_mm: Point3<f64>,
    /// Outward normal of the surface the mark lies on.
    pub normal: Unit<Vector3<f64>>,
}

/// The poses expected in operation (see `working_range` in the data contract).
#[derive(Debug, Clone, PartialEq)]
pub struct WorkingRange {
    /// Camera centre to object origin, `[min, max]`, mm.
    pub distance_mm: [f64; 2],
    /// Largest angle between the optical axis and the object's `-z` axis, degrees.
    pub max_tilt_deg: f64,
    /// Rotation about the optical axis, `[min, max]`, degrees.
    pub roll_deg: [f64; 2],
    /// Largest angle between the optical axis and the ray to the object origin, degrees.
    pub max_off_axis_deg: f64,
}

/// A validated constellation config.
#[derive(Debug, Clone, PartialEq)]
pub struct Constellation {
    /// Use-case name, e.g. `knuckle`.
    pub name: String,
    /// Free text.
    pub description: String,
    /// Appearance and size shared by all marks.
    pub marker: MarkerStyle,
    /// The marks, in file order (which carries no meaning).
    pub markers: Vec<Marker>,
    /// The camera used at detection time.
    pub camera: Camera,
    /// Poses expected in operation.
    pub working_range: WorkingRange,
}

impl Constellation {
    /// Reads and validates a config file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = json::read_text(path)?;
        Self::from_json_str(&text, path)
    }

    /// Validates config text; `path` is only used in error messages.
    pub fn from_json_str(text: &str, path: &Path) -> Result<Self> {
        let value = json::parse(path, text)?;
        Self::from_json_value(&value, path)
    }

    /// Validates a parsed config; `path` is only used in error messages.
    ///
    /// Near-miss keys ([`Constellation::key_warnings`]) go to the warning
    /// handler ([`set_warning_handler`]) first, once per file and key, so
    /// that a misspelt key is reported even when its absence is an error.
    pub fn from_json_value(value: &Value, path: &Path) -> Result<Self> {
        emit_warnings(Self::key_warnings(value, path));
        let root = Node::root(path, value);
        root.required("format", |n| {
            if n.str()? == CONSTELLATION_FORMAT {
                Ok(())
            } else {
                Err(n.error(&format!("\"{CONSTELLATION_FORMAT}\"")))
            }
        })?;
        let name = root.required("name", |n| {
            let s = n.str()?;
            if s.trim().is_empty() {
                Err(n.error("a non-empty string"))
            } else {
                Ok(s.to_string())
            }
        })?;
        let description = root
            .optional("description", |n| n.str().map(str::to_string))?
            .unwrap_or_default();
        let marker = root.required("marker", |m| {
            Ok(MarkerStyle {
                appearance: m.required("appearance", |n| match n.str()? {
                    "bright" => Ok(Appearance::Bright),
                    "dark" => Ok(Appearance::Dark),
                    _ => Err(n.error("\"bright\" or \"dark\"")),
                })?,
                diameter_mm: m.required("diameter_mm", |n| n.positive_f64())?,
            })
        })?;
        let markers = markers_field(&root, path)?;
        check_spacing(path, &marker, &markers)?;
        let camera = camera_field(&root)?;
        let working_range = working_range_field(&root)?;
        check_visible(path, &marker, &markers, &camera, &working_range)?;
        Ok(Constellation {
            name,
            description,
            marker,
            markers,
            camera,
            working_range,
        })
    }

    /// The keys of a config that are probably mistakes: unknown to the
    /// contract, but a known key of the same object misspelt (case, `-` for
    /// `_`, a unit suffix missing or another unit, or an edit distance of 1,
    /// 2 for keys longer than 4 letters), or OpenCV's (or ROS's) name for
    /// one of ours (`distortion_coefficients` for `camera.distortion`,
    /// `camera_matrix` for `camera.fx` ...). Other unknown keys are
    /// allowed and not reported. `path` names the file in the warnings.
    pub fn key_warnings(value: &Value, path: &Path) -> Vec<ConfigWarning> {
        let mut warnings = Vec::new();
        let Some(root) = value.as_object() else {
            return warnings;
        };
        let mut warn = |key: String, meant: String, why: &'static str, occurrences: usize| {
            warnings.push(ConfigWarning {
                path: path.to_path_buf(),
                key,
                meant,
                why,
                occurrences,
            });
        };
        for key in root.keys() {
            if let Some((meant, why)) = near_miss(key, "", ROOT_KEYS, true) {
                warn(key.clone(), meant, why, 1);
            }
        }
        let object = |name: &str| root.get(name).and_then(Value::as_object);
        for (level, known, opencv) in [
            ("marker", MARKER_STYLE_KEYS, false),
            ("camera", CAMERA_KEYS, true),
            ("working_range", WORKING_RANGE_KEYS, false),
        ] {
            for key in object(level).into_iter().flat_map(|o| o.keys()) {
                if let Some((meant, why)) = near_miss(key, &format!("{level}."), known, opencv) {
                    warn(format!("{level}.{key}"), meant, why, 1);
                }
            }
        }
        // The marks: each near-miss key once, at its first mark, with a count.
        let marks = root.get("markers").and_then(Value::as_array);
        let mut seen: Vec<(String, usize, String, &'static str, usize)> = Vec::new();
        for (i, mark) in marks.into_iter().flatten().enumerate() {
            for key in mark.as_object().into_iter().flat_map(|o| o.keys()) {
                if let Some(entry) = seen.iter_mut().find(|e| &e.0 == key) {
                    entry.4 += 1;
                } else if let Some((meant, why)) =
                    near_miss(key, &format!("markers[{i}]."), MARK_KEYS, false)
                {
                    seen.push((key.clone(), i, meant, why, 1));
                }
            }
        }
        for (key, i, meant, why, n) in seen {
            warn(format!("markers[{i}].{key}"), meant, why, n);
        }
        warnings
    }

    /// The config as a JSON value in the contract's layout.
    pub fn to_json_value(&self) -> Value {
        let c = &self.camera;
        let w = &self.working_range;
        json!({
            "format": CONSTELLATION_FORMAT,
            "name": self.name,
            "description": self.description,
            "marker": { "appearance": self.marker.appearance.as_str(), "diameter_mm": self.marker.diameter_mm },
            "markers": self.markers.iter().map(|m| json!({
                "id": m.id,
                "position_mm": [m.position_mm.x, m.position_mm.y, m.position_mm.z],
                "normal": [m.normal.x, m.normal.y, m.normal.z],
            })).collect::<Vec<_>>(),
            "camera": c.to_json_value(),
            "working_range": {
                "distance_mm": w.distance_mm,
                "max_tilt_deg": w.max_tilt_deg,
                "roll_deg": w.roll_deg,
                "max_off_axis_deg": w.max_off_axis_deg,
            },
        })
    }

    /// The marker with this id.
    pub fn marker(&self, id: u32) -> Option<&Marker> {
        self.markers.iter().find(|m| m.id == id)
    }

    /// A stable 64-bit fingerprint of everything that changes what images of
    /// this constellation look like geometrically (marks, camera, working
    /// range), as 16 hex digits. Models store it to refuse another constellation.
    pub fn fingerprint(&self) -> String {
        let mut v = self.to_json_value();
        if let Some(o) = v.as_object_mut() {
            o.remove("name");
            o.remove("description");
        }
        // FNV-1a over the canonical (sorted-key, shortest-float) serialisation.
        let text = v.to_string();
        let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
        for byte in text.bytes() {
            hash ^= u64::from(byte);
            hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
        format!("{hash:016x}")
    }

    /// How `other` describes other geometry than `self`: `None` when both
    /// have the same [`fingerprint`](Self::fingerprint), else the fields
    /// that differ (`markers`, `marker`, `camera`, `working_range`, joined
    /// by commas; "their geometry" when none of them does).
    pub fn geometry_difference(&self, other: &Constellation) -> Option<String> {
        if self.fingerprint() == other.fingerprint() {
            return None;
        }
        let differs: Vec<&str> = [
            (self.markers != other.markers, "markers"),
            (self.marker != other.marker, "marker"),
            (self.camera != other.camera, "camera"),
            (self.working_range != other.working_range, "working_range"),
        ]
        .iter()
        .filter(|(d, _)| *d)
        .map(|(_, f)| *f)
        .collect();
        Some(if differs.is_empty() {
            "their geometry".to_string()
        } else {
            differs.join(", ")
        })
    }
}

/// The keys of the contract's config, per object.
const ROOT_KEYS: &[&str] = &[
    "format",
    "name",
    "description",
    "marker",
    "markers",
    "camera",
    "working_range",
];
const MARKER_STYLE_KEYS: &[&str] = &["appearance", "diameter_mm"];
const MARK_KEYS: &[&str] = &["id", "position_mm", "normal"];
const CAMERA_KEYS: &[&str] = &["width", "height", "fx", "fy", "cx", "cy", "distortion"];
const WORKING_RANGE_KEYS: &[&str] = &[
    "distance_mm",
    "max_tilt_deg",
    "roll_deg",
    "max_off_axis_deg",
];

/// OpenCV's (calibration files, `cv::FileStorage`) and ROS `camera_info`'s
/// names for our camera fields, lower case without `_`, and what they are
/// in a config.
const OPENCV_NAMES: &[(&str, &str)] = &[
    ("distortioncoefficients", "`camera.distortion`"),
    ("distcoeffs", "`camera.distortion`"),
    ("distcoeff", "`camera.distortion`"),
    ("distortioncoeffs", "`camera.distortion`"),
    ("d", "`camera.distortion`"),
    ("cameramatrix", CAMERA_MATRIX),
    ("intrinsicmatrix", CAMERA_MATRIX),
    ("intrinsics", CAMERA_MATRIX),
    ("k", CAMERA_MATRIX),
    ("imagewidth", "`camera.width`"),
    ("imageheight", "`camera.height`"),
];

/// What a camera matrix is in a config.
const CAMERA_MATRIX: &str = "`camera.fx`, `camera.fy`, `camera.cx` and `camera.cy` (the camera \
matrix's entries; `itertag camera show FILE` prints a calibration file's camera as a config's)";

/// The unit suffixes of the contract's keys and the ones a user might use instead.
const UNIT_SUFFIXES: &[&str] = &["_mm", "_deg", "_rad", "_px", "_cm", "_m"];

/// A key as compared: lower case, `-` and spaces as `_`.
fn normalised(key: &str) -> String {
    key.trim()
        .chars()
        .map(|c| match c {
            '-' | ' ' => '_',
            c => c.to_ascii_lowercase(),
        })
        .collect()
}

/// A key without its unit suffix.
fn stem(key: &str) -> &str {
    UNIT_SUFFIXES
        .iter()
        .find_map(|s| key.strip_suffix(s).filter(|k| !k.is_empty()))
        .unwrap_or(key)
}

/// The optimal-string-alignment distance (Levenshtein with adjacent
/// transpositions), on bytes.
fn edit_distance(a: &str, b: &str) -> usize {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    let mut rows = vec![vec![0usize; b.len() + 1]; a.len() + 1];
    for (i, row) in rows.iter_mut().enumerate() {
        row[0] = i;
    }
    for (j, cell) in rows[0].iter_mut().enumerate() {
        *cell = j;
    }
    for i in 1..=a.len() {
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut d = (rows[i - 1][j] + 1)
                .min(rows[i][j - 1] + 1)
                .min(rows[i - 1][j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                d = d.min(rows[i - 2][j - 2] + 1);
            }
            rows[i][j] = d;
        }
    }
    rows[a.len()][b.len()]
}

/// What an unknown `key` of the object whose keys are `known` probably
/// meant (quoted with the object's path `prefix`: `""` for the root,
/// `camera.`, `markers[3].`), and why we think so; `None` for a known key
/// or one that resembles none. `opencv`: also look for OpenCV's names.
fn near_miss(
    key: &str,
    prefix: &str,
    known: &[&str],
    opencv: bool,
) -> Option<(String, &'static str)> {
    if known.contains(&key) {
        return None;
    }
    let quoted = |k: &str| format!("`{prefix}{k}`");
    let n = normalised(key);
    if opencv {
        let squashed: String = n.chars().filter(|&c| c != '_').collect();
        if let Some((_, ours)) = OPENCV_NAMES.iter().find(|(name, _)| *name == squashed) {
            return Some(((*ours).to_string(), "OpenCV's name for it"));
        }
    }
    if let Some(k) = known
        .iter()
        .find(|k| normalised(k) == n || stem(&normalised(k)) == stem(&n))
    {
        return Some((
            quoted(k),
            "the same key with another case, unit or separator",
        ));
    }
    if key.len() < 2 {
        return None;
    }
    let scored: Vec<(usize, &str)> = known
        .iter()
        .map(|k| (edit_distance(&n, k), *k))
        .filter(|&(d, k)| d <= if n.len().min(k.len()) <= 4 { 1 } else { 2 })
        .collect();
    let best = scored.iter().map(|s| s.0).min()?;
    let meant: Vec<String> = scored
        .iter()
        .filter(|s| s.0 == best)
        .map(|s| quoted(s.1))
        .collect();
    Some((meant.join(" or "), "a misspelling"))
}

/// A key of a config that is probably a mistake: it is not in the contract
/// (so it is ignored) but resembles one that is. See
/// [`Constellation::key_warnings`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigWarning {
    /// The config file.
    pub path: PathBuf,
    /// The key as found, with its dotted path (`camera.distortion_coefficients`,
    /// `markers[2].nromal`).
    pub key: String,
    /// What it probably meant, quoted (`` `camera.distortion` ``).
    pub meant: String,
    /// Why we think so (`OpenCV's name for it`, `a misspelling`, ...).
    pub why: &'static str,
    /// In how many marks the key appears (1 outside `markers`).
    pub occurrences: usize,
}

impl fmt::Display for ConfigWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: key `{}` is not part of {CONSTELLATION_FORMAT} and is ignored: did you mean {} ({})?",
            self.path.display(),
            self.key,
            self.meant,
            self.why
        )?;
        if self.occurrences > 1 {
            write!(f, " (in {} marks)", self.occurrences)?;
        }
        Ok(())
    }
}

/// Where config warnings go; see [`set_warning_handler`].
static WARNING_HANDLER: RwLock<fn(&ConfigWarning)> = RwLock::new(warn_on_stderr);

/// The warnings already handed to the handler (file and key), so each is
/// given once per process however often its file is read.
static WARNED: Mutex<BTreeSet<(PathBuf, String)>> = Mutex::new(BTreeSet::new());

/// The default warning handler: `warning: ...` on standard error, the
/// stream every itertag command reports warnings on.
fn warn_on_stderr(warning: &ConfigWarning) {
    eprintln!("warning: {warning}");
}

/// Replaces what is done with each [`ConfigWarning`] of the configs this
/// process reads (by default it is printed as `warning: ...` on standard
/// error): a GUI can show them, a library caller silence them
/// (`set_warning_handler(|_| {})`). Each warning (file and key) reaches the
/// handler once per process.
pub fn set_warning_handler(handler: fn(&ConfigWarning)) {
    if let Ok(mut h) = WARNING_HANDLER.write() {
        *h = handler;
    }
}

/// Hands the warnings not given before to the handler.
fn emit_warnings(warnings: Vec<ConfigWarning>) {
    if warnings.is_empty() {
        return;
    }
    let handler = WARNING_HANDLER
        .read()
        .map_or(warn_on_stderr as fn(&ConfigWarning), |h| *h);
    for w in warnings {
        let fresh = WARNED.lock().map_or(true, |mut seen| {
            seen.insert((w.path.clone(), w.key.clone()))
        });
        if fresh {
            handler(&w);
        }
    }
}

/// A number for a message: plain when moderate, else in exponent form
/// (`1e30`, not thirty-one digits), at most 4 significant decimals.
fn short(v: f64) -> String {
    let a = v.abs();
    let text = if a == 0.0 || (1e-3..1e7).contains(&a) {
        format!("{v:.4}")
    } else {
        format!("{v:.3e}")
    };
    // Trailing zeros of the mantissa: 1.500 -> 1.5, 2.000e30 -> 2e30.
    let (mantissa, exponent) = match text.find('e') {
        Some(i) => text.split_at(i),
        None => (text.as_str(), ""),
    };
    let mantissa = if mantissa.contains('.') {
        mantissa.trim_end_matches('0').trim_end_matches('.')
    } else {
        mantissa
    };
    format!("{mantissa}{exponent}")
}

/// The median of `values` (the upper one of an even count); `values` non-empty, finite.
fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// The rules that make a config describe something a camera can see (the
/// per-field rules hold already): marks not absurdly far apart for their
/// size, marks big enough to see at the nearest distance, the camera
/// outside the part there, and the part fitting the view at the farthest.
/// Every comparison is written so that an overflow (inf) or NaN fails it
/// (`let ok = x <= limit; if !ok`).
fn check_visible(
    path: &Path,
    style: &MarkerStyle,
    markers: &[Marker],
    camera: &Camera,
    range: &WorkingRange,
) -> Result<()> {
    let d = style.diameter_mm;
    let [near, far] = range.distance_mm;
    let found_range = format!("found [{}, {}]", short(near), short(far));
    let middle = Point3::new(
        median(markers.iter().map(|m| m.position_mm.x).collect()),
        median(markers.iter().map(|m| m.position_mm.y).collect()),
        median(markers.iter().map(|m| m.position_mm.z).collect()),
    );
    let spread_mm = MAX_SPREAD_DIAMETERS * d;
    for (i, m) in markers.iter().enumerate() {
        let off = (m.position_mm - middle).norm();
        let near_the_others = off <= spread_mm;
        if !near_the_others {
            return Err(CoreError::invalid(
                path,
                format!("markers[{i}].position_mm"),
                format!(
                    "a mark within {} diameters ({} mm) of the middle of the marks ([{}, {}, {}] mm, their median): \
                     marks so far apart for their size are never seen in one image; mark {} is {} mm from it",
                    short(MAX_SPREAD_DIAMETERS),
                    short(spread_mm),
                    short(middle.x),
                    short(middle.y),
                    short(middle.z),
                    m.id,
                    short(off)
                ),
            ));
        }
    }
    // A mark must be seen both ways; the part must fit both ways.
    let (focal_min, focal_max) = (camera.fx.min(camera.fy), camera.fx.max(camera.fy));
    let mark_px = d * focal_min / near;
    let big_enough = mark_px >= MIN_MARK_PX;
    if !big_enough {
        return Err(CoreError::invalid(
            path,
            "marker.diameter_mm",
            format!(
                "a mark at least {MIN_MARK_PX} px across at the nearest working distance ({} mm, \
                 camera focal length {} px), found {} mm: {} px",
                short(near),
                short(focal_min),
                short(d),
                short(mark_px)
            ),
        ));
    }
    let radii: Vec<f64> = markers
        .iter()
        .map(|m| m.position_mm.coords.norm())
        .collect();
    let part_radius = median(radii);
    let outside_the_part = near > part_radius;
    if !outside_the_part {
        return Err(CoreError::invalid(
            path,
            "working_range.distance_mm",
            format!(
                "a nearest distance beyond most of the part (more than {} mm, the median distance of \
                 the marks from the object origin): nearer, the camera is inside the part or the \
                 part behind it; {found_range}",
                short(part_radius)
            ),
        ));
    }
    let mut span = 0.0f64;
    for (i, a) in markers.iter().enumerate() {
        for b in &markers[i + 1..] {
            span = span.max((a.position_mm - b.position_mm).norm());
        }
    }
    let diagonal_px = f64::from(camera.width).hypot(f64::from(camera.height));
    let part_px = span * focal_max / far;
    let fits = part_px <= MAX_PART_VIEWS * diagonal_px;
    if !fits {
        return Err(CoreError::invalid(
            path,
            "working_range.distance_mm",
            format!(
                "a farthest distance at which the part fits the view: there its {} mm span is {} px \
                 across, more than {} image diagonals ({} px); {found_range}",
                short(span),
                short(part_px),
                short(MAX_PART_VIEWS),
                short(MAX_PART_VIEWS * diagonal_px)
            ),
        ));
    }
    Ok(())
}

/// The config's `markers`: at least [`MIN_MARKERS`], each with a positive
/// id (unique), a position and an optional normal (default +z).
fn markers_field(root: &Node<'_>, path: &Path) -> Result<Vec<Marker>> {
    root.required("markers", |list| {
        let markers = list.each(|_, m| {
            let id = m.required("id", |n| n.positive_u32())?;
            let position_mm = m.required("position_mm", |n| n.f64_array::<3>())?;
            let normal = m
                .optional("normal", |n| {
                    let v = Vector3::from(n.f64_array::<3>()?);
                    // Huge components overflow the norm: scale them first.
                    let v = if v.amax() > 1e100 { v / v.amax() } else { v };
                    Unit::try_new(v, 1e-9).ok_or_else(|| n.error("a non-zero vector"))
                })?
                .unwrap_or_else(Vector3::z_axis);
            Ok(Marker {
                id,
                position_mm: Point3::from(position_mm),
                normal,
            })
        })?;
        if markers.len() < MIN_MARKERS {
            return Err(list.error_msg(format!(
                "at least {MIN_MARKERS} markers (a pose needs {MIN_MARKERS}), found {}",
                markers.len()
            )));
        }
        let mut seen = BTreeSet::new();
        for (i, m) in markers.iter().enumerate() {
            if !seen.insert(m.id) {
                return Err(CoreError::invalid(
                    path,
                    format!("markers[{i}].id"),
                    format!("a unique id, but id {} is used twice", m.id),
                ));
            }
        }
        Ok(markers)
    })
}

/// Marks at least one diameter apart (centre to centre).
fn check_spacing(path: &Path, marker: &MarkerStyle, markers: &[Marker]) -> Result<()> {
    let diameter = marker.diameter_mm;
    for (i, a) in markers.iter().enumerate() {
        for b in &markers[i + 1..] {
            if (a.position_mm - b.position_mm).norm() < diameter {
                return Err(CoreError::invalid(
                    path,
                    format!("markers[{i}].position_mm"),
                    format!(
                        "marks at least one diameter ({diameter} mm) apart, but marks {} and {} overlap",
                        a.id, b.id
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The config's `camera`: image size, focal lengths, principal point and
/// optional distortion.
fn camera_field(root: &Node<'_>) -> Result<Camera> {
    root.required("camera", |c| {
        let dim = |key: &str| {
            c.required(key, |n| {
                let v = n.positive_u32()?;
                if v > MAX_IMAGE_SIDE_PX {
                    Err(n.error("an image size from 1 to 32768 pixels"))
                } else {
                    Ok(v)
                }
            })
        };
        Ok(Camera {
            width: dim("width")?,
            height: dim("height")?,
            fx: c.required("fx", |n| n.positive_f64())?,
            fy: c.required("fy", |n| n.positive_f64())?,
            cx: c.required("cx", |n| n.f64())?,
            cy: c.required("cy", |n| n.f64())?,
            distortion: c
                .optional("distortion", |n| n.f64_array::<5>())?
                .unwrap_or([0.0; 5]),
        })
    })
}

/// The config's `working_range`: distances, tilt, roll and off-axis angle.
fn working_range_field(root: &Node<'_>) -> Result<WorkingRange> {
    root.required("working_range", |w| {
        let distance_mm = w.required("distance_mm", |n| {
            let r = n.range()?;
            if r[0] <= 0.0 {
                Err(n.error("a range of positive distances"))
            } else {
                Ok(r)
            }
        })?;
        Ok(WorkingRange {
            distance_mm,
            max_tilt_deg: w.required("max_tilt_deg", |n| n.f64_in(0.0, MAX_ANGLE_DEG))?,
            roll_deg: w.required("roll_deg", |n| {
                let r = n.range()?;
                if r[0] < -360.0 || r[1] > 360.0 {
                    Err(n.error("a range within [-360, 360] degrees"))
                } else {
                    Ok(r)
                }
            })?,
            max_off_axis_deg: w.required("max_off_axis_deg", |n| n.f64_in(0.0, MAX_ANGLE_DEG))?,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn knuckle() -> Value {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/knuckle.json");
        serde_json::from_str(&std::fs::read_to_string(path).expect("config")).expect("json")
    }

    #[test]
    fn geometry_difference_names_the_fields_that_differ_and_ignores_the_name() {
        let path = Path::new("k.json");
        let a = Constellation::from_json_value(&knuckle(), path).expect("knuckle");
        let mut renamed = a.clone();
        renamed.name = "another_name".into();
        renamed.description = "other words".into();
        assert_eq!(a.geometry_difference(&renamed), None);
        let mut moved = a.clone();
        moved.markers[0].position_mm[0] += 1.0;
        moved.camera.fx += 10.0;
        assert_eq!(
            a.geometry_difference(&moved).as_deref(),
            Some("markers, camera")
        );
    }

    /// The error of `value` read as `p.json`, which must name the file and `field`.
    fn error_at(value: &Value, field: &str) -> String {
        let e = Constellation::from_json_value(value, Path::new("p.json"))
            .expect_err("an absurd config")
            .to_string();
        assert!(
            e.starts_with(&format!("p.json: field `{field}`: expected")),
            "{e}"
        );
        e
    }

    #[test]
    fn a_mark_absurdly_far_from_the_others_is_refused_by_name() {
        for far in [1e6, 1e9, 1e30, 1e300] {
            let mut v = knuckle();
            v["markers"][3]["position_mm"] = json!([far, 0.0, 0.0]);
            let e = error_at(&v, "markers[3].position_mm");
            assert!(e.contains("within 1000 diameters (8000 mm)"), "{e}");
            assert!(!e.contains("000000000"), "numbers in short form: {e}");
        }
        // Both far marks of a four-mark layout: the median lies between
        // them and the rest, and the first mark is named.
        let mut v = knuckle();
        v["markers"][0]["position_mm"] = json!([0.0, 0.0, 1e12]);
        v["markers"][1]["position_mm"] = json!([0.0, 20.0, 1e12]);
        error_at(&v, "markers[0].position_mm");
        // 900 diameters is allowed (the part then does not fit the view
        // at the farthest distance, which is named instead).
        let mut v = knuckle();
        v["markers"][3]["position_mm"] = json!([7000.0, 0.0, 0.0]);
        let e = error_at(&v, "working_range.distance_mm");
        assert!(
            e.contains("fits the view") && e.contains("found [500, 1000]"),
            "{e}"
        );
    }

    #[test]
    fn a_working_range_with_the_camera_inside_the_part_is_refused() {
        for range in [[1.0, 2.0], [13.0, 26.0], [50.0, 600.0]] {
            let mut v = knuckle();
            v["working_range"]["distance_mm"] = json!(range);
            let e = error_at(&v, "working_range.distance_mm");
            assert!(e.contains("beyond most of the part"), "{e}");
            assert!(
                e.contains(&format!("found [{}, {}]", range[0], range[1])),
                "{e}"
            );
        }
        let mut v = knuckle();
        v["working_range"]["distance_mm"] = json!([100.0, 600.0]);
        Constellation::from_json_value(&v, Path::new("p.json")).expect("the camera outside");
    }

    #[test]
    fn marks_too_small_to_see_and_parts_too_big_for_the_view_are_refused() {
        let mut v = knuckle();
        v["working_range"]["distance_mm"] = json!([1e9, 2e9]);
        let e = error_at(&v, "marker.diameter_mm");
        assert!(e.contains("at least 0.5 px") && e.contains("1e9 mm"), "{e}");
        let mut v = knuckle();
        v["camera"]["fx"] = json!(1e-6);
        error_at(&v, "marker.diameter_mm");
        let mut v = knuckle();
        v["camera"]["fx"] = json!(1e300);
        let e = error_at(&v, "working_range.distance_mm");
        assert!(e.contains("fits the view"), "{e}");
        let mut v = knuckle();
        v["camera"]["width"] = json!(1);
        v["camera"]["height"] = json!(1);
        error_at(&v, "working_range.distance_mm");
    }

    #[test]
    fn huge_normals_are_directions_and_tiny_ones_are_refused() {
        let mut v = knuckle();
        v["markers"][0]["normal"] = json!([1e300, 0.0, 1e300]);
        let c = Constellation::from_json_value(&v, Path::new("p.json")).expect("valid");
        let n = c.markers[0].normal;
        assert!(
            (n.x - n.z).abs() < 1e-12 && (n.norm() - 1.0).abs() < 1e-12,
            "{n:?}"
        );
        v["markers"][0]["normal"] = json!([1e-300, 0.0, 0.0]);
        error_at(&v, "markers[0].normal");
    }

    #[test]
    fn every_shipped_and_fixture_config_keeps_passing() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        for name in [
            "configs/knuckle.json",
            "configs/pipe_flange.json",
            "configs/bridging_link.json",
            "configs/checks/four_plate.json",
            "configs/checks/nine_dark.json",
            "tests/fixtures/four_dots_video/constellation.json",
        ] {
            let path = root.join(name);
            let text = std::fs::read_to_string(&path).expect(name);
            let value: Value = serde_json::from_str(&text).expect(name);
            assert_eq!(Constellation::key_warnings(&value, &path), vec![], "{name}");
            Constellation::from_json_value(&value, &path).expect(name);
        }
    }

    fn warnings_of(value: &Value) -> Vec<String> {
        Constellation::key_warnings(value, Path::new("p.json"))
            .iter()
            .map(ToString::to_string)
            .collect()
    }

    #[test]
    fn opencv_names_and_misspelt_keys_are_warned_and_other_keys_are_not() {
        let mut v = knuckle();
        assert!(warnings_of(&v).is_empty());
        v["camera"]["distortion_coefficients"] = json!([0.1, 0.0, 0.0, 0.0, 0.0]);
        v["camera_matrix"] = json!({"rows": 3});
        v["camera"]["hieght"] = json!(576);
        v["marker"]["diameter"] = json!(8);
        v["working_range"]["max_tilt_rad"] = json!(0.5);
        v["markers"][1]["nromal"] = json!([0, 0, 1]);
        v["markers"][2]["nromal"] = json!([0, 0, 1]);
        v["comment"] = json!("free text is allowed");
        v["camera"]["serial"] = json!("A123");
        v["markers"][0]["label"] = json!("top");
        let w = warnings_of(&v);
        let expected = [
            "p.json: key `camera_matrix` is not part of itertag-constellation/1 and is ignored: did you mean `camera.fx`, `camera.fy`, `camera.cx` and `camera.cy`",
            "p.json: key `marker.diameter` is not part of itertag-constellation/1 and is ignored: did you mean `marker.diameter_mm` (the same key with another case, unit or separator)?",
            "p.json: key `camera.distortion_coefficients` is not part of itertag-constellation/1 and is ignored: did you mean `camera.distortion` (OpenCV's name for it)?",
            "p.json: key `camera.hieght` is not part of itertag-constellation/1 and is ignored: did you mean `camera.height` (a misspelling)?",
            "p.json: key `working_range.max_tilt_rad` is not part of itertag-constellation/1 and is ignored: did you mean `working_range.max_tilt_deg`",
            "p.json: key `markers[1].nromal` is not part of itertag-constellation/1 and is ignored: did you mean `markers[1].normal` (a misspelling)? (in 2 marks)",
        ];
        assert_eq!(w.len(), expected.len(), "{w:#?}");
        for e in expected {
            assert!(w.iter().any(|w| w.starts_with(e)), "{e}\nnot in {w:#?}");
        }
    }

    #[test]
    fn short_keys_need_a_closer_match() {
        let known = CAMERA_KEYS;
        assert!(near_miss("f", "camera.", known, true).is_none());
        assert!(near_miss("FX", "camera.", known, true).is_some());
        assert!(near_miss("id2", "", MARK_KEYS, false).is_some());
        assert!(near_miss("note", "", ROOT_KEYS, true).is_none());
        assert!(near_miss("x", "", ROOT_KEYS, false).is_none());
        let (meant, _) = near_miss("marks", "", ROOT_KEYS, true).expect("near");
        assert_eq!(meant, "`marker` or `markers`");
        assert_eq!(edit_distance("hieght", "height"), 1);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("kitten", "sitting"), 3);
    }

    #[test]
    fn numbers_in_messages_are_short() {
        assert_eq!(short(450.0), "450");
        assert_eq!(short(1e30), "1e30");
        assert_eq!(short(-2.5e-9), "-2.5e-9");
        assert_eq!(short(0.000_23), "2.3e-4");
        assert_eq!(short(0.0), "0");
        assert_eq!(short(1234.56789), "1234.5679");
    }
}
