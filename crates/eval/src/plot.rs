//! Small PNG charts drawn with OpenCV (no plotting dependency): grouped
//! bar charts of rates and histograms of errors.

use std::path::Path;

use opencv::core::{CV_8UC3, Mat, Point, Rect, Scalar, Vector};
use opencv::{imgcodecs, imgproc};

const W: i32 = 760;
const H: i32 = 420;
const LEFT: i32 = 60;
const RIGHT: i32 = 20;
const TOP: i32 = 50;
const BOTTOM: i32 = 60;

fn colour(i: usize) -> Scalar {
    const C: [(f64, f64, f64); 4] = [
        (200.0, 120.0, 30.0),
        (60.0, 160.0, 60.0),
        (40.0, 60.0, 220.0),
        (150.0, 150.0, 150.0),
    ];
    let (b, g, r) = C[i % C.len()];
    Scalar::new(b, g, r, 0.0)
}

fn text(img: &mut Mat, s: &str, x: i32, y: i32, scale: f64) -> opencv::Result<()> {
    imgproc::put_text(
        img,
        s,
        Point::new(x, y),
        imgproc::FONT_HERSHEY_SIMPLEX,
        scale,
        Scalar::new(20.0, 20.0, 20.0, 0.0),
        1,
        imgproc::LINE_AA,
        false,
    )
}

fn canvas(title: &str) -> opencv::Result<Mat> {
    let mut img = Mat::new_rows_cols_with_default(H, W, CV_8UC3, Scalar::all(255.0))?;
    text(&mut img, title, LEFT, 28, 0.6)?;
    let axis = Scalar::new(60.0, 60.0, 60.0, 0.0);
    imgproc::line(
        &mut img,
        Point::new(LEFT, TOP),
        Point::new(LEFT, H - BOTTOM),
        axis,
        1,
        imgproc::LINE_8,
        0,
    )?;
    imgproc::line(
        &mut img,
        Point::new(LEFT, H - BOTTOM),
        Point::new(W - RIGHT, H - BOTTOM),
        axis,
        1,
        imgproc::LINE_8,
        0,
    )?;
    Ok(img)
}

fn save(path: &Path, img: &Mat) -> Result<(), String> {
    let mut buf = Vector::<u8>::new();
    imgcodecs::imencode_def(".png", img, &mut buf).map_err(|e| e.message)?;
    itertag_core::io::write_atomic(path, buf.as_slice()).map_err(|e| e.to_string())
}

/// A grouped bar chart of rates in `[0, 1]`: one group per label, one bar
/// per series (`None`: no bar). A legend names the series.
pub fn bar_chart(
    path: &Path,
    title: &str,
    labels: &[String],
    series: &[(String, Vec<Option<f64>>)],
) -> Result<(), String> {
    let draw = || -> opencv::Result<Mat> {
        let mut img = canvas(title)?;
        let plot_h = f64::from(H - TOP - BOTTOM);
        for k in 0..=4 {
            let v = f64::from(k) * 0.25;
            let y = H - BOTTOM - (v * plot_h) as i32;
            imgproc::line(
                &mut img,
                Point::new(LEFT - 4, y),
                Point::new(W - RIGHT, y),
                Scalar::all(225.0),
                1,
                imgproc::LINE_8,
                0,
            )?;
            text(&mut img, &format!("{:.0}%", v * 100.0), 8, y + 4, 0.4)?;
        }
        let groups = labels.len().max(1) as i32;
        let group_w = (W - LEFT - RIGHT) / groups;
        let bar_w = (group_w - 10) / series.len().max(1) as i32;
        for (g, label) in labels.iter().enumerate() {
            let x0 = LEFT + g as i32 * group_w + 5;
            for (s, (_, values)) in series.iter().enumerate() {
                if let Some(Some(v)) = values.get(g) {
                    let h = (v.clamp(0.0, 1.0) * plot_h) as i32;
                    let rect =
                        Rect::new(x0 + s as i32 * bar_w, H - BOTTOM - h, bar_w - 2, h.max(1));
                    imgproc::rectangle(&mut img, rect, colour(s), -1, imgproc::LINE_8, 0)?;
                }
            }
            text(&mut img, label, x0, H - BOTTOM + 18, 0.45)?;
        }
        for (s, (name, _)) in series.iter().enumerate() {
            let y = H - 18;
            let x = LEFT + s as i32 * 240;
            imgproc::rectangle(
                &mut img,
                Rect::new(x, y - 10, 12, 12),
                colour(s),
                -1,
                imgproc::LINE_8,
                0,
            )?;
            text(&mut img, name, x + 18, y, 0.45)?;
        }
        Ok(img)
    };
    let img = draw().map_err(|e| e.message)?;
    save(path, &img)
}

/// A histogram of `values` (20 bins from 0 to the largest value), with the
/// mean and maximum written under the title.
pub fn histogram(path: &Path, title: &str, unit: &str, values: &[f64]) -> Result<(), String> {
    let draw = || -> opencv::Result<Mat> {
        let mut img = canvas(title)?;
        if values.is_empty() {
            text(&mut img, "no values", LEFT + 20, H / 2, 0.6)?;
            return Ok(img);
        }
        let max = values.iter().copied().fold(0.0f64, f64::max).max(1e-9);
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        text(
            &mut img,
            &format!(
                "n = {}, mean {mean:.3} {unit}, max {max:.3} {unit}",
                values.len()
            ),
            LEFT,
            46,
            0.45,
        )?;
        let bins = 20usize;
        let mut counts = vec![0usize; bins];
        for v in values {
            counts[((v / max * bins as f64) as usize).min(bins - 1)] += 1;
        }
        let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
        let plot_h = f64::from(H - TOP - BOTTOM - 10);
        let bw = (W - LEFT - RIGHT) / bins as i32;
        for (i, c) in counts.iter().enumerate() {
            let h = (*c as f64 / top * plot_h) as i32;
            let rect = Rect::new(LEFT + i as i32 * bw + 1, H - BOTTOM - h, bw - 2, h.max(0));
            imgproc::rectangle(&mut img, rect, colour(0), -1, imgproc::LINE_8, 0)?;
        }
        for k in 0..=4 {
            let x = LEFT + (f64::from(k) / 4.0 * f64::from(W - LEFT - RIGHT)) as i32;
            text(
                &mut img,
                &format!("{:.2}", max * f64::from(k) / 4.0),
                x - 10,
                H - BOTTOM + 18,
                0.4,
            )?;
        }
        text(&mut img, unit, W - RIGHT - 40, H - BOTTOM + 40, 0.45)?;
        text(&mut img, &format!("{}", top as usize), 8, TOP + 14, 0.4)?;
        Ok(img)
    };
    let img = draw().map_err(|e| e.message)?;
    save(path, &img)
}
