//! The checked-in C header must be what cbindgen makes of the source.
//! Regenerate it with `ITERTAG_BLESS=1 cargo test -p itertag-capi --test header`.

use std::path::Path;

#[test]
fn checked_in_header_is_up_to_date() {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config =
        cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_crate(crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen runs on the capi crate")
        .write(&mut generated);
    let generated = String::from_utf8(generated).expect("utf-8");
    let header = crate_dir.join("../../include/itertag.h");
    if std::env::var_os("ITERTAG_BLESS").is_some() {
        std::fs::write(&header, &generated).expect("write the header");
        return;
    }
    let checked_in = std::fs::read_to_string(&header).unwrap_or_default();
    assert!(
        checked_in == generated,
        "include/itertag.h is out of date with crates/capi/src/lib.rs; regenerate it with \
         `ITERTAG_BLESS=1 cargo test -p itertag-capi --test header` and commit it"
    );
}
