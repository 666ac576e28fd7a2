//! The itertag C ABI (`libitertag.so`, `libitertag.a`, header
//! `include/itertag.h`, generated from this file by cbindgen).
//!
//! A C or C++ program opens a model bundle once ([`itertag_model_open`]),
//! then detects in 8-bit greyscale frames it already holds in memory
//! ([`itertag_detect`]: pointer, width, height, row stride; the pixels are
//! read in place as an OpenCV `Mat` with that step — the only new buffers
//! are the stage's own intermediates: the pre-smoothed frame and, for dark
//! marks, its inverse) or in image files ([`itertag_detect_file`]). A result is
//! read through plain structs ([`ItertagResult`]) and freed with
//! [`itertag_result_free`]; [`itertag_result_json`] gives the data
//! contract's detection-result JSON, byte for byte what `itertag detect`
//! prints for the same image (timings aside).
//!
//! # Errors
//! Every call that can fail returns an [`ItertagCode`]; on failure
//! [`itertag_last_error`] gives a message naming the argument or file and
//! what was expected. The message is kept per thread, so threads sharing a
//! model do not overwrite each other's messages. No Rust panic crosses the
//! boundary: one is caught and returned as [`ItertagCode::Internal`] (a
//! bug; please report it). This needs the default `panic = "unwind"`.
//!
//! # Threads
//! A model handle is immutable after opening: any number of threads may
//! call [`itertag_detect`] / [`itertag_detect_file`] on the same handle at
//! once (each call uses only its own memory; the results are the same as
//! one thread at a time). Results belong to the caller and may be read or
//! freed on any thread. Free a model only after every call using it has
//! returned.

// An FFI boundary: raw pointers from C are unavoidable here, and only here.
#![allow(unsafe_code)]

use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use itertag_core::GrayView;
use itertag_pipeline::{DetectOptions, DetectionResult, ModelBundle, Pipeline, Status, Tracker};

/// What a call returned. `ITERTAG_CODE_OK` (0) is success; on any other
/// code [`itertag_last_error`] says what went wrong.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ItertagCode {
    /// Success.
    Ok = 0,
    /// A required pointer argument was NULL.
    NullArgument = 1,
    /// An argument was out of range: a size of zero or below, a stride
    /// smaller than the width, a path that is not UTF-8, an output folder
    /// that would replace an input or a folder of other files.
    InvalidArgument = 2,
    /// The model bundle could not be opened (missing, corrupt, or its
    /// files do not belong together).
    Model = 3,
    /// The image could not be processed: an unreadable or undecodable
    /// file, or a size other than the model's camera.
    Image = 4,
    /// An internal error (a caught panic): a bug in itertag.
    Internal = 5,
    /// A model could not be trained: the dataset is missing or invalid,
    /// has no labelled train image, its layout's ids cannot be known, or
    /// the bundle could not be written.
    Training = 6,
}

/// What happened to a frame (the data contract's `status`; input errors
/// are returned as an [`ItertagCode`] instead, so a result never has the
/// contract's `"error"` status).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ItertagStatus {
    /// Marks identified, a pose estimated, and the identification verified.
    Identified = 0,
    /// Marks found but no identification passed verification: nothing is
    /// known (no marks or pose are reported).
    Rejected = 1,
    /// Too few marker candidates.
    NotFound = 2,
}

/// An open model bundle (opaque). Safe to share between threads.
pub struct ItertagModel {
    /// Shared with the model's trackers, which keep it alive.
    pipeline: std::sync::Arc<Pipeline>,
}

/// One identified marker.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ItertagMarker {
    /// Constellation id (from the config).
    pub id: u32,
    /// Refined image centre, pixels (OpenCV's convention: x to the right,
    /// the centre of the top-left pixel is (0, 0)).
    pub x: f64,
    /// Refined image centre, pixels (y down).
    pub y: f64,
    /// The filter's probability that the candidate is a mark, in [0, 1].
    pub score: f64,
}

/// The estimated pose: `p_camera = R(rvec) * p_object + tvec`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ItertagPose {
    /// Rodrigues rotation vector, radians.
    pub rvec: [f64; 3],
    /// Translation, millimetres.
    pub tvec: [f64; 3],
    /// Reprojection RMS over the identified markers, pixels.
    pub reprojection_rms_px: f64,
}

/// Per-stage wall-clock times, milliseconds.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ItertagTiming {
    /// Reading and decoding the file (0 for in-memory frames).
    pub decode: f64,
    /// MSER candidates and their features.
    pub candidates: f64,
    /// The candidate filter.
    pub filter: f64,
    /// Identification.
    pub identify: f64,
    /// Pose estimation and verification.
    pub pose: f64,
    /// Everything.
    pub total: f64,
}

/// The result of one frame. Owned by the caller; free it with
/// [`itertag_result_free`]. Every pointer in it stays valid until then.
#[repr(C)]
#[derive(Debug)]
pub struct ItertagResult {
    /// What happened.
    pub status: ItertagStatus,
    /// Identified markers, by increasing id (`marker_count` of them; NULL
    /// when there are none). Empty unless `status` is identified.
    pub markers: *const ItertagMarker,
    /// Number of entries in `markers`.
    pub marker_count: usize,
    /// Whether `pose` holds a pose (only when identified).
    pub has_pose: bool,
    /// The pose (zeros unless `has_pose`).
    pub pose: ItertagPose,
    /// Candidates found.
    pub candidates: usize,
    /// Candidates the filter kept.
    pub kept: usize,
    /// The verification's bound on false alarms (NFA: an expected number
    /// of false identifications per frame of clutter, not a probability);
    /// NaN unless identified.
    pub false_alarm_bound: f64,
    /// The bound of the uniqueness test's runner-up (the strongest
    /// hypothesis giving the same candidates other ids); NaN when none was
    /// found.
    pub runner_up_false_alarm_bound: f64,
    /// For coplanar marks: the second planar pose also verifies (the pose,
    /// not the ids, is ambiguous). False unless identified.
    pub pose_ambiguous: bool,
    /// How the identification was found (`"identifier"`, `"p3p_search"`,
    /// or `"tracked"` from [`itertag_tracker_track`]); NULL unless
    /// identified.
    pub method: *const c_char,
    /// Why the frame was rejected or not found; NULL otherwise.
    pub reason: *const c_char,
    /// Per-stage times.
    pub timing: ItertagTiming,
}

/// What [`ItertagResult`] points into; the public struct comes first, so a
/// pointer to this is a pointer to it.
#[repr(C)]
struct ResultBox {
    public: ItertagResult,
    markers: Vec<ItertagMarker>,
    method: Option<CString>,
    reason: Option<CString>,
    detection: DetectionResult,
}

/// What a model says about itself.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ItertagModelInfo {
    /// Width of the camera the model was made for; frames must match.
    pub camera_width: u32,
    /// Height of the camera the model was made for; frames must match.
    pub camera_height: u32,
    /// Markers in the constellation.
    pub marker_count: usize,
    /// The operating point in use: the threshold on the false-alarm bound
    /// (see [`ItertagModelOptions::max_false_alarms`]).
    pub max_false_alarms: f64,
}

thread_local! {
    static LAST_ERROR: RefCell<Option<CString>> = const { RefCell::new(None) };
}

/// A failed call: its code and message.
struct Failure {
    code: ItertagCode,
    message: String,
}

fn fail<T>(code: ItertagCode, message: impl Into<String>) -> Result<T, Failure> {
    Err(Failure {
        code,
        message: message.into(),
    })
}

fn set_error(message: &str) {
    // Interior NULs cannot be shown by C; replace them.
    let text = CString::new(message.replace('\0', "\\0")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = Some(text));
}

fn clear_error() {
    LAST_ERROR.with(|e| *e.borrow_mut() = None);
}

/// Runs a call body: catches panics, records the message, returns the code.
fn guard(body: impl FnOnce() -> Result<(), Failure>) -> ItertagCode {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => {
            clear_error();
            ItertagCode::Ok
        }
        Ok(Err(f)) => {
            set_error(&f.message);
            f.code
        }
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            set_error(&format!(
                "internal error (a bug in itertag, please report it): {what}"
            ));
            ItertagCode::Internal
        }
    }
}

/// Reads a C string argument as a UTF-8 path.
///
/// # Safety
/// `ptr` is NULL or a NUL-terminated string.
unsafe fn c_str_arg<'a>(func: &str, name: &str, ptr: *const c_char) -> Result<&'a str, Failure> {
    if ptr.is_null() {
        return fail(
            ItertagCode::NullArgument,
            format!("{func}: `{name}` is NULL"),
        );
    }
    // SAFETY: the caller passes a NUL-terminated string (documented).
    let s = unsafe { CStr::from_ptr(ptr) };
    s.to_str().map_err(|_| Failure {
        code: ItertagCode::InvalidArgument,
        message: format!("{func}: `{name}` is not valid UTF-8"),
    })
}

/// The library version (`"MAJOR.MINOR.PATCH"`), a static string.
#[unsafe(no_mangle)]
pub extern "C" fn itertag_version() -> *const c_char {
    static VERSION: &CStr =
        match CStr::from_bytes_with_nul(concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes()) {
            Ok(v) => v,
            Err(_) => c"unknown",
        };
    VERSION.as_ptr()
}

/// The message of the last failed call on this thread, or an empty string
/// when the last call succeeded. Valid until the next itertag call on this
/// thread; copy it to keep it.
#[unsafe(no_mangle)]
pub extern "C" fn itertag_last_error() -> *const c_char {
    LAST_ERROR.with(|e| match &*e.borrow() {
        Some(message) => message.as_ptr(),
        None => c"".as_ptr(),
    })
}

/// Opens a model bundle folder (from `itertag train`) into `*out_model`
/// (NULL on failure). Free it with [`itertag_model_free`].
///
/// # Safety
/// `path` is NULL or a NUL-terminated UTF-8 string; `out_model` is NULL or
/// points to writable storage for a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_model_open(
    path: *const c_char,
    out_model: *mut *mut ItertagModel,
) -> ItertagCode {
    guard(|| {
        // SAFETY: the documented contracts of `path` and `out_model`.
        unsafe { open_model("itertag_model_open", path, None, out_model) }
    })
}

/// Settings of a model handle that are chosen when it is opened
/// ([`itertag_model_open_with`]); [`itertag_model_options_default`] gives
/// the bundle's own.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ItertagModelOptions {
    /// The operating point: an identification is accepted only when its
    /// false-alarm bound (an expected number of false identifications per
    /// frame of clutter) is below this, in (0, 1); e.g. 1e-6 for fewer
    /// lies at the cost of more rejected frames. 0 keeps the bundle's own
    /// (1e-3 unless trained otherwise). Every detection and tracker of the
    /// handle uses it (`itertag detect --max-false-alarms`).
    pub max_false_alarms: f64,
}

/// The options that keep every setting of the bundle
/// (`max_false_alarms` 0).
#[unsafe(no_mangle)]
pub extern "C" fn itertag_model_options_default() -> ItertagModelOptions {
    ItertagModelOptions {
        max_false_alarms: 0.0,
    }
}

/// As [`itertag_model_open`], with `options` (NULL: the bundle's own
/// settings). A `max_false_alarms` outside (0, 1), other than 0, is
/// `ITERTAG_CODE_INVALID_ARGUMENT`.
///
/// # Safety
/// As [`itertag_model_open`]; `options` is NULL or readable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_model_open_with(
    path: *const c_char,
    options: *const ItertagModelOptions,
    out_model: *mut *mut ItertagModel,
) -> ItertagCode {
    guard(|| {
        // SAFETY: NULL or readable (documented).
        let options = unsafe { options.as_ref() }.copied();
        // SAFETY: the documented contracts of `path` and `out_model`.
        unsafe { open_model("itertag_model_open_with", path, options, out_model) }
    })
}

/// Opens `path` into `*out_model` with `options` (see
/// [`itertag_model_open_with`]).
///
/// # Safety
/// As [`itertag_model_open`].
unsafe fn open_model(
    func: &str,
    path: *const c_char,
    options: Option<ItertagModelOptions>,
    out_model: *mut *mut ItertagModel,
) -> Result<(), Failure> {
    // SAFETY: `out_model` is NULL or writable (documented).
    unsafe { clear_out(func, "out_model", out_model) }?;
    // SAFETY: documented contract of `path`.
    let path = unsafe { c_str_arg(func, "path", path) }?;
    let max_false_alarms = options.map_or(0.0, |o| o.max_false_alarms);
    let valid = |t: f64| t.is_finite() && t > 0.0 && t < 1.0;
    if max_false_alarms != 0.0 && !valid(max_false_alarms) {
        return fail(
            ItertagCode::InvalidArgument,
            format!(
                "{func}: `options.max_false_alarms` must be in (0, 1), or 0 for the bundle's own, got {max_false_alarms}"
            ),
        );
    }
    let bundle = ModelBundle::load(Path::new(path)).map_err(|e| Failure {
        code: ItertagCode::Model,
        message: e.to_string(),
    })?;
    let mut pipeline = Pipeline::new(bundle);
    if max_false_alarms != 0.0 {
        pipeline = pipeline
            .with_max_false_alarms(max_false_alarms)
            .map_err(|message| Failure {
                code: ItertagCode::InvalidArgument,
                message: format!("{func}: {message}"),
            })?;
    }
    let model = Box::new(ItertagModel {
        pipeline: std::sync::Arc::new(pipeline),
    });
    // SAFETY: as above.
    unsafe { *out_model = Box::into_raw(model) };
    Ok(())
}

/// Trains a model bundle from a labelled dataset folder (as `itertag
/// train --dataset DATASET --out OUT --seed SEED` does: the same bundle,
/// byte for byte) and writes it to the folder `out`. As for `itertag
/// train`, `out` may be new or empty; an earlier bundle there is replaced
/// only when `force`; the dataset, a folder holding it, or a folder of
/// other files is refused with `ITERTAG_CODE_INVALID_ARGUMENT` before any
/// work. Blocks until done (seconds to a minute), using all cores.
///
/// # Safety
/// `dataset` and `out` are NULL or NUL-terminated UTF-8 strings.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_train(
    dataset: *const c_char,
    out: *const c_char,
    seed: u64,
    force: bool,
) -> ItertagCode {
    guard(|| {
        const F: &str = "itertag_train";
        // SAFETY: documented contract of `dataset` and `out`.
        let dataset = unsafe { c_str_arg(F, "dataset", dataset) }?;
        // SAFETY: as above.
        let out = unsafe { c_str_arg(F, "out", out) }?;
        let training = |message: String| Failure {
            code: ItertagCode::Training,
            message,
        };
        let out = Path::new(out);
        // The same check as `itertag train`: never the dataset, never a
        // folder of other files, an earlier bundle only when `force`.
        let mut plan = itertag_core::outputs::Plan::new();
        plan.input(dataset)
            .folder(out, "out", itertag_core::outputs::FolderKind::Bundle, force);
        plan.check().map_err(|e| Failure {
            code: ItertagCode::InvalidArgument,
            message: format!("{F}: {e}"),
        })?;
        let data = itertag_core::Dataset::load(Path::new(dataset))
            .map_err(|e| training(format!("{F}: {e}")))?;
        let options = itertag_pipeline::train::TrainOptions::new(seed);
        let bundle = itertag_pipeline::train::train_bundle(&data, &options, &|_| {})
            .map_err(|e| training(format!("{F}: {e}")))?;
        bundle
            .save(out, force)
            .map_err(|e| training(format!("{F}: {e}")))
    })
}

/// Frees a model from [`itertag_model_open`]; NULL is ignored.
///
/// # Safety
/// `model` is NULL or a model from [`itertag_model_open`] not yet freed,
/// with no call using it still running.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_model_free(model: *mut ItertagModel) {
    if !model.is_null() {
        // SAFETY: created by `Box::into_raw` in `itertag_model_open`.
        let _ = catch_unwind(AssertUnwindSafe(|| drop(unsafe { Box::from_raw(model) })));
    }
}

/// Fills `*out_info` with what the model expects of frames.
///
/// # Safety
/// `model` is NULL or a live model; `out_info` is NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_model_info(
    model: *const ItertagModel,
    out_info: *mut ItertagModelInfo,
) -> ItertagCode {
    guard(|| {
        const F: &str = "itertag_model_info";
        // SAFETY: NULL or live (documented).
        let Some(model) = (unsafe { model.as_ref() }) else {
            return fail(ItertagCode::NullArgument, format!("{F}: `model` is NULL"));
        };
        if out_info.is_null() {
            return fail(
                ItertagCode::NullArgument,
                format!("{F}: `out_info` is NULL"),
            );
        }
        let c = &model.pipeline.bundle().constellation;
        let info = ItertagModelInfo {
            camera_width: c.camera.width,
            camera_height: c.camera.height,
            marker_count: c.markers.len(),
            max_false_alarms: model.pipeline.max_false_alarms(),
        };
        // SAFETY: non-NULL and writable (documented).
        unsafe { *out_info = info };
        Ok(())
    })
}

/// Detects, identifies and estimates the pose in an 8-bit greyscale frame
/// held by the caller: `height` rows of `width` pixels, row `y` starting
/// at `pixels + y * stride` (so `stride >= width`; the last row needs only
/// `width` bytes). The pixels are read in place and not kept after the
/// call. The frame must have the model's camera size
/// ([`itertag_model_info`]). On success `*out_result` holds the result
/// (free it with [`itertag_result_free`]); on failure it is NULL.
///
/// # Safety
/// `model` is NULL or a live model; `pixels` is NULL or readable for
/// `(height - 1) * stride + width` bytes for the duration of the call;
/// `out_result` is NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_detect(
    model: *const ItertagModel,
    pixels: *const u8,
    width: i32,
    height: i32,
    stride: i64,
    out_result: *mut *mut ItertagResult,
) -> ItertagCode {
    guard(|| {
        const F: &str = "itertag_detect";
        // SAFETY: the documented contracts of `model` and `out_result`.
        let model = unsafe { begin_detect(F, model, out_result) }?;
        // SAFETY: the documented contract of `pixels`.
        let view = unsafe { frame_view(F, pixels, width, height, stride) }?;
        let detection = model.pipeline.detect_image(view, "");
        // SAFETY: `out_result` was checked by `begin_detect`.
        unsafe { *out_result = into_result(detection)? };
        Ok(())
    })
}

/// Checks a frame's geometry and wraps its pixels as a view (see
/// [`itertag_detect`]).
///
/// # Safety
/// `pixels` is NULL or readable for `(height - 1) * stride + width` bytes
/// for `'a`.
unsafe fn frame_view<'a>(
    func: &str,
    pixels: *const u8,
    width: i32,
    height: i32,
    stride: i64,
) -> Result<GrayView<'a>, Failure> {
    if pixels.is_null() {
        return fail(
            ItertagCode::NullArgument,
            format!("{func}: `pixels` is NULL"),
        );
    }
    if width <= 0 || height <= 0 {
        return fail(
            ItertagCode::InvalidArgument,
            format!("{func}: `width` and `height` must be at least 1, got {width} x {height}"),
        );
    }
    if stride < i64::from(width) {
        return fail(
            ItertagCode::InvalidArgument,
            format!("{func}: `stride` must be at least `width` ({width} bytes), got {stride}"),
        );
    }
    let (w, h) = (width as usize, height as usize);
    let Some(len) = usize::try_from(stride)
        .ok()
        .and_then(|s| (h - 1).checked_mul(s))
        .and_then(|n| n.checked_add(w))
        .filter(|&n| isize::try_from(n).is_ok())
    else {
        return fail(
            ItertagCode::InvalidArgument,
            format!(
                "{func}: a {width} x {height} frame with stride {stride} does not fit in memory"
            ),
        );
    };
    // SAFETY: the caller guarantees `len` readable bytes (documented).
    let data = unsafe { std::slice::from_raw_parts(pixels, len) };
    GrayView::new(w, h, stride as usize, data).ok_or_else(|| Failure {
        code: ItertagCode::InvalidArgument,
        message: format!("{func}: bad frame geometry"),
    })
}

/// As [`itertag_detect`], on an image file (8- or 16-bit greyscale, RGB or
/// RGBA PNG, JPEG or TIFF; decoded as `itertag detect` does). The result's
/// JSON names the file `path`, as given.
///
/// # Safety
/// `model` is NULL or a live model; `path` is NULL or a NUL-terminated
/// UTF-8 string; `out_result` is NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_detect_file(
    model: *const ItertagModel,
    path: *const c_char,
    out_result: *mut *mut ItertagResult,
) -> ItertagCode {
    guard(|| {
        const F: &str = "itertag_detect_file";
        // SAFETY: the documented contracts of `model` and `out_result`.
        let model = unsafe { begin_detect(F, model, out_result) }?;
        // SAFETY: documented contract of `path`.
        let path = unsafe { c_str_arg(F, "path", path) }?;
        let detection = model.pipeline.detect_file(Path::new(path), path);
        // SAFETY: `out_result` was checked by `begin_detect`.
        unsafe { *out_result = into_result(detection)? };
        Ok(())
    })
}

/// A tracker: one part followed through the frames of one video stream
/// (opaque; see [`itertag_tracker_create`]). Not for use by two threads at
/// once.
pub struct ItertagTracker {
    /// Borrows `model`'s pipeline; declared first, so dropped first.
    tracker: Tracker<'static>,
    /// Keeps the pipeline alive (and in place) while the tracker lives,
    /// whenever the model handle is freed.
    #[allow(dead_code)] // held for its lifetime, never read
    model: std::sync::Arc<Pipeline>,
}

/// Creates a tracker of `model`'s part: each frame given to
/// [`itertag_tracker_track`] is looked for first around where the last
/// verified frames predict its marks (the prior never vouches for an
/// answer: every result is verified on its own frame), else detected in
/// full. All cores serve a frame's full detection; no time budget. The
/// tracker holds on to the model: the model handle may be freed before
/// it. On success `*out_tracker` holds it (free it with
/// [`itertag_tracker_free`]); on failure it is NULL.
///
/// # Safety
/// `model` is NULL or a live model; `out_tracker` is NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_tracker_create(
    model: *const ItertagModel,
    out_tracker: *mut *mut ItertagTracker,
) -> ItertagCode {
    guard(|| {
        const F: &str = "itertag_tracker_create";
        // SAFETY: `out_tracker` is NULL or writable (documented).
        unsafe { clear_out(F, "out_tracker", out_tracker) }?;
        if model.is_null() {
            return fail(ItertagCode::NullArgument, format!("{F}: `model` is NULL"));
        }
        // SAFETY: `model` is a live model (documented).
        let model = std::sync::Arc::clone(unsafe { &(*model).pipeline });
        // SAFETY: the pipeline lives on the heap, in place, as long as the
        // `Arc` stored beside the tracker, which drops the tracker first:
        // the 'static borrow never outlives it.
        let pipeline: &'static Pipeline = unsafe { &*std::sync::Arc::as_ptr(&model) };
        let tracker = Tracker::new(pipeline, DetectOptions::default());
        // SAFETY: checked non-NULL above.
        unsafe { *out_tracker = Box::into_raw(Box::new(ItertagTracker { tracker, model })) };
        Ok(())
    })
}

/// Tracks the next frame of the tracker's stream: the frame as for
/// [`itertag_detect`] (8-bit greyscale, row `y` at `pixels + y * stride`,
/// the model's camera size, read in place). The result's `method` is
/// `"tracked"` when the frame was identified in the windows the prior
/// gave. A frame of the wrong size is an error (`ITERTAG_CODE_IMAGE`)
/// and ends the track; the next frame is then detected in full. On
/// success `*out_result` holds the result (free it with
/// [`itertag_result_free`]); on failure it is NULL.
///
/// # Safety
/// `tracker` is NULL or a live tracker, not in use by another thread; `pixels` as for [`itertag_detect`]; `out_result` is
/// NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_tracker_track(
    tracker: *mut ItertagTracker,
    pixels: *const u8,
    width: i32,
    height: i32,
    stride: i64,
    out_result: *mut *mut ItertagResult,
) -> ItertagCode {
    guard(|| {
        const F: &str = "itertag_tracker_track";
        // SAFETY: `out_result` is NULL or writable (documented).
        unsafe { clear_out(F, "out_result", out_result) }?;
        if tracker.is_null() {
            return fail(ItertagCode::NullArgument, format!("{F}: `tracker` is NULL"));
        }
        // SAFETY: the documented contract of `pixels`.
        let view = unsafe { frame_view(F, pixels, width, height, stride) }?;
        // SAFETY: a live tracker used by this thread only (documented).
        let tracker = unsafe { &mut (*tracker).tracker };
        let detection = tracker.track(view, "");
        // SAFETY: `out_result` was checked above.
        unsafe { *out_result = into_result(detection)? };
        Ok(())
    })
}

/// Forgets the tracked part (the next frame is detected in full), as at
/// the start of a new stream. NULL is ignored.
///
/// # Safety
/// `tracker` is NULL or a live tracker not in use by another thread.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_tracker_reset(tracker: *mut ItertagTracker) {
    if !tracker.is_null() {
        // SAFETY: a live tracker (documented).
        unsafe { (*tracker).tracker.reset() };
    }
}

/// Frees a tracker (not its model). NULL is ignored.
///
/// # Safety
/// `tracker` is NULL or a tracker from [`itertag_tracker_create`] not yet
/// freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_tracker_free(tracker: *mut ItertagTracker) {
    if !tracker.is_null() {
        // SAFETY: from `Box::into_raw` in `itertag_tracker_create`, freed once.
        drop(unsafe { Box::from_raw(tracker) });
    }
}

/// The checks every detect call starts with: `out_result` is not NULL
/// (and is cleared), `model` is not NULL. Returns the model.
///
/// # Safety
/// `model` is NULL or a live model; `out_result` is NULL or writable.
unsafe fn begin_detect<'a>(
    func: &str,
    model: *const ItertagModel,
    out_result: *mut *mut ItertagResult,
) -> Result<&'a ItertagModel, Failure> {
    // SAFETY: `out_result` is NULL or writable (documented).
    unsafe { clear_out(func, "out_result", out_result) }?;
    // SAFETY: NULL or live (documented).
    match unsafe { model.as_ref() } {
        Some(model) => Ok(model),
        None => fail(
            ItertagCode::NullArgument,
            format!("{func}: `model` is NULL"),
        ),
    }
}

/// Checks an out-pointer and clears what it points to (NULL), so that a
/// failing call leaves no stale value behind.
///
/// # Safety
/// `out` is NULL or writable.
unsafe fn clear_out<T>(func: &str, name: &str, out: *mut *mut T) -> Result<(), Failure> {
    if out.is_null() {
        return fail(
            ItertagCode::NullArgument,
            format!("{func}: `{name}` is NULL"),
        );
    }
    // SAFETY: non-NULL and writable (the caller's contract).
    unsafe { *out = std::ptr::null_mut() };
    Ok(())
}

/// Turns a pipeline result into the C result (or the error it reports).
fn into_result(detection: DetectionResult) -> Result<*mut ItertagResult, Failure> {
    let status = match detection.status {
        Status::Identified => ItertagStatus::Identified,
        Status::Rejected => ItertagStatus::Rejected,
        Status::NotFound => ItertagStatus::NotFound,
        Status::Error => {
            let what = detection
                .error
                .as_deref()
                .unwrap_or("cannot process the image");
            let message = if detection.file.is_empty() || what.starts_with(&detection.file) {
                what.to_string()
            } else {
                format!("{}: {what}", detection.file)
            };
            return fail(ItertagCode::Image, message);
        }
    };
    let markers: Vec<ItertagMarker> = detection
        .markers
        .iter()
        .map(|m| ItertagMarker {
            id: m.id,
            x: m.x,
            y: m.y,
            score: m.score,
        })
        .collect();
    let c_string = |s: &str| CString::new(s.replace('\0', "\\0")).ok();
    let method = detection.method.map(|m| m.as_str()).and_then(c_string);
    let reason = detection.reason.as_deref().and_then(c_string);
    let pose = detection.pose.as_ref().map(|p| {
        let (rvec, tvec) = itertag_core::pose::rvec_tvec(&p.object_to_camera);
        ItertagPose {
            rvec,
            tvec,
            reprojection_rms_px: p.reprojection_rms_px,
        }
    });
    let t = detection.timing_ms;
    let public = ItertagResult {
        status,
        markers: if markers.is_empty() {
            std::ptr::null()
        } else {
            markers.as_ptr()
        },
        marker_count: markers.len(),
        has_pose: pose.is_some(),
        pose: pose.unwrap_or(ItertagPose {
            rvec: [0.0; 3],
            tvec: [0.0; 3],
            reprojection_rms_px: 0.0,
        }),
        candidates: detection.candidates,
        kept: detection.kept,
        false_alarm_bound: detection.false_alarm_bound.unwrap_or(f64::NAN),
        runner_up_false_alarm_bound: detection.runner_up_false_alarm_bound.unwrap_or(f64::NAN),
        pose_ambiguous: detection.pose_ambiguous.unwrap_or(false),
        method: method.as_ref().map_or(std::ptr::null(), |s| s.as_ptr()),
        reason: reason.as_ref().map_or(std::ptr::null(), |s| s.as_ptr()),
        timing: ItertagTiming {
            decode: t.decode,
            candidates: t.candidates,
            filter: t.filter,
            identify: t.identify,
            pose: t.pose,
            total: t.total,
        },
    };
    // The Vec's and CStrings' heap buffers do not move with the box, so
    // the pointers above stay valid.
    let boxed = Box::new(ResultBox {
        public,
        markers,
        method,
        reason,
        detection,
    });
    Ok(Box::into_raw(boxed).cast::<ItertagResult>())
}

/// Frees a result; NULL is ignored.
///
/// # Safety
/// `result` is NULL or a result from this library not yet freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_result_free(result: *mut ItertagResult) {
    if !result.is_null() {
        // SAFETY: every result is a `ResultBox` made by `into_result`,
        // whose first field is the public struct.
        let boxed = unsafe { Box::from_raw(result.cast::<ResultBox>()) };
        let _ = catch_unwind(AssertUnwindSafe(|| drop(boxed)));
    }
}

/// The result as the data contract's detection-result JSON object (one
/// line, no newline), into `*out_json` (free it with
/// [`itertag_string_free`]). `file` names the image in the object's
/// `file` field; NULL keeps the path given to [`itertag_detect_file`]
/// (an empty string for in-memory frames).
///
/// # Safety
/// `result` is NULL or a live result from this library; `file` is NULL or
/// a NUL-terminated UTF-8 string; `out_json` is NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_result_json(
    result: *const ItertagResult,
    file: *const c_char,
    out_json: *mut *mut c_char,
) -> ItertagCode {
    guard(|| {
        const F: &str = "itertag_result_json";
        // SAFETY: `out_json` is NULL or writable (documented).
        unsafe { clear_out(F, "out_json", out_json) }?;
        if result.is_null() {
            return fail(ItertagCode::NullArgument, format!("{F}: `result` is NULL"));
        }
        // SAFETY: a live result is a `ResultBox` (see `into_result`).
        let boxed = unsafe { &*result.cast::<ResultBox>() };
        let mut detection = boxed.detection.clone();
        if !file.is_null() {
            // SAFETY: documented contract of `file`.
            detection.file = unsafe { c_str_arg(F, "file", file) }?.to_string();
        }
        let wire = itertag_pipeline::wire::DetectionJson::from(&detection);
        let text = serde_json::to_string(&wire).map_err(|e| Failure {
            code: ItertagCode::Internal,
            message: format!("{F}: {e}"),
        })?;
        let text = CString::new(text).map_err(|_| Failure {
            code: ItertagCode::Internal,
            message: format!("{F}: NUL in JSON"),
        })?;
        // SAFETY: as above.
        unsafe { *out_json = text.into_raw() };
        Ok(())
    })
}

/// Frees a string from [`itertag_result_json`]; NULL is ignored.
///
/// # Safety
/// `s` is NULL or a string from this library not yet freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn itertag_string_free(s: *mut c_char) {
    if !s.is_null() {
        // SAFETY: made by `CString::into_raw` in `itertag_result_json`.
        drop(unsafe { CString::from_raw(s) });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_an_internal_error_with_its_message() {
        let code = guard(|| panic!("boom"));
        assert_eq!(code, ItertagCode::Internal);
        // SAFETY: itertag_last_error returns a NUL-terminated string.
        let message = unsafe { CStr::from_ptr(itertag_last_error()) };
        let message = message.to_str().expect("utf-8");
        assert!(
            message.contains("boom") && message.contains("internal error"),
            "{message}"
        );
        assert_eq!(guard(|| Ok(())), ItertagCode::Ok);
        // SAFETY: as above.
        assert!(unsafe { CStr::from_ptr(itertag_last_error()) }.is_empty());
    }

    #[test]
    fn a_model_handle_can_be_shared_between_threads() {
        fn shareable<T: Send + Sync>() {}
        shareable::<ItertagModel>();
    }

    #[test]
    fn version_matches_the_crate() {
        // SAFETY: a static NUL-terminated string.
        let v = unsafe { CStr::from_ptr(itertag_version()) };
        assert_eq!(v.to_str().expect("utf-8"), env!("CARGO_PKG_VERSION"));
    }
}
