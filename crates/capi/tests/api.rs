//! The C ABI's argument and model errors, called as C would call it. The
//! end-to-end checks with a real model, C and C++ compilers, threads and
//! valgrind are in `scripts/test-capi`.

// Calling a C ABI from Rust needs unsafe blocks.
#![allow(unsafe_code)]

use std::ffi::{CStr, CString, c_char};
use std::ptr;

use itertag::{
    ItertagCode, ItertagModel, ItertagResult, itertag_detect, itertag_detect_file,
    itertag_last_error, itertag_model_open, itertag_result_json,
};

fn last_error() -> String {
    // SAFETY: the library returns a NUL-terminated string.
    unsafe { CStr::from_ptr(itertag_last_error()) }
        .to_string_lossy()
        .into_owned()
}

fn open(path: &CStr) -> (ItertagCode, *mut ItertagModel) {
    let mut model = ptr::dangling_mut::<ItertagModel>();
    // SAFETY: valid string and out pointer.
    let code = unsafe { itertag_model_open(path.as_ptr(), &mut model) };
    (code, model)
}

#[test]
fn null_arguments_are_refused_and_named() {
    let mut model = ptr::dangling_mut::<ItertagModel>();
    // SAFETY: NULL is allowed and must be refused.
    assert_eq!(
        unsafe { itertag_model_open(ptr::null(), &mut model) },
        ItertagCode::NullArgument
    );
    assert!(model.is_null(), "out_model cleared");
    assert!(last_error().contains("`path`"), "{}", last_error());

    let mut result = ptr::dangling_mut::<ItertagResult>();
    let pixels = [0u8; 4];
    // SAFETY: NULL model must be refused before anything is read.
    let code = unsafe { itertag_detect(ptr::null(), pixels.as_ptr(), 2, 2, 2, &mut result) };
    assert_eq!(code, ItertagCode::NullArgument);
    assert!(result.is_null());
    assert!(last_error().contains("`model`"), "{}", last_error());
    // SAFETY: as above.
    let code = unsafe { itertag_detect_file(ptr::null(), c"x.png".as_ptr(), ptr::null_mut()) };
    assert_eq!(code, ItertagCode::NullArgument);
    assert!(last_error().contains("`out_result`"), "{}", last_error());
    let mut json: *mut c_char = ptr::dangling_mut();
    // SAFETY: as above.
    let code = unsafe { itertag_result_json(ptr::null(), ptr::null(), &mut json) };
    assert_eq!(code, ItertagCode::NullArgument);
    assert!(json.is_null());
}

#[test]
fn missing_and_corrupt_models_give_model_errors_naming_the_file() {
    let tmp = tempfile::tempdir().expect("tmp");
    let missing = CString::new(tmp.path().join("nothing").to_str().expect("utf-8")).expect("c");
    let (code, model) = open(&missing);
    assert_eq!(code, ItertagCode::Model);
    assert!(model.is_null());
    assert!(last_error().contains("nothing"), "{}", last_error());

    let bundle = tmp.path().join("bundle");
    std::fs::create_dir(&bundle).expect("mkdir");
    std::fs::write(bundle.join("model.json"), "{ not json").expect("write");
    let path = CString::new(bundle.to_str().expect("utf-8")).expect("c");
    let (code, model) = open(&path);
    assert_eq!(code, ItertagCode::Model);
    assert!(model.is_null());
    assert!(last_error().contains("model.json"), "{}", last_error());
}

#[test]
fn a_path_that_is_not_utf8_is_an_invalid_argument() {
    let bytes = CString::new(vec![b'/', 0xff, 0xfe]).expect("c");
    let (code, _) = open(&bytes);
    assert_eq!(code, ItertagCode::InvalidArgument);
    assert!(last_error().contains("UTF-8"), "{}", last_error());
}

#[test]
fn error_messages_are_per_thread() {
    let (code, _) = open(c"/nonexistent/a");
    assert_eq!(code, ItertagCode::Model);
    let mine = last_error();
    std::thread::spawn(|| {
        let (code, _) = open(c"/nonexistent/b");
        assert_eq!(code, ItertagCode::Model);
        assert!(last_error().contains("/nonexistent/b"));
    })
    .join()
    .expect("thread");
    assert_eq!(last_error(), mine);
}
