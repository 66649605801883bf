//! The tiny fixture bundled with the source tree (tests/fixtures/vidm-tiny: the authors' code run with
//! random weights): `vidm inpaint`'s no-argument example and the tests' references. Its large files
//! are stored gzip-compressed and unpacked by build.rs into the build directory.

use std::path::{Path, PathBuf};

/// The bundled file `name` (relative to the fixture folder), unpacked where it was compressed.
pub fn bundled_file(name: &str) -> PathBuf {
    let unpacked = Path::new(env!("VIDM_BUNDLED_UNPACKED")).join(name);
    if unpacked.exists() {
        unpacked
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/vidm-tiny").join(name)
    }
}
