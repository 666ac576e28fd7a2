//! One scene: everything about an image that repeats share (pose, lighting,
//! clutter, occluders), drawn from the pose group's random stream.

use itertag_core::{Appearance, Constellation, Rng};
use nalgebra::{Isometry3, Vector3};

use crate::body::{Body, bounds};

/// A soft round or elongated specular glint on a face, in face coordinates.
#[derive(Debug, Clone)]
pub(crate) struct Glint {
    pub(crate) face: usize,
    pub(crate) uv: [f64; 2],
    /// Major semi-axis, mm.
    pub(crate) size_mm: f64,
    /// Major / minor axis ratio, >= 1.
    pub(crate) elongation: f64,
    /// Orientation of the major axis in the image, radians.
    pub(crate) angle: f64,
    /// Peak added radiance (1 = saturation).
    pub(crate) intensity: f32,
}

/// Share of stains and dust spots that are plain round discs.
const ROUND_SPOT_SHARE: f64 = 0.2;

/// A spot on a face (stain, dust, drilled dimple), in face coordinates.
#[derive(Debug, Clone)]
pub(crate) struct Spot {
    pub(crate) face: usize,
    pub(crate) uv: [f64; 2],
    pub(crate) radius_mm: f64,
    /// Multiplicative change of reflectance at the centre (-1 .. +inf).
    pub(crate) strength: f32,
    /// Soft edge width, mm.
    pub(crate) softness_mm: f64,
    /// Outline: `(elongation >= 1, orientation rad, lumpiness 0..1, phase rad)`.
    /// Dirt and oxidation are irregular; a share of spots stays round, as
    /// hard negatives only geometry can reject.
    pub(crate) shape: (f64, f64, f64, f64),
}

/// Background shapes, in image coordinates.
#[derive(Debug, Clone)]
pub(crate) enum Clutter {
    /// A rotated rectangle (panel, bracket).
    Panel {
        centre: [f64; 2],
        half: [f64; 2],
        angle: f64,
        level: f32,
    },
    /// A disc (bolt head, hole, lamp reflection).
    Disc {
        centre: [f64; 2],
        radius: f64,
        level: f32,
    },
    /// A bar with cylindrical shading (pipe, cable).
    Bar {
        a: [f64; 2],
        b: [f64; 2],
        half_width: f64,
        level: f32,
    },
}

/// A tool or manipulator arm in front of the scene: a capsule in image space.
#[derive(Debug, Clone)]
pub(crate) struct Occluder {
    pub(crate) a: [f64; 2],
    pub(crate) b: [f64; 2],
    pub(crate) half_width: f64,
    pub(crate) level: f32,
    /// Signed position (-1..1 across the width) of its specular stripe.
    pub(crate) stripe_at: f64,
    pub(crate) stripe_level: f32,
}

impl Occluder {
    /// Distance from an image point to the capsule's axis, and the signed
    /// offset across it (for shading).
    pub(crate) fn distance(&self, x: f64, y: f64) -> (f64, f64) {
        let (ax, ay) = (self.b[0] - self.a[0], self.b[1] - self.a[1]);
        let len2 = (ax * ax + ay * ay).max(1e-12);
        let t = (((x - self.a[0]) * ax + (y - self.a[1]) * ay) / len2).clamp(0.0, 1.0);
        let (px, py) = (self.a[0] + t * ax - x, self.a[1] + t * ay - y);
        let side = (ax * (y - self.a[1]) - ay * (x - self.a[0])).signum();
        let d = (px * px + py * py).sqrt();
        (d, side * d)
    }

    /// Draws an occluder in a `w` x `h` image: from a point just outside a
    /// random border, usually towards the part's image centre `centre_px`.
    pub(crate) fn draw(
        w: f64,
        h: f64,
        centre_px: Option<nalgebra::Point2<f64>>,
        bright: bool,
        rng: &mut Rng,
    ) -> Occluder {
        let side = rng.below(4);
        let s = rng.uniform();
        let a = match side {
            0 => [s * w, -20.0],
            1 => [w + 20.0, s * h],
            2 => [s * w, h + 20.0],
            _ => [-20.0, s * h],
        };
        let target = match centre_px {
            Some(c) if rng.chance(0.8) => [
                c.x + rng.range(-0.25, 0.25) * w,
                c.y + rng.range(-0.25, 0.25) * h,
            ],
            _ => [rng.range(0.0, w), rng.range(0.0, h)],
        };
        let reach = rng.range(0.6, 1.1);
        let b = [
            a[0] + (target[0] - a[0]) * reach,
            a[1] + (target[1] - a[1]) * reach,
        ];
        Occluder {
            a,
            b,
            half_width: rng.range(0.03, 0.12) * w,
            level: if bright {
                rng.range(0.02, 0.2)
            } else {
                rng.range(0.1, 0.6)
            } as f32,
            stripe_at: rng.range(-0.7, 0.7),
            stripe_level: rng.range(0.0, if bright { 0.6 } else { 0.4 }) as f32,
        }
    }
}

/// How the marks look in this scene.
#[derive(Debug, Clone)]
pub(crate) enum MarkLook {
    /// Retro-reflective: radiance (often above saturation) and halo.
    Bright {
        radiance: f32,
        halo_amplitude: f32,
        /// Halo width as a fraction of the mark radius.
        halo_width: f64,
    },
    /// Engraving: fractional darkening and edge softness (fraction of radius).
    Dark { depth: f32, softness: f64 },
}

/// Everything repeats of one pose share.
#[derive(Debug, Clone)]
pub(crate) struct Scene {
    pub(crate) object_to_camera: Isometry3<f64>,
    pub(crate) exposure: f32,
    pub(crate) ambient: f32,
    /// Direction towards the key light, camera frame.
    pub(crate) light: Vector3<f64>,
    pub(crate) sheen: f32,
    pub(crate) shininess: i32,
    pub(crate) background_level: f32,
    pub(crate) background_contrast: f32,
    pub(crate) background_scale: f32,
    pub(crate) background_seed: u32,
    pub(crate) clutter: Vec<Clutter>,
    pub(crate) glints: Vec<Glint>,
    pub(crate) spots: Vec<Spot>,
    pub(crate) occluders: Vec<Occluder>,
    pub(crate) look: MarkLook,
    pub(crate) vignetting: f32,
    pub(crate) gamma: f32,
    /// Electrons at saturation (sets the shot noise).
    pub(crate) full_well: f32,
    /// Read noise as a fraction of full scale.
    pub(crate) read_noise: f32,
}

fn random_face_point(body: &Body, rng: &mut Rng, margin: f64) -> (usize, [f64; 2]) {
    for _ in 0..50 {
        let f = rng.below(body.faces.len());
        let (lo, hi) = bounds(&body.faces[f].outline);
        let uv = [rng.range(lo[0], hi[0]), rng.range(lo[1], hi[1])];
        if body.faces[f].inside_distance(uv) > margin {
            return (f, uv);
        }
    }
    (body.faces.len() - 1, [0.0, 0.0])
}

/// The scene's background clutter: panels, round things (about mark
/// size: the hard ones) and bars.
fn draw_clutter(
    constellation: &Constellation,
    background_level: f32,
    rng: &mut Rng,
) -> Vec<Clutter> {
    let cam = &constellation.camera;
    let (w, h) = (f64::from(cam.width), f64::from(cam.height));
    let d = constellation.marker.diameter_mm;
    let bright = constellation.marker.appearance == Appearance::Bright;
    let mut clutter = Vec::new();
    let n_clutter = 6 + rng.below(14);
    for _ in 0..n_clutter {
        let centre = [rng.range(0.0, w), rng.range(0.0, h)];
        let level = background_level * rng.range(0.3, 2.5) as f32;
        clutter.push(match rng.below(10) {
            0..=3 => Clutter::Panel {
                centre,
                half: [rng.range(10.0, w * 0.3), rng.range(10.0, h * 0.3)],
                angle: rng.range(0.0, std::f64::consts::PI),
                level,
            },
            4..=7 => {
                // Round things at about mark size are the hard ones.
                let radius =
                    rng.range(0.2, 3.0) * cam.fx * d / constellation.working_range.distance_mm[1];
                let level = if bright && rng.chance(0.4) {
                    rng.range(0.3, 1.5) as f32 // lamp reflections
                } else if !bright && rng.chance(0.6) {
                    background_level * rng.range(0.1, 0.6) as f32 // holes
                } else {
                    level
                };
                Clutter::Disc {
                    centre,
                    radius,
                    level,
                }
            }
            _ => {
                let angle = rng.range(0.0, std::f64::consts::PI);
                let len = rng.range(0.3, 1.2) * w;
                Clutter::Bar {
                    a: [centre[0] - len * angle.cos(), centre[1] - len * angle.sin()],
                    b: [centre[0] + len * angle.cos(), centre[1] + len * angle.sin()],
                    half_width: rng.range(3.0, 40.0),
                    level,
                }
            }
        });
    }
    clutter
}

/// Specular glints on the part's faces, beside the marks only.
fn draw_glints(constellation: &Constellation, body: &Body, rng: &mut Rng) -> Vec<Glint> {
    let d = constellation.marker.diameter_mm;
    let bright = constellation.marker.appearance == Appearance::Bright;
    let mut glints = Vec::new();
    let n_glints = if bright {
        2 + rng.below(8)
    } else {
        rng.below(5)
    };
    for _ in 0..n_glints {
        let (face, uv) = random_face_point(body, rng, 1.0);
        let size_mm = d * 0.5 * rng.range(0.5, 2.5);
        // A glint over a mark would hide it: keep them beside marks only.
        let p = body.faces[face].point(uv);
        if constellation
            .markers
            .iter()
            .any(|m| (m.position_mm - p).norm() < 3.0 * size_mm + d)
        {
            continue;
        }
        let elongation = if rng.chance(0.35) {
            rng.range(1.0, 1.3)
        } else {
            rng.range(1.3, 5.0)
        };
        glints.push(Glint {
            face,
            uv,
            size_mm,
            elongation,
            angle: rng.range(0.0, std::f64::consts::PI),
            intensity: if bright {
                rng.range(0.15, 2.0)
            } else {
                rng.range(0.05, 0.4)
            } as f32,
        });
    }
    glints
}

/// Spots (stains, pits, specks) on the part's faces, away from the marks.
fn draw_spots(constellation: &Constellation, body: &Body, rng: &mut Rng) -> Vec<Spot> {
    let d = constellation.marker.diameter_mm;
    let bright = constellation.marker.appearance == Appearance::Bright;
    let mut spots = Vec::new();
    let n_spots = if bright {
        rng.below(6)
    } else {
        6 + rng.below(14)
    };
    for _ in 0..n_spots {
        let (face, uv) = random_face_point(body, rng, 0.0);
        let near_mark = constellation.markers.iter().any(|m| {
            let q = body.faces[face].to_uv(&m.position_mm);
            ((q[0] - uv[0]).powi(2) + (q[1] - uv[1]).powi(2)).sqrt() < 1.2 * d
        });
        if near_mark {
            continue;
        }
        let radius_mm = d * 0.5 * rng.range(0.3, 1.6);
        spots.push(Spot {
            face,
            uv,
            radius_mm,
            strength: if bright {
                rng.range(0.5, 2.5)
            } else {
                -rng.range(0.1, 0.55)
            } as f32,
            softness_mm: radius_mm * rng.range(0.1, 0.6),
            shape: if rng.chance(ROUND_SPOT_SHARE) {
                (1.0, 0.0, 0.0, 0.0)
            } else {
                (
                    rng.range(1.0, 3.0),
                    rng.range(0.0, std::f64::consts::PI),
                    rng.range(0.1, 0.4),
                    rng.range(0.0, std::f64::consts::TAU),
                )
            },
        });
    }
    spots
}

impl MarkLook {
    /// The marks' look in one image: retro-reflective (`bright`) or
    /// engraved.
    fn draw(bright: bool, rng: &mut Rng) -> MarkLook {
        if bright {
            MarkLook::Bright {
                radiance: rng.range(0.75, 2.5) as f32,
                halo_amplitude: rng.range(0.03, 0.15) as f32,
                halo_width: rng.range(0.3, 1.0),
            }
        } else {
            MarkLook::Dark {
                depth: rng.range(0.2, 0.5) as f32,
                softness: rng.range(0.1, 0.35),
            }
        }
    }
}

impl Scene {
    /// Draws a scene for `constellation` at `object_to_camera`.
    pub(crate) fn draw(
        constellation: &Constellation,
        body: &Body,
        object_to_camera: Isometry3<f64>,
        occlusion_probability: f64,
        rng: &mut Rng,
    ) -> Scene {
        let cam = &constellation.camera;
        let (w, h) = (f64::from(cam.width), f64::from(cam.height));
        let bright = constellation.marker.appearance == Appearance::Bright;
        let exposure = if bright {
            rng.range(0.05, 0.16)
        } else {
            rng.range(0.5, 0.95)
        } as f32;
        let light = Vector3::new(rng.range(-0.8, 0.8), rng.range(-0.8, 0.8), -1.0).normalize();
        let background_level = if bright {
            rng.range(0.01, 0.10)
        } else {
            rng.range(0.12, 0.45)
        } as f32;

        let clutter = draw_clutter(constellation, background_level, rng);
        let glints = draw_glints(constellation, body, rng);
        let spots = draw_spots(constellation, body, rng);

        let mut occluders = Vec::new();
        if rng.chance(occlusion_probability) {
            let n = 1 + rng.below(2);
            let centre_px = cam.project(&(object_to_camera * nalgebra::Point3::origin()));
            for _ in 0..n {
                occluders.push(Occluder::draw(w, h, centre_px, bright, rng));
            }
        }

        let look = MarkLook::draw(bright, rng);

        Scene {
            object_to_camera,
            exposure,
            ambient: rng.range(0.2, 0.5) as f32,
            light,
            sheen: rng.range(0.0, if bright { 0.15 } else { 0.25 }) as f32,
            shininess: 8 + rng.below(40) as i32,
            background_level,
            background_contrast: rng.range(0.2, 0.7) as f32,
            background_scale: rng.range(20.0, 120.0) as f32,
            background_seed: rng.next_u64() as u32,
            clutter,
            glints,
            spots,
            occluders,
            look,
            vignetting: rng.range(0.1, 0.45) as f32,
            gamma: if bright {
                rng.range(1.0, 1.8)
            } else {
                rng.range(1.0, 2.2)
            } as f32,
            full_well: if bright {
                rng.range(500.0, 3000.0)
            } else {
                rng.range(1500.0, 6000.0)
            } as f32,
            read_noise: rng.range(0.002, 0.008) as f32,
        }
    }
}
