//! Shared by the integration tests: the tiny fixture (reference tensors of the authors' code run
//! with random weights, see tests/fixtures/vidm-tiny/README.md) and error measures.

pub mod torch_save;

use std::path::PathBuf;
use std::sync::{Mutex, OnceLock};
use vidm::model::weights::{SafetensorsFile, TensorSource};
use vidm::model::ModelConfig;
use vidm::pipeline::image::Rgb8;
use vidm::pipeline::preprocess::{load_frame, load_mask, prepare_frame, PreparedFrame};
use vidm::pipeline::{Engine, EngineError, EngineOptions, InpaintRequest, Noise};

/// A file of the tiny fixture (the large ones unpacked from their .gz by build.rs).
pub fn fixture(name: &str) -> PathBuf {
    vidm::pipeline::bundled::bundled_file(name)
}

/// A file of the ldm-tiny fixture (the single-frame LDM model; its .gz files unpacked by build.rs).
pub fn ldm_fixture(name: &str) -> PathBuf {
    let unpacked = std::path::Path::new(env!("VIDM_LDM_UNPACKED")).join(name);
    if unpacked.exists() {
        unpacked
    } else {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ldm-tiny").join(name)
    }
}

/// The `vidm` binary with a cache folder of the test run's own (target/tmp), so that no table
/// tuned in `~/.cache` changes how it runs, and no schedule forced from outside.
pub fn vidm_command() -> std::process::Command {
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_vidm"));
    command.env("XDG_CACHE_HOME", std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("xdg-cache")).env_remove("VIDM_SCHEDULE");
    if let Some(dir) = driver_cache() {
        command.env("MESA_SHADER_CACHE_DIR", dir);
    }
    command
}

/// The folder of Mesa's shader cache as this process sees it (`MESA_SHADER_CACHE_DIR` names the
/// folder Mesa keeps its cache in, as `XDG_CACHE_HOME` does), so that a child given its own
/// XDG_CACHE_HOME still finds the pipelines compiled before: a cold compile of every kernel costs
/// minutes on lavapipe.
pub fn driver_cache() -> Option<std::path::PathBuf> {
    let set = |v: &str| std::env::var_os(v).filter(|s| !s.is_empty()).map(std::path::PathBuf::from);
    set("MESA_SHADER_CACHE_DIR").or_else(|| set("XDG_CACHE_HOME")).or_else(|| set("HOME").map(|h| h.join(".cache")))
}

/// Runs the `vidm` binary: (success, stderr + stdout).
pub fn vidm(args: &[&str]) -> (bool, String) {
    let out = vidm_command().args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout))
}

/// An empty folder of this test process.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vidm-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn s(p: &std::path::Path) -> &str {
    p.to_str().unwrap()
}

/// `fixture(name)` as a command-line argument.
pub fn fixture_arg(name: &str) -> &'static str {
    Box::leak(fixture(name).to_str().expect("a UTF-8 path").to_owned().into_boxed_str())
}

pub fn reference() -> &'static SafetensorsFile {
    static R: OnceLock<SafetensorsFile> = OnceLock::new();
    R.get_or_init(|| SafetensorsFile::open(&fixture("reference.safetensors")).unwrap())
}

pub fn r(name: &str) -> Vec<f32> {
    reference().read_f32(name).unwrap_or_else(|e| panic!("{e}"))
}

pub fn tiny_config() -> ModelConfig {
    ModelConfig::from_file(&fixture("config.yaml")).unwrap()
}

/// One engine for the whole test binary (loading and recording is the slow part).
pub fn engine() -> std::sync::MutexGuard<'static, Engine> {
    static E: OnceLock<Mutex<Engine>> = OnceLock::new();
    E.get_or_init(|| {
        let opts = EngineOptions::default();
        Mutex::new(Engine::from_file(&fixture("model.safetensors"), Some(tiny_config()), &opts).unwrap_or_else(|e| panic!("{e}")))
    })
    .lock()
    .unwrap_or_else(|p| p.into_inner())
}

/// The fixture's 4 frames, pre-processed as the demo does.
pub fn frames(size: usize) -> Vec<PreparedFrame> {
    (0..4)
        .map(|i| {
            let name = format!("frame_{i:04}.png");
            let rgb = load_frame(fixture("inputs/raw").join(&name)).unwrap();
            let mask = load_mask(fixture("inputs/masks").join(&name)).unwrap();
            prepare_frame(&rgb, &mask, size, 7)
        })
        .collect()
}

/// (max |got - want|, max |want|): the errors the closing note reports.
pub fn max_err(got: &[f32], want: &[f32]) -> (f32, f32) {
    assert_eq!(got.len(), want.len(), "lengths");
    let d = got.iter().zip(want).map(|(g, w)| (g - w).abs()).fold(0f32, f32::max);
    (d, want.iter().map(|w| w.abs()).fold(0f32, f32::max))
}

/// Asserts max |got - want| <= rel * max |want| and prints the measured error.
pub fn assert_rel(got: &[f32], want: &[f32], rel: f32, what: &str) {
    let (d, m) = max_err(got, want);
    println!("{what}: max abs err {d:.3e}, max |ref| {m:.3e}, relative {:.3e}", d / m.max(1e-30));
    assert!(d <= rel * m, "{what}: max abs err {d:e} exceeds {rel:e} * {m:e}");
}

/// One inpainted row with its intermediates.
pub struct Row {
    pub cond: Vec<f32>,
    pub latent: Vec<f32>,
    pub codes: Vec<u32>,
    pub decoded: Vec<f32>,
    pub generated: Rgb8,
    pub result: Rgb8,
}

/// `targets` of `frames` (the demo's rotations) through the engine with eta 1, keeping the
/// intermediates.
pub fn inpaint(e: &mut Engine, frames: &[PreparedFrame], targets: &[usize], steps: usize, noise: Noise) -> Result<Vec<Row>, EngineError> {
    let request = InpaintRequest { steps, eta: 1.0, noise, keep_intermediates: true, ..InpaintRequest::targets(frames, targets) };
    let (rows, _) = e.run(&request, &mut |_, _| {})?;
    Ok(rows
        .into_iter()
        .map(|r| {
            let k = r.kept.expect("kept");
            Row { cond: k.cond, latent: k.latent, codes: k.codes, decoded: k.decoded, generated: r.generated, result: r.result }
        })
        .collect())
}

/// No `.partial` file left anywhere under `dir`: every write finished or was cleaned up.
pub fn no_partial_files(dir: &std::path::Path) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        assert!(!p.to_string_lossy().ends_with(".partial"), "{}", p.display());
        if p.is_dir() {
            no_partial_files(&p);
        }
    }
}

/// The weight-free temporal baseline at `size` on the default adapter.
pub fn temporal_inpainter(size: usize) -> Box<dyn vidm::pipeline::factor::inpainter::Inpainter> {
    let request = vidm::gpu::AdapterRequest::from_arg_or_env(None);
    Box::new(vidm::pipeline::factor::temporal::TemporalInpainter::new(&request, size).unwrap_or_else(|e| panic!("{e}")))
}
