//! Unpacks the tiny fixture's large files, kept gzip-compressed in git so the checkout stays small
//! (tests/fixtures/vidm-tiny/*.gz), into OUT_DIR, where `pipeline::bundled` finds them.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

fn unpack(gz: &Path, to: &Path) -> io::Result<()> {
    let partial = to.with_extension("partial");
    io::copy(&mut flate2::read::GzDecoder::new(fs::File::open(gz)?), &mut fs::File::create(&partial)?)?;
    fs::rename(&partial, to)
}

fn main() {
    let fixture = Path::new("tests/fixtures/vidm-tiny");
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("vidm-tiny");
    fs::create_dir_all(&out).expect("create OUT_DIR/vidm-tiny");
    println!("cargo:rustc-env=VIDM_BUNDLED_UNPACKED={}", out.display());
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed={}", fixture.display());
    // A source package without the fixtures builds too; the bundled example then names what is missing.
    let Ok(entries) = fs::read_dir(fixture) else { return };
    for entry in entries.flatten() {
        let path = entry.path();
        if let Some(name) = path.file_name().and_then(|n| n.to_str()).and_then(|n| n.strip_suffix(".gz")) {
            unpack(&path, &out.join(name)).unwrap_or_else(|e| panic!("unpacking {}: {e}", path.display()));
        }
    }
}
