//! cargo-fuzz target: see `itertag_fuzz::config_json`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| itertag_fuzz::config_json(data));
