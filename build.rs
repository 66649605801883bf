//! Unpacks the fixtures' large files, kept gzip-compressed in git so the checkout stays small
//! (tests/fixtures/vidm-tiny/*.gz, found by `pipeline::bundled`; tests/fixtures/deeplab/*.gz,
//! found by tests/integration/deeplab.rs; tests/fixtures/ldm-tiny/*.gz, found by tests/integration/fixture_ldm.rs), into
//! OUT_DIR; and lists
//! the files of `vidm inpaint`'s bundled example in OUT_DIR/bundled_example.rs, which the binary
//! embeds (`include_bytes!`), so an installed binary runs the example without the checkout.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

fn unpack(gz: &Path, to: &Path) -> io::Result<()> {
    let partial = to.with_extension("partial");
    io::copy(&mut flate2::read::GzDecoder::new(fs::File::open(gz)?), &mut fs::File::create(&partial)?)?;
    fs::rename(&partial, to)
}

/// The example's files, relative to the fixture folder; the model stays gzip-compressed.
fn example_files(fixture: &Path) -> Vec<String> {
    let mut files = vec!["config.yaml".to_string(), "model.safetensors.gz".to_string()];
    for dir in ["inputs/raw", "inputs/masks"] {
        let mut names: Vec<String> = fs::read_dir(fixture.join(dir))
            .map(|e| e.flatten().filter_map(|e| e.file_name().into_string().ok()).map(|n| format!("{dir}/{n}")).collect())
            .unwrap_or_default();
        names.sort();
        files.extend(names);
    }
    files.retain(|f| fixture.join(f).is_file());
    files
}

fn write_example_list(fixture: &Path, out_dir: &Path) {
    let root = fs::canonicalize(fixture).ok();
    let entries: String = match &root {
        Some(root) => example_files(fixture)
            .iter()
            .map(|f| format!("    ({f:?}, include_bytes!({:?})),\n", root.join(f).display().to_string()))
            .collect(),
        None => String::new(),
    };
    let text =
        format!("/// (path in the fixture folder, bytes) of the bundled example.\npub const FILES: &[(&str, &[u8])] = &[\n{entries}];\n");
    fs::write(out_dir.join("bundled_example.rs"), text).expect("write OUT_DIR/bundled_example.rs");
}

fn main() {
    let out_dir = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    write_example_list(Path::new("tests/fixtures/vidm-tiny"), &out_dir);
    println!("cargo:rerun-if-changed=build.rs");
    // (fixture folder, variable naming where its .gz files are unpacked)
    for (folder, variable) in
        [("vidm-tiny", "VIDM_BUNDLED_UNPACKED"), ("deeplab", "VIDM_DEEPLAB_UNPACKED"), ("ldm-tiny", "VIDM_LDM_UNPACKED")]
    {
        let fixture = Path::new("tests/fixtures").join(folder);
        let out = out_dir.join(folder);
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
