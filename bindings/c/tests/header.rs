//! include/vidm.h is what cbindgen makes of the crate's source now: fails when the committed header
//! is stale. `VIDM_BLESS=1 cargo test -p vidm-c --test header` rewrites it.

use std::path::Path;

#[test]
fn committed_header_is_current() {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let mut generated = Vec::new();
    cbindgen::Builder::new().with_crate(crate_dir).with_config(config).generate().expect("cbindgen reads the crate").write(&mut generated);
    let path = crate_dir.join("include/vidm.h");
    if std::env::var_os("VIDM_BLESS").is_some() {
        std::fs::write(&path, &generated).unwrap();
    }
    let committed = std::fs::read(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "{} is stale: regenerate it with `VIDM_BLESS=1 cargo test --release -p vidm-c --test header` and commit it",
        path.display()
    );
}
