//! The fuzzed entry points, shared by the fuzz targets and the regression test in
//! tests/integration/convert.rs (which replays tests/fixtures/fuzz/<target>/*). Any panic is a bug.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use vidm::checkpoint::Checkpoint;
use vidm::model::weights::{SafetensorsFile, TensorSource};
use vidm::model::ModelConfig;
use vidm::model::ModelParts;

/// The readers take paths: `data` in a file of its own, removed on drop.
struct TempFile(PathBuf);

impl TempFile {
    fn new(data: &[u8]) -> TempFile {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let name = format!("vidm-fuzz-{}-{}", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed));
        let path = std::env::temp_dir().join(name);
        std::fs::write(&path, data).expect("temp file");
        TempFile(path)
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Opens `data` as a PyTorch zip checkpoint and reads every tensor.
pub fn checkpoint(data: &[u8]) {
    let file = TempFile::new(data);
    let Ok(ckpt) = Checkpoint::open(&file.0) else { return };
    for name in ckpt.names() {
        let _ = ckpt.read_bytes(name);
        let _ = ckpt.read_f32(name);
    }
}

/// `data` is a config YAML, a NUL byte, then a safetensors file: parses both, checks that the
/// config survives `to_yaml`, reads every tensor and describes the model against the file.
pub fn safetensors_config(data: &[u8]) {
    let split = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let cfg = std::str::from_utf8(&data[..split]).ok().and_then(|yaml| ModelConfig::from_yaml(yaml, "fuzz").ok());
    if let Some(cfg) = &cfg {
        let again = ModelConfig::from_yaml(&cfg.to_yaml(), "to_yaml").unwrap_or_else(|e| panic!("to_yaml does not read back: {e}"));
        assert_eq!(&again, cfg, "to_yaml round trip");
        let _ = ModelParts::describe(cfg, None);
    }
    let file = TempFile::new(data.get(split + 1..).unwrap_or_default());
    let Ok(st) = SafetensorsFile::open(&file.0) else { return };
    for name in st.names() {
        let _ = st.read_f32(&name);
    }
    if let Some(yaml) = st.embedded_config() {
        let _ = ModelConfig::from_yaml(&yaml, "embedded");
    }
    if let Some(cfg) = &cfg {
        let _ = ModelParts::describe(cfg, Some(Arc::new(st)));
    }
}
