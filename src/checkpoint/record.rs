//! Reading tensor descriptions out of the inert pickle graph: the
//! `state_dict` and its `_rebuild_tensor_v2` calls.

use super::pickle::{ObjId, Object, Pickle};
use super::Dtype;

/// A tensor as the pickle describes it, before its storage is located.
pub struct TensorRecord {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub stride: Vec<usize>,
    pub storage_offset: usize,
    pub storage_key: String,
    pub storage_numel: usize,
}

pub enum RecordError {
    NotATensor(String),
    Malformed(&'static str),
    UnsupportedStorage(String),
}

/// Why a pickle holds no state dict.
#[derive(Debug, thiserror::Error)]
pub enum StateDictProblem {
    #[error("the pickle holds {0}, not a dict")]
    RootNotADict(String),
    #[error("'{key}' is {found}, not a dict")]
    EntryNotADict { key: String, found: String },
    #[error("the top-level dict has no 'state_dict' or 'model' key and no tensors")]
    Missing,
}

/// The `(key, value)` pairs of the state dict: `root['state_dict']`, else `root['model']` (how
/// many training scripts save theirs), or the root itself when it directly holds tensors.
pub fn state_dict(pickle: &Pickle) -> Result<&[(ObjId, ObjId)], StateDictProblem> {
    let root = pickle.root();
    let Some(top) = pickle.as_dict(root) else {
        return Err(StateDictProblem::RootNotADict(pickle.describe(root)));
    };
    let entry = |name| top.iter().find(|&&(key, _)| pickle.as_str(key) == Some(name));
    let nested = entry("state_dict").or_else(|| entry("model").filter(|&&(_, value)| pickle.as_dict(value).is_some()));
    match nested {
        Some(&(key, value)) => pickle.as_dict(value).ok_or_else(|| StateDictProblem::EntryNotADict {
            key: pickle.as_str(key).unwrap_or_default().to_string(),
            found: pickle.describe(value),
        }),
        None if top.iter().any(|&(_, value)| is_tensor(pickle, value)) => Ok(top),
        None => Err(StateDictProblem::Missing),
    }
}

fn is_tensor(pickle: &Pickle, id: ObjId) -> bool {
    match pickle.get(id) {
        Object::Call { callable, .. } => rebuild_function(pickle, *callable).is_some(),
        _ => false,
    }
}

enum Rebuild {
    Tensor,
    Parameter,
}

fn rebuild_function(pickle: &Pickle, callable: ObjId) -> Option<Rebuild> {
    match pickle.as_global(callable)? {
        ("torch._utils", "_rebuild_tensor_v2") => Some(Rebuild::Tensor),
        ("torch._utils", "_rebuild_parameter" | "_rebuild_parameter_with_state") => Some(Rebuild::Parameter),
        _ => None,
    }
}

/// Decodes `_rebuild_tensor_v2(...)` or `_rebuild_parameter(_rebuild_tensor_v2(...), ...)`.
pub fn tensor(pickle: &Pickle, id: ObjId) -> Result<TensorRecord, RecordError> {
    let not_a_tensor = || RecordError::NotATensor(pickle.describe(id));
    let Object::Call { callable, args } = pickle.get(id) else {
        return Err(not_a_tensor());
    };
    match rebuild_function(pickle, *callable).ok_or_else(not_a_tensor)? {
        Rebuild::Tensor => rebuild_tensor(pickle, *args),
        Rebuild::Parameter => {
            // The data must be a plain tensor: no nesting, so no deep recursion.
            let data = first_arg(pickle, *args).ok_or(RecordError::Malformed("parameter without data"))?;
            match pickle.get(data) {
                Object::Call { callable, args } if matches!(rebuild_function(pickle, *callable), Some(Rebuild::Tensor)) => {
                    rebuild_tensor(pickle, *args)
                }
                _ => Err(RecordError::NotATensor(format!("a parameter of {}", pickle.describe(data)))),
            }
        }
    }
}

fn first_arg(pickle: &Pickle, args: ObjId) -> Option<ObjId> {
    pickle.as_tuple(args)?.first().copied()
}

/// `_rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad, hooks[, metadata])`.
fn rebuild_tensor(pickle: &Pickle, args: ObjId) -> Result<TensorRecord, RecordError> {
    let args = pickle.as_tuple(args).filter(|args| args.len() >= 4);
    let args = args.ok_or(RecordError::Malformed("_rebuild_tensor_v2 needs at least 4 arguments"))?;
    let (dtype, storage_key, storage_numel) = storage(pickle, args[0])?;
    let storage_offset = index(pickle.as_int(args[1])).ok_or(RecordError::Malformed("storage offset is not a non-negative int"))?;
    let shape = indices(pickle, args[2]).ok_or(RecordError::Malformed("size is not a tuple of non-negative ints"))?;
    let stride = indices(pickle, args[3]).ok_or(RecordError::Malformed("stride is not a tuple of non-negative ints"))?;
    if shape.len() != stride.len() {
        return Err(RecordError::Malformed("size and stride differ in length"));
    }
    Ok(TensorRecord { dtype, shape, stride, storage_offset, storage_key, storage_numel })
}

/// The persistent id `('storage', <torch.XStorage>, key, location, numel)`.
fn storage(pickle: &Pickle, id: ObjId) -> Result<(Dtype, String, usize), RecordError> {
    let malformed = RecordError::Malformed("storage is not a ('storage', type, key, location, numel) persistent id");
    let Object::PersistentId(pid) = pickle.get(id) else {
        return Err(malformed);
    };
    let fields = pickle.as_tuple(*pid).filter(|fields| fields.len() == 5).ok_or(malformed)?;
    let key = pickle.as_str(fields[2]);
    let numel = index(pickle.as_int(fields[4]));
    let (Some("storage"), Some(key), Some(numel)) = (pickle.as_str(fields[0]), key, numel) else {
        return Err(RecordError::Malformed("storage persistent id has wrong field types"));
    };
    Ok((storage_dtype(pickle, fields[1])?, key.to_string(), numel))
}

fn storage_dtype(pickle: &Pickle, id: ObjId) -> Result<Dtype, RecordError> {
    let dtype = match pickle.as_global(id) {
        Some(("torch", "FloatStorage")) => Dtype::F32,
        Some(("torch", "HalfStorage")) => Dtype::F16,
        Some(("torch", "BFloat16Storage")) => Dtype::BF16,
        Some(("torch", "LongStorage")) => Dtype::I64,
        Some(("torch", "IntStorage")) => Dtype::I32,
        Some(("torch", "ByteStorage")) => Dtype::U8,
        Some(("torch", "BoolStorage")) => Dtype::Bool,
        _ => return Err(RecordError::UnsupportedStorage(pickle.describe(id))),
    };
    Ok(dtype)
}

fn index(value: Option<i64>) -> Option<usize> {
    usize::try_from(value?).ok()
}

fn indices(pickle: &Pickle, id: ObjId) -> Option<Vec<usize>> {
    pickle.as_tuple(id)?.iter().map(|&item| index(pickle.as_int(item))).collect()
}
