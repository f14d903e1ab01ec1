//! `include/dpvo.h` is what cbindgen generates from the sources now: the test
//! fails when a signature, a type or a doc comment changed without the
//! header. `DPVO_WRITE_HEADER=1` rewrites it instead.

use std::path::Path;

#[test]
fn header_is_current() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let mut builder = cbindgen::Builder::new().with_config(config);
    for file in ["lib.rs", "status.rs", "pipeline_handle.rs"] {
        builder = builder.with_src(dir.join("src").join(file));
    }
    let mut generated = Vec::new();
    builder.generate().expect("header generated").write(&mut generated);
    let path = dir.join("include/dpvo.h");
    if std::env::var_os("DPVO_WRITE_HEADER").is_some() {
        std::fs::write(&path, &generated).expect("header written");
    }
    let committed = std::fs::read(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "core/capi/include/dpvo.h is stale: regenerate it with DPVO_WRITE_HEADER=1 cargo test -p dpvo-capi --test header"
    );
}
