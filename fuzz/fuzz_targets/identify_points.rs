//! cargo-fuzz target: see `itertag_fuzz::identify_points`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| itertag_fuzz::identify_points(data));
