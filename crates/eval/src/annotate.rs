//! Annotated detection images, like the paper's Figures 4-6: every
//! candidate faintly circled, identified marks circled in green with their
//! ids, the whole constellation projected from the pose (crosses, joined in
//! id order) and the status written in the corner.

use std::path::Path;

use nalgebra::Point3;
use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::{imgcodecs, imgproc};

use itertag_core::{Constellation, GrayImage};

use itertag_pipeline::{DetectOptions, DetectionResult, Keep, Pipeline, Status};

/// Detects in an image file (as [`Pipeline::detect_file_with`]) and
/// writes the annotated image to `out` (PNG, atomically). A failure to
/// annotate does not change the result; it is returned beside it.
pub fn detect_file_annotated(
    pipeline: &Pipeline,
    path: &Path,
    name: &str,
    out: &Path,
    options: &DetectOptions,
) -> (DetectionResult, Result<(), String>) {
    let mut keep = Keep::default();
    let result = pipeline.detect_file_with(path, name, options, &mut keep);
    let written = match &keep.image {
        Some(image) => {
            let marks: Vec<(f64, f64, bool)> = keep
                .scored
                .iter()
                .map(|s| (s.candidate.centre_px.x, s.candidate.centre_px.y, s.kept))
                .collect();
            write_detection(
                out,
                image,
                &pipeline.bundle().constellation,
                &result,
                &marks,
            )
            .map_err(|e| format!("{}: cannot write annotated image: {e}", out.display()))
        }
        None => Ok(()),
    };
    (result, written)
}

/// Writes the annotated image as PNG (atomically).
pub fn write_detection(
    path: &Path,
    image: &GrayImage,
    constellation: &Constellation,
    result: &DetectionResult,
    candidates: &[(f64, f64, bool)],
) -> Result<(), String> {
    let err = |e: opencv::Error| e.message;
    let grey =
        Mat::new_rows_cols_with_data(image.height() as i32, image.width() as i32, image.pixels())
            .map_err(err)?;
    let mut colour = Mat::default();
    imgproc::cvt_color_def(&grey, &mut colour, imgproc::COLOR_GRAY2BGR).map_err(err)?;
    let p = |x: f64, y: f64| Point::new(x.round() as i32, y.round() as i32);
    for &(x, y, kept) in candidates {
        let c = if kept {
            Scalar::new(0.0, 200.0, 255.0, 0.0)
        } else {
            Scalar::new(0.0, 0.0, 160.0, 0.0)
        };
        imgproc::circle(&mut colour, p(x, y), 6, c, 1, imgproc::LINE_AA, 0).map_err(err)?;
    }
    if let Some(pose) = &result.pose {
        draw_pose(&mut colour, constellation, &pose.object_to_camera).map_err(err)?;
    }
    let green = Scalar::new(0.0, 255.0, 0.0, 0.0);
    for m in &result.markers {
        imgproc::circle(&mut colour, p(m.x, m.y), 9, green, 2, imgproc::LINE_AA, 0).map_err(err)?;
        imgproc::put_text(
            &mut colour,
            &m.id.to_string(),
            p(m.x + 10.0, m.y - 10.0),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.6,
            green,
            2,
            imgproc::LINE_AA,
            false,
        )
        .map_err(err)?;
    }
    let status = status_line(result);
    let colour_of = if result.status == Status::Identified {
        green
    } else {
        Scalar::new(0.0, 0.0, 255.0, 0.0)
    };
    imgproc::put_text(
        &mut colour,
        &status,
        Point::new(8, 22),
        imgproc::FONT_HERSHEY_SIMPLEX,
        0.6,
        colour_of,
        2,
        imgproc::LINE_AA,
        false,
    )
    .map_err(err)?;
    let mut buf = Vector::<u8>::new();
    imgcodecs::imencode_def(".png", &colour, &mut buf).map_err(err)?;
    itertag_core::io::write_atomic(path, buf.as_slice()).map_err(|e| e.to_string())?;
    Ok(())
}

/// The pose's marks, projected, as blue crosses joined in id order.
fn draw_pose(
    colour: &mut Mat,
    constellation: &Constellation,
    iso: &nalgebra::Isometry3<f64>,
) -> opencv::Result<()> {
    let p = |x: f64, y: f64| Point::new(x.round() as i32, y.round() as i32);
    let blue = Scalar::new(255.0, 160.0, 0.0, 0.0);
    let mut sorted: Vec<_> = constellation.markers.iter().collect();
    sorted.sort_by_key(|m| m.id);
    let pts: Vec<Option<Point>> = sorted
        .iter()
        .map(|m| {
            let q: Point3<f64> = iso * m.position_mm;
            constellation.camera.project(&q).map(|q| p(q.x, q.y))
        })
        .collect();
    for w in pts.windows(2) {
        if let [Some(a), Some(b)] = w {
            imgproc::line(colour, *a, *b, blue, 1, imgproc::LINE_AA, 0)?;
        }
    }
    for q in pts.iter().flatten() {
        imgproc::draw_marker(
            colour,
            *q,
            blue,
            imgproc::MARKER_CROSS,
            10,
            1,
            imgproc::LINE_AA,
        )?;
    }
    Ok(())
}

/// The annotation's first line: the status, and for an identification its
/// marks, reprojection RMS and whether it was tracked.
fn status_line(result: &DetectionResult) -> String {
    match result.status {
        Status::Identified => format!(
            "identified {} marks, rms {:.2} px{}",
            result.markers.len(),
            result.pose.as_ref().map_or(0.0, |p| p.reprojection_rms_px),
            match result.method {
                Some(itertag_pipeline::verify::Method::Tracked) => ", tracked",
                _ => "",
            }
        ),
        other => other.as_str().to_string(),
    }
}
