//! Weights: the files they come from, the builder that names and checks them, and their upload.
//!
//! Loading is two-phase. The model structs are built first from a `VarBuilder`, which only records
//! each requested key and shape and collects every problem (missing, mis-shaped, unexpected keys);
//! nothing is allocated until `VarBuilder::finish` has checked the whole list. `DeviceWeights` then
//! uploads each requested tensor once, repacked for the kernel that reads it.

use crate::checkpoint::Checkpoint;
use crate::gpu::{DType, GpuError, Recorder, Tensor};
use crate::ops::conv::pack_weight;
use std::cell::RefCell;
use std::collections::{HashMap, HashSet};
use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;

#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("{path}: {message}")]
    File { path: String, message: String },
    /// A checkpoint's own error, which names its file.
    #[error(transparent)]
    Checkpoint(#[from] crate::checkpoint::CheckpointError),
    #[error("{0}")]
    Mismatch(Box<Mismatch>),
    #[error(transparent)]
    Gpu(#[from] GpuError),
}

/// Every problem found between the tensors a model expects and those a file holds.
#[derive(Debug)]
pub struct Mismatch {
    pub file: String,
    pub missing: Vec<(String, Vec<usize>)>,
    pub misshaped: Vec<Misshaped>,
    pub unexpected: Vec<String>,
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const SHOWN: usize = 12;
        writeln!(
            f,
            "{}: does not fit the model config: {} missing, {} mis-shaped, {} unexpected tensors",
            self.file,
            self.missing.len(),
            self.misshaped.len(),
            self.unexpected.len()
        )?;
        for (k, s) in self.missing.iter().take(SHOWN) {
            writeln!(f, "  missing {k} {s:?}")?;
        }
        for (k, want, got) in self.misshaped.iter().take(SHOWN) {
            writeln!(f, "  mis-shaped {k}: expected {want:?}, file has {got:?}")?;
        }
        for k in self.unexpected.iter().take(SHOWN) {
            writeln!(f, "  unexpected {k}")?;
        }
        let hidden =
            [&self.missing.len(), &self.misshaped.len(), &self.unexpected.len()].iter().map(|&&n| n.saturating_sub(SHOWN)).sum::<usize>();
        if hidden > 0 {
            writeln!(f, "  ... and {hidden} more")?;
        }
        Ok(())
    }
}

/// A file (or generator) of named f32-convertible tensors.
pub trait TensorSource {
    fn origin(&self) -> String;
    fn names(&self) -> Vec<String>;
    fn shape(&self, name: &str) -> Option<Vec<usize>>;
    fn read_f32(&self, name: &str) -> Result<Vec<f32>, WeightsError>;
    /// A model config embedded in the file (`vidm convert` writes one).
    fn embedded_config(&self) -> Option<String> {
        None
    }
}

/// A memory-mapped safetensors file; the header is parsed once.
pub struct SafetensorsFile {
    path: PathBuf,
    map: memmap2::Mmap,
    data_start: usize,
    tensors: HashMap<String, safetensors::tensor::TensorInfo>,
    order: Vec<String>,
    metadata: HashMap<String, String>,
}

/// Metadata key under which `vidm convert` stores the model config YAML.
pub const CONFIG_METADATA_KEY: &str = "vidm_config_yaml";

impl SafetensorsFile {
    pub fn open(path: &Path) -> Result<SafetensorsFile, WeightsError> {
        let err = |m: String| WeightsError::File { path: path.display().to_string(), message: m };
        let file = open_regular(path)?;
        // SAFETY: the mapping is read-only; a file truncated while mapped is the caller's race.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| err(format!("cannot map: {e}")))?;
        let (header, meta) =
            safetensors::SafeTensors::read_metadata(&map).map_err(|e| err(format!("not a valid safetensors file: {e}")))?;
        let mut order: Vec<(usize, String)> = meta.tensors().iter().map(|(k, v)| (v.data_offsets.0, k.clone())).collect();
        order.sort();
        let tensors = meta.tensors().into_iter().map(|(k, v)| (k, v.clone())).collect();
        Ok(SafetensorsFile {
            path: path.to_path_buf(),
            map,
            data_start: 8 + header,
            tensors,
            order: order.into_iter().map(|(_, k)| k).collect(),
            metadata: meta.metadata().clone().unwrap_or_default(),
        })
    }
}

impl TensorSource for SafetensorsFile {
    fn origin(&self) -> String {
        self.path.display().to_string()
    }

    fn names(&self) -> Vec<String> {
        self.order.clone()
    }

    fn shape(&self, name: &str) -> Option<Vec<usize>> {
        self.tensors.get(name).map(|t| t.shape.clone())
    }

    fn read_f32(&self, name: &str) -> Result<Vec<f32>, WeightsError> {
        use safetensors::Dtype;
        let err = |m: String| WeightsError::File { path: self.origin(), message: format!("{name}: {m}") };
        let info = self.tensors.get(name).ok_or_else(|| err("no such tensor".into()))?;
        let bytes = &self.map[self.data_start + info.data_offsets.0..self.data_start + info.data_offsets.1];
        let words = |n: usize| bytes.chunks_exact(n);
        Ok(match info.dtype {
            Dtype::F32 => words(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect(),
            Dtype::F16 => words(2).map(|c| half::f16::from_le_bytes(c.try_into().unwrap()).to_f32()).collect(),
            Dtype::BF16 => words(2).map(|c| half::bf16::from_le_bytes(c.try_into().unwrap()).to_f32()).collect(),
            Dtype::I32 => words(4).map(|c| i32::from_le_bytes(c.try_into().unwrap()) as f32).collect(),
            Dtype::I64 => words(8).map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f32).collect(),
            Dtype::U8 => bytes.iter().map(|&b| b as f32).collect(),
            other => return Err(err(format!("unsupported dtype {other:?}"))),
        })
    }

    fn embedded_config(&self) -> Option<String> {
        self.metadata.get(CONFIG_METADATA_KEY).cloned()
    }
}

/// Opens `path` for reading, refusing what is not a regular file (a directory given as `--weights`
/// would otherwise fail later as "cannot map: No such device").
fn open_regular(path: &Path) -> Result<std::fs::File, WeightsError> {
    let err = |m: String| WeightsError::File { path: path.display().to_string(), message: m };
    match std::fs::metadata(path) {
        Ok(meta) if meta.is_dir() => {
            return Err(err("is a directory; weights are one file (the authors' .ckpt or a safetensors file)".into()))
        }
        Ok(meta) if !meta.is_file() => return Err(err("is not a regular file".into())),
        Ok(_) => {}
        Err(e) => return Err(err(format!("cannot open: {e}"))),
    }
    std::fs::File::open(path).map_err(|e| err(format!("cannot open: {e}")))
}

/// Extensions under which PyTorch checkpoints are saved: such a file without the zip signature is
/// reported as a bad checkpoint, not as a bad safetensors file.
const CHECKPOINT_EXTENSIONS: &[&str] = &["ckpt", "pt", "pth", "bin"];

/// Opens a weights file by its contents: a PyTorch zip checkpoint (`PK` magic) or safetensors.
pub fn open_weights(path: &Path) -> Result<Arc<dyn TensorSource>, WeightsError> {
    let mut magic = [0u8; 2];
    let is_zip = open_regular(path)?.read_exact(&mut magic).is_ok() && &magic == b"PK";
    let named_checkpoint =
        path.extension().and_then(|x| x.to_str()).is_some_and(|x| CHECKPOINT_EXTENSIONS.contains(&x.to_ascii_lowercase().as_str()));
    if !is_zip && named_checkpoint {
        // A safetensors file under a checkpoint's name still opens as what it is.
        if let Ok(file) = SafetensorsFile::open(path) {
            return Ok(Arc::new(file));
        }
        return Err(WeightsError::File {
            path: path.display().to_string(),
            message:
                "not a PyTorch checkpoint: it does not start with the zip signature PK (torch.save writes a zip archive since torch 1.6)"
                    .into(),
        });
    }
    if is_zip {
        let ckpt = Checkpoint::open(path)?;
        return Ok(Arc::new(CheckpointFile { path: path.to_path_buf(), ckpt }));
    }
    Ok(Arc::new(SafetensorsFile::open(path)?))
}

/// A PyTorch Lightning checkpoint's `state_dict` as a tensor source.
pub struct CheckpointFile {
    path: PathBuf,
    ckpt: Checkpoint,
}

impl TensorSource for CheckpointFile {
    fn origin(&self) -> String {
        self.path.display().to_string()
    }

    fn names(&self) -> Vec<String> {
        self.ckpt.names().into_iter().map(String::from).collect()
    }

    fn shape(&self, name: &str) -> Option<Vec<usize>> {
        self.ckpt.info(name).map(|i| i.shape.clone())
    }

    fn read_f32(&self, name: &str) -> Result<Vec<f32>, WeightsError> {
        Ok(self.ckpt.read_weight_f32(name)?)
    }
}

/// How a tensor is laid out on the device.
#[derive(Clone, Debug, PartialEq)]
pub enum Layout {
    Plain,
    /// A conv weight stored [cout][cin][k][k] (any singleton axes), repacked for shaders/conv.wgsl.
    Conv {
        cout: usize,
        cin: usize,
        k: usize,
    },
}

/// One requested tensor: the key in the file, the expected shape, the device layout.
#[derive(Clone, Debug, PartialEq)]
pub struct Param {
    pub key: String,
    pub shape: Vec<usize>,
    pub layout: Layout,
}

impl Param {
    /// The shape the device stores: conv weights repacked [cin * k * k, cout rounded up to 4].
    pub fn device_shape(&self) -> Vec<usize> {
        match self.layout {
            Layout::Plain => self.shape.clone(),
            Layout::Conv { cout, cin, k } => vec![cin * k * k, cout.div_ceil(4) * 4],
        }
    }
}

#[derive(Clone)]
enum Naming {
    Plain,
    /// LitEma buffers: `prefix` + the module path with every '.' removed (VIDM-SPEC §7.3).
    Dotless {
        prefix: String,
    },
}

/// (key, expected shape, shape in the file)
type Misshaped = (String, Vec<usize>, Vec<usize>);

struct Requests {
    source: Option<Arc<dyn TensorSource>>,
    params: RefCell<Vec<Param>>,
    missing: RefCell<Vec<(String, Vec<usize>)>>,
    misshaped: RefCell<Vec<Misshaped>>,
}

/// Names tensors by module path, as the checkpoint spells them, and checks them against a source.
#[derive(Clone)]
pub struct VarBuilder {
    requests: Rc<Requests>,
    path: String,
    naming: Naming,
}

impl VarBuilder {
    /// Checks requests against `source`.
    pub fn new(source: Arc<dyn TensorSource>) -> VarBuilder {
        VarBuilder::with_source(Some(source))
    }

    /// Accepts every request: builds a model for its key list alone.
    pub fn collecting() -> VarBuilder {
        VarBuilder::with_source(None)
    }

    fn with_source(source: Option<Arc<dyn TensorSource>>) -> VarBuilder {
        let requests = Requests { source, params: RefCell::default(), missing: RefCell::default(), misshaped: RefCell::default() };
        VarBuilder { requests: Rc::new(requests), path: String::new(), naming: Naming::Plain }
    }

    /// One level deeper: `pp("down").pp(0)` names `down.0.*`.
    pub fn pp(&self, part: impl fmt::Display) -> VarBuilder {
        let path = if self.path.is_empty() { part.to_string() } else { format!("{}.{part}", self.path) };
        VarBuilder { path, ..self.clone() }
    }

    /// Below this point, keys are EMA buffer names: `prefix` + the path relative to here's parent
    /// component, dots removed. `vb.pp("model").pp("diffusion_model").ema("model_ema.")` maps
    /// `model.diffusion_model.out.4.bias` to `model_ema.diffusion_modelout4bias`.
    pub fn ema(&self, prefix: &str, relative_to: &str) -> VarBuilder {
        let rest = self.path.strip_prefix(relative_to).unwrap_or(&self.path).trim_start_matches('.');
        VarBuilder { path: rest.to_string(), naming: Naming::Dotless { prefix: prefix.to_string() }, ..self.clone() }
    }

    pub fn has(&self, name: &str) -> bool {
        let key = self.key(name);
        self.requests.source.as_ref().is_some_and(|s| s.shape(&key).is_some())
    }

    fn key(&self, name: &str) -> String {
        let full = if self.path.is_empty() { name.to_string() } else { format!("{}.{name}", self.path) };
        match &self.naming {
            Naming::Plain => full,
            Naming::Dotless { prefix } => format!("{prefix}{}", full.replace('.', "")),
        }
    }

    pub fn get(&self, name: &str, shape: &[usize]) -> Param {
        self.request(name, shape, Layout::Plain)
    }

    pub fn conv(&self, name: &str, shape: &[usize], cout: usize, cin: usize, k: usize) -> Param {
        self.request(name, shape, Layout::Conv { cout, cin, k })
    }

    fn request(&self, name: &str, shape: &[usize], layout: Layout) -> Param {
        let key = self.key(name);
        if let Some(source) = &self.requests.source {
            match source.shape(&key) {
                None => self.requests.missing.borrow_mut().push((key.clone(), shape.to_vec())),
                Some(got) if got != shape => self.requests.misshaped.borrow_mut().push((key.clone(), shape.to_vec(), got)),
                Some(_) => {}
            }
        }
        let param = Param { key, shape: shape.to_vec(), layout };
        self.requests.params.borrow_mut().push(param.clone());
        param
    }

    /// Every requested tensor, once all were found with the right shapes and the source holds no
    /// other tensors than those `ignored` accepts.
    pub fn finish(&self, ignored: &dyn Fn(&str) -> bool) -> Result<Vec<Param>, WeightsError> {
        let params = self.requests.params.borrow().clone();
        let Some(source) = &self.requests.source else { return Ok(params) };
        let wanted: HashSet<&str> = params.iter().map(|p| p.key.as_str()).collect();
        let unexpected: Vec<String> = source.names().into_iter().filter(|k| !wanted.contains(k.as_str()) && !ignored(k)).collect();
        let missing = self.requests.missing.borrow().clone();
        let misshaped = self.requests.misshaped.borrow().clone();
        if missing.is_empty() && misshaped.is_empty() && unexpected.is_empty() {
            return Ok(params);
        }
        Err(WeightsError::Mismatch(Box::new(Mismatch { file: source.origin(), missing, misshaped, unexpected })))
    }
}

/// The model's tensors on the device, by key.
pub struct DeviceWeights {
    tensors: HashMap<String, Tensor>,
}

impl DeviceWeights {
    /// Uploads each param once, stored as `dtype_of` says; `progress` is called after each with
    /// (done, total).
    pub fn upload(
        rec: &Recorder,
        source: &dyn TensorSource,
        params: &[Param],
        dtype_of: &dyn Fn(&Param) -> DType,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<DeviceWeights, WeightsError> {
        let mut tensors = HashMap::new();
        for (i, p) in params.iter().enumerate() {
            if tensors.contains_key(&p.key) {
                continue;
            }
            let data = source.read_f32(&p.key)?;
            let tensor = match p.layout {
                Layout::Plain => Tensor::from_f32_as(rec.gpu, &data, &p.shape, dtype_of(p), &p.key)?,
                Layout::Conv { cout, cin, k } => {
                    Tensor::from_f32_as(rec.gpu, &pack_weight(&data, cout, cin, k), &p.device_shape(), dtype_of(p), &p.key)?
                }
            };
            tensors.insert(p.key.clone(), tensor);
            progress(i + 1, params.len());
        }
        Ok(DeviceWeights { tensors })
    }

    /// Every param as a storage-less placeholder: for memory plans and costs of a model whose
    /// weights are not uploaded (`Recorder::finish_plan`).
    pub fn placeholders(params: &[Param], dtype_of: &dyn Fn(&Param) -> DType) -> DeviceWeights {
        DeviceWeights { tensors: params.iter().map(|p| (p.key.clone(), Tensor::placeholder(&p.device_shape(), dtype_of(p)))).collect() }
    }

    pub fn get(&self, p: &Param) -> &Tensor {
        self.tensors.get(&p.key).unwrap_or_else(|| panic!("{} was not uploaded", p.key))
    }

    pub fn total_bytes(&self) -> u64 {
        self.tensors.values().map(|t| t.bytes()).sum()
    }
}

/// Deterministic random tensors for any key list (the full-size config with no file).
pub struct RandomWeights {
    shapes: HashMap<String, Vec<usize>>,
    order: Vec<String>,
    seed: u64,
}

impl RandomWeights {
    /// Weights ~ N(0, 1) / sqrt(fan_in) (GroupNorm scales 1 + 0.1 N, 1-D tensors 0.05 N), seeded per key.
    pub fn new(params: &[Param], extra: &[(&str, Vec<usize>)], seed: u64) -> RandomWeights {
        let mut shapes = HashMap::new();
        let mut order = Vec::new();
        for (k, s) in params.iter().map(|p| (p.key.as_str(), p.shape.clone())).chain(extra.iter().map(|(k, s)| (*k, s.clone()))) {
            if shapes.insert(k.to_string(), s).is_none() {
                order.push(k.to_string());
            }
        }
        RandomWeights { shapes, order, seed }
    }
}

impl TensorSource for RandomWeights {
    fn origin(&self) -> String {
        format!("random weights (seed {})", self.seed)
    }

    fn names(&self) -> Vec<String> {
        self.order.clone()
    }

    fn shape(&self, name: &str) -> Option<Vec<usize>> {
        self.shapes.get(name).cloned()
    }

    fn read_f32(&self, name: &str) -> Result<Vec<f32>, WeightsError> {
        let shape =
            self.shapes.get(name).ok_or_else(|| WeightsError::File { path: self.origin(), message: format!("{name}: no such tensor") })?;
        let key_hash = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
        let mut rng = crate::rng::Normal::new(self.seed ^ key_hash);
        let n: usize = shape.iter().product();
        let is_norm = name.contains("norm")
            || name.contains("in_layers0")
            || name.contains("out_layers0")
            || name.contains("in_layers.0")
            || name.contains("out_layers.0")
            || name.ends_with("out.0.weight")
            || name.ends_with("out0weight");
        Ok(match shape.len() {
            1 if is_norm && name.ends_with("weight") => (0..n).map(|_| 1.0 + 0.1 * rng.sample()).collect(),
            1 => (0..n).map(|_| 0.05 * rng.sample()).collect(),
            _ if name.ends_with("alphas_cumprod") => rng.fill(n),
            _ => {
                let fan_in = (n / shape[0]).max(1) as f32;
                (0..n).map(|_| rng.sample() / fan_in.sqrt()).collect()
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A source with the given names and shapes (no data needed to check names).
    fn source(entries: &[(&str, &[usize])]) -> Arc<dyn TensorSource> {
        let params: Vec<Param> =
            entries.iter().map(|(k, s)| Param { key: k.to_string(), shape: s.to_vec(), layout: Layout::Plain }).collect();
        Arc::new(RandomWeights::new(&params, &[], 0))
    }

    #[test]
    fn ema_names_strip_every_dot_below_the_wrapper() {
        let vb = VarBuilder::collecting().pp("model").pp("diffusion_model").ema("model_ema.", "model");
        assert_eq!(vb.pp("input_blocks").pp(4).pp(1).pp("qkv").get("weight", &[1]).key, "model_ema.diffusion_modelinput_blocks41qkvweight");
        assert_eq!(vb.pp("out").pp(4).get("bias", &[1]).key, "model_ema.diffusion_modelout4bias");
    }

    #[test]
    fn every_problem_is_listed_at_once() {
        let src = source(&[("a.weight", &[2, 3]), ("b.weight", &[4]), ("stray", &[1]), ("ignored.x", &[1])]);
        let vb = VarBuilder::new(src);
        vb.pp("a").get("weight", &[3, 2]);
        vb.pp("b").get("weight", &[4]);
        vb.pp("c").get("weight", &[5]);
        let err = vb.finish(&|k| k.starts_with("ignored.")).unwrap_err();
        let WeightsError::Mismatch(m) = &err else { panic!("{err}") };
        assert_eq!(m.missing, vec![("c.weight".to_string(), vec![5])]);
        assert_eq!(m.misshaped, vec![("a.weight".to_string(), vec![3, 2], vec![2, 3])]);
        assert_eq!(m.unexpected, vec!["stray".to_string()]);
        let text = err.to_string();
        assert!(text.contains("1 missing, 1 mis-shaped, 1 unexpected") && text.contains("missing c.weight"), "{text}");
    }
}
