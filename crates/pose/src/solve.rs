//! Pose from identified marks with OpenCV, and the checks OpenCV skips.
//!
//! Solver: all used marks coplanar -> `SOLVEPNP_IPPE` (both of its
//! solutions are refined and the runner-up is reported, since a planar
//! target seen small is often ambiguous); otherwise `SOLVEPNP_SQPNP`; then
//! Levenberg-Marquardt refinement on all points (in Rust: the same
//! minimisation as `solvePnPRefineLM` without its per-call overhead). When
//! SQPnP's answer fits worse than `FALLBACK_RMS_PX` (OpenCV 4.6's SQPnP
//! can land in a wrong minimum with few points, depending on their order),
//! the refinement also starts from the P3P solutions of point triples and
//! the best fit wins.
//! [`refine`] (from a given pose, used thousands of times per image by the
//! verification) runs the same Levenberg-Marquardt minimisation.
//! Distortion comes from the config.
//!
//! OpenCV may report success with a meaningless pose, so every estimate is
//! checked: inputs finite and not degenerate (spread and collinearity of
//! the image points), result finite, every used mark in front of the camera
//! and facing it, and the pose well conditioned: the first-order covariance
//! `sigma^2 (J^T J)^-1` of the six pose parameters for `noise_px` centre
//! noise must not leave the distance uncertain by more than
//! `max_depth_uncertainty` of itself.

use nalgebra::{DMatrix, Isometry3, Matrix3, Point2, Point3, SymmetricEigen, Vector3};
use opencv::calib3d;
use opencv::core::{Mat, Point2d, Point3d, Vector};
use opencv::prelude::*;

use itertag_core::Constellation;
use itertag_core::pose::{object_to_camera_from_rvec_tvec, rvec_tvec};

use crate::error::{PoseError, Result};

/// One identified mark: which marker (index in the config's `markers`) is
/// seen where (pixels, as detected).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correspondence {
    /// Index of the marker in `Constellation::markers`.
    pub marker: usize,
    /// Detected centre in pixels.
    pub pixel: Point2<f64>,
}

/// Settings of the pose checks.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseOptions {
    /// Centre noise assumed for the conditioning check (pixels).
    pub noise_px: f64,
    /// Largest accepted standard deviation of the distance, as a fraction
    /// of the distance, at `noise_px`.
    pub max_depth_uncertainty: f64,
    /// Smallest accepted spread of the image points: RMS radius about their
    /// centroid, in pixels.
    pub min_spread_px: f64,
    /// Smallest accepted ratio of the image points' minor to major axis
    /// (0: collinear).
    pub min_axis_ratio: f64,
}

impl Default for PoseOptions {
    fn default() -> Self {
        PoseOptions {
            noise_px: 0.3,
            max_depth_uncertainty: 0.03,
            min_spread_px: 8.0,
            min_axis_ratio: 0.05,
        }
    }
}

/// Which OpenCV solver gave the initial pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Solver {
    /// `SOLVEPNP_IPPE` (coplanar marks).
    Ippe,
    /// `SOLVEPNP_SQPNP` (general layouts).
    Sqpnp,
    /// Refinement from a given initial pose.
    Refined,
}

/// A checked pose estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseEstimate {
    /// The pose: `p_cam = object_to_camera * p_obj`.
    pub object_to_camera: Isometry3<f64>,
    /// Reprojection distance of each correspondence, pixels.
    pub residuals_px: Vec<f64>,
    /// RMS of `residuals_px`.
    pub reprojection_rms_px: f64,
    /// The solver used.
    pub solver: Solver,
    /// For coplanar marks: IPPE's other solution (refined) and its
    /// reprojection RMS, when it is a physical pose. Close RMS values mean
    /// the pose is ambiguous (the flip of a planar target seen small).
    pub alternative: Option<(Isometry3<f64>, f64)>,
    /// Standard deviation of the distance (mm) at the assumed noise.
    pub depth_std_mm: f64,
    /// Standard deviation of the rotation (degrees, largest axis) at the
    /// assumed noise.
    pub rotation_std_deg: f64,
}

fn object_points(constellation: &Constellation, c: &[Correspondence]) -> Vector<Point3d> {
    c.iter()
        .map(|c| {
            let p = constellation.markers[c.marker].position_mm;
            Point3d::new(p.x, p.y, p.z)
        })
        .collect()
}

fn image_points(c: &[Correspondence]) -> Vector<Point2d> {
    c.iter()
        .map(|c| Point2d::new(c.pixel.x, c.pixel.y))
        .collect()
}

fn camera_mats(constellation: &Constellation) -> Result<(Mat, Mat)> {
    let cam = &constellation.camera;
    let k = Mat::from_slice_2d(&[
        [cam.fx, 0.0, cam.cx],
        [0.0, cam.fy, cam.cy],
        [0.0, 0.0, 1.0],
    ])?;
    let d = Mat::from_slice(&cam.distortion)?.try_clone()?;
    Ok((k, d))
}

fn vec3(m: &Mat) -> Result<[f64; 3]> {
    let mut out = [0.0; 3];
    for (i, v) in out.iter_mut().enumerate() {
        *v = *m.at::<f64>(i as i32)?;
    }
    Ok(out)
}

/// Reprojection distance of each correspondence under a pose.
pub fn residuals(
    constellation: &Constellation,
    correspondences: &[Correspondence],
    object_to_camera: &Isometry3<f64>,
) -> Vec<f64> {
    correspondences
        .iter()
        .map(|c| {
            let p: Point3<f64> = object_to_camera * constellation.markers[c.marker].position_mm;
            constellation
                .camera
                .project(&p)
                .map_or(f64::INFINITY, |q| (q - c.pixel).norm())
        })
        .collect()
}

fn rms(values: &[f64]) -> f64 {
    (values.iter().map(|v| v * v).sum::<f64>() / values.len().max(1) as f64).sqrt()
}

/// Checks the correspondences themselves.
fn check_input(
    constellation: &Constellation,
    c: &[Correspondence],
    options: &PoseOptions,
    min_points: usize,
) -> Result<()> {
    if c.len() < min_points {
        return Err(PoseError::TooFewPoints(c.len()));
    }
    let mut seen = vec![false; constellation.markers.len()];
    for (i, c) in c.iter().enumerate() {
        if c.marker >= seen.len() {
            return Err(PoseError::BadCorrespondence(format!(
                "marker index {} but the constellation has {} markers",
                c.marker,
                seen.len()
            )));
        }
        if seen[c.marker] {
            return Err(PoseError::BadCorrespondence(format!(
                "marker id {} used twice",
                constellation.markers[c.marker].id
            )));
        }
        seen[c.marker] = true;
        if !c.pixel.x.is_finite() || !c.pixel.y.is_finite() {
            return Err(PoseError::NonFinite(i));
        }
    }
    let n = c.len() as f64;
    let mean = c
        .iter()
        .fold(nalgebra::Vector2::zeros(), |a, c| a + c.pixel.coords)
        / n;
    let mut cov = nalgebra::Matrix2::zeros();
    for c in c {
        let d = c.pixel.coords - mean;
        cov += d * d.transpose() / n;
    }
    let eig = SymmetricEigen::new(cov);
    let (lo, hi) = (
        eig.eigenvalues.min().max(0.0),
        eig.eigenvalues.max().max(0.0),
    );
    let spread = (lo + hi).sqrt();
    if spread < options.min_spread_px {
        return Err(PoseError::Degenerate(format!(
            "image points spread {spread:.1} px, at least {} px needed",
            options.min_spread_px
        )));
    }
    if (lo / hi).sqrt() < options.min_axis_ratio {
        return Err(PoseError::Degenerate(format!(
            "image points nearly collinear (axis ratio {:.3}, at least {} needed)",
            (lo / hi).sqrt(),
            options.min_axis_ratio
        )));
    }
    Ok(())
}

/// Whether the used marks are coplanar (within 1e-3 of the layout's size).
pub fn coplanar(constellation: &Constellation, c: &[Correspondence]) -> bool {
    let pts: Vec<Vector3<f64>> = c
        .iter()
        .map(|c| constellation.markers[c.marker].position_mm.coords)
        .collect();
    let n = pts.len() as f64;
    let mean = pts.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let mut cov = Matrix3::zeros();
    for p in &pts {
        let d = p - mean;
        cov += d * d.transpose();
    }
    let e = SymmetricEigen::new(cov).eigenvalues;
    e.min().max(0.0).sqrt() <= 1e-3 * e.max().max(0.0).sqrt()
}

/// Levenberg-Marquardt refinement of the reprojection error in Rust (no
/// OpenCV round trip: the verification loop refines thousands of times per
/// image). Parameters: a rotation increment applied on the left and the
/// translation; Jacobian by central differences through the camera model
/// (distortion included).
fn refine_lm_native(
    constellation: &Constellation,
    c: &[Correspondence],
    initial: &Isometry3<f64>,
) -> Isometry3<f64> {
    use nalgebra::{Matrix6, Translation3, UnitQuaternion, Vector6};
    let cam = &constellation.camera;
    let pts: Vec<Point3<f64>> = c
        .iter()
        .map(|c| constellation.markers[c.marker].position_mm)
        .collect();
    let residuals = |pose: &Isometry3<f64>, out: &mut Vec<f64>| {
        out.clear();
        for (p, c) in pts.iter().zip(c) {
            let q: Point3<f64> = pose * p;
            match cam.project(&q) {
                Some(px) => {
                    out.push(px.x - c.pixel.x);
                    out.push(px.y - c.pixel.y);
                }
                None => {
                    out.push(1e6);
                    out.push(1e6);
                }
            }
        }
    };
    let apply = |pose: &Isometry3<f64>, d: &Vector6<f64>| {
        let dr = UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
        Isometry3::from_parts(
            Translation3::from(pose.translation.vector + Vector3::new(d[3], d[4], d[5])),
            dr * pose.rotation,
        )
    };
    let cost = |r: &[f64]| r.iter().map(|v| v * v).sum::<f64>();
    let mut pose = *initial;
    let mut r = Vec::with_capacity(2 * c.len());
    residuals(&pose, &mut r);
    let mut e = cost(&r);
    let mut lambda: f64 = 1e-3;
    let (mut rp, mut rm) = (Vec::new(), Vec::new());
    let mut jac = vec![[0.0f64; 6]; 2 * c.len()];
    for _ in 0..30 {
        let ht = 1e-5 * pose.translation.vector.norm().max(1.0);
        for k in 0..6 {
            let h = if k < 3 { 1e-6 } else { ht };
            let mut d = Vector6::zeros();
            d[k] = h;
            residuals(&apply(&pose, &d), &mut rp);
            d[k] = -h;
            residuals(&apply(&pose, &d), &mut rm);
            for (row, (a, b)) in rp.iter().zip(&rm).enumerate() {
                jac[row][k] = (a - b) / (2.0 * h);
            }
        }
        let mut jtj = Matrix6::<f64>::zeros();
        let mut jtr = Vector6::<f64>::zeros();
        for (row, jr) in jac.iter().enumerate() {
            for a in 0..6 {
                jtr[a] += jr[a] * r[row];
                for b in 0..6 {
                    jtj[(a, b)] += jr[a] * jr[b];
                }
            }
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut m = jtj;
            for a in 0..6 {
                m[(a, a)] += lambda * jtj[(a, a)].max(1e-12);
            }
            let Some(delta) = m.lu().solve(&(-jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let trial = apply(&pose, &delta);
            residuals(&trial, &mut rp);
            let e_new = cost(&rp);
            if e_new < e {
                let small = delta.norm() < 1e-10 || (e - e_new) < 1e-14 * e.max(1e-300);
                pose = trial;
                std::mem::swap(&mut r, &mut rp);
                e = e_new;
                lambda = (lambda * 0.1).max(1e-12);
                improved = !small;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    pose
}

/// Why a pose is not physical, if it is not: not finite, a used mark
/// behind the camera or facing away.
fn implausibility(
    constellation: &Constellation,
    c: &[Correspondence],
    pose: &Isometry3<f64>,
) -> Option<String> {
    let (r, t) = rvec_tvec(pose);
    if r.iter().chain(t.iter()).any(|v| !v.is_finite()) {
        return Some("not finite".into());
    }
    for c in c {
        let id = constellation.markers[c.marker].id;
        let expected = constellation.expected_mark(pose, c.marker);
        if expected.camera_mm.z <= 0.0 {
            return Some(format!("marker {id} behind the camera"));
        }
        if !expected.facing {
            return Some(format!("marker {id} would face away from the camera"));
        }
    }
    None
}

/// First-order uncertainty of a pose: (distance std in mm, largest rotation
/// std in degrees) for `noise_px` isotropic centre noise.
fn uncertainty(
    constellation: &Constellation,
    c: &[Correspondence],
    pose: &Isometry3<f64>,
    noise_px: f64,
) -> (f64, f64) {
    let (r, t) = rvec_tvec(pose);
    let params = [r[0], r[1], r[2], t[0], t[1], t[2]];
    let project = |p: &[f64; 6]| -> Vec<f64> {
        let iso = object_to_camera_from_rvec_tvec([p[0], p[1], p[2]], [p[3], p[4], p[5]]);
        c.iter()
            .flat_map(|c| {
                let q: Point3<f64> = iso * constellation.markers[c.marker].position_mm;
                let px = constellation
                    .camera
                    .project(&q)
                    .unwrap_or(Point2::new(f64::NAN, f64::NAN));
                [px.x, px.y]
            })
            .collect()
    };
    let mut j = DMatrix::zeros(2 * c.len(), 6);
    for k in 0..6 {
        let h = if k < 3 {
            1e-6
        } else {
            1e-4 * t[2].abs().max(1.0)
        };
        let (mut plus, mut minus) = (params, params);
        plus[k] += h;
        minus[k] -= h;
        let (a, b) = (project(&plus), project(&minus));
        for row in 0..a.len() {
            j[(row, k)] = (a[row] - b[row]) / (2.0 * h);
        }
    }
    let info = j.transpose() * &j;
    let Some(cov) = info.try_inverse() else {
        return (f64::INFINITY, f64::INFINITY);
    };
    let cov = cov * (noise_px * noise_px);
    let dir = Vector3::new(t[0], t[1], t[2]).normalize();
    let ct = cov.fixed_view::<3, 3>(3, 3).into_owned();
    let depth_var = (dir.transpose() * ct * dir)[(0, 0)];
    let cr = cov.fixed_view::<3, 3>(0, 0).into_owned();
    let rot_var = SymmetricEigen::new(cr).eigenvalues.max();
    (
        depth_var.max(0.0).sqrt(),
        rot_var.max(0.0).sqrt().to_degrees(),
    )
}

fn finish(
    constellation: &Constellation,
    c: &[Correspondence],
    pose: Isometry3<f64>,
    solver: Solver,
    alternative: Option<(Isometry3<f64>, f64)>,
    options: &PoseOptions,
) -> Result<PoseEstimate> {
    if let Some(why) = implausibility(constellation, c, &pose) {
        return Err(PoseError::Implausible(why));
    }
    let (depth_std_mm, rotation_std_deg) = uncertainty(constellation, c, &pose, options.noise_px);
    let distance = pose.translation.vector.norm();
    let well_conditioned = depth_std_mm <= options.max_depth_uncertainty * distance;
    if !well_conditioned {
        return Err(PoseError::Implausible(format!(
            "ill-conditioned: distance {distance:.0} mm uncertain by {depth_std_mm:.1} mm at {} px noise (at most {:.0}% accepted)",
            options.noise_px,
            100.0 * options.max_depth_uncertainty
        )));
    }
    let residuals_px = residuals(constellation, c, &pose);
    Ok(PoseEstimate {
        object_to_camera: pose,
        reprojection_rms_px: rms(&residuals_px),
        residuals_px,
        solver,
        alternative,
        depth_std_mm,
        rotation_std_deg,
    })
}

/// Estimates the pose from at least 4 identified marks (see the module docs).
pub fn estimate(
    constellation: &Constellation,
    correspondences: &[Correspondence],
    options: &PoseOptions,
) -> Result<PoseEstimate> {
    check_input(constellation, correspondences, options, 4)?;
    let objects = object_points(constellation, correspondences);
    let images = image_points(correspondences);
    let (k, d) = camera_mats(constellation)?;
    let planar = coplanar(constellation, correspondences);
    let method = if planar {
        calib3d::SolvePnPMethod::SOLVEPNP_IPPE
    } else {
        calib3d::SolvePnPMethod::SOLVEPNP_SQPNP
    };
    let mut rvecs: Vector<Mat> = Vector::new();
    let mut tvecs: Vector<Mat> = Vector::new();
    let mut errors = Mat::default();
    let found = calib3d::solve_pnp_generic(
        &objects,
        &images,
        &k,
        &d,
        &mut rvecs,
        &mut tvecs,
        false,
        method,
        &Mat::default(),
        &Mat::default(),
        &mut errors,
    )?;
    // A start refined on all points, with its RMS, when physical.
    let refined = |pose: &Isometry3<f64>| -> Option<(Isometry3<f64>, f64)> {
        let r = refine_lm_native(constellation, correspondences, pose);
        implausibility(constellation, correspondences, &r)
            .is_none()
            .then(|| (r, rms(&residuals(constellation, correspondences, &r))))
    };
    let mut solutions: Vec<(Isometry3<f64>, f64)> = Vec::new();
    for i in 0..found.max(0) as usize {
        let pose = object_to_camera_from_rvec_tvec(vec3(&rvecs.get(i)?)?, vec3(&tvecs.get(i)?)?);
        solutions.extend(refined(&pose));
    }
    solutions.sort_by(|a, b| a.1.total_cmp(&b.1));
    // OpenCV 4.6's SQPnP can return a wrong local minimum for few points,
    // depending on their order (measured: 4 knuckle marks fitted to 4.3 px
    // RMS in one order, 0.04 px in another). When its answer does not fit,
    // refine also from the best P3P solution of each of the first
    // MAX_FALLBACK_TRIPLES point triples (all of them for 4 points) and keep
    // the best fit. (A wrong assignment pays this too, so it stays small.)
    if !planar && solutions.first().is_none_or(|s| s.1 > FALLBACK_RMS_PX) {
        for triple in triples(correspondences.len()) {
            let three = [
                correspondences[triple[0]],
                correspondences[triple[1]],
                correspondences[triple[2]],
            ];
            let Ok(poses) = p3p(constellation, &three) else {
                continue;
            };
            // Only the P3P pose fitting all points best is refined.
            let best = poses
                .into_iter()
                .filter(|p| implausibility(constellation, correspondences, p).is_none())
                .map(|p| {
                    let e = rms(&residuals(constellation, correspondences, &p));
                    (p, e)
                })
                .filter(|(_, e)| e.is_finite())
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((pose, _)) = best {
                solutions.extend(refined(&pose));
            }
        }
        solutions.sort_by(|a, b| a.1.total_cmp(&b.1));
        solutions.dedup_by(|a, b| {
            (a.0.translation.vector - b.0.translation.vector).norm() < 1e-6
                && (a.0.rotation.inverse() * b.0.rotation).angle() < 1e-9
        });
    }
    let Some(&(best, _)) = solutions.first() else {
        return Err(PoseError::Implausible(format!(
            "{} returned no physical pose ({found} solutions)",
            if planar { "IPPE" } else { "SQPnP" }
        )));
    };
    let alternative = solutions.get(1).copied();
    let solver = if planar { Solver::Ippe } else { Solver::Sqpnp };
    finish(
        constellation,
        correspondences,
        best,
        solver,
        alternative,
        options,
    )
}

/// Reprojection RMS (pixels) above which [`estimate`] distrusts SQPnP's
/// answer and also starts from P3P solutions.
const FALLBACK_RMS_PX: f64 = 0.5;

/// Most point triples the P3P fallback tries.
const MAX_FALLBACK_TRIPLES: usize = 4;

/// Index triples of `n` points (first [`MAX_FALLBACK_TRIPLES`]).
fn triples(n: usize) -> Vec<[usize; 3]> {
    let mut out = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            for c in b + 1..n {
                if out.len() < MAX_FALLBACK_TRIPLES {
                    out.push([a, b, c]);
                }
            }
        }
    }
    out
}

/// Refines a pose from an initial guess (Levenberg-Marquardt, in Rust) and
/// checks it. Needs at least 4 correspondences.
pub fn refine(
    constellation: &Constellation,
    correspondences: &[Correspondence],
    initial: &Isometry3<f64>,
    options: &PoseOptions,
) -> Result<PoseEstimate> {
    check_input(constellation, correspondences, options, 4)?;
    let pose = refine_lm_native(constellation, correspondences, initial);
    finish(
        constellation,
        correspondences,
        pose,
        Solver::Refined,
        None,
        options,
    )
}

/// Levenberg-Marquardt refinement from `initial` on as few as 3
/// correspondences (then exactly determined: the nearest P3P solution),
/// without the conditioning checks; for leave-one-out predictions. `None`
/// when the result is not physical.
pub fn refine_minimal(
    constellation: &Constellation,
    correspondences: &[Correspondence],
    initial: &Isometry3<f64>,
) -> Option<Isometry3<f64>> {
    if correspondences.len() < 3 {
        return None;
    }
    let pose = refine_lm_native(constellation, correspondences, initial);
    implausibility(constellation, correspondences, &pose)
        .is_none()
        .then_some(pose)
}

/// The poses (up to 4) that put three markers exactly on three image points
/// (OpenCV `solveP3P`, `SOLVEPNP_AP3P`), keeping only physical ones (in
/// front of the camera, marks facing it). No conditioning check: these are
/// hypotheses to verify against the other marks.
pub fn p3p(
    constellation: &Constellation,
    correspondences: &[Correspondence; 3],
) -> Result<Vec<Isometry3<f64>>> {
    for (i, c) in correspondences.iter().enumerate() {
        if c.marker >= constellation.markers.len() {
            return Err(PoseError::BadCorrespondence(format!(
                "marker index {}",
                c.marker
            )));
        }
        if !c.pixel.x.is_finite() || !c.pixel.y.is_finite() {
            return Err(PoseError::NonFinite(i));
        }
    }
    let objects = object_points(constellation, correspondences);
    let images = image_points(correspondences);
    let (k, d) = camera_mats(constellation)?;
    let mut rvecs: Vector<Mat> = Vector::new();
    let mut tvecs: Vector<Mat> = Vector::new();
    let n = calib3d::solve_p3p(
        &objects,
        &images,
        &k,
        &d,
        &mut rvecs,
        &mut tvecs,
        calib3d::SOLVEPNP_AP3P,
    )?;
    let mut out = Vec::new();
    for i in 0..n.max(0) as usize {
        let pose = object_to_camera_from_rvec_tvec(vec3(&rvecs.get(i)?)?, vec3(&tvecs.get(i)?)?);
        if implausibility(constellation, correspondences, &pose).is_none() {
            out.push(pose);
        }
    }
    Ok(out)
}
