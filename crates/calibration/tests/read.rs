//! Calibration files as their writers write them, and every way one can be
//! wrong. OpenCV files are written here with `cv::FileStorage` in write
//! mode, with the keys `samples/cpp/calibration.cpp` writes; ROS files are
//! text in the layout `camera_calibration` writes.

use std::path::{Path, PathBuf};

use itertag_calibration::{Calibration, CalibrationError, CalibrationFormat, read};
use itertag_core::{Camera, Constellation};
use opencv::core::{
    CV_32F, CV_64F, FileStorage, FileStorage_WRITE, FileStorageTrait, Mat, MatTrait, Scalar,
};

/// The camera every sample file holds unless a test changes it.
fn camera() -> Camera {
    Camera {
        width: 720,
        height: 576,
        fx: 1043.5182731,
        fy: 1041.0701944,
        cx: 362.147823,
        cy: 285.902114,
        distortion: [-0.08312, 0.1417, 0.000912, -0.000433, -0.0521],
    }
}

fn mat(rows: i32, cols: i32, depth: i32, data: &[f64]) -> Mat {
    let mut m = Mat::new_rows_cols_with_default(rows, cols, depth, Scalar::all(0.0)).expect("mat");
    for (i, &v) in data.iter().enumerate() {
        let (r, c) = (i as i32 / cols, i as i32 % cols);
        if depth == CV_32F {
            *m.at_2d_mut::<f32>(r, c).expect("at") = v as f32;
        } else {
            *m.at_2d_mut::<f64>(r, c).expect("at") = v;
        }
    }
    m
}

fn k_of(c: &Camera) -> [f64; 9] {
    [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]
}

/// What a sample file holds; each test changes what it needs.
struct Sample {
    width: Option<i32>,
    height: Option<i32>,
    k: Option<Mat>,
    d: Option<Mat>,
    /// The camera calibration tutorial's `fisheye_model` key.
    fisheye_model: Option<i32>,
}

impl Sample {
    /// As `calibration.cpp` writes it: 8 coefficients in a column, k4-k6 zero.
    fn calibration_cpp() -> Self {
        let c = camera();
        let mut d = c.distortion.to_vec();
        d.extend([0.0; 3]);
        Sample {
            width: Some(c.width as i32),
            height: Some(c.height as i32),
            k: Some(mat(3, 3, CV_64F, &k_of(&c))),
            d: Some(mat(8, 1, CV_64F, &d)),
            fisheye_model: None,
        }
    }

    fn with_d(mut self, rows: i32, cols: i32, data: &[f64]) -> Self {
        self.d = Some(mat(rows, cols, CV_64F, data));
        self
    }

    fn with_k(mut self, rows: i32, cols: i32, data: &[f64]) -> Self {
        self.k = Some(mat(rows, cols, CV_64F, data));
        self
    }

    /// Writes it with FileStorage to `path` (the extension picks the syntax).
    fn write(&self, path: &Path) {
        let mut fs = FileStorage::new(path.to_str().expect("utf-8"), FileStorage_WRITE, "")
            .expect("open for writing");
        fs.write_str("calibration_time", "Thu 18 Dec 2026 10:12:31 CET")
            .expect("w");
        fs.write_i32("nframes", 14).expect("w");
        if let Some(w) = self.width {
            fs.write_i32("image_width", w).expect("w");
        }
        if let Some(h) = self.height {
            fs.write_i32("image_height", h).expect("w");
        }
        fs.write_i32("board_width", 9).expect("w");
        fs.write_i32("board_height", 6).expect("w");
        fs.write_f64("square_size", 25.0).expect("w");
        if let Some(f) = self.fisheye_model {
            fs.write_i32("fisheye_model", f).expect("w");
        }
        fs.write_i32("flags", 0).expect("w");
        if let Some(k) = &self.k {
            fs.write_mat("camera_matrix", k).expect("w");
        }
        if let Some(d) = &self.d {
            fs.write_mat("distortion_coefficients", d).expect("w");
        }
        fs.write_f64("avg_reprojection_error", 0.213).expect("w");
        let errs: Vec<f64> = (0..14).map(|i| 0.2 + 0.01 * f64::from(i)).collect();
        fs.write_mat("per_view_reprojection_errors", &mat(14, 1, CV_32F, &errs))
            .expect("w");
        let ext: Vec<f64> = (0..14 * 6).map(|i| f64::from(i) * 0.1).collect();
        fs.write_mat("extrinsic_parameters", &mat(14, 6, CV_64F, &ext))
            .expect("w");
        let points =
            Mat::new_rows_cols_with_default(14, 54, opencv::core::CV_32FC2, Scalar::all(3.5))
                .expect("mat");
        fs.write_mat("image_points", &points).expect("w");
        fs.release().expect("release");
    }
}

struct Dir(tempfile::TempDir);

impl Dir {
    fn new() -> Self {
        Dir(tempfile::tempdir().expect("tmp"))
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.path().join(name)
    }

    fn sample(&self, name: &str, sample: &Sample) -> PathBuf {
        let p = self.path(name);
        sample.write(&p);
        p
    }

    fn text(&self, name: &str, text: &str) -> PathBuf {
        let p = self.path(name);
        std::fs::write(&p, text).expect("write");
        p
    }
}

fn ok(path: &Path) -> Calibration {
    match read(path) {
        Ok(c) => c,
        Err(e) => panic!("{}: {e}", path.display()),
    }
}

/// The error text, checked to name the file and each of `words`.
fn err(path: &Path, words: &[&str]) -> CalibrationError {
    let e = match read(path) {
        Ok(c) => panic!("{} should be refused, read {c:?}", path.display()),
        Err(e) => e,
    };
    let text = e.to_string();
    assert!(
        text.starts_with(&format!("{}: ", path.display())),
        "names the file first: {text}"
    );
    for w in words {
        assert!(text.contains(w), "`{w}` missing from: {text}");
    }
    e
}

#[test]
fn opencv_yaml_xml_and_json_as_calibration_cpp_writes_them() {
    let dir = Dir::new();
    for (name, format) in [
        ("out_camera_data.yml", CalibrationFormat::OpenCvYaml),
        ("out_camera_data.xml", CalibrationFormat::OpenCvXml),
        ("out_camera_data.json", CalibrationFormat::OpenCvJson),
    ] {
        let path = dir.sample(name, &Sample::calibration_cpp());
        let c = ok(&path);
        assert_eq!(c.camera, camera(), "{name}: every value exact");
        assert_eq!(c.format, format, "{name}");
        assert_eq!(c.coefficients_in_file, 8);
        assert_eq!(c.camera_name, None);
    }
}

#[test]
fn the_content_decides_the_format_not_the_name() {
    let dir = Dir::new();
    let xml = dir.sample("a.xml", &Sample::calibration_cpp());
    let yaml = dir.sample("a.yml", &Sample::calibration_cpp());
    let misnamed_xml = dir.path("camera.yaml");
    std::fs::copy(&xml, &misnamed_xml).expect("copy");
    let misnamed_yaml = dir.path("camera.txt");
    std::fs::copy(&yaml, &misnamed_yaml).expect("copy");
    assert_eq!(ok(&misnamed_xml).format, CalibrationFormat::OpenCvXml);
    assert_eq!(ok(&misnamed_yaml).format, CalibrationFormat::OpenCvYaml);
    assert_eq!(ok(&misnamed_xml).camera, camera());
}

#[test]
fn four_five_and_zero_padded_coefficient_layouts_are_read() {
    let dir = Dir::new();
    let c = camera();
    let d5 = c.distortion;
    let d4 = &d5[..4];
    let mut d14 = d5.to_vec();
    d14.extend([0.0; 9]);
    let mut d12 = d5.to_vec();
    d12.extend([0.0; 7]);
    for (i, (rows, cols, data, k3)) in [
        (1, 5, d5.to_vec(), d5[4]),
        (5, 1, d5.to_vec(), d5[4]),
        (1, 4, d4.to_vec(), 0.0),
        (1, 12, d12, d5[4]),
        (14, 1, d14, d5[4]),
    ]
    .into_iter()
    .enumerate()
    {
        let n = data.len();
        let path = dir.sample(
            &format!("d{i}.yml"),
            &Sample::calibration_cpp().with_d(rows, cols, &data),
        );
        let read = ok(&path);
        assert_eq!(read.coefficients_in_file, n);
        assert_eq!(&read.camera.distortion[..4], &d5[..4], "{rows}x{cols}");
        assert_eq!(read.camera.distortion[4], k3, "{rows}x{cols}");
    }
}

#[test]
fn single_precision_matrices_are_read() {
    let dir = Dir::new();
    let c = camera();
    let mut s = Sample::calibration_cpp();
    s.k = Some(mat(3, 3, CV_32F, &k_of(&c)));
    s.d = Some(mat(1, 5, CV_32F, &c.distortion));
    let read = ok(&dir.sample("f32.yml", &s));
    assert_eq!(read.camera.fx, f64::from(c.fx as f32));
    assert_eq!(read.camera.distortion[0], f64::from(c.distortion[0] as f32));
}

#[test]
fn models_beyond_five_coefficients_are_refused_naming_the_coefficient() {
    let dir = Dir::new();
    let d5 = camera().distortion;
    let padded = |n: usize, at: usize| {
        let mut d = d5.to_vec();
        d.resize(n, 0.0);
        d[at] = 0.013;
        d
    };
    for (name, rows, cols, data, words) in [
        (
            "rational.yml",
            1,
            8,
            padded(8, 6),
            vec!["rational", "k5", "element 6"],
        ),
        (
            "rational_col.xml",
            8,
            1,
            padded(8, 5),
            vec!["rational", "k4"],
        ),
        ("prism.yml", 1, 12, padded(12, 9), vec!["thin prism", "s2"]),
        (
            "tilted.json",
            1,
            14,
            padded(14, 13),
            vec!["tilted", "tau_y"],
        ),
    ] {
        let path = dir.sample(name, &Sample::calibration_cpp().with_d(rows, cols, &data));
        let mut all = vec![
            "`distortion_coefficients`",
            "5-coefficient",
            "not supported",
        ];
        all.extend(words);
        let e = err(&path, &all);
        assert!(
            matches!(e, CalibrationError::UnsupportedModel { .. }),
            "{e:?}"
        );
    }
}

#[test]
fn coefficient_counts_and_shapes_opencv_does_not_write_are_refused() {
    let dir = Dir::new();
    let six = [0.1, 0.01, 0.0, 0.0, 0.0, 0.0];
    err(
        &dir.sample("six.yml", &Sample::calibration_cpp().with_d(1, 6, &six)),
        &[
            "`distortion_coefficients`",
            "4, 5, 8, 12 or 14",
            "found 1x6",
        ],
    );
    err(
        &dir.sample(
            "grid.yml",
            &Sample::calibration_cpp().with_d(2, 4, &[0.0; 8]),
        ),
        &[
            "`distortion_coefficients`",
            "one row or one column",
            "found 2x4",
        ],
    );
}

#[test]
fn missing_keys_are_named() {
    let dir = Dir::new();
    let mut s = Sample::calibration_cpp();
    s.width = None;
    err(
        &dir.sample("no_width.yml", &s),
        &["`image_width`", "missing"],
    );
    let mut s = Sample::calibration_cpp();
    s.height = None;
    err(
        &dir.sample("no_height.xml", &s),
        &["`image_height`", "missing"],
    );
    let mut s = Sample::calibration_cpp();
    s.k = None;
    err(&dir.sample("no_k.yml", &s), &["`camera_matrix`", "missing"]);
    let mut s = Sample::calibration_cpp();
    s.d = None;
    err(
        &dir.sample("no_d.json", &s),
        &["`distortion_coefficients`", "missing"],
    );
}

#[test]
fn bad_camera_values_are_refused_naming_key_and_value() {
    let dir = Dir::new();
    let c = camera();
    let with_k = |i: usize, v: f64| {
        let mut k = k_of(&c);
        k[i] = v;
        Sample::calibration_cpp().with_k(3, 3, &k)
    };
    err(
        &dir.sample("fx0.yml", &with_k(0, 0.0)),
        &["`camera_matrix`", "fx", "greater than 0", "found 0"],
    );
    err(
        &dir.sample("fyneg.xml", &with_k(4, -1041.0)),
        &["`camera_matrix`", "fy", "greater than 0", "found -1041"],
    );
    err(
        &dir.sample("fxnan.yml", &with_k(0, f64::NAN)),
        &["`camera_matrix`", "fx", "found NaN"],
    );
    err(
        &dir.sample("cyinf.json", &with_k(5, f64::INFINITY)),
        &["`camera_matrix`", "cy", "finite", "found inf"],
    );
    err(
        &dir.sample("skew.yml", &with_k(1, 0.7)),
        &["`camera_matrix`", "row 0, column 1", "skew", "found 0.7"],
    );
    err(
        &dir.sample("row3.yml", &with_k(8, 2.0)),
        &["`camera_matrix`", "row 2, column 2", "found 2"],
    );
    let mut d = c.distortion;
    d[1] = f64::NAN;
    err(
        &dir.sample("dnan.yml", &Sample::calibration_cpp().with_d(1, 5, &d)),
        &["`distortion_coefficients`", "finite", "NaN", "element 1"],
    );
    err(
        &dir.sample(
            "k3x2.yml",
            &Sample::calibration_cpp().with_k(3, 2, &[1000.0, 0.0, 0.0, 1000.0, 0.0, 0.0]),
        ),
        &["`camera_matrix`", "3x3", "found 3x2"],
    );
    let mut s = Sample::calibration_cpp();
    s.width = Some(0);
    err(&dir.sample("w0.yml", &s), &["`image_width`", "found 0"]);
    let mut s = Sample::calibration_cpp();
    s.height = Some(40_000);
    err(
        &dir.sample("h40k.yml", &s),
        &["`image_height`", "1 to 32768", "found 40000"],
    );
}

#[test]
fn wrong_kinds_of_values_are_refused() {
    let dir = Dir::new();
    let yaml = |k: &str, w: &str| {
        format!(
            "%YAML:1.0\n---\nimage_width: {w}\nimage_height: 576\ncamera_matrix: {k}\n\
             distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n"
        )
    };
    let k = "!!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1000., 0., 360., 0., 1000., 288., 0., 0., 1. ]";
    assert_eq!(ok(&dir.text("fine.yml", &yaml(k, "720"))).camera.fx, 1000.0);
    err(
        &dir.text("wreal.yml", &yaml(k, "720.5")),
        &["`image_width`", "an integer", "found 720.5"],
    );
    err(
        &dir.text("wstr.yml", &yaml(k, "wide")),
        &["`image_width`", "found the string \"wide\""],
    );
    err(
        &dir.text("kseq.yml", &yaml("[ 1000., 0., 360. ]", "720")),
        &["`camera_matrix`", "3x3", "found a sequence of 3 items"],
    );
    err(
        &dir.text(
            "kbroken.yml",
            &yaml(
                "!!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 2. ]",
                "720",
            ),
        ),
        &[
            "`camera_matrix`",
            "3x3 matrix whose `data` holds 9 numbers, found 2",
        ],
    );
    let e = err(
        &dir.text(
            "khuge.yml",
            &yaml(
                "!!opencv-matrix\n   rows: 300000\n   cols: 300000\n   dt: d\n   data: [ 1. ]",
                "720",
            ),
        ),
        &["`camera_matrix`", "300000x300000"],
    );
    assert!(!e.to_string().contains("nelems"), "{e}");
}

#[test]
fn the_tutorials_fisheye_files_are_refused() {
    let dir = Dir::new();
    let mut s = Sample::calibration_cpp().with_d(4, 1, &[0.01, -0.02, 0.003, -0.001]);
    s.fisheye_model = Some(1);
    let e = err(
        &dir.sample("fisheye.xml", &s),
        &[
            "`fisheye_model`",
            "fisheye",
            "not supported",
            "5-coefficient",
        ],
    );
    assert!(matches!(e, CalibrationError::UnsupportedModel { .. }));
    let mut s = Sample::calibration_cpp();
    s.fisheye_model = Some(0);
    assert_eq!(ok(&dir.sample("pinhole.xml", &s)).camera, camera());
}

/// A `camera_calibration` (`cameracalibrator`) file, as its `lryaml`
/// formats one: matrices through numpy's `array2string`, continuation
/// lines indented, no `%YAML` header.
const ROS_CAMERA_CALIBRATION: &str = "\
image_width: 720
image_height: 576
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [1043.51827,    0.     ,  362.14782,
            0.     , 1041.07019,  285.90211,
            0.     ,    0.     ,    1.     ]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.083120, 0.141700, 0.000912, -0.000433, -0.052100]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1., 0., 0.,
         0., 1., 0.,
         0., 0., 1.]
projection_matrix:
  rows: 3
  cols: 4
  data: [1021.49854,    0.     ,  361.81531,    0.     ,
            0.     , 1031.77185,  285.3927 ,    0.     ,
            0.     ,    0.     ,    1.     ,    0.     ]
";

/// The same camera as `camera_calibration_parsers` (yaml-cpp) writes it.
const ROS_PARSERS: &str = "\
image_width: 720
image_height: 576
camera_name: cam0
camera_matrix:
  rows: 3
  cols: 3
  data: [1043.51827, 0, 362.14782, 0, 1041.07019, 285.90211, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.08312, 0.1417, 0.000912, -0.000433, -0.0521]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [1021.49854, 0, 361.81531, 0, 0, 1031.77185, 285.3927, 0, 0, 0, 1, 0]
";

fn ros_camera() -> Camera {
    Camera {
        fx: 1043.51827,
        fy: 1041.07019,
        cx: 362.14782,
        cy: 285.90211,
        ..camera()
    }
}

#[test]
fn ros_camera_info_files_are_read_with_k_and_d_of_the_raw_image() {
    let dir = Dir::new();
    for (name, text, camera_name) in [
        ("ost.yaml", ROS_CAMERA_CALIBRATION, "narrow_stereo"),
        ("cam0.yaml", ROS_PARSERS, "cam0"),
    ] {
        let c = ok(&dir.text(name, text));
        assert_eq!(c.format, CalibrationFormat::RosCameraInfo, "{name}");
        assert_eq!(c.camera, ros_camera(), "{name}: K and D, not P");
        assert_eq!(c.camera_name.as_deref(), Some(camera_name));
        assert_eq!(c.coefficients_in_file, 5);
    }
    // With a YAML header, and with Windows line ends, it is the same file.
    let c = ok(&dir.text("header.yaml", &format!("%YAML:1.0\n{ROS_PARSERS}")));
    assert_eq!(c.camera, ros_camera());
    let c = ok(&dir.text("crlf.yaml", &ROS_PARSERS.replace('\n', "\r\n")));
    assert_eq!(c.camera, ros_camera());
}

fn ros_with(from: &str, to: &str) -> String {
    assert!(ROS_PARSERS.contains(from), "{from}");
    ROS_PARSERS.replace(from, to)
}

#[test]
fn ros_distortion_models_other_than_plumb_bob() {
    let dir = Dir::new();
    let d = "  cols: 5\n  data: [-0.08312, 0.1417, 0.000912, -0.000433, -0.0521]";
    let rational_zero = ros_with("plumb_bob", "rational_polynomial").replace(
        d,
        "  cols: 8\n  data: [-0.08312, 0.1417, 0.000912, -0.000433, -0.0521, 0, 0, 0]",
    );
    let c = ok(&dir.text("rational_zero.yaml", &rational_zero));
    assert_eq!(c.camera, ros_camera());
    assert_eq!(c.coefficients_in_file, 8);
    let rational = rational_zero.replace("-0.0521, 0, 0, 0]", "-0.0521, 0.4, 0, 0]");
    err(
        &dir.text("rational.yaml", &rational),
        &[
            "`distortion_coefficients.data`",
            "ROS rational_polynomial",
            "k4",
            "not supported",
        ],
    );
    let fisheye = ros_with("plumb_bob", "equidistant")
        .replace(d, "  cols: 4\n  data: [0.01, -0.02, 0.003, -0.001]");
    let e = err(
        &dir.text("fisheye.yaml", &fisheye),
        &[
            "`distortion_model`",
            "equidistant",
            "not supported",
            "plumb_bob",
        ],
    );
    assert!(matches!(e, CalibrationError::UnsupportedModel { .. }));
    err(
        &dir.text("unknown.yaml", &ros_with("plumb_bob", "kannala_brandt")),
        &["`distortion_model`", "\"kannala_brandt\"", "not supported"],
    );
}

#[test]
fn ros_files_with_bad_values_name_the_key() {
    let dir = Dir::new();
    let k = "  data: [1043.51827, 0, 362.14782, 0, 1041.07019, 285.90211, 0, 0, 1]";
    err(
        &dir.text(
            "nan.yaml",
            &ros_with(
                k,
                "  data: [.nan, 0, 362.14782, 0, 1041.07019, 285.90211, 0, 0, 1]",
            ),
        ),
        &["`camera_matrix.data`", "fx", "found NaN"],
    );
    err(
        &dir.text(
            "fy0.yaml",
            &ros_with(k, "  data: [1043.5, 0, 362.1, 0, 0, 285.9, 0, 0, 1]"),
        ),
        &["`camera_matrix.data`", "fy", "greater than 0", "found 0"],
    );
    err(
        &dir.text(
            "k3x2.yaml",
            &ros_with(
                &format!("  cols: 3\n{k}"),
                "  cols: 2\n  data: [1043.5, 0, 0, 1041.0, 0, 0]",
            ),
        ),
        &["`camera_matrix`", "3x3", "found 3x2"],
    );
    err(
        &dir.text(
            "short.yaml",
            &ros_with(k, "  data: [1043.5, 0, 362.1, 0, 1041.0, 285.9, 0, 0]"),
        ),
        &["`camera_matrix.data`", "9 numbers, found 8"],
    );
    err(
        &dir.text(
            "dshort.yaml",
            &ros_with("-0.000433, -0.0521]", "-0.000433]"),
        ),
        &["`distortion_coefficients.data`", "5 numbers, found 4"],
    );
    err(
        &dir.text("nocols.yaml", &ros_with("  cols: 5\n", "")),
        &["`distortion_coefficients.cols`", "found nothing"],
    );
    err(
        &dir.text("noheight.yaml", &ros_with("image_height: 576\n", "")),
        &["`image_height`", "missing"],
    );
    err(
        &dir.text(
            "strdata.yaml",
            &ros_with(k, "  data: [a, b, c, d, e, f, g, h, i]"),
        ),
        &[
            "`camera_matrix.data`",
            "a sequence of numbers",
            "found the string \"a\"",
        ],
    );
}

#[test]
fn truncated_files_are_errors_naming_the_file_never_panics() {
    let dir = Dir::new();
    for name in ["t.yml", "t.xml", "t.json"] {
        let full = std::fs::read_to_string(dir.sample(name, &Sample::calibration_cpp()))
            .expect("read back");
        // Cut before the distortion coefficients end, the file cannot be
        // complete: every such prefix must be refused.
        let d = full.find("distortion_coefficients").expect("key");
        let end = if name.ends_with("xml") {
            "</distortion_coefficients>"
        } else {
            "]"
        };
        let needed = d + full[d..].find(end).expect("end of the coefficients");
        let cut = dir.path(&format!("cut_{name}"));
        for n in (0..needed).filter(|n| full.is_char_boundary(*n)) {
            std::fs::write(&cut, &full[..n]).expect("write");

            err(&cut, &[]);
        }
    }
    let d = ROS_CAMERA_CALIBRATION
        .find("distortion_coefficients")
        .expect("key");
    let needed = d + ROS_CAMERA_CALIBRATION[d..].find(']').expect("end");
    for n in 0..needed {
        let cut = dir.text("cut_ros.yaml", &ROS_CAMERA_CALIBRATION[..n]);
        err(&cut, &[]);
    }
}

#[test]
fn a_broken_yaml_file_says_where() {
    let dir = Dir::new();
    let broken = ROS_PARSERS.replace("data: [-0.08312, 0.1417,", "data: [-0.08312 0.1417,");
    err(
        &dir.text("broken.yaml", &broken),
        &["not valid YAML", "line 12"],
    );
    err(
        &dir.text("blank_first.yaml", &format!("\n\n{broken}")),
        &["not valid YAML", "line 14"],
    );
    let opencv = "%YAML:1.0\n---\nimage_width: 720\nimage_height: [ 576\n";
    err(
        &dir.text("cut.yml", &format!("\n{opencv}")),
        &["not valid YAML", "line 5"],
    );
    err(
        &dir.text("cut.xml", "<?xml version=\"1.0\"?>\n<opencv_storage>\n<image_width>720</image_width>\n<camera_matrix type_id="),
        &["not valid XML", "a tag is not closed"],
    );
}

#[test]
fn files_that_are_not_calibrations_at_all() {
    let dir = Dir::new();
    let png = dir.path("image.png");
    std::fs::write(&png, b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR\xff\xfe").expect("write");
    err(&png, &["not a camera calibration file", "binary"]);
    err(
        &dir.text("empty.yml", ""),
        &["not a camera calibration file", "empty"],
    );
    err(
        &dir.text("notes.txt", "focal length about 1000 px\n"),
        &["not a camera calibration file", "ROS camera_info"],
    );
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/knuckle.json");
    err(&config, &["`camera_matrix`", "missing"]);
    err(
        &dir.text("other.yml", "%YAML:1.0\n---\nname: something else\n"),
        &["`camera_matrix`", "missing"],
    );
    let missing = dir.path("no_such_file.yml");
    let e = err(&missing, &["cannot read"]);
    assert!(matches!(e, CalibrationError::Io { .. }));
}

#[test]
fn absurd_nesting_is_refused_before_opencvs_recursive_parsers() {
    let dir = Dir::new();
    let deep = 100_000;
    err(
        &dir.text(
            "deep.yml",
            &format!(
                "%YAML:1.0\ncamera_matrix: {}{}\n",
                "[".repeat(deep),
                "]".repeat(deep)
            ),
        ),
        &["nested more than 256 levels"],
    );
    err(
        &dir.text(
            "deep.xml",
            &format!(
                "<?xml version=\"1.0\"?>\n<opencv_storage>\n{}{}</opencv_storage>\n",
                "<a>".repeat(deep),
                "</a>".repeat(deep)
            ),
        ),
        &["nested more than 256 levels"],
    );
    let block: String = (0..2000)
        .map(|i| format!("{}a:\n", " ".repeat(i + 1)))
        .collect();
    err(
        &dir.text("deep_block.yaml", &format!("camera_matrix:\n{block}")),
        &["indented by more than 1024"],
    );
}

#[test]
fn every_camera_read_fits_a_constellation_config() {
    let dir = Dir::new();
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/knuckle.json");
    let text = std::fs::read_to_string(&config).expect("config");
    let mut value: serde_json::Value = serde_json::from_str(&text).expect("json");
    for path in [
        dir.sample("a.yml", &Sample::calibration_cpp()),
        dir.sample(
            "a.xml",
            &Sample::calibration_cpp().with_d(1, 4, &[0.1, 0.0, 0.0, 0.0]),
        ),
        dir.text("ost.yaml", ROS_CAMERA_CALIBRATION),
    ] {
        let c = ok(&path);
        value["camera"] = c.camera.to_json_value();
        let back = Constellation::from_json_value(&value, &config).expect("a valid config");
        assert_eq!(back.camera, c.camera);
    }
}
