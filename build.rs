//! Unpacks the fixtures' large files, kept gzip-compressed in git so the checkout stays small
//! (tests/fixtures/vidm-tiny/*.gz, found by `pipeline::bundled`; tests/fixtures/deeplab/*.gz), into OUT_DIR.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

fn unpack(gz: &Path, to: &Path) -> io::Result<()> {
    let partial = to.with_extension("partial");
    io::copy(&mut flate2::read::GzDecoder::new(fs::File::open(gz)?), &mut fs::File::create(&partial)?)?;
    fs::rename(&partial, to)
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    // (fixture folder, variable naming where its files are unpacked)
    for (folder, variable) in [("vidm-tiny", "VIDM_BUNDLED_UNPACKED"), ("deeplab", "VIDM_DEEPLAB_UNPACKED")] {
        let fixture = Path::new("tests/fixtures").join(folder);
        let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join(folder);
        fs::create_dir_all(&out).unwrap_or_else(|e| panic!("create {}: {e}", out.display()));
        println!("cargo:rustc-env={variable}={}", out.display());
        println!("cargo:rerun-if-changed={}", fixture.display());
        // A source package without the fixtures builds too; the bundled example then names what is missing.
        let Ok(entries) = fs::read_dir(&fixture) else { continue };
        for entry in entries.flatten() {
            let path = entry.path();
            if let Some(name) = path.file_name().and_then(|n| n.to_str()).and_then(|n| n.strip_suffix(".gz")) {
                unpack(&path, &out.join(name)).unwrap_or_else(|e| panic!("unpacking {}: {e}", path.display()));
            }
        }
    }
}
