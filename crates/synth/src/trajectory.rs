//! Smooth motion of the part through the working range: the poses of a
//! video sequence, and what else changes from frame to frame.
//!
//! Path: keyframe poses are drawn by the working range's own sampler
//! ([`WorkingRange::sample_object_to_camera`]) and joined by a uniform cubic
//! B-spline in the range's own coordinates: the distance, the direction of
//! the object origin, the direction of the object's `-z` axis, and the roll.
//! Each of these sets is convex (an interval, or a cone of half-angle below
//! 90 degrees, whose blended directions are normalised again), and a B-spline
//! point is a convex combination of four keyframes, so every pose of the
//! sequence lies inside the range by construction; the rotation and the
//! translation change with continuous velocity and acceleration. (A slerp
//! between two poses inside the range can leave it: its tilt or roll can
//! overshoot.) A roll range of a full turn is unwrapped, so the part turns
//! the short way between keyframes.
//!
//! Timing: the curve is re-timed so that the fastest-moving mark centre
//! moves a given number of pixels per frame, following a speed profile: a
//! knot every [`SPEED_KNOT_FRAMES`] frames, each a cruise speed
//! ([`CRUISE_SPEED_PX`], a slowly moving manipulator or hand-held camera) or,
//! with probability [`FAST_SHARE`], a fast one ([`FAST_SPEED_PX`]), joined by
//! smooth steps. The mean is 4-5 px per frame (4.3 expected, 4.8 measured
//! over 3000 frames) and no mark centre ever moves more than
//! [`MAX_MARK_MOTION_PX_PER_FRAME`] between two frames.
//!
//! Defocus drifts slowly (a knot every [`DEFOCUS_KNOT_FRAMES`] frames, in the
//! range single images are drawn from) with a small jitter per frame.
//!
//! Occlusion: an arm (1-2 occluders, drawn as for single images) slides in
//! from an image border, hovers over the part following its motion, and
//! slides out again; episodes are scheduled so that the expected share of
//! frames with an arm in view is the occlusion probability.
//!
//! Every random choice is drawn in frame order from its own stream, so the
//! first `k` frames of a sequence do not depend on its length.

use itertag_core::sampling::pose_roll_deg;
use itertag_core::{Appearance, Constellation, Rng, WorkingRange};
use nalgebra::{Isometry3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::render::DEFOCUS_SIGMA_PX;
use crate::scene::Occluder;

/// The most any mark centre moves between two consecutive frames, pixels
/// (the top of [`FAST_SPEED_PX`]).
pub const MAX_MARK_MOTION_PX_PER_FRAME: f64 = 16.0;
/// Cruise speeds of the fastest mark, pixels per frame: from an almost
/// stopped manipulator to a steady hand-held pan.
pub const CRUISE_SPEED_PX: [f64; 2] = [0.5, 5.0];
/// Speeds of the occasional fast stretches, pixels per frame.
pub const FAST_SPEED_PX: [f64; 2] = [10.0, MAX_MARK_MOTION_PX_PER_FRAME];
/// Probability that a speed knot is a fast one.
pub const FAST_SHARE: f64 = 0.15;
/// Frames between knots of the speed profile.
pub const SPEED_KNOT_FRAMES: usize = 24;
/// Frames between knots of the slowly drifting defocus.
pub const DEFOCUS_KNOT_FRAMES: usize = 48;
/// Largest per-frame defocus jitter on top of the drift (sigma, pixels).
const DEFOCUS_JITTER_PX: f64 = 0.03;
/// Curve samples per B-spline segment for re-timing: a segment spans some
/// hundred pixels of motion, so a sample is under a pixel and the
/// piecewise-linear arc length is exact to far below the motion bound.
const SAMPLES_PER_SEGMENT: usize = 512;
/// Keyframes a path starts with (a cubic B-spline segment needs four); it
/// gets at most one more per frame, far more than any working range needs
/// (a segment spans some hundred pixels of motion, a frame at most 16).
const MIN_KEYS: usize = 4;
/// Occlusion episodes drawn beyond one per frame at most: an episode
/// lasts 12 frames or more, so the schedule passes the last frame long
/// before (the bound only guards against a tiny occlusion probability's
/// huge gaps being lost to float rounding).
const SPARE_EPISODES: usize = 100;
/// Peak speed of an arm sliding in or out of view, pixels per frame.
const OCCLUDER_SLIDE_PX_PER_FRAME: f64 = 20.0;
/// Frames an arm stays fully in view, drawn uniformly in this range.
const OCCLUDER_HOLD_FRAMES: [usize; 2] = [10, 60];

/// Salt separating the trajectory's random streams from the scenes'.
const TRAJECTORY_SALT: u64 = 0x7a3c_70a1_7a3c_70a1;
/// Streams under [`TRAJECTORY_SALT`].
const PATH_STREAM: u64 = 0;
const SPEED_STREAM: u64 = 1;
const DEFOCUS_STREAM: u64 = 2;
const OCCLUSION_STREAM: u64 = 3;
const DEFOCUS_JITTER_STREAM: u64 = 4;

/// A pose in the working range's coordinates (see the module docs).
#[derive(Debug, Clone, Copy)]
struct RangePose {
    distance_mm: f64,
    /// Unit vector from the camera centre towards the object origin.
    towards: Vector3<f64>,
    /// Unit vector along the object's `-z` axis, camera frame.
    minus_z: Vector3<f64>,
    /// Roll, degrees (unwrapped along the path).
    roll_deg: f64,
}

impl RangePose {
    /// The coordinates of a pose the working range's sampler drew. For a
    /// roll range shorter than a turn the roll is put back into the range.
    fn of(pose: &Isometry3<f64>, range: &WorkingRange) -> RangePose {
        let t = pose.translation.vector;
        let mut roll_deg = pose_roll_deg(pose);
        if !full_turn(range) {
            let lo = range.roll_deg[0];
            roll_deg = (lo + (roll_deg - lo).rem_euclid(360.0)).clamp(lo, range.roll_deg[1]);
        }
        RangePose {
            distance_mm: t.norm(),
            towards: t.normalize(),
            minus_z: pose.rotation * -Vector3::z(),
            roll_deg,
        }
    }

    /// The pose, composed exactly as the working range's sampler does.
    fn object_to_camera(&self) -> Isometry3<f64> {
        let facing = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let rolled = Rotation3::from_axis_angle(&Vector3::z_axis(), self.roll_deg.to_radians());
        let tilted = Rotation3::rotation_between(&Vector3::z(), &self.minus_z)
            .unwrap_or_else(Rotation3::identity);
        let t = self.towards * self.distance_mm;
        Isometry3::from_parts(
            Translation3::new(t.x, t.y, t.z),
            UnitQuaternion::from_rotation_matrix(&(tilted * rolled * facing)),
        )
    }
}

/// Whether the roll range covers a full turn (then roll is an angle on the
/// circle, not an interval).
fn full_turn(range: &WorkingRange) -> bool {
    range.roll_deg[1] - range.roll_deg[0] >= 360.0 - 1e-9
}

/// The uniform cubic B-spline weights at `u` in `[0, 1]` (non-negative,
/// summing to 1).
fn bspline_weights(u: f64) -> [f64; 4] {
    let (u2, u3) = (u * u, u * u * u);
    [
        (1.0 - u).powi(3) / 6.0,
        (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0,
        (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0,
        u3 / 6.0,
    ]
}

fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// A value per frame from knots every `every` frames, joined by smooth steps.
fn smooth_knots(knots: &[f64], every: usize, frame: usize) -> f64 {
    let (q, r) = (frame / every, frame % every);
    let (a, b) = (knots[q], knots[(q + 1).min(knots.len() - 1)]);
    a + (b - a) * smoothstep(r as f64 / every as f64)
}

/// The keyframes and their B-spline, with the image arc length along it.
struct Path<'a> {
    constellation: &'a Constellation,
    keys: Vec<RangePose>,
    /// Arc length (pixels, fastest mark per sample) at `s = i / SAMPLES_PER_SEGMENT`.
    arc_px: Vec<f64>,
    last_centres: Vec<Option<Point2<f64>>>,
}

impl<'a> Path<'a> {
    fn new(constellation: &'a Constellation, rng: &mut Rng) -> Self {
        let mut path = Path {
            constellation,
            keys: Vec::new(),
            arc_px: vec![0.0],
            last_centres: Vec::new(),
        };
        for _ in 0..MIN_KEYS {
            path.add_key(rng);
        }
        path.last_centres = path.centres(0.0);
        path.measure_last_segment();
        path
    }

    fn add_key(&mut self, rng: &mut Rng) {
        let range = &self.constellation.working_range;
        let mut key = RangePose::of(&range.sample_object_to_camera(rng), range);
        if let (Some(prev), true) = (self.keys.last(), full_turn(range)) {
            // The short way round from the previous keyframe.
            key.roll_deg =
                prev.roll_deg + (key.roll_deg - prev.roll_deg + 180.0).rem_euclid(360.0) - 180.0;
        }
        self.keys.push(key);
    }

    /// The curve at `s` in `[0, keys - 3]`.
    fn at(&self, s: f64) -> RangePose {
        let segments = self.keys.len() - 3;
        let j = (s.floor() as usize).min(segments - 1);
        let w = bspline_weights(s - j as f64);
        let k = &self.keys[j..j + 4];
        let blend = |f: &dyn Fn(&RangePose) -> Vector3<f64>| {
            (0..4).fold(Vector3::zeros(), |acc, i| acc + f(&k[i]) * w[i])
        };
        let scalar = |f: &dyn Fn(&RangePose) -> f64| (0..4).map(|i| f(&k[i]) * w[i]).sum::<f64>();
        RangePose {
            distance_mm: scalar(&|p| p.distance_mm),
            towards: blend(&|p| p.towards).normalize(),
            minus_z: blend(&|p| p.minus_z).normalize(),
            roll_deg: scalar(&|p| p.roll_deg),
        }
    }

    fn centres(&self, s: f64) -> Vec<Option<Point2<f64>>> {
        let pose = self.at(s).object_to_camera();
        self.constellation
            .markers
            .iter()
            .map(|m| self.constellation.camera.project(&(pose * m.position_mm)))
            .collect()
    }

    /// Extends the arc-length table over the last segment.
    fn measure_last_segment(&mut self) {
        let j = self.keys.len() - 4;
        for i in 1..=SAMPLES_PER_SEGMENT {
            let s = j as f64 + i as f64 / SAMPLES_PER_SEGMENT as f64;
            let now = self.centres(s);
            let step = now
                .iter()
                .zip(&self.last_centres)
                .filter_map(|(a, b)| Some((a.as_ref()? - b.as_ref()?).norm()))
                .fold(0.0, f64::max);
            let total = self.arc_px.last().copied().unwrap_or(0.0) + step;
            self.arc_px.push(total);
            self.last_centres = now;
        }
    }

    /// Grows the path until it is at least `length_px` long, or has
    /// `max_keys` keyframes: a working range of one pose (or one whose
    /// marks are never in front of the camera) moves no mark, and the
    /// sequence then stands still where the path ends.
    fn extend_to(&mut self, length_px: f64, max_keys: usize, rng: &mut Rng) {
        while self.arc_px.last().copied().unwrap_or(0.0) < length_px && self.keys.len() < max_keys {
            self.add_key(rng);
            self.measure_last_segment();
        }
    }

    /// The curve parameter where the arc length is `length_px`.
    fn parameter_at(&self, length_px: f64) -> f64 {
        let i = self
            .arc_px
            .partition_point(|&a| a <= length_px)
            .clamp(1, self.arc_px.len() - 1)
            - 1;
        let (a, b) = (self.arc_px[i], self.arc_px[i + 1]);
        let frac = if b > a {
            ((length_px - a) / (b - a)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (i as f64 + frac) / SAMPLES_PER_SEGMENT as f64
    }
}

/// The motion of the fastest mark from frame `k` to `k + 1`, pixels, for
/// `frames - 1` steps.
fn speed_profile(frames: usize, rng: &mut Rng) -> Vec<f64> {
    let steps = frames.saturating_sub(1);
    let knots: Vec<f64> = (0..=steps / SPEED_KNOT_FRAMES + 1)
        .map(|_| {
            if rng.chance(FAST_SHARE) {
                rng.range(FAST_SPEED_PX[0], FAST_SPEED_PX[1])
            } else {
                rng.range(CRUISE_SPEED_PX[0], CRUISE_SPEED_PX[1])
            }
        })
        .collect();
    (0..steps)
        .map(|k| smooth_knots(&knots, SPEED_KNOT_FRAMES, k))
        .collect()
}

/// The defocus blur of each frame (sigma, pixels); knots and jitter come
/// from separate streams so that a frame's value does not depend on the
/// sequence's length.
fn defocus_profile(frames: usize, knots_rng: &mut Rng, jitter_rng: &mut Rng) -> Vec<f32> {
    let [lo, hi] = DEFOCUS_SIGMA_PX;
    let knots: Vec<f64> = (0..=frames / DEFOCUS_KNOT_FRAMES + 1)
        .map(|_| knots_rng.range(lo, hi))
        .collect();
    (0..frames)
        .map(|k| {
            let jitter = jitter_rng.range(-DEFOCUS_JITTER_PX, DEFOCUS_JITTER_PX);
            (smooth_knots(&knots, DEFOCUS_KNOT_FRAMES, k) + jitter).clamp(lo, hi) as f32
        })
        .collect()
}

/// The occluders in view in each frame.
fn occlusion_episodes(
    constellation: &Constellation,
    poses: &[Isometry3<f64>],
    probability: f64,
    rng: &mut Rng,
) -> Vec<Vec<Occluder>> {
    let frames = poses.len();
    let mut per_frame = vec![Vec::new(); frames];
    if probability <= 0.0 || frames == 0 {
        return per_frame;
    }
    let cam = &constellation.camera;
    let (w, h) = (f64::from(cam.width), f64::from(cam.height));
    let bright = constellation.marker.appearance == Appearance::Bright;
    let centre = |k: usize| {
        cam.project(&(poses[k.min(frames - 1)] * Point3::origin()))
            .unwrap_or(Point2::new(cam.cx, cam.cy))
    };
    // The gap before an episode is drawn so that episodes fill a share
    // `probability` of the frames on average; the first starts at a random
    // phase (possibly before frame 0, so an arm may be in view from the start).
    let gap_per_episode_frame = (1.0 - probability) / probability;
    let mut start = -(rng.range(0.0, 1.0) * 120.0 * (1.0 + gap_per_episode_frame));
    let mut episodes = 0;
    while start < frames as f64 && episodes < frames + SPARE_EPISODES {
        episodes += 1;
        let n = 1 + rng.below(2);
        let hold = OCCLUDER_HOLD_FRAMES[0]
            + rng.below(OCCLUDER_HOLD_FRAMES[1] - OCCLUDER_HOLD_FRAMES[0] + 1);
        // The arm aims at the part as it is when the episode starts (or at
        // frame 0), then follows it.
        let anchor = centre(start.max(0.0) as usize);
        let arms: Vec<(Occluder, [f64; 2])> = (0..n)
            .map(|_| {
                let o = Occluder::draw(w, h, Some(anchor), bright, rng);
                (o.clone(), retracted(&o, w, h))
            })
            .collect();
        // Slide-in frames: a smooth step peaks at 1.5 x its mean speed.
        let longest = arms
            .iter()
            .map(|(o, out)| (o.b[0] - out[0]).hypot(o.b[1] - out[1]))
            .fold(0.0, f64::max);
        let ramp = (1.5 * longest / OCCLUDER_SLIDE_PX_PER_FRAME)
            .ceil()
            .max(1.0) as usize;
        let length = 2 * ramp + hold;
        let first = start.ceil().max(0.0) as usize;
        for (k, in_view) in per_frame.iter_mut().enumerate().skip(first) {
            let t = k as f64 - start;
            if t >= length as f64 {
                break;
            }
            let extension =
                smoothstep(t / ramp as f64).min(smoothstep((length as f64 - t) / ramp as f64));
            if extension <= 0.0 {
                continue;
            }
            let c = centre(k);
            let drift = [c.x - anchor.x, c.y - anchor.y];
            for (o, out) in &arms {
                let target = [o.b[0] + drift[0], o.b[1] + drift[1]];
                let mut arm = o.clone();
                arm.a = *out;
                arm.b = [
                    out[0] + (target[0] - out[0]) * extension,
                    out[1] + (target[1] - out[1]) * extension,
                ];
                in_view.push(arm);
            }
        }
        let gap = rng.range(0.0, 2.0) * length as f64 * gap_per_episode_frame;
        start += length as f64 + gap;
    }
    per_frame
}

/// The arm's root pushed out past the border by its half-width, so that a
/// fully retracted arm is out of view.
fn retracted(o: &Occluder, w: f64, h: f64) -> [f64; 2] {
    let [x, y] = o.a;
    let r = o.half_width;
    if y < 0.0 {
        [x, y - r]
    } else if x > w {
        [x + r, y]
    } else if y > h {
        [x, y + r]
    } else {
        [x - r, y]
    }
}

/// Everything that changes from frame to frame of a sequence.
#[derive(Debug, Clone)]
pub(crate) struct Frames {
    pub(crate) poses: Vec<Isometry3<f64>>,
    pub(crate) defocus_sigma_px: Vec<f32>,
    pub(crate) occluders: Vec<Vec<Occluder>>,
}

impl Frames {
    /// Draws the motion of `frames` frames from `seed`.
    pub(crate) fn draw(
        constellation: &Constellation,
        seed: u64,
        frames: usize,
        occlusion_probability: f64,
    ) -> Frames {
        let stream = |s| Rng::for_stream(seed ^ TRAJECTORY_SALT, s);
        let speeds = speed_profile(frames, &mut stream(SPEED_STREAM));
        let mut path_rng = stream(PATH_STREAM);
        let mut path = Path::new(constellation, &mut path_rng);
        let mut travelled = 0.0;
        let mut lengths = Vec::with_capacity(frames);
        for k in 0..frames {
            lengths.push(travelled);
            travelled += speeds.get(k).copied().unwrap_or(0.0);
        }
        path.extend_to(
            lengths.last().copied().unwrap_or(0.0),
            MIN_KEYS + frames,
            &mut path_rng,
        );
        let poses: Vec<Isometry3<f64>> = lengths
            .iter()
            .map(|&l| path.at(path.parameter_at(l)).object_to_camera())
            .collect();
        let defocus_sigma_px = defocus_profile(
            frames,
            &mut stream(DEFOCUS_STREAM),
            &mut stream(DEFOCUS_JITTER_STREAM),
        );
        let occluders = occlusion_episodes(
            constellation,
            &poses,
            occlusion_probability,
            &mut stream(OCCLUSION_STREAM),
        );
        Frames {
            poses,
            defocus_sigma_px,
            occluders,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use itertag_core::sampling::pose_geometry;

    /// Slack on the motion bound: the arc length is measured on samples
    /// under a pixel apart, so re-timing errs by far less than this, pixels.
    const MOTION_SLACK_PX: f64 = 0.05;
    /// Slack on the working range's angles and distance (float error).
    const RANGE_SLACK: f64 = 1e-6;

    fn config(name: &str) -> Constellation {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../../configs/{name}.json"));
        Constellation::load(path).expect("shipped config")
    }

    fn max_motion(c: &Constellation, a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
        c.markers
            .iter()
            .filter_map(|m| {
                let p = c.camera.project(&(a * m.position_mm))?;
                let q = c.camera.project(&(b * m.position_mm))?;
                Some((p - q).norm())
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn composing_the_range_coordinates_gives_the_sampled_pose_back() {
        for name in ["knuckle", "pipe_flange", "bridging_link"] {
            let c = config(name);
            let mut rng = Rng::new(3);
            for _ in 0..200 {
                let pose = c.working_range.sample_object_to_camera(&mut rng);
                let back = RangePose::of(&pose, &c.working_range).object_to_camera();
                assert!((back.translation.vector - pose.translation.vector).norm() < 1e-9);
                assert!(back.rotation.angle_to(&pose.rotation) < 1e-9, "{name}");
            }
        }
    }

    #[test]
    fn long_sequences_stay_in_range_and_move_at_the_documented_speeds() {
        for name in ["knuckle", "pipe_flange", "bridging_link"] {
            let c = config(name);
            let range = &c.working_range;
            let frames = Frames::draw(&c, 7, 3000, 0.0);
            let mut motions = Vec::new();
            for (k, pose) in frames.poses.iter().enumerate() {
                let (tilt, off_axis, distance) = pose_geometry(pose);
                assert!(
                    tilt <= range.max_tilt_deg + RANGE_SLACK,
                    "{name} {k}: tilt {tilt}"
                );
                assert!(
                    off_axis <= range.max_off_axis_deg + RANGE_SLACK,
                    "{name} {k}"
                );
                assert!(
                    distance >= range.distance_mm[0] - RANGE_SLACK
                        && distance <= range.distance_mm[1] + RANGE_SLACK,
                    "{name} {k}: {distance} mm"
                );
                if !full_turn(range) {
                    let roll = pose_roll_deg(pose);
                    assert!(
                        roll >= range.roll_deg[0] - RANGE_SLACK
                            && roll <= range.roll_deg[1] + RANGE_SLACK,
                        "{name} {k}: roll {roll}"
                    );
                }
                if k > 0 {
                    motions.push(max_motion(&c, &frames.poses[k - 1], pose));
                }
            }
            let worst = motions.iter().copied().fold(0.0, f64::max);
            let mean = motions.iter().sum::<f64>() / motions.len() as f64;
            let fast = motions.iter().filter(|&&m| m > 8.0).count();
            let slowest = motions.iter().copied().fold(f64::INFINITY, f64::min);
            assert!(
                worst <= MAX_MARK_MOTION_PX_PER_FRAME + MOTION_SLACK_PX,
                "{name}: {worst} px"
            );
            assert!((2.5..=6.5).contains(&mean), "{name}: mean {mean} px");
            assert!(fast > 50, "{name}: {fast} fast frames");
            assert!(slowest > 0.2, "{name}: slowest {slowest} px");
        }
    }

    #[test]
    fn a_shorter_sequence_is_the_start_of_a_longer_one() {
        let c = config("knuckle");
        let (short, long) = (Frames::draw(&c, 4, 70, 0.6), Frames::draw(&c, 4, 400, 0.6));
        assert_eq!(short.poses[..], long.poses[..70]);
        assert_eq!(short.defocus_sigma_px[..], long.defocus_sigma_px[..70]);
        for (a, b) in short.occluders.iter().zip(&long.occluders) {
            assert_eq!(a.len(), b.len());
            assert!(a.iter().zip(b).all(|(x, y)| x.a == y.a && x.b == y.b));
        }
        assert!(long.occluders.iter().any(|o| !o.is_empty()));
    }

    #[test]
    fn defocus_drifts_within_the_single_image_range() {
        let c = config("knuckle");
        let frames = Frames::draw(&c, 2, 500, 0.0);
        let d = &frames.defocus_sigma_px;
        assert!(d.iter().all(|&s| (0.45..=1.3).contains(&s)));
        let step = d
            .windows(2)
            .map(|w| (w[1] - w[0]).abs())
            .fold(0.0, f32::max);
        assert!(step < 0.1, "defocus step {step}");
        let (lo, hi) = d
            .iter()
            .fold((f32::MAX, f32::MIN), |(a, b), &s| (a.min(s), b.max(s)));
        assert!(hi - lo > 0.2, "defocus should drift: {lo}..{hi}");
    }

    #[test]
    fn occluders_fill_about_the_asked_share_and_slide_smoothly() {
        let c = config("knuckle");
        for p in [0.3, 0.7] {
            let frames = Frames::draw(&c, 5, 4000, p);
            let share = frames.occluders.iter().filter(|o| !o.is_empty()).count() as f64 / 4000.0;
            assert!((share - p).abs() < 0.15, "asked {p}, got {share}");
            for k in 1..frames.occluders.len() {
                let (a, b) = (&frames.occluders[k - 1], &frames.occluders[k]);
                if a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.a == y.a) {
                    for (x, y) in a.iter().zip(b) {
                        let tip = (x.b[0] - y.b[0]).hypot(x.b[1] - y.b[1]);
                        assert!(
                            tip <= OCCLUDER_SLIDE_PX_PER_FRAME + MAX_MARK_MOTION_PX_PER_FRAME + 1.0,
                            "frame {k}: tip moved {tip} px"
                        );
                    }
                }
            }
        }
        let none = Frames::draw(&c, 5, 300, 0.0);
        assert!(none.occluders.iter().all(Vec::is_empty));
    }
}
