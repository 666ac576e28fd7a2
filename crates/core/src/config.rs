//! The constellation config (`itertag-constellation/1`): one JSON file per
//! use case holding the marks' geometry, the camera and the working range.
//!
//! [`Constellation::load`] reads and validates a file once; everything
//! downstream receives a [`Constellation`] that is known to be valid.

use std::collections::BTreeSet;
use std::path::Path;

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
    pub fn from_json_value(value: &Value, path: &Path) -> Result<Self> {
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
        let markers = root.required("markers", |list| {
            let markers = list.each(|_, m| {
                let id = m.required("id", |n| n.positive_u32())?;
                let position_mm = m.required("position_mm", |n| n.f64_array::<3>())?;
                let normal = m
                    .optional("normal", |n| {
                        let v = Vector3::from(n.f64_array::<3>()?);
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
        })?;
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
        let camera = root.required("camera", |c| {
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
        })?;
        let working_range = root.required("working_range", |w| {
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
                max_off_axis_deg: w
                    .required("max_off_axis_deg", |n| n.f64_in(0.0, MAX_ANGLE_DEG))?,
            })
        })?;
        Ok(Constellation {
            name,
            description,
            marker,
            markers,
            camera,
            working_range,
        })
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
}
