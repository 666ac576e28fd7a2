//! Turning a [`Scene`] into an 8-bit image and its marker labels.

use itertag_core::{Constellation, MarkerLabel, Rng};
use nalgebra::{Point2, Point3, Vector3};

use crate::body::{Body, Texture, stamp_disc};
use crate::image::FloatImage;
use crate::noise::fractal_noise;
use crate::scene::{Clutter, MarkLook, Scene};

/// Sub-samples per pixel side when rasterising marks (anti-aliasing).
const MARK_SUBSAMPLES: usize = 5;

/// Pixels whose centre is within this many pixel footprints of a mark's
/// edge are super-sampled (a pixel's corner is 0.71 footprints away).
const EDGE_BAND_PX: f64 = 1.0;

/// A mark is hidden by a face nearer than its own by more than this, mm:
/// well above float error at working distance, well below any step height.
const DEPTH_TOLERANCE_MM: f32 = 1.0;

/// Fraction of a mark's disc that must be seen for it to count as visible
/// (the issue: "more than half of its disc covered" makes it not visible).
const MIN_VISIBLE_FRACTION: f64 = 0.5;

/// A visible mark is `difficult` (data contract) when its centre lies
/// within this of an occluding edge or of the frame border, pixels.
const DIFFICULT_EDGE_PX: f64 = 1.5;

/// A visible mark is `difficult` when less than this fraction of its disc
/// is seen (data contract).
const DIFFICULT_SEEN_FRACTION: f64 = 0.6;

/// Range of the defocus blur (Gaussian sigma, pixels) an image is drawn
/// with: from sharp to slightly soft.
pub(crate) const DEFOCUS_SIGMA_PX: [f64; 2] = [0.45, 1.3];

/// Resolution of the linear-to-gamma table (16 bits).
const GAMMA_LUT_MAX: usize = 65535;

/// Size (a power of two) of the table of standard normal samples that
/// sensor noise draws from: Box-Muller per pixel costs more than the rest
/// of the image, and 2^16 distinct values are far finer than 8-bit output.
const NORMAL_TABLE_BITS: u32 = 16;
const NORMAL_MASK: u64 = (1 << NORMAL_TABLE_BITS) - 1;

/// Standard normal samples at the table's stratified quantiles.
static NORMALS: std::sync::LazyLock<Vec<f32>> = std::sync::LazyLock::new(|| {
    let n = 1usize << NORMAL_TABLE_BITS;
    (0..n)
        .map(|i| inverse_normal_cdf((i as f64 + 0.5) / n as f64) as f32)
        .collect()
});

/// The standard normal quantile function (Acklam's rational approximation,
/// relative error below 1.2e-9).
fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Per-camera precomputed state: one unit ray per pixel.
pub(crate) struct RayMap {
    width: usize,
    height: usize,
    rays: Vec<[f32; 3]>,
}

impl RayMap {
    pub(crate) fn new(constellation: &Constellation) -> Self {
        let cam = &constellation.camera;
        let (width, height) = (cam.width as usize, cam.height as usize);
        let mut rays = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                let r = cam.ray(&Point2::new(x as f64, y as f64));
                rays.push([r.x as f32, r.y as f32, r.z as f32]);
            }
        }
        RayMap {
            width,
            height,
            rays,
        }
    }

    fn at(&self, x: usize, y: usize) -> Vector3<f64> {
        let r = self.rays[y * self.width + x];
        Vector3::new(f64::from(r[0]), f64::from(r[1]), f64::from(r[2]))
    }

    /// The ray (not normalised) through a sub-pixel position: bilinear inside
    /// the image, where distortion is smooth at pixel scale; exact outside.
    fn interpolated(&self, constellation: &Constellation, x: f64, y: f64) -> Vector3<f64> {
        let (w, h) = ((self.width - 1) as f64, (self.height - 1) as f64);
        if x < 0.0 || y < 0.0 || x >= w || y >= h {
            return constellation.camera.ray(&Point2::new(x, y));
        }
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (tx, ty) = (x - x0 as f64, y - y0 as f64);
        let top = self.at(x0, y0) * (1.0 - tx) + self.at(x0 + 1, y0) * tx;
        let bottom = self.at(x0, y0 + 1) * (1.0 - tx) + self.at(x0 + 1, y0 + 1) * tx;
        top * (1.0 - ty) + bottom * ty
    }
}

/// Working buffers of one render.
struct Buffers {
    radiance: FloatImage,
    depth: Vec<f32>,
    face: Vec<u8>,
}

const NO_FACE: u8 = u8::MAX;

/// What [`render`] returns: the 8-bit image, the labels, and where the
/// part's body is seen.
pub(crate) struct Rendered {
    pub(crate) pixels: Vec<u8>,
    pub(crate) labels: Vec<MarkerLabel>,
    pub(crate) part_mask: Vec<bool>,
}

/// Renders a scene; `noise_rng` supplies what differs between repeats
/// (sensor noise, and the defocus unless `defocus_sigma_px` gives it).
pub(crate) fn render(
    constellation: &Constellation,
    body: &Body,
    rays: &RayMap,
    scene: &Scene,
    no_marks: bool,
    defocus_sigma_px: Option<f32>,
    noise_rng: &mut Rng,
) -> Rendered {
    let (w, h) = (rays.width, rays.height);
    let mut buf = Buffers {
        radiance: FloatImage::new(w, h, 0.0),
        depth: vec![f32::INFINITY; w * h],
        face: vec![NO_FACE; w * h],
    };
    draw_background(&mut buf.radiance, scene);
    draw_faces(constellation, body, rays, scene, &mut buf);
    draw_glints(constellation, body, scene, &mut buf);
    let labels = if no_marks {
        constellation
            .markers
            .iter()
            .map(|m| {
                let p: Point3<f64> = scene.object_to_camera * m.position_mm;
                MarkerLabel {
                    id: m.id,
                    centre_px: constellation.camera.project(&p),
                    visible: false,
                    difficult: false,
                }
            })
            .collect()
    } else {
        draw_marks(constellation, rays, scene, &mut buf)
    };
    draw_occluders(scene, &mut buf.radiance);
    let part_mask = buf.face.iter().map(|&f| f != NO_FACE).collect();
    let pixels = expose(buf.radiance, scene, defocus_sigma_px, noise_rng);
    Rendered {
        pixels,
        labels,
        part_mask,
    }
}

fn draw_background(img: &mut FloatImage, scene: &Scene) {
    // Low-frequency structure at 1/8 resolution, upsampled bilinearly.
    const STEP: usize = 8;
    let (w, h) = (img.width, img.height);
    let (gw, gh) = (w / STEP + 2, h / STEP + 2);
    let mut grid = vec![0.0f32; gw * gh];
    for gy in 0..gh {
        for gx in 0..gw {
            let (x, y) = ((gx * STEP) as f32, (gy * STEP) as f32);
            let n = fractal_noise(
                x / scene.background_scale,
                y / scene.background_scale,
                scene.background_seed,
                4,
            );
            grid[gy * gw + gx] = scene.background_level * (1.0 + scene.background_contrast * n);
        }
    }
    for y in 0..h {
        let (gy, ty) = (y / STEP, (y % STEP) as f32 / STEP as f32);
        for x in 0..w {
            let (gx, tx) = (x / STEP, (x % STEP) as f32 / STEP as f32);
            let a = grid[gy * gw + gx];
            let b = grid[gy * gw + gx + 1];
            let c = grid[(gy + 1) * gw + gx];
            let d = grid[(gy + 1) * gw + gx + 1];
            let top = a + (b - a) * tx;
            img.data[y * w + x] = top + (c + (d - c) * tx - top) * ty;
        }
    }
    for item in &scene.clutter {
        match *item {
            Clutter::Panel {
                centre,
                half,
                angle,
                level,
            } => {
                let (ca, sa) = (angle.cos(), angle.sin());
                let rx = half[0] * ca.abs() + half[1] * sa.abs();
                let ry = half[0] * sa.abs() + half[1] * ca.abs();
                for_rect(img, centre, [rx, ry], |x, y, v| {
                    let (dx, dy) = (x - centre[0], y - centre[1]);
                    let (u, vv) = (dx * ca + dy * sa, -dx * sa + dy * ca);
                    if u.abs() <= half[0] && vv.abs() <= half[1] {
                        // A panel with a gentle gradient across it.
                        *v = level * (0.85 + 0.15 * (u / half[0]) as f32);
                    }
                });
            }
            Clutter::Disc {
                centre,
                radius,
                level,
            } => {
                for_box(img, centre, radius + 1.0, |x, y, v| {
                    let d = ((x - centre[0]).powi(2) + (y - centre[1]).powi(2)).sqrt();
                    let cov = (radius + 0.5 - d).clamp(0.0, 1.0) as f32;
                    *v = *v * (1.0 - cov) + level * cov;
                });
            }
            Clutter::Bar {
                a,
                b,
                half_width,
                level,
            } => {
                let (ax, ay) = (b[0] - a[0], b[1] - a[1]);
                let len2 = ax * ax + ay * ay;
                let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
                let half = [ax.abs() / 2.0 + half_width, ay.abs() / 2.0 + half_width];
                for_rect(img, mid, half, |x, y, v| {
                    let t = (((x - a[0]) * ax + (y - a[1]) * ay) / len2).clamp(0.0, 1.0);
                    let d = ((a[0] + t * ax - x).powi(2) + (a[1] + t * ay - y).powi(2)).sqrt();
                    if d < half_width {
                        let q = (d / half_width) as f32;
                        *v = level * (0.3 + 0.9 * (1.0 - q * q).sqrt());
                    }
                });
            }
        }
    }
}

/// Calls `f(x, y, &mut value)` for every pixel within `reach` of `centre`'s box.
fn for_box(img: &mut FloatImage, centre: [f64; 2], reach: f64, f: impl FnMut(f64, f64, &mut f32)) {
    for_rect(img, centre, [reach, reach], f);
}

/// Calls `f(x, y, &mut value)` for every pixel of the box `centre +- half`.
fn for_rect(
    img: &mut FloatImage,
    centre: [f64; 2],
    half: [f64; 2],
    mut f: impl FnMut(f64, f64, &mut f32),
) {
    let (w, h) = (img.width as f64, img.height as f64);
    let x0 = (centre[0] - half[0]).floor().clamp(0.0, w) as usize;
    let x1 = (centre[0] + half[0]).ceil().clamp(0.0, w) as usize;
    let y0 = (centre[1] - half[1]).floor().clamp(0.0, h) as usize;
    let y1 = (centre[1] + half[1]).ceil().clamp(0.0, h) as usize;
    for y in y0..y1 {
        for x in x0..x1 {
            f(x as f64, y as f64, &mut img.data[y * img.width + x]);
        }
    }
}

/// Textures of this scene: the body's, with the scene's spots stamped in.
fn scene_textures(body: &Body, scene: &Scene) -> Vec<Texture> {
    let mut textures: Vec<Texture> = body.faces.iter().map(|f| f.texture.clone()).collect();
    for spot in &scene.spots {
        let t = &mut textures[spot.face];
        let (tx, ty) = t.texel(spot.uv[0], spot.uv[1]);
        let mpt = t.mm_per_texel;
        stamp_disc(
            t,
            tx,
            ty,
            spot.radius_mm / mpt,
            spot.strength / 0.6,
            (spot.softness_mm / mpt).max(0.5),
            spot.shape,
        );
    }
    textures
}

fn draw_faces(
    constellation: &Constellation,
    body: &Body,
    rays: &RayMap,
    scene: &Scene,
    buf: &mut Buffers,
) {
    let cam = &constellation.camera;
    let pose = &scene.object_to_camera;
    let textures = scene_textures(body, scene);
    let (w, h) = (rays.width, rays.height);
    for (fi, face) in body.faces.iter().enumerate() {
        let n = pose.rotation * face.normal;
        let o = pose * face.origin;
        let (u_axis, v_axis) = (pose.rotation * face.u, pose.rotation * face.v);
        let plane = n.dot(&o.coords);
        if plane >= 0.0 {
            continue; // seen from behind
        }
        // Image box: the outline's edges, sampled (distortion bends them).
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        let m = face.outline.len();
        let mut all_in_front = true;
        for i in 0..m {
            let a = face.outline[i];
            let b = face.outline[(i + 1) % m];
            for k in 0..8 {
                let s = f64::from(k) / 8.0;
                let uv = [a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s];
                match cam.project(&(pose * face.point(uv))) {
                    Some(p) => {
                        x0 = x0.min(p.x);
                        y0 = y0.min(p.y);
                        x1 = x1.max(p.x);
                        y1 = y1.max(p.y);
                    }
                    None => all_in_front = false,
                }
            }
        }
        let (bx0, by0, bx1, by1) = if all_in_front {
            (
                (x0 - 3.0).floor().clamp(0.0, w as f64) as usize,
                (y0 - 3.0).floor().clamp(0.0, h as f64) as usize,
                (x1 + 4.0).ceil().clamp(0.0, w as f64) as usize,
                (y1 + 4.0).ceil().clamp(0.0, h as f64) as usize,
            )
        } else {
            (0, 0, w, h)
        };
        let texture = &textures[fi];
        let hole_dark = 0.08f32;
        for y in by0..by1 {
            for x in bx0..bx1 {
                let idx = y * w + x;
                let r = rays.at(x, y);
                let denom = n.dot(&r);
                if denom >= -1e-9 {
                    continue;
                }
                let t = plane / denom;
                if t <= 0.0 || t as f32 >= buf.depth[idx] {
                    continue;
                }
                let local = r * t - o.coords;
                let uv = [local.dot(&u_axis), local.dot(&v_axis)];
                if !face.contains(uv) {
                    continue;
                }
                buf.depth[idx] = t as f32;
                buf.face[idx] = fi as u8;
                let mut albedo = texture.sample(uv[0], uv[1]);
                for hole in &face.holes {
                    let (du, dv) = (uv[0] - hole.centre_uv[0], uv[1] - hole.centre_uv[1]);
                    let d2 = du * du + dv * dv;
                    let chamfer = hole.radius_mm + 0.4;
                    if d2 < chamfer * chamfer {
                        let d = d2.sqrt();
                        if d < hole.radius_mm {
                            // Dark inside, a little wall light near the rim.
                            let rim = (d / hole.radius_mm) as f32;
                            albedo *= hole_dark + 0.25 * rim.powi(8);
                        } else {
                            albedo *= 1.25; // chamfer catching the light
                        }
                    }
                }
                let cos_i = (-denom) as f32;
                let half = (scene.light - r).normalize();
                let spec = (n.dot(&half).max(0.0) as f32).powi(scene.shininess) * scene.sheen;
                buf.radiance.data[idx] =
                    scene.exposure * albedo * (scene.ambient + (1.0 - scene.ambient) * cos_i)
                        + spec;
            }
        }
    }
}

fn draw_glints(constellation: &Constellation, body: &Body, scene: &Scene, buf: &mut Buffers) {
    let cam = &constellation.camera;
    let pose = &scene.object_to_camera;
    let (w, h) = (buf.radiance.width, buf.radiance.height);
    for g in &scene.glints {
        let face = &body.faces[g.face];
        let p = pose * face.point(g.uv);
        let Some(c) = cam.project(&p) else { continue };
        let sa = cam.fx * g.size_mm / p.z;
        let sb = sa / g.elongation;
        let reach = 3.0 * sa;
        let (ca, sn) = (g.angle.cos(), g.angle.sin());
        let x0 = (c.x - reach).floor().clamp(0.0, w as f64) as usize;
        let x1 = (c.x + reach).ceil().clamp(0.0, w as f64) as usize;
        let y0 = (c.y - reach).floor().clamp(0.0, h as f64) as usize;
        let y1 = (c.y + reach).ceil().clamp(0.0, h as f64) as usize;
        for y in y0..y1 {
            for x in x0..x1 {
                let idx = y * w + x;
                if buf.face[idx] != g.face as u8 {
                    continue;
                }
                let (dx, dy) = (x as f64 - c.x, y as f64 - c.y);
                let (a, b) = (dx * ca + dy * sn, -dx * sn + dy * ca);
                let e = (a / sa).powi(2) + (b / sb).powi(2);
                buf.radiance.data[idx] += g.intensity * (-0.5 * e).exp() as f32;
            }
        }
    }
}

fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Draws every facing mark into `buf` and labels each (centre, visible,
/// difficult), in the constellation's order.
fn draw_marks(
    constellation: &Constellation,
    rays: &RayMap,
    scene: &Scene,
    buf: &mut Buffers,
) -> Vec<MarkerLabel> {
    (0..constellation.markers.len())
        .map(|m| draw_mark(constellation, rays, scene, buf, m))
        .collect()
}

/// Whether an occluder covers the image point `(x, y)`.
fn occluded(scene: &Scene, x: f64, y: f64) -> bool {
    scene
        .occluders
        .iter()
        .any(|o| o.distance(x, y).0 < o.half_width)
}

/// A facing mark in the camera frame.
#[derive(Clone, Copy)]
struct MarkPlane {
    /// Its projected centre, pixels.
    c: Point2<f64>,
    /// Its centre, mm.
    p: Point3<f64>,
    /// Its normal.
    n: Vector3<f64>,
    /// `n . p`: the plane it lies in.
    plane: f64,
    /// Its radius, mm.
    radius: f64,
    /// Size of a pixel on its plane, mm (worst case for foreshortening).
    footprint_mm: f64,
}

/// What a mark's disc samples showed, for `visible` and `difficult`.
struct DiscCount {
    /// Samples on the disc (beyond the image too, up to an image's size).
    disc_samples: usize,
    /// Of those, samples inside the image, not hidden and not occluded.
    seen_samples: usize,
    /// The nearest disc sample hidden by a nearer face: distance from the
    /// centre to that sample's cell, pixels.
    nearest_hidden_px: f64,
    /// Which occluders hide some of the disc.
    hiding: Vec<bool>,
}

/// Draws mark `m` into `buf` (when it faces the camera) and labels it.
fn draw_mark(
    constellation: &Constellation,
    rays: &RayMap,
    scene: &Scene,
    buf: &mut Buffers,
    m: usize,
) -> MarkerLabel {
    let cam = &constellation.camera;
    let radius = constellation.marker.diameter_mm / 2.0;
    let (w, h) = (rays.width, rays.height);
    let expected = constellation.expected_mark(&scene.object_to_camera, m);
    let (p, n, centre_px) = (
        expected.camera_mm,
        expected.normal_camera,
        expected.centre_px,
    );
    let mut label = MarkerLabel {
        id: constellation.markers[m].id,
        centre_px,
        visible: false,
        difficult: false,
    };
    let Some(c) = expected.facing_centre() else {
        return label;
    };
    let r_px = cam.fx.max(cam.fy) * radius / p.z;
    let halo_reach = match scene.look {
        MarkLook::Bright { halo_width, .. } => 1.0 + 3.0 * halo_width,
        MarkLook::Dark { softness, .. } => 1.0 + softness,
    };
    let reach = r_px * halo_reach * 1.2 + 3.0;
    // The disc's samples are counted beyond the image too (a mark half
    // out of the frame is not visible), but only up to an image's size
    // beyond it: the work stays bounded by the image however near and
    // large a mark is, and a disc reaching further has over half of it
    // out of the frame either way (`as` saturates).
    let (w_i, h_i) = (w as i64, h as i64);
    let (bx0, bx1) = (
        ((c.x - reach).floor() as i64).max(-w_i),
        ((c.x + reach).ceil() as i64).min(2 * w_i),
    );
    let (by0, by1) = (
        ((c.y - reach).floor() as i64).max(-h_i),
        ((c.y + reach).ceil() as i64).min(2 * h_i),
    );
    let cos_view = expected.view_cosine().max(0.05);
    let mark = MarkPlane {
        c,
        p,
        n,
        plane: n.dot(&p.coords),
        radius,
        footprint_mm: p.z / cam.fx.min(cam.fy) / cos_view,
    };
    let mut count = DiscCount {
        disc_samples: 0,
        seen_samples: 0,
        nearest_hidden_px: f64::INFINITY,
        hiding: vec![false; scene.occluders.len()],
    };
    for y in by0..=by1 {
        for x in bx0..=bx1 {
            shade_pixel(constellation, rays, scene, buf, &mark, (x, y), &mut count);
        }
    }
    label.visible = centre_seen(constellation, rays, scene, buf, &mark)
        && count.disc_samples > 0
        && count.seen_samples as f64 > MIN_VISIBLE_FRACTION * count.disc_samples as f64;
    label.difficult = label.visible && is_difficult(scene, &mark, &count, (w, h));
    label
}

/// Pixel `(x, y)` of a mark's box: its samples counted into `count`, and,
/// inside the image, the mark drawn over it.
fn shade_pixel(
    constellation: &Constellation,
    rays: &RayMap,
    scene: &Scene,
    buf: &mut Buffers,
    mark: &MarkPlane,
    (x, y): (i64, i64),
    count: &mut DiscCount,
) {
    let w = rays.width;
    let inside = x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < rays.height;
    let idx = if inside {
        y as usize * w + x as usize
    } else {
        0
    };
    let pixel = MarkPixel {
        x,
        y,
        inside,
        zbuf: if inside {
            buf.depth[idx]
        } else {
            f32::INFINITY
        },
    };
    let coverage = sample_pixel(constellation, rays, scene, mark, &pixel, count);
    if inside {
        blend(scene, mark, &mut buf.radiance.data[idx], coverage);
    }
}

/// A pixel of a mark's box.
#[derive(Clone, Copy)]
struct MarkPixel {
    /// Its column (may be outside the image).
    x: i64,
    /// Its row (may be outside the image).
    y: i64,
    /// Whether it is in the image.
    inside: bool,
    /// The depth of the nearest face there (infinite outside the image).
    zbuf: f32,
}

/// How much of a pixel the mark covers: its disc, the dark mark's soft
/// edge and the bright mark's halo (fractions of the pixel's samples).
#[derive(Clone, Copy)]
struct Coverage {
    cover: f64,
    soft: f64,
    halo: f64,
}

/// Samples `pixel` against the mark's disc (super-sampled near its edge),
/// counting the disc's samples into `count`.
fn sample_pixel(
    constellation: &Constellation,
    rays: &RayMap,
    scene: &Scene,
    mark: &MarkPlane,
    pixel: &MarkPixel,
    count: &mut DiscCount,
) -> Coverage {
    let MarkPlane {
        c,
        p,
        n,
        plane,
        radius,
        footprint_mm,
    } = *mark;
    let MarkPixel { x, y, inside, zbuf } = *pixel;
    let (mut cover, mut soft, mut halo) = (0.0f64, 0.0f64, 0.0f64);
    // Super-sample only pixels near the disc's edge; elsewhere
    // the pixel centre stands for all its samples.
    let centre_ray = rays.interpolated(constellation, x as f64, y as f64);
    let centre_denom = n.dot(&centre_ray);
    let near_edge = centre_denom >= -1e-12 || {
        let t = plane / centre_denom;
        let dist = (centre_ray * t - p.coords).norm();
        (dist - radius).abs() < EDGE_BAND_PX * footprint_mm
    };
    let (s, inv, weight) = if near_edge {
        (
            MARK_SUBSAMPLES,
            1.0 / (MARK_SUBSAMPLES * MARK_SUBSAMPLES) as f64,
            1,
        )
    } else {
        (1, 1.0, MARK_SUBSAMPLES * MARK_SUBSAMPLES)
    };
    for sy in 0..s {
        for sx in 0..s {
            let fx = x as f64 + (sx as f64 + 0.5) / s as f64 - 0.5;
            let fy = y as f64 + (sy as f64 + 0.5) / s as f64 - 0.5;
            let ray = if s == 1 {
                centre_ray
            } else {
                rays.interpolated(constellation, fx, fy)
            };
            let denom = n.dot(&ray);
            if denom >= -1e-12 {
                continue;
            }
            let t = plane / denom;
            let hit = ray * t;
            let dist = (hit - p.coords).norm();
            // Hidden behind a nearer face (depth of the pixel centre).
            let hidden = (t as f32) > zbuf + DEPTH_TOLERANCE_MM;
            if dist <= radius {
                count.disc_samples += weight;
                if inside && !hidden && !occluded(scene, fx, fy) {
                    count.seen_samples += weight;
                } else if inside {
                    if hidden {
                        let half = 0.5 / s as f64;
                        let dx = ((fx - c.x).abs() - half).max(0.0);
                        let dy = ((fy - c.y).abs() - half).max(0.0);
                        count.nearest_hidden_px = count.nearest_hidden_px.min(dx.hypot(dy));
                    }
                    for (o, flag) in scene.occluders.iter().zip(&mut count.hiding) {
                        *flag |= o.distance(fx, fy).0 < o.half_width;
                    }
                }
            }
            if hidden || !inside {
                continue;
            }
            if dist <= radius {
                cover += inv;
            }
            match scene.look {
                MarkLook::Bright { halo_width, .. } => {
                    if dist > radius {
                        let q = (dist - radius) / (halo_width * radius);
                        halo += inv * (-q * q).exp();
                    }
                }
                MarkLook::Dark { softness, .. } => {
                    let sw = softness * radius;
                    soft += inv * smoothstep((radius + sw - dist) / (2.0 * sw));
                }
            }
        }
    }
    Coverage { cover, soft, halo }
}

/// Draws the mark over a pixel's radiance `v`.
fn blend(scene: &Scene, mark: &MarkPlane, v: &mut f32, Coverage { cover, soft, halo }: Coverage) {
    let (p, n) = (mark.p, mark.n);
    match scene.look {
        MarkLook::Bright {
            radiance,
            halo_amplitude,
            ..
        } => {
            // Retro-reflection weakens slowly with incidence.
            let incidence = (-n.dot(&p.coords.normalize())).max(0.0) as f32;
            let lm = radiance * (0.55 + 0.45 * incidence);
            *v = *v * (1.0 - cover as f32) + lm * cover as f32 + halo_amplitude * lm * halo as f32;
        }
        MarkLook::Dark { depth, .. } => {
            *v *= 1.0 - depth * soft as f32;
        }
    }
}

/// Whether a mark's centre is seen: in the frame, not occluded, and not
/// behind a nearer face.
fn centre_seen(
    constellation: &Constellation,
    rays: &RayMap,
    scene: &Scene,
    buf: &Buffers,
    mark: &MarkPlane,
) -> bool {
    let (c, n, plane) = (mark.c, mark.n, mark.plane);
    let (w, h) = (rays.width, rays.height);
    constellation.camera.contains(&c) && !occluded(scene, c.x, c.y) && {
        let (cx, cy) = (c.x.round().max(0.0) as usize, c.y.round().max(0.0) as usize);
        let (cx, cy) = (cx.min(w - 1), cy.min(h - 1));
        let idx = cy * w + cx;
        // Compare with the mark's plane along the same pixel's ray (not
        // with the distance of the centre itself): on a face seen at a
        // grazing angle the two differ by more than the tolerance.
        let ray = rays.at(cx, cy);
        let denom = n.dot(&ray);
        let t_plane = if denom < -1e-12 {
            plane / denom
        } else {
            mark.p.coords.norm()
        };
        buf.depth[idx] + DEPTH_TOLERANCE_MM >= t_plane as f32
    }
}

/// Whether a visible mark is `difficult` (data contract): its centre near
/// an occluding edge or the frame border (of a `w` x `h` image), or too
/// little of its disc seen.
fn is_difficult(
    scene: &Scene,
    mark: &MarkPlane,
    count: &DiscCount,
    (w, h): (usize, usize),
) -> bool {
    let c = mark.c;
    // The occluders' edges are known exactly: the capsule's outline.
    let occluder_edge_px = scene
        .occluders
        .iter()
        .zip(&count.hiding)
        .filter(|(_, hides)| **hides)
        .map(|(o, _)| (o.distance(c.x, c.y).0 - o.half_width).abs())
        .fold(f64::INFINITY, f64::min);
    let border_px = (c.x + 0.5)
        .min(w as f64 - 0.5 - c.x)
        .min(c.y + 0.5)
        .min(h as f64 - 0.5 - c.y);
    count.nearest_hidden_px.min(occluder_edge_px) <= DIFFICULT_EDGE_PX
        || border_px <= DIFFICULT_EDGE_PX
        || (count.seen_samples as f64) < DIFFICULT_SEEN_FRACTION * count.disc_samples as f64
}

fn draw_occluders(scene: &Scene, img: &mut FloatImage) {
    for o in &scene.occluders {
        let mid = [(o.a[0] + o.b[0]) / 2.0, (o.a[1] + o.b[1]) / 2.0];
        let reach = (o.b[0] - o.a[0]).hypot(o.b[1] - o.a[1]) / 2.0 + o.half_width + 1.0;
        for_box(img, mid, reach, |x, y, v| {
            let (d, signed) = o.distance(x, y);
            let cov = (o.half_width - d + 0.5).clamp(0.0, 1.0) as f32;
            if cov > 0.0 {
                let q = (signed / o.half_width).clamp(-1.0, 1.0);
                let shade = o.level * (0.35 + 0.65 * (1.0 - q * q).max(0.0).sqrt() as f32);
                let stripe = o.stripe_level * (-((q - o.stripe_at) / 0.12).powi(2)).exp() as f32;
                *v = *v * (1.0 - cov) + (shade + stripe) * cov;
            }
        });
    }
}

/// Optics and sensor: defocus, vignetting, shot and read noise, gamma, 8 bits.
fn expose(
    mut img: FloatImage,
    scene: &Scene,
    defocus_sigma_px: Option<f32>,
    rng: &mut Rng,
) -> Vec<u8> {
    let blur = defocus_sigma_px
        .unwrap_or_else(|| rng.range(DEFOCUS_SIGMA_PX[0], DEFOCUS_SIGMA_PX[1]) as f32);
    img.gaussian_blur(blur);
    let (w, h) = (img.width, img.height);
    let (cx, cy) = ((w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0);
    let r2max = cx * cx + cy * cy;
    let fw = scene.full_well;
    let read = scene.read_noise * fw;
    // Linear [0, 1] at 16 bits -> gamma-encoded 8 bits.
    let inv_gamma = 1.0 / scene.gamma;
    let lut: Vec<u8> = (0..=GAMMA_LUT_MAX)
        .map(|i| ((i as f32 / GAMMA_LUT_MAX as f32).powf(inv_gamma) * 255.0).round() as u8)
        .collect();
    let normals: &[f32] = &NORMALS;
    // Vignetting 1 - v r^2 / r_max^2 splits into a column and a row term.
    let k = scene.vignetting / r2max;
    let column: Vec<f32> = (0..w).map(|x| k * (x as f32 - cx).powi(2)).collect();
    let scale = GAMMA_LUT_MAX as f32 / fw;
    let mut out = vec![0u8; w * h];
    for (y, (row_in, row_out)) in img
        .data
        .chunks_exact(w)
        .zip(out.chunks_exact_mut(w))
        .enumerate()
    {
        let row_vig = 1.0 - k * (y as f32 - cy).powi(2);
        for ((&value, o), &col) in row_in.iter().zip(row_out.iter_mut()).zip(&column) {
            let signal = (value * (row_vig - col)).clamp(0.0, 4.0);
            let electrons = signal * fw;
            let bits = rng.next_u64();
            let n1 = normals[(bits & NORMAL_MASK) as usize];
            let n2 = normals[((bits >> 32) & NORMAL_MASK) as usize];
            let noisy = electrons + electrons.sqrt() * n1 + read * n2;
            let index = (noisy * scale + 0.5).clamp(0.0, GAMMA_LUT_MAX as f32) as usize;
            *o = lut[index];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Occluder;
    use nalgebra::{Isometry3, Translation3};

    fn knuckle() -> Constellation {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/knuckle.json");
        Constellation::load(path).expect("shipped config")
    }

    struct Setup {
        c: Constellation,
        body: Body,
        rays: RayMap,
        scene: Scene,
    }

    /// A scene without occluders whose every mark is visible and not
    /// difficult, and the projected radius of mark `0`, pixels.
    fn setup() -> (Setup, f64) {
        let c = knuckle();
        let mut rng = Rng::new(5);
        let body = Body::build(&c, &mut rng);
        let rays = RayMap::new(&c);
        let pose = c.working_range.sample_object_to_camera(&mut rng);
        let scene = Scene::draw(&c, &body, pose, 0.0, &mut rng);
        let mut s = Setup {
            c,
            body,
            rays,
            scene,
        };
        for _ in 0..200 {
            if labels(&s).iter().all(|l| l.visible && !l.difficult) {
                let r_px = 0.5 * s.c.expected_mark(&s.scene.object_to_camera, 0).diameter_px;
                return (s, r_px);
            }
            let pose = s.c.working_range.sample_object_to_camera(&mut rng);
            s.scene = Scene::draw(&s.c, &s.body, pose, 0.0, &mut rng);
        }
        panic!("no pose with every mark plainly visible");
    }

    fn labels(s: &Setup) -> Vec<MarkerLabel> {
        render(
            &s.c,
            &s.body,
            &s.rays,
            &s.scene,
            false,
            None,
            &mut Rng::new(1),
        )
        .labels
    }

    fn centre(s: &Setup) -> Point2<f64> {
        labels(s)[0].centre_px.expect("in front")
    }

    /// A horizontal occluder whose near edge runs `offset` pixels below
    /// (`+`) or above (`-`) the point.
    fn occluder_at(p: Point2<f64>, offset: f64) -> Occluder {
        let half_width = 12.0;
        let y = p.y + offset + offset.signum() * half_width;
        Occluder {
            a: [p.x - 60.0, y],
            b: [p.x + 60.0, y],
            half_width,
            level: 0.2,
            stripe_at: 0.0,
            stripe_level: 0.0,
        }
    }

    #[test]
    fn normal_table_has_unit_moments_and_symmetry() {
        let n = NORMALS.len() as f64;
        let mean: f64 = NORMALS.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var: f64 = NORMALS.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / n;
        assert!(mean.abs() < 1e-6, "{mean}");
        assert!((var - 1.0).abs() < 2e-3, "{var}");
        assert!((inverse_normal_cdf(0.975) - 1.959_964).abs() < 1e-6);
        assert!((inverse_normal_cdf(0.001) + 3.090_232).abs() < 1e-6);
    }

    #[test]
    fn marks_near_an_occluding_edge_are_difficult() {
        let (mut s, r_px) = setup();
        let c0 = centre(&s);
        assert!(r_px > 4.0, "mark radius {r_px} px");
        let mark0 = |s: &Setup| labels(s)[0].clone();

        // Edge 1 px from the centre: seen (over half the disc) but difficult.
        s.scene.occluders = vec![occluder_at(c0, 1.0)];
        let m = mark0(&s);
        assert!(m.visible && m.difficult, "edge at 1 px: {m:?}");
        s.scene.occluders = vec![occluder_at(c0, -1.4)];
        let m = mark0(&s);
        assert!(m.visible && m.difficult, "edge at 1.4 px above: {m:?}");

        // Edge well away (over half a radius): a small cap hidden, not difficult.
        s.scene.occluders = vec![occluder_at(c0, (0.6 * r_px).max(1.8))];
        let m = mark0(&s);
        assert!(
            m.visible && !m.difficult,
            "edge at {:.1} px: {m:?}",
            0.6 * r_px
        );

        // Two edges 0.45 r away on either side: each more than 1.5 px from
        // the centre, but only about 55% of the disc seen.
        s.scene.occluders = vec![occluder_at(c0, 0.45 * r_px), occluder_at(c0, -0.45 * r_px)];
        let m = mark0(&s);
        assert!(0.45 * r_px > DIFFICULT_EDGE_PX);
        assert!(m.visible && m.difficult, "55% seen: {m:?}");

        // Over the centre: not visible, hence not difficult.
        let mut over = occluder_at(c0, 1.0);
        (over.a[1], over.b[1]) = (c0.y, c0.y);
        s.scene.occluders = vec![over];
        let m = mark0(&s);
        assert!(!m.visible && !m.difficult, "centre covered: {m:?}");
        // Other marks are untouched.
        assert!(labels(&s)[1..].iter().all(|l| l.visible && !l.difficult));
    }

    #[test]
    fn marks_near_the_frame_border_are_difficult() {
        let (mut s, r_px) = setup();
        let pose = s.scene.object_to_camera;
        let z = (pose * s.c.markers[0].position_mm).z;
        // Moves the part sideways until mark 0's centre is at `x`.
        let place = |s: &mut Setup, x: f64| {
            s.scene.object_to_camera = pose;
            for _ in 0..8 {
                let now = centre(s).x;
                let shift = Translation3::new((x - now) * z / s.c.camera.fx, 0.0, 0.0);
                s.scene.object_to_camera = Isometry3::from_parts(
                    shift * s.scene.object_to_camera.translation,
                    s.scene.object_to_camera.rotation,
                );
            }
            assert!((centre(s).x - x).abs() < 1e-3, "placed at {}", centre(s).x);
            labels(s)[0].clone()
        };
        // The frame's left edge is at x = -0.5: 1.4 px from x = 0.9.
        let m = place(&mut s, 0.9);
        assert!(m.visible && m.difficult, "1.4 px from the border: {m:?}");
        let right = f64::from(s.c.camera.width) - 0.5;
        let m = place(&mut s, right - 1.2);
        assert!(
            m.visible && m.difficult,
            "1.2 px from the right border: {m:?}"
        );
        // Further in than the radius: the whole disc in the frame.
        let m = place(&mut s, r_px + 2.0);
        assert!(m.visible && !m.difficult, "inside: {m:?}");
    }
}
