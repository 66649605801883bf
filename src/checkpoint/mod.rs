//! A safe reader for PyTorch zip checkpoints (`torch.save`, torch >= 1.6).
//!
//! Only the `state_dict` is decoded. The pickle is interpreted without
//! executing anything it names, and storages stay in the memory-mapped file
//! until a tensor is read, so multi-GB checkpoints need no matching RAM and a
//! storage shared by several tensors is paged in once. Every zip entry's CRC-32 is verified as it is
//! first read (data.pkl at open, a storage on the first read of a tensor in it), so a damaged file
//! is an error naming the entry, never different weights, without a separate pass over the file.

mod archive;
mod pickle;
mod record;
pub use record::StateDictProblem;

use std::collections::HashMap;
use std::fs::File;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use half::{bf16, f16};
use memmap2::Mmap;

use archive::{check_crc, Archive, Entry};
pub use pickle::PickleProblem;
use record::{RecordError, TensorRecord};

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: cannot read the file: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {what}; a checkpoint is one file (as torch.save writes it)")]
    NotAFile { path: PathBuf, what: &'static str },
    #[error("{path}: not a readable zip archive: {source}")]
    Zip { path: PathBuf, source: zip::result::ZipError },
    #[error("{path}: the zip has no entry ending in data.pkl")]
    MissingDataPkl { path: PathBuf },
    #[error("{path}: the zip has no entry {entry}")]
    MissingEntry { path: PathBuf, entry: String },
    #[error("{path}: entry {entry} is compressed ({method}); torch.save stores entries uncompressed")]
    CompressedEntry { path: PathBuf, entry: String, method: String },
    #[error("{path}: entry {entry} is damaged: its bytes have CRC-32 {found:08x}, the zip records {expected:08x}")]
    Crc { path: PathBuf, entry: String, expected: u32, found: u32 },
    #[error("{path}: entry {entry} extends past the end of the file (truncated?)")]
    EntryOutOfBounds { path: PathBuf, entry: String },
    #[error("{path}: storages were written with byte order {order:?}; only little-endian is supported")]
    ByteOrder { path: PathBuf, order: String },
    #[error("{path}: malformed data.pkl at byte {offset}: {problem}")]
    Pickle { path: PathBuf, offset: usize, problem: PickleProblem },
    #[error("{path}: no state_dict: {problem}")]
    NoStateDict { path: PathBuf, problem: record::StateDictProblem },
    #[error("{path}: state_dict key {key} is not a string")]
    NonStringKey { path: PathBuf, key: String },
    #[error("{path}: state_dict entry {name} is {found}, not a tensor")]
    NotATensor { path: PathBuf, name: String, found: String },
    #[error("{path}: tensor {name}: {problem}")]
    MalformedTensor { path: PathBuf, name: String, problem: &'static str },
    #[error("{path}: tensor {name} has unsupported storage type {storage_type}")]
    UnsupportedStorage { path: PathBuf, name: String, storage_type: String },
    #[error("{path}: tensor {name} needs {needed} elements of storage {key}, which holds {available}")]
    StorageTooShort { path: PathBuf, name: String, key: String, needed: usize, available: usize },
    #[error(
        "{path}: tensor {name} declares shape {shape:?} ({numel} elements) over a storage of {available}: \
         a broadcast (stride 0) view, which no saved weight is"
    )]
    Broadcast { path: PathBuf, name: String, shape: Vec<usize>, numel: usize, available: usize },
    #[error("{path}: tensor {name} is too large to address or allocate")]
    TensorTooLarge { path: PathBuf, name: String },
    #[error("{path}: no tensor named {name}")]
    UnknownTensor { path: PathBuf, name: String },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    F32,
    F16,
    BF16,
    I64,
    I32,
    U8,
    Bool,
}

impl Dtype {
    pub fn size_bytes(self) -> usize {
        match self {
            Dtype::F32 | Dtype::I32 => 4,
            Dtype::F16 | Dtype::BF16 => 2,
            Dtype::I64 => 8,
            Dtype::U8 | Dtype::Bool => 1,
        }
    }
}

#[derive(Clone, Debug)]
pub struct TensorInfo {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    /// In elements, as torch counts them.
    pub stride: Vec<usize>,
    /// In elements from the start of the storage.
    pub storage_offset: usize,
    /// Tensors with the same key share storage (e.g. aliased modules).
    pub storage_key: String,
    /// The storage's bytes within the file, checked to cover every element.
    storage_bytes: Range<usize>,
    /// Elements the storage holds (fewer than `numel` only for a broadcast view).
    storage_numel: usize,
    /// Index of the storage's entry in `Checkpoint::storages`.
    storage: usize,
}

impl TensorInfo {
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// Calls `visit(first_element, len)` for each run of storage elements
    /// that is contiguous in row-major order, in row-major order.
    fn for_each_run(&self, mut visit: impl FnMut(usize, usize)) {
        if self.numel() == 0 {
            return;
        }
        let (outer, run_len) = self.contiguous_suffix();
        let mut index = vec![0; outer];
        let mut start = self.storage_offset;
        loop {
            visit(start, run_len);
            let mut dim = outer;
            loop {
                if dim == 0 {
                    return;
                }
                dim -= 1;
                // Never steps past the last element, so no overflow.
                if index[dim] + 1 < self.shape[dim] {
                    index[dim] += 1;
                    start += self.stride[dim];
                    break;
                }
                start -= self.stride[dim] * index[dim];
                index[dim] = 0;
            }
        }
    }

    /// Splits the dims into `(outer dim count, elements per run)`, where the
    /// trailing dims form one contiguous run.
    fn contiguous_suffix(&self) -> (usize, usize) {
        let mut run_len = 1;
        let mut dims = self.shape.len();
        while dims > 0 {
            let (size, stride) = (self.shape[dims - 1], self.stride[dims - 1]);
            if size != 1 && stride != run_len {
                break;
            }
            run_len *= size;
            dims -= 1;
        }
        (dims, run_len)
    }
}

#[derive(Debug)]
pub struct Checkpoint {
    path: PathBuf,
    file: Mmap,
    names: Vec<String>,
    tensors: HashMap<String, TensorInfo>,
    storages: Vec<Storage>,
}

/// A storage entry and the CRC-32 of its bytes, computed on the first read of a tensor in it: each
/// storage is hashed as it is first paged in, so a multi-GB file is never read in a separate pass.
#[derive(Debug)]
struct Storage {
    entry: Entry,
    crc32: OnceLock<u32>,
}

impl Checkpoint {
    pub fn open(path: &Path) -> Result<Checkpoint, CheckpointError> {
        let io_error = |source| CheckpointError::Io { path: path.to_owned(), source };
        // A directory opens, then fails to map as "No such device": say what it is.
        match std::fs::metadata(path).map_err(io_error)? {
            meta if meta.is_dir() => return Err(CheckpointError::NotAFile { path: path.to_owned(), what: "is a directory" }),
            meta if !meta.is_file() => return Err(CheckpointError::NotAFile { path: path.to_owned(), what: "is not a regular file" }),
            _ => {}
        }
        let file = File::open(path).map_err(io_error)?;
        // SAFETY: the map is only read; like every mmap-based reader this
        // assumes nobody truncates or rewrites the file while it is open.
        let file = unsafe { Mmap::map(&file) }.map_err(io_error)?;
        let mut archive = Archive::open(path, &file)?;
        archive.check_byte_order()?;
        let pickle = pickle::parse(archive.data_pkl()?).map_err(|failure| CheckpointError::Pickle {
            path: path.to_owned(),
            offset: failure.offset,
            problem: failure.problem,
        })?;
        let mut loader = Loader { path, archive, storages: HashMap::new(), entries: Vec::new() };
        let (names, tensors) = loader.state_dict(&pickle)?;
        let storages = loader.entries.into_iter().map(|entry| Storage { entry, crc32: OnceLock::new() }).collect();
        Ok(Checkpoint { path: path.to_owned(), file, names, tensors, storages })
    }

    /// State dict keys in file order.
    pub fn names(&self) -> Vec<&str> {
        self.names.iter().map(String::as_str).collect()
    }

    pub fn info(&self, name: &str) -> Option<&TensorInfo> {
        self.tensors.get(name)
    }

    /// Any dtype converted to f32, contiguous row-major.
    pub fn read_f32(&self, name: &str) -> Result<Vec<f32>, CheckpointError> {
        let info = self.tensor(name)?;
        let mut out = self.allocate(name, info.numel())?;
        let storage = &self.file[info.storage_bytes.clone()];
        let size = info.dtype.size_bytes();
        info.for_each_run(|start, len| {
            extend_f32(&mut out, info.dtype, &storage[start * size..(start + len) * size]);
        });
        Ok(out)
    }

    /// Contiguous row-major little-endian bytes in the tensor's own dtype.
    pub fn read_bytes(&self, name: &str) -> Result<Vec<u8>, CheckpointError> {
        let info = self.tensor(name)?;
        let size = info.dtype.size_bytes();
        let mut out = self.allocate(name, info.numel() * size)?;
        let storage = &self.file[info.storage_bytes.clone()];
        info.for_each_run(|start, len| out.extend_from_slice(&storage[start * size..(start + len) * size]));
        Ok(out)
    }

    /// [`Self::read_f32`] for a model's weight, refused when it declares more elements than its
    /// storage holds: a broadcast (stride 0) view, as `expand` makes and `torch.save` keeps, which
    /// no model's weights are, and through which a small file would fill a tensor of any size.
    pub fn read_weight_f32(&self, name: &str) -> Result<Vec<f32>, CheckpointError> {
        let t = self.tensor(name)?;
        if t.numel() > t.storage_numel {
            return Err(CheckpointError::Broadcast {
                path: self.path.clone(),
                name: name.to_string(),
                shape: t.shape.clone(),
                numel: t.numel(),
                available: t.storage_numel,
            });
        }
        self.read_f32(name)
    }

    /// The tensor's info, once its storage's CRC-32 is verified.
    fn tensor(&self, name: &str) -> Result<&TensorInfo, CheckpointError> {
        let info = self.info(name).ok_or_else(|| CheckpointError::UnknownTensor { path: self.path.clone(), name: name.to_string() })?;
        let storage = &self.storages[info.storage];
        let found = *storage.crc32.get_or_init(|| crc32fast::hash(&self.file[storage.entry.bytes.clone()]));
        check_crc(&self.path, &storage.entry, found)?;
        Ok(info)
    }

    /// Fails with an error instead of aborting when memory runs out.
    fn allocate<T>(&self, name: &str, len: usize) -> Result<Vec<T>, CheckpointError> {
        let mut out = Vec::new();
        out.try_reserve_exact(len).map_err(|_| CheckpointError::TensorTooLarge { path: self.path.clone(), name: name.to_string() })?;
        Ok(out)
    }
}

fn extend_f32(out: &mut Vec<f32>, dtype: Dtype, bytes: &[u8]) {
    match dtype {
        Dtype::F32 => out.extend(decode(bytes, f32::from_le_bytes)),
        Dtype::F16 => out.extend(decode(bytes, |b| f16::from_le_bytes(b).to_f32())),
        Dtype::BF16 => out.extend(decode(bytes, |b| bf16::from_le_bytes(b).to_f32())),
        Dtype::I64 => out.extend(decode(bytes, |b| i64::from_le_bytes(b) as f32)),
        Dtype::I32 => out.extend(decode(bytes, |b| i32::from_le_bytes(b) as f32)),
        Dtype::U8 => out.extend(bytes.iter().map(|&b| f32::from(b))),
        Dtype::Bool => out.extend(bytes.iter().map(|&b| f32::from(u8::from(b != 0)))),
    }
}

fn decode<const N: usize>(bytes: &[u8], to_f32: fn([u8; N]) -> f32) -> impl Iterator<Item = f32> + '_ {
    bytes.as_chunks::<N>().0.iter().map(move |&b| to_f32(b))
}

/// Turns the pickle's state dict into validated [`TensorInfo`]s.
struct Loader<'a> {
    path: &'a Path,
    archive: Archive<'a>,
    /// Storage key -> its index in `entries`; each storage is looked up once.
    storages: HashMap<String, usize>,
    entries: Vec<Entry>,
}

type Tensors = (Vec<String>, HashMap<String, TensorInfo>);

impl Loader<'_> {
    fn state_dict(&mut self, pickle: &pickle::Pickle) -> Result<Tensors, CheckpointError> {
        let entries = record::state_dict(pickle).map_err(|problem| CheckpointError::NoStateDict { path: self.path.to_owned(), problem })?;
        let mut names = Vec::new();
        let mut tensors = HashMap::new();
        for &(key, value) in entries {
            let name = pickle
                .as_str(key)
                .ok_or_else(|| CheckpointError::NonStringKey { path: self.path.to_owned(), key: pickle.describe(key) })?;
            let record = record::tensor(pickle, value).map_err(|error| self.record_error(name, error))?;
            let info = self.locate(name, record)?;
            // A repeated key replaces the value but keeps its place, as in Python.
            if tensors.insert(name.to_string(), info).is_none() {
                names.push(name.to_string());
            }
        }
        Ok((names, tensors))
    }

    fn record_error(&self, name: &str, error: RecordError) -> CheckpointError {
        let (path, name) = (self.path.to_owned(), name.to_string());
        match error {
            RecordError::NotATensor(found) => CheckpointError::NotATensor { path, name, found },
            RecordError::Malformed(problem) => CheckpointError::MalformedTensor { path, name, problem },
            RecordError::UnsupportedStorage(storage_type) => CheckpointError::UnsupportedStorage { path, name, storage_type },
        }
    }

    /// Checks that the storage entry holds every element the tensor addresses.
    fn locate(&mut self, name: &str, record: TensorRecord) -> Result<TensorInfo, CheckpointError> {
        let too_large = || CheckpointError::TensorTooLarge { path: self.path.to_owned(), name: name.to_string() };
        let size = record.dtype.size_bytes();
        let numel = checked_product(&record.shape).ok_or_else(too_large)?;
        numel.checked_mul(size).ok_or_else(too_large)?;
        let needed = elements_needed(&record).ok_or_else(too_large)?;
        let storage = self.storage(&record.storage_key)?;
        let storage_bytes = self.entries[storage].bytes.clone();
        let available = record.storage_numel.min(storage_bytes.len() / size);
        if needed > available {
            return Err(CheckpointError::StorageTooShort {
                path: self.path.to_owned(),
                name: name.to_string(),
                key: record.storage_key,
                needed,
                available,
            });
        }
        Ok(TensorInfo {
            dtype: record.dtype,
            shape: record.shape,
            stride: record.stride,
            storage_offset: record.storage_offset,
            storage_key: record.storage_key,
            storage_bytes,
            storage_numel: available,
            storage,
        })
    }

    fn storage(&mut self, key: &str) -> Result<usize, CheckpointError> {
        if let Some(&index) = self.storages.get(key) {
            return Ok(index);
        }
        self.entries.push(self.archive.storage(key)?);
        self.storages.insert(key.to_string(), self.entries.len() - 1);
        Ok(self.entries.len() - 1)
    }
}

fn checked_product(values: &[usize]) -> Option<usize> {
    values.iter().try_fold(1usize, |product, &value| product.checked_mul(value))
}

/// One past the highest storage element the tensor touches (0 if empty).
fn elements_needed(record: &TensorRecord) -> Option<usize> {
    if record.shape.contains(&0) {
        return Some(0);
    }
    let last = record
        .shape
        .iter()
        .zip(&record.stride)
        .try_fold(record.storage_offset, |last, (&size, &stride)| last.checked_add((size - 1).checked_mul(stride)?))?;
    last.checked_add(1)
}
