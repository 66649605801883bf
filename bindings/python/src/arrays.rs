//! NumPy arrays in and out: inputs are checked (dtype, shape, C order, size) and copied once into the
//! library's packed RGB; result planes become new arrays that own their bytes (no second copy).

use crate::errors::BindError;
use numpy::ndarray::{Array2, Array3};
use numpy::prelude::*;
use numpy::{PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArray};
use pyo3::prelude::*;
use vidm::limits::MAX_FRAME_SIDE;
use vidm::pipeline::image::Rgb8;

/// `obj` as a C-contiguous NumPy array of `ndim` dimensions (`shape` names them for messages).
fn array<'a, 'py>(obj: &'a Bound<'py, PyAny>, what: &str, shape: &str, ndim: usize) -> Result<&'a Bound<'py, PyUntypedArray>, BindError> {
    let a = obj.cast::<PyUntypedArray>().map_err(|_| {
        let type_name = obj.get_type().name().map(|n| n.to_string()).unwrap_or_default();
        BindError::Value(format!("{what}: expected a NumPy array {shape}, got {type_name}"))
    })?;
    if a.ndim() != ndim {
        return Err(BindError::Value(format!("{what}: expected {shape}, got shape {:?}", a.shape())));
    }
    if !a.is_c_contiguous() {
        return Err(BindError::Value(format!("{what}: the array is not C-contiguous; pass numpy.ascontiguousarray({what})")));
    }
    if a.shape().contains(&0) {
        return Err(BindError::Value(format!("{what}: shape {:?} is empty", a.shape())));
    }
    Ok(a)
}

/// Checks the size of an array of `dims` before anything is copied: its value count (checked
/// arithmetic), each frame side (`height`, `width`) within [`MAX_FRAME_SIDE`], and the copy the call
/// makes (`copy_per_value` bytes a value, as RGB) within the available memory.
fn check_size(
    what: &'static str,
    dims: &[usize],
    batched: bool,
    (height, width): (usize, usize),
    copy_per_value: u64,
) -> Result<(), BindError> {
    if height > MAX_FRAME_SIDE || width > MAX_FRAME_SIDE {
        return Err(BindError::Value(format!(
            "{what}: a frame is {width}x{height} pixels (shape {dims:?}); each side must be at most {MAX_FRAME_SIDE}"
        )));
    }
    let copy = dims.iter().try_fold(copy_per_value, |n, &d| n.checked_mul(d as u64));
    let copy = copy.ok_or_else(|| BindError::Value(format!("{what}: shape {dims:?} holds more values than memory can address")))?;
    let frames = if batched { dims[0] } else { 1 };
    vidm::limits::host_memory(what, frames, "the copy as RGB", copy).map_err(|e| BindError::Value(e.to_string()))
}

/// The values of a checked C-contiguous array, borrowed (no copy).
fn values<'py, T: numpy::Element>(a: &Bound<'py, PyUntypedArray>, what: &str) -> Result<PyReadonlyArrayDyn<'py, T>, BindError> {
    let typed = a.cast::<PyArrayDyn<T>>().map_err(|_| BindError::Value(format!("{what}: unexpected dtype {}", dtype_name(a))))?;
    typed.try_readonly().map_err(|_| BindError::Value(format!("{what}: the array is being written elsewhere")))
}

fn dtype_name(a: &Bound<'_, PyUntypedArray>) -> String {
    a.dtype().str().map(|s| s.to_string()).unwrap_or_default()
}

/// RGB frames: uint8 `[T, H, W, 3]` (`batched`) or `[H, W, 3]`, sizes checked, then copied once.
pub fn frames(obj: &Bound<'_, PyAny>, what: &'static str, batched: bool) -> Result<Vec<Rgb8>, BindError> {
    let shape = if batched { "uint8 [T, H, W, 3] (RGB)" } else { "uint8 [H, W, 3] (RGB)" };
    let a = array(obj, what, shape, if batched { 4 } else { 3 })?;
    if !a.dtype().is_equiv_to(&numpy::dtype::<u8>(obj.py())) {
        return Err(BindError::Value(format!("{what}: expected {shape}, got dtype {}", dtype_name(a))));
    }
    let dims = a.shape();
    let (h, w, c) = (dims[dims.len() - 3], dims[dims.len() - 2], dims[dims.len() - 1]);
    if c != 3 {
        return Err(BindError::Value(format!("{what}: expected {shape}, got {c} channels (shape {dims:?})")));
    }
    check_size(what, dims, batched, (h, w), 1)?;
    let values = values::<u8>(a, what)?;
    let data = values.as_slice().map_err(|_| BindError::Value(format!("{what}: the array is not C-contiguous")))?;
    Ok(data.chunks_exact(h * w * 3).map(|f| Rgb8 { width: w, height: h, data: f.to_vec() }).collect())
}

/// Masks: uint8 (> 10 = agent, as a mask PNG's values) or bool (True = agent), `[T, H, W]` or
/// `[H, W]`; as the library's masks (grey in all three channels, True as 255), sizes checked, then
/// copied once.
pub fn masks(obj: &Bound<'_, PyAny>, what: &'static str, batched: bool) -> Result<Vec<Rgb8>, BindError> {
    let shape = if batched { "uint8 or bool [T, H, W]" } else { "uint8 or bool [H, W]" };
    let a = array(obj, what, shape, if batched { 3 } else { 2 })?;
    let py = obj.py();
    let dims = a.shape();
    let (h, w) = (dims[dims.len() - 2], dims[dims.len() - 1]);
    // Each mask straight into its RGB copy.
    fn rgb<T: numpy::Element + Copy>(
        a: &Bound<'_, PyUntypedArray>,
        what: &str,
        (h, w): (usize, usize),
        grey: fn(T) -> u8,
    ) -> Result<Vec<Rgb8>, BindError> {
        let values = values::<T>(a, what)?;
        let data = values.as_slice().map_err(|_| BindError::Value(format!("{what}: the array is not C-contiguous")))?;
        Ok(data.chunks_exact(h * w).map(|m| Rgb8 { width: w, height: h, data: m.iter().flat_map(|&v| [grey(v); 3]).collect() }).collect())
    }
    if a.dtype().is_equiv_to(&numpy::dtype::<u8>(py)) {
        check_size(what, dims, batched, (h, w), 3)?;
        rgb::<u8>(a, what, (h, w), |g| g)
    } else if a.dtype().is_equiv_to(&numpy::dtype::<bool>(py)) {
        check_size(what, dims, batched, (h, w), 3)?;
        rgb::<bool>(a, what, (h, w), |m| if m { 255 } else { 0 })
    } else {
        Err(BindError::Value(format!("{what}: expected {shape}, got dtype {}", dtype_name(a))))
    }
}

/// An `[h, w, 3]` array owning `rgb`'s bytes.
pub fn rgb_array<'py>(py: Python<'py>, rgb: Rgb8) -> Bound<'py, PyAny> {
    Array3::from_shape_vec((rgb.height, rgb.width, 3), rgb.data).expect("an Rgb8 is height x width x 3").into_pyarray(py).into_any()
}

/// An `[h, w]` array owning `plane`.
pub fn plane_array(py: Python<'_>, width: usize, height: usize, plane: Vec<u8>) -> Bound<'_, PyAny> {
    Array2::from_shape_vec((height, width), plane).expect("a plane is height x width").into_pyarray(py).into_any()
}
