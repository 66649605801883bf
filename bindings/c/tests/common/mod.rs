//! Compiling C and C++ programs against include/vidm.h and the built libvidm_c.so.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Where cargo put libvidm_c.so for this test: `target/<profile>/deps` beside the test binary
/// (`cargo test` leaves it there), else `target/<profile>` (where `cargo build` copies it).
pub fn lib_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    let deps = exe.parent().expect("target/<profile>/deps/<test>");
    let candidates = [deps.to_path_buf(), deps.parent().expect("target/<profile>").to_path_buf()];
    candidates.iter().find(|d| d.join("libvidm_c.so").exists()).unwrap_or(&candidates[0]).clone()
}

pub fn crate_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vidm-c-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Compiles `source` (relative to the crate) with `compiler` ("cc" or "c++") into `dir`, warnings as
/// errors, linked against libvidm_c; returns the executable.
pub fn compile(compiler: &str, source: &str, extra: &[&str], dir: &Path) -> PathBuf {
    let lib = lib_dir();
    assert!(lib.join("libvidm_c.so").exists(), "{} has no libvidm_c.so", lib.display());
    let exe = dir.join(Path::new(source).file_stem().unwrap());
    let output = Command::new(compiler)
        .args(extra)
        .args(["-Wall", "-Wextra", "-Werror", "-O1", "-I"])
        .arg(crate_dir().join("include"))
        .arg(crate_dir().join(source))
        .arg("-L")
        .arg(&lib)
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .args(["-lvidm_c", "-o"])
        .arg(&exe)
        .output()
        .unwrap_or_else(|e| panic!("running {compiler}: {e}"));
    assert!(output.status.success(), "{compiler} {source} failed:\n{}", String::from_utf8_lossy(&output.stderr));
    exe
}

/// Runs `exe` with `args`; its stdout, after asserting it succeeded. The library is the one the
/// program was linked against (its rpath): cargo's LD_LIBRARY_PATH, which would win over the rpath,
/// may name a folder holding an older libvidm_c.so (`target/release`, from an earlier build).
pub fn run(exe: &Path, args: &[&str]) -> String {
    let output =
        Command::new(exe).args(args).env_remove("LD_LIBRARY_PATH").output().unwrap_or_else(|e| panic!("running {}: {e}", exe.display()));
    let (stdout, stderr) = (String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "{} failed:\n{stdout}\n{stderr}", exe.display());
    stdout.into_owned()
}
