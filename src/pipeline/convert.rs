//! `vidm convert`: a weights file (the authors' `.ckpt`, or safetensors) to the safetensors file
//! inference reads: the U-Net (its EMA copy when there is one) under plain
//! `model.diffusion_model.*` names, the VQ model once, the schedule buffers, and the config YAML
//! in the metadata. Every key and shape is checked against the config before anything is written.
//!
//! Memory: the safetensors serializer asks for each tensor's bytes in turn, and each is read and
//! converted only then, so the heap holds about one tensor (as f32 and as bytes, 150 MB at most
//! for the full model). The input's pages that were read stay mapped: they count in the RSS but
//! are page cache, not heap.

use super::output::{write_atomically, WriteError, WriteFailure};
use crate::model::weights::{open_weights, Mismatch, TensorSource, WeightsError, CONFIG_METADATA_KEY};
use crate::model::{ModelConfig, ModelParts, SCHEDULE_BUFFERS};
use crate::setting::{Worded, Words};
use safetensors::{Dtype, View};
use std::borrow::Cow;
use std::cell::{Cell, RefCell};
use std::collections::{HashMap, HashSet};
use std::fmt;
use std::path::Path;
use std::sync::Arc;

#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Overlap(#[from] crate::pipeline::run_files::OverlapError),
}

impl Worded for ConvertError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConvertError::Overlap(e) => e.write_in(words, f),
            other => fmt::Display::fmt(other, f),
        }
    }
}

/// What a conversion wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvertReport {
    pub source_tensors: usize,
    pub tensors: usize,
    /// The U-Net came from the EMA copy.
    pub uses_ema: bool,
    /// Tensor payload written, and what f16 storage saved against f32 (0 without `half`).
    pub tensor_bytes: u64,
    pub bytes_saved: u64,
    /// Finite values that became ±inf in f16 (beyond 65504).
    pub overflowed: usize,
    pub file_bytes: u64,
}

/// One output tensor: its name in the output and its key in the source.
struct Planned {
    name: String,
    key: String,
    shape: Vec<usize>,
    dtype: Dtype,
}

impl Planned {
    fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    fn bytes(&self) -> usize {
        self.numel() * self.dtype.bitsize() / 8
    }
}

/// Converts `input` to `output` for `cfg`; `half` stores the weights as f16 (the schedule buffers
/// stay f32). `progress` gets (tensors done, total). On any failure no output file is left.
pub fn convert(
    input: &Path,
    output: &Path,
    cfg: &ModelConfig,
    half: bool,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<ConvertReport, ConvertError> {
    crate::pipeline::run_files::RunFiles::new().input("input", input).output("output", output).check()?;
    let source = open_weights(input)?;
    let (plan, uses_ema) = plan(source.clone(), cfg, half)?;
    let metadata = HashMap::from([(CONFIG_METADATA_KEY.to_string(), cfg.to_yaml()), ("format".to_string(), "pt".to_string())]);
    let stream = Stream {
        source: source.as_ref(),
        failure: RefCell::new(None),
        done: Cell::new(0),
        overflowed: Cell::new(0),
        total: plan.len(),
        progress: RefCell::new(progress),
    };
    let written = write_atomically(output, |tmp| {
        let views = plan.iter().map(|p| (p.name.as_str(), Lazy { plan: p, stream: &stream }));
        safetensors::serialize_to_file(views, Some(metadata), tmp)?;
        if stream.failure.borrow().is_some() {
            return Err(WriteFailure::Abandoned);
        }
        Ok(sort_header(tmp)?)
    });
    if let Some(e) = stream.failure.take() {
        return Err(e.into());
    }
    written?;
    let tensor_bytes: u64 = plan.iter().map(|p| p.bytes() as u64).sum();
    let f32_bytes: u64 = plan.iter().map(|p| 4 * p.numel() as u64).sum();
    Ok(ConvertReport {
        source_tensors: source.names().len(),
        tensors: plan.len(),
        uses_ema,
        tensor_bytes,
        bytes_saved: f32_bytes - tensor_bytes,
        overflowed: stream.overflowed.get(),
        file_bytes: std::fs::metadata(output).map(|m| m.len()).unwrap_or(0),
    })
}

/// Rewrites the header of the safetensors file at `path` with its keys sorted, so the output is
/// byte-reproducible: safetensors serialises the metadata from a `HashMap`, whose order changes from
/// run to run. Same keys and values, so the same length: only the header's bytes are rewritten.
fn sort_header(path: &Path) -> std::io::Result<()> {
    use std::collections::BTreeMap;
    use std::io::{Read, Seek, SeekFrom, Write};
    let mut file = std::fs::OpenOptions::new().read(true).write(true).open(path)?;
    let mut len = [0u8; 8];
    file.read_exact(&mut len)?;
    let mut header = vec![0u8; u64::from_le_bytes(len) as usize];
    file.read_exact(&mut header)?;
    let mut top: BTreeMap<String, serde_json::Value> = serde_json::from_slice(&header)?;
    if let Some(meta) = top.get_mut("__metadata__") {
        let sorted: BTreeMap<String, serde_json::Value> = serde_json::from_value(meta.take())?;
        *meta = serde_json::to_value(sorted)?;
    }
    let mut sorted = serde_json::to_vec(&top)?;
    if sorted.len() > header.len() {
        return Err(std::io::Error::other("the sorted header is longer than the original"));
    }
    // The safetensors header is padded with spaces to its 8-byte aligned length.
    sorted.resize(header.len(), b' ');
    file.seek(SeekFrom::Start(8))?;
    file.write_all(&sorted)
}

/// The output tensors, once the source fits `cfg` (every problem in one error).
fn plan(source: Arc<dyn TensorSource>, cfg: &ModelConfig, half: bool) -> Result<(Vec<Planned>, bool), WeightsError> {
    let schedule_problems = misshaped_schedule(source.as_ref(), cfg.timesteps);
    let parts = match ModelParts::describe(cfg, Some(source.clone())) {
        Err(WeightsError::Mismatch(mut m)) => {
            m.misshaped.extend(schedule_problems);
            return Err(WeightsError::Mismatch(m));
        }
        Ok(_) if !schedule_problems.is_empty() => {
            let m = Mismatch { file: source.origin(), missing: Vec::new(), misshaped: schedule_problems, unexpected: Vec::new() };
            return Err(WeightsError::Mismatch(Box::new(m)));
        }
        other => other?,
    };
    // The plain description requests the same tensors in the same order, under the output names.
    let plain = ModelParts::describe(cfg, None)?.params;
    let weight_dtype = if half { Dtype::F16 } else { Dtype::F32 };
    let mut seen = HashSet::new();
    let weights = plain.into_iter().zip(parts.params).filter(|(p, _)| seen.insert(p.key.clone()));
    let mut planned: Vec<Planned> =
        weights.map(|(p, s)| Planned { name: p.key, key: s.key, shape: s.shape, dtype: weight_dtype }).collect();
    let buffers = SCHEDULE_BUFFERS.iter().filter(|k| source.shape(k).is_some());
    planned.extend(buffers.map(|k| Planned { name: k.to_string(), key: k.to_string(), shape: vec![cfg.timesteps], dtype: Dtype::F32 }));
    Ok((planned, parts.uses_ema))
}

fn misshaped_schedule(source: &dyn TensorSource, timesteps: usize) -> Vec<(String, Vec<usize>, Vec<usize>)> {
    let shaped = SCHEDULE_BUFFERS.iter().filter_map(|k| source.shape(k).map(|s| (k.to_string(), vec![timesteps], s)));
    shaped.filter(|(_, want, got)| want != got).collect()
}

/// Reads tensors for the serializer; the first read error is kept and later reads are skipped.
struct Stream<'a> {
    source: &'a dyn TensorSource,
    failure: RefCell<Option<WeightsError>>,
    done: Cell<usize>,
    overflowed: Cell<usize>,
    total: usize,
    progress: RefCell<&'a mut dyn FnMut(usize, usize)>,
}

impl Stream<'_> {
    fn read(&self, p: &Planned) -> Vec<u8> {
        let bytes = if self.failure.borrow().is_some() { None } else { self.encode(p) };
        self.done.set(self.done.get() + 1);
        (self.progress.borrow_mut())(self.done.get(), self.total);
        // Zeros keep the file's layout after a failure; the file is deleted anyway.
        bytes.unwrap_or_else(|| vec![0; p.bytes()])
    }

    fn encode(&self, p: &Planned) -> Option<Vec<u8>> {
        let values = match self.source.read_f32(&p.key) {
            Ok(v) if v.len() == p.numel() => v,
            Ok(v) => {
                return self.fail(WeightsError::File {
                    path: self.source.origin(),
                    message: format!("{}: {} values for shape {:?}", p.key, v.len(), p.shape),
                })
            }
            Err(e) => return self.fail(e),
        };
        if p.dtype == Dtype::F32 {
            return Some(values.iter().flat_map(|v| v.to_le_bytes()).collect());
        }
        let halves: Vec<half::f16> = values.iter().map(|&v| half::f16::from_f32(v)).collect();
        let overflowed = halves.iter().zip(&values).filter(|(h, v)| h.is_infinite() && v.is_finite()).count();
        self.overflowed.set(self.overflowed.get() + overflowed);
        Some(halves.iter().flat_map(|h| h.to_le_bytes()).collect())
    }

    fn fail(&self, e: WeightsError) -> Option<Vec<u8>> {
        *self.failure.borrow_mut() = Some(e);
        None
    }
}

/// A tensor whose bytes are produced when the serializer writes it.
struct Lazy<'a> {
    plan: &'a Planned,
    stream: &'a Stream<'a>,
}

impl View for Lazy<'_> {
    fn dtype(&self) -> Dtype {
        self.plan.dtype
    }

    fn shape(&self) -> &[usize] {
        &self.plan.shape
    }

    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Owned(self.stream.read(self.plan))
    }

    fn data_len(&self) -> usize {
        self.plan.bytes()
    }
}
