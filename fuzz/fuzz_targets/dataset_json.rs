//! cargo-fuzz target: see `itertag_fuzz::dataset_json`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| itertag_fuzz::dataset_json(data));
