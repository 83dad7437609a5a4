//! `include/eepnet.h` must be what cbindgen makes of the current source. With `EEPNET_BLESS=1`
//! the test rewrites the header instead of failing.

use std::path::PathBuf;

#[test]
fn committed_header_is_current() {
    let crate_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let config =
        cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let mut fresh = Vec::new();
    cbindgen::Builder::new()
        .with_config(config)
        .with_src(crate_dir.join("src/lib.rs"))
        .with_src(crate_dir.join("src/status.rs"))
        .generate()
        .expect("cbindgen could not parse the crate")
        .write(&mut fresh);
    let path = crate_dir.join("include/eepnet.h");
    if std::env::var_os("EEPNET_BLESS").is_some() {
        std::fs::write(&path, &fresh).expect("write include/eepnet.h");
        return;
    }
    let committed = std::fs::read(&path).unwrap_or_default();
    if committed != fresh {
        let text = String::from_utf8_lossy(&fresh);
        let old = String::from_utf8_lossy(&committed);
        let first = text
            .lines()
            .zip(old.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(text.lines().count().min(old.lines().count()));
        panic!(
            "capi/include/eepnet.h is stale (first difference at line {}).\n\
             Refresh it with: EEPNET_BLESS=1 cargo test --workspace --test header\n\
             and commit the result.",
            first + 1
        );
    }
}
