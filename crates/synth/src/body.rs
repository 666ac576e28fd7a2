//! The target body: planar faces derived from the constellation's marks.
//!
//! A config holds only the marks, so the renderer builds a plausible part
//! around them, for any constellation: marks are grouped by the plane they
//! lie on (same normal, same offset), each group becomes a face (the convex
//! hull of its marks, grown by a margin), and a base plate behind all faces
//! carries them, so steps, bosses and angled faces appear where the marks
//! are. Each face gets a fixed metal texture with scratches and drilled
//! holes: fixed per dataset (same seed, same part), as on a real part.

use itertag_core::geometry::convex_hull;
use itertag_core::{Appearance, Constellation, Rng};
use nalgebra::{Point3, Vector3};

use crate::noise::fractal_noise;

/// Two marks are on one face when their normals differ by less than this, degrees.
const SAME_PLANE_ANGLE_DEG: f64 = 3.0;
/// ... and their planes' offsets by less than this, mm.
const SAME_PLANE_OFFSET_MM: f64 = 1.5;
/// Most texels of all the body's textures together (128 MB of `f32`):
/// a part far larger than its marks gets coarser texels instead of an
/// allocation without bound. The shipped parts use about 3 million.
const MAX_BODY_TEXELS: usize = 1 << 25;
/// Most texels along one side of a face's texture.
const MAX_TEXTURE_SIDE: f64 = 8192.0;

/// A hole drilled into a face (bolt hole, pin hole), in face coordinates.
#[derive(Debug, Clone)]
pub(crate) struct Hole {
    pub(crate) centre_uv: [f64; 2],
    pub(crate) radius_mm: f64,
}

/// A texture raster over a face's bounding rectangle.
#[derive(Debug, Clone)]
pub(crate) struct Texture {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) min_uv: [f64; 2],
    pub(crate) mm_per_texel: f64,
    pub(crate) data: Vec<f32>,
}

impl Texture {
    /// Bilinear lookup at face coordinates (mm); clamps at the border.
    pub(crate) fn sample(&self, u: f64, v: f64) -> f32 {
        let x = ((u - self.min_uv[0]) / self.mm_per_texel).clamp(0.0, (self.width - 1) as f64);
        let y = ((v - self.min_uv[1]) / self.mm_per_texel).clamp(0.0, (self.height - 1) as f64);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (tx, ty) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let d = &self.data;
        let w = self.width;
        let top = d[y0 * w + x0] + (d[y0 * w + x1] - d[y0 * w + x0]) * tx;
        let bottom = d[y1 * w + x0] + (d[y1 * w + x1] - d[y1 * w + x0]) * tx;
        top + (bottom - top) * ty
    }

    /// Texel coordinates of face coordinates, for stamping.
    pub(crate) fn texel(&self, u: f64, v: f64) -> (f64, f64) {
        (
            (u - self.min_uv[0]) / self.mm_per_texel,
            (v - self.min_uv[1]) / self.mm_per_texel,
        )
    }
}

/// One planar face of the body, in object coordinates.
#[derive(Debug, Clone)]
pub(crate) struct Face {
    /// A point of the plane (the origin of face coordinates).
    pub(crate) origin: Point3<f64>,
    /// In-plane unit axes; `u x v = normal`.
    pub(crate) u: Vector3<f64>,
    pub(crate) v: Vector3<f64>,
    /// Outward unit normal.
    pub(crate) normal: Vector3<f64>,
    /// Convex outline, counter-clockwise in face coordinates (mm).
    pub(crate) outline: Vec<[f64; 2]>,
    /// Reflectance texture (linear, around the face's albedo).
    pub(crate) texture: Texture,
    pub(crate) holes: Vec<Hole>,
}

impl Face {
    /// Face coordinates of an object point.
    pub(crate) fn to_uv(&self, p: &Point3<f64>) -> [f64; 2] {
        let d = p - self.origin;
        [d.dot(&self.u), d.dot(&self.v)]
    }

    /// Object point of face coordinates.
    pub(crate) fn point(&self, uv: [f64; 2]) -> Point3<f64> {
        self.origin + self.u * uv[0] + self.v * uv[1]
    }

    /// Whether face coordinates lie inside the outline.
    pub(crate) fn contains(&self, uv: [f64; 2]) -> bool {
        let n = self.outline.len();
        (0..n).all(|i| {
            let a = self.outline[i];
            let b = self.outline[(i + 1) % n];
            (b[0] - a[0]) * (uv[1] - a[1]) - (b[1] - a[1]) * (uv[0] - a[0]) >= 0.0
        })
    }

    /// Distance from face coordinates to the outline (positive inside).
    pub(crate) fn inside_distance(&self, uv: [f64; 2]) -> f64 {
        let n = self.outline.len();
        (0..n)
            .map(|i| {
                let a = self.outline[i];
                let b = self.outline[(i + 1) % n];
                let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
                let len = (ex * ex + ey * ey).sqrt().max(1e-12);
                (ex * (uv[1] - a[1]) - ey * (uv[0] - a[0])) / len
            })
            .fold(f64::INFINITY, f64::min)
    }
}

/// The whole target body.
#[derive(Debug, Clone)]
pub(crate) struct Body {
    pub(crate) faces: Vec<Face>,
}

/// The hull of `points` grown by `margin` (Minkowski sum with an octagon,
/// chamfered corners as on a machined part).
fn grown_outline(points: &[[f64; 2]], margin: f64, sides: u32) -> Vec<[f64; 2]> {
    let mut pts = Vec::with_capacity(points.len() * sides as usize);
    for p in points {
        for k in 0..sides {
            let a = (f64::from(k) + 0.5) * std::f64::consts::TAU / f64::from(sides);
            pts.push([p[0] + margin * a.cos(), p[1] + margin * a.sin()]);
        }
    }
    convex_hull(pts)
}

fn face_axes(normal: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let x = Vector3::x();
    let mut u = x - normal * normal.dot(&x);
    if u.norm() < 1e-6 {
        let y = Vector3::y();
        u = y - normal * normal.dot(&y);
    }
    let u = u.normalize();
    (u, normal.cross(&u))
}

/// Brushed-metal reflectance around `albedo` with dataset-fixed scratches,
/// at `mm_per_texel` or coarser, so that it has at most `max_texels`
/// texels and [`MAX_TEXTURE_SIDE`] a side.
fn metal_texture(
    outline: &[[f64; 2]],
    mm_per_texel: f64,
    max_texels: usize,
    albedo: f32,
    rng: &mut Rng,
    appearance: Appearance,
) -> Texture {
    let min_u = outline.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min) - 2.0;
    let max_u = outline
        .iter()
        .map(|p| p[0])
        .fold(f64::NEG_INFINITY, f64::max)
        + 2.0;
    let min_v = outline.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min) - 2.0;
    let max_v = outline
        .iter()
        .map(|p| p[1])
        .fold(f64::NEG_INFINITY, f64::max)
        + 2.0;
    let (span_u, span_v) = (max_u - min_u, max_v - min_v);
    // The random draws below do not depend on the texel size, so a coarser
    // one changes nothing else.
    let mm_per_texel = mm_per_texel
        .max((span_u * span_v / max_texels as f64).sqrt())
        .max(span_u.max(span_v) / MAX_TEXTURE_SIDE);
    // `as` saturates (and gives 0 for NaN); the sides are at most
    // MAX_TEXTURE_SIDE + 2 for any finite outline, 1 for a broken one.
    let side =
        |span: f64| ((span / mm_per_texel).ceil() as usize).min(MAX_TEXTURE_SIDE as usize) + 1;
    let (width, height) = (side(span_u), side(span_v));
    let seed = rng.next_u64() as u32;
    let brush_angle = rng.range(0.0, std::f64::consts::PI) as f32;
    let (ca, sa) = (brush_angle.cos(), brush_angle.sin());
    let grain = rng.range(0.04, 0.10) as f32;
    let blotch = rng.range(0.05, 0.15) as f32;
    let mpt = mm_per_texel as f32;
    let mut data = vec![0.0f32; width * height];
    for y in 0..height {
        for x in 0..width {
            let (u, v) = (x as f32 * mpt, y as f32 * mpt);
            let (a, b) = (u * ca + v * sa, -u * sa + v * ca);
            let brushed = fractal_noise(a / 25.0, b / 0.35, seed, 2);
            let low = fractal_noise(u / 40.0, v / 40.0, seed ^ 0xabc, 3);
            data[y * width + x] = albedo * (1.0 + grain * brushed + blotch * low);
        }
    }
    let mut texture = Texture {
        width,
        height,
        min_uv: [min_u, min_v],
        mm_per_texel,
        data,
    };
    // Scratches: thin straight or slightly curved strokes, darker or brighter.
    let n_scratches = 6 + rng.below(14);
    for _ in 0..n_scratches {
        let len_mm = rng.range(4.0, 60.0);
        let start = [rng.range(min_u, max_u), rng.range(min_v, max_v)];
        let angle = rng.range(0.0, std::f64::consts::TAU);
        let bend = rng.range(-0.02, 0.02);
        let width_mm = rng.range(0.15, 0.6);
        let strength = match appearance {
            // On dark-mark parts scratches are mostly dark grooves: hard negatives.
            Appearance::Dark => rng.range(-0.45, 0.2),
            Appearance::Bright => rng.range(-0.3, 0.5),
        } as f32;
        stroke(&mut texture, start, angle, bend, len_mm, width_mm, strength);
    }
    texture
}

/// Multiplies the texture along a stroke by `1 + strength` (soft edged).
pub(crate) fn stroke(
    texture: &mut Texture,
    start: [f64; 2],
    angle: f64,
    bend_per_mm: f64,
    len_mm: f64,
    width_mm: f64,
    strength: f32,
) {
    let step = texture.mm_per_texel * 0.5;
    let steps = (len_mm / step).ceil() as usize;
    let (mut u, mut v, mut a) = (start[0], start[1], angle);
    let r_tex = (width_mm / texture.mm_per_texel * 0.5).max(0.5);
    let mut last: Option<(isize, isize)> = None;
    for _ in 0..steps {
        let (tx, ty) = texture.texel(u, v);
        let cell = (tx.round() as isize, ty.round() as isize);
        if last != Some(cell) {
            stamp_disc(texture, tx, ty, r_tex, strength, 1.0, ROUND);
            last = Some(cell);
        }
        u += step * a.cos();
        v += step * a.sin();
        a += bend_per_mm * step;
    }
}

/// The outline of a plain disc for [`stamp_disc`].
pub(crate) const ROUND: (f64, f64, f64, f64) = (1.0, 0.0, 0.0, 0.0);

/// Multiplies texels inside a soft disc (texel units) towards `1 + strength`,
/// never compounding beyond it; `softness` is the edge width in texels.
pub(crate) fn stamp_disc(
    texture: &mut Texture,
    cx: f64,
    cy: f64,
    radius: f64,
    strength: f32,
    softness: f64,
    shape: (f64, f64, f64, f64),
) {
    let (elongation, angle, lumpiness, phase) = shape;
    let (ca, sa) = (angle.cos(), angle.sin());
    let r_out = radius * (1.0 + lumpiness) + softness;
    let x0 = (cx - r_out).floor().max(0.0) as usize;
    let y0 = (cy - r_out).floor().max(0.0) as usize;
    let x1 = ((cx + r_out).ceil() as usize).min(texture.width.saturating_sub(1));
    let y1 = ((cy + r_out).ceil() as usize).min(texture.height.saturating_sub(1));
    if cx + r_out < 0.0 || cy + r_out < 0.0 {
        return;
    }
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            // Squash along the orientation, wobble the radius with angle.
            let (u, v) = (dx * ca + dy * sa, (-dx * sa + dy * ca) * elongation);
            let d = (u * u + v * v).sqrt();
            let theta = v.atan2(u);
            let r = radius
                * (1.0
                    + lumpiness
                        * (0.6 * (3.0 * theta + phase).sin()
                            + 0.4 * (5.0 * theta + 2.0 * phase).sin()));
            let w = ((r + softness - d) / (2.0 * softness).max(1e-6)).clamp(0.0, 1.0) as f32;
            if w > 0.0 {
                let t = &mut texture.data[y * texture.width + x];
                // Blend towards the stroke's value without compounding overlaps.
                *t *= 1.0 + strength * w * 0.6;
            }
        }
    }
}

impl Body {
    /// Builds the body of a constellation; features are drawn from `rng`.
    pub(crate) fn build(constellation: &Constellation, rng: &mut Rng) -> Body {
        let d = constellation.marker.diameter_mm;
        let appearance = constellation.marker.appearance;
        let mm_per_texel = (d / 10.0).clamp(0.15, 0.5);
        // Group marks by plane.
        let mut groups: Vec<(Vector3<f64>, f64, Vec<usize>)> = Vec::new();
        for (i, m) in constellation.markers.iter().enumerate() {
            let n = m.normal.into_inner();
            let offset = n.dot(&m.position_mm.coords);
            match groups.iter_mut().find(|(gn, go, _)| {
                gn.angle(&n).to_degrees() < SAME_PLANE_ANGLE_DEG
                    && (go - offset).abs() < SAME_PLANE_OFFSET_MM
            }) {
                Some(g) => g.2.push(i),
                None => groups.push((n, offset, vec![i])),
            }
        }
        // The faces and the base plate share the texel budget.
        let max_texels = MAX_BODY_TEXELS / (groups.len() + 1);
        let base_albedo = rng.range(0.45, 0.75) as f32;
        let mut faces = Vec::new();
        let margin = (3.0 * d).max(12.0);
        for (normal, offset, members) in &groups {
            let (u, v) = face_axes(normal);
            let origin = Point3::from(normal * *offset);
            let mut pts: Vec<[f64; 2]> = members
                .iter()
                .map(|&i| {
                    let p = constellation.markers[i].position_mm - origin;
                    [p.dot(&u), p.dot(&v)]
                })
                .collect();
            // A few extra points so a face is not a halo centred on its marks.
            let (lo, hi) = bounds(&pts);
            for _ in 0..2 + rng.below(3) {
                pts.push([
                    rng.range(lo[0] - margin, hi[0] + margin),
                    rng.range(lo[1] - margin, hi[1] + margin),
                ]);
            }
            let outline = grown_outline(&pts, margin, 8);
            let albedo = (f64::from(base_albedo) * rng.range(0.8, 1.2)) as f32;
            let texture =
                metal_texture(&outline, mm_per_texel, max_texels, albedo, rng, appearance);
            faces.push(Face {
                origin,
                u,
                v,
                normal: *normal,
                outline,
                texture,
                holes: Vec::new(),
            });
        }
        // Base plate: behind every mark, parallel to the object's x-y plane.
        let min_z = constellation
            .markers
            .iter()
            .map(|m| m.position_mm.z)
            .fold(f64::INFINITY, f64::min);
        let normal = Vector3::z();
        let (u, v) = face_axes(&normal);
        let origin = Point3::new(0.0, 0.0, min_z - rng.range(4.0, 12.0));
        let pts: Vec<[f64; 2]> = constellation
            .markers
            .iter()
            .map(|m| [m.position_mm.x, m.position_mm.y])
            .collect();
        let outline = grown_outline(&pts, (6.0 * d).max(25.0) * rng.range(1.0, 1.6), 16);
        let texture = metal_texture(
            &outline,
            mm_per_texel,
            max_texels,
            base_albedo * 0.9,
            rng,
            appearance,
        );
        faces.push(Face {
            origin,
            u,
            v,
            normal,
            outline,
            texture,
            holes: Vec::new(),
        });
        let mut body = Body { faces };
        body.drill_holes(constellation, rng);
        body
    }

    /// Drills holes of mark-like to bolt-like size, clear of every mark,
    /// and a central bore where the marks ring an empty centre (a flange).
    fn drill_holes(&mut self, constellation: &Constellation, rng: &mut Rng) {
        let d = constellation.marker.diameter_mm;
        let base = self.faces.len() - 1;
        for face in &mut self.faces {
            let on_face: Vec<[f64; 2]> = constellation
                .markers
                .iter()
                .map(|m| face.to_uv(&m.position_mm))
                .collect();
            let n = on_face.len() as f64;
            let centroid = [
                on_face.iter().map(|p| p[0]).sum::<f64>() / n,
                on_face.iter().map(|p| p[1]).sum::<f64>() / n,
            ];
            let clearance = on_face
                .iter()
                .map(|p| ((p[0] - centroid[0]).powi(2) + (p[1] - centroid[1]).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min);
            if clearance > 8.0 * d && face.contains(centroid) {
                face.holes.push(Hole {
                    centre_uv: centroid,
                    radius_mm: clearance - 3.0 * d,
                });
            }
        }
        for f in 0..self.faces.len() {
            let wanted = if f == base {
                4 + rng.below(6)
            } else {
                rng.below(3)
            };
            let mut placed = 0;
            for _attempt in 0..200 {
                if placed == wanted {
                    break;
                }
                let face = &self.faces[f];
                let radius_mm = d * 0.5 * rng.range(0.8, 4.5);
                let (lo, hi) = bounds(&face.outline);
                let uv = [rng.range(lo[0], hi[0]), rng.range(lo[1], hi[1])];
                if face.inside_distance(uv) < radius_mm + 1.0 {
                    continue;
                }
                let p = face.point(uv);
                let clear = constellation.markers.iter().all(|m| {
                    // Keep clear of marks on every face, measured in 3D and
                    // in the face plane (a hole under a raised face is fine).
                    (m.position_mm - p).norm() > radius_mm + 1.5 * d + 2.0 && {
                        let q = face.to_uv(&m.position_mm);
                        ((q[0] - uv[0]).powi(2) + (q[1] - uv[1]).powi(2)).sqrt()
                            > radius_mm + 1.5 * d + 2.0
                    }
                });
                let apart = face.holes.iter().all(|h| {
                    ((h.centre_uv[0] - uv[0]).powi(2) + (h.centre_uv[1] - uv[1]).powi(2)).sqrt()
                        > h.radius_mm + radius_mm + 2.0
                });
                if clear && apart {
                    self.faces[f].holes.push(Hole {
                        centre_uv: uv,
                        radius_mm,
                    });
                    placed += 1;
                }
            }
        }
    }
}

/// Bounding box of an outline.
pub(crate) fn bounds(outline: &[[f64; 2]]) -> ([f64; 2], [f64; 2]) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in outline {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}
