//! NumPy arrays in and out: inputs are checked (dtype, shape, C order, size) and copied once into the
//! library's packed RGB; result planes become new arrays that own their bytes (no second copy).

use crate::errors::BindError;
use numpy::ndarray::{Array2, Array3};
use numpy::prelude::*;
use numpy::{PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArray};
use pyo3::prelude::*;
use vidm::pipeline::factor::inputs::FrameInputs;
use vidm::pipeline::factor::FactorError;
use vidm::pipeline::image::Rgb8;
use vidm::pipeline::pixels::{PixelEncoding, PixelLayout, PixelView};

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
    Ok(a)
}

/// The values of a checked C-contiguous array, borrowed (no copy).
fn values<'py, T: numpy::Element>(a: &Bound<'py, PyUntypedArray>, what: &str) -> Result<PyReadonlyArrayDyn<'py, T>, BindError> {
    let typed = a.cast::<PyArrayDyn<T>>().map_err(|_| BindError::Value(format!("{what}: unexpected dtype {}", dtype_name(a))))?;
    typed.try_readonly().map_err(|_| BindError::Value(format!("{what}: the array is being written elsewhere")))
}

fn dtype_name(a: &Bound<'_, PyUntypedArray>) -> String {
    a.dtype().str().map(|s| s.to_string()).unwrap_or_default()
}

/// The encodings frames may come in: `[..., 3]` RGB (the default) or BGR (OpenCV's), `[..., 4]` RGBA.
fn frame_encoding(name: &str) -> Result<PixelEncoding, BindError> {
    match PixelEncoding::from_name(name) {
        Some(e @ (PixelEncoding::Rgb8 | PixelEncoding::Bgr8 | PixelEncoding::Rgba8)) => Ok(e),
        _ => Err(BindError::Value(format!("encoding={name:?}: expected \"rgb8\", \"bgr8\" or \"rgba8\""))),
    }
}

/// Frames and their masks (None: the segmenter makes them; the library refuses None without one)
/// as a call hands them over, checked and copied into the library once: frames uint8
/// `[T, H, W, C]` (`batched`) or `[H, W, C]` with C the `encoding`'s bytes a pixel; masks uint8
/// (> 10 = agent, as a mask PNG's values) or bool (True = agent), `[T, H, W]` or `[H, W]`.
pub fn inputs(
    frames: &Bound<'_, PyAny>,
    masks: Option<&Bound<'_, PyAny>>,
    batched: bool,
    encoding: &str,
) -> Result<FrameInputs, BindError> {
    let encoding = frame_encoding(encoding)?;
    let (what_frames, what_masks) = if batched { ("frames", "masks") } else { ("frame", "mask") };
    let frames = frame_array(frames, what_frames, batched, encoding)?;
    let masks = masks.map(|m| mask_array(m, what_masks, batched)).transpose()?;
    // The library's checks of the copy, before a byte is mapped or a view made.
    let layouts = std::iter::once(&frames).chain(&masks).flat_map(|images| std::iter::repeat_n(images.layout, images.count));
    FrameInputs::check_copy(frames.count, layouts)?;
    let frame_bytes = frames.bytes(what_frames)?;
    let frame_views = frames.views(frame_bytes.as_slice()?, "frame")?;
    let mask_bytes = masks.as_ref().map(|m| m.bytes(what_masks)).transpose()?;
    let mask_views = masks.as_ref().zip(mask_bytes.as_ref()).map(|(m, bytes)| m.views(bytes.as_slice()?, "mask")).transpose()?;
    Ok(FrameInputs::copy(&frame_views, mask_views.as_deref())?)
}

fn not_contiguous(what: &str) -> BindError {
    BindError::Value(format!("{what}: the array is not C-contiguous"))
}

/// A checked array of images of one layout, `count` of them back to back.
struct Images<'py> {
    array: Bound<'py, PyUntypedArray>,
    layout: PixelLayout,
    count: usize,
    bool_mask: bool,
}

impl<'py> Images<'py> {
    /// The images of a checked array: their layout checked by the library (sides, stride).
    fn new(array: &Bound<'py, PyUntypedArray>, layout: PixelLayout, batched: bool, bool_mask: bool) -> Result<Images<'py>, BindError> {
        layout.extent(if layout.encoding == PixelEncoding::Mono8 { "mask" } else { "frame" }, 0).map_err(FactorError::from)?;
        let count = if batched { array.shape()[0] } else { 1 };
        Ok(Images { array: array.clone(), layout, count, bool_mask })
    }
}

impl Images<'_> {
    /// Each image's view into `bytes`, named `what` and its index.
    fn views<'a>(&self, bytes: &'a [u8], what: &'static str) -> Result<Vec<PixelView<'a>>, BindError> {
        let size = self.layout.height * self.layout.stride;
        let views = bytes.chunks_exact(size).take(self.count).enumerate().map(|(i, b)| PixelView::new(b, self.layout, what, i));
        Ok(views.collect::<Result<_, _>>().map_err(FactorError::from)?)
    }

    /// The array's bytes in its layout: uint8 borrowed as they are, a bool mask's as 0 / 255.
    fn bytes(&self, what: &'static str) -> Result<Bytes<'_>, BindError> {
        if self.bool_mask {
            let values = values::<bool>(&self.array, what)?;
            let data = values.as_slice().map_err(|_| not_contiguous(what))?;
            return Ok(Bytes::Mapped(data.iter().map(|&m| if m { 255 } else { 0 }).collect()));
        }
        Ok(Bytes::Borrowed(values::<u8>(&self.array, what)?, what))
    }
}

/// An array's bytes: borrowed from NumPy (read-only while held), or mapped from bools.
enum Bytes<'py> {
    Borrowed(PyReadonlyArrayDyn<'py, u8>, &'static str),
    Mapped(Vec<u8>),
}

impl Bytes<'_> {
    fn as_slice(&self) -> Result<&[u8], BindError> {
        match self {
            Bytes::Borrowed(values, what) => values.as_slice().map_err(|_| not_contiguous(what)),
            Bytes::Mapped(bytes) => Ok(bytes),
        }
    }
}

/// Frames: uint8 `[T, H, W, C]` or `[H, W, C]`, C the encoding's channels, the layout checked.
fn frame_array<'py>(obj: &Bound<'py, PyAny>, what: &'static str, batched: bool, encoding: PixelEncoding) -> Result<Images<'py>, BindError> {
    let channels = encoding.bytes_per_pixel();
    let label = if encoding == PixelEncoding::Rgb8 { "RGB" } else { encoding.name() };
    let shape = format!("uint8 [{}H, W, {channels}] ({label})", if batched { "T, " } else { "" });
    let a = array(obj, what, &shape, if batched { 4 } else { 3 })?;
    if !a.dtype().is_equiv_to(&numpy::dtype::<u8>(obj.py())) {
        return Err(BindError::Value(format!("{what}: expected {shape}, got dtype {}", dtype_name(a))));
    }
    let dims = a.shape();
    let (h, w, c) = (dims[dims.len() - 3], dims[dims.len() - 2], dims[dims.len() - 1]);
    if c != channels {
        return Err(BindError::Value(format!("{what}: expected {shape}, got {c} channels (shape {dims:?})")));
    }
    Images::new(a, PixelLayout::packed(w, h, encoding), batched, false)
}

/// Masks: uint8 or bool `[T, H, W]` or `[H, W]`, the layout checked.
fn mask_array<'py>(obj: &Bound<'py, PyAny>, what: &'static str, batched: bool) -> Result<Images<'py>, BindError> {
    let shape = if batched { "uint8 or bool [T, H, W]" } else { "uint8 or bool [H, W]" };
    let a = array(obj, what, shape, if batched { 3 } else { 2 })?;
    let py = obj.py();
    let bool_mask = a.dtype().is_equiv_to(&numpy::dtype::<bool>(py));
    if !bool_mask && !a.dtype().is_equiv_to(&numpy::dtype::<u8>(py)) {
        return Err(BindError::Value(format!("{what}: expected {shape}, got dtype {}", dtype_name(a))));
    }
    let dims = a.shape();
    let (h, w) = (dims[dims.len() - 2], dims[dims.len() - 1]);
    Images::new(a, PixelLayout::packed(w, h, PixelEncoding::Mono8), batched, bool_mask)
}

/// An `[h, w, 3]` array owning `rgb`'s bytes.
pub fn rgb_array<'py>(py: Python<'py>, rgb: Rgb8) -> Bound<'py, PyAny> {
    Array3::from_shape_vec((rgb.height, rgb.width, 3), rgb.data).expect("an Rgb8 is height x width x 3").into_pyarray(py).into_any()
}

/// An `[h, w]` array owning `plane`.
pub fn plane_array(py: Python<'_>, width: usize, height: usize, plane: Vec<u8>) -> Bound<'_, PyAny> {
    Array2::from_shape_vec((height, width), plane).expect("a plane is height x width").into_pyarray(py).into_any()
}
