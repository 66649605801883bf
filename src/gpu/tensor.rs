//! A tensor is a storage buffer of f32, f16 or u32 elements plus a row-major shape. Host data is
//! always f32 (or u32): f16 tensors are converted on upload and read-back.

use super::{Gpu, GpuError};
use std::borrow::Cow;
use std::sync::{Arc, OnceLock};
use wgpu::util::DeviceExt;

/// A tensor: storage plus shape. Clones and reshapes share the storage.
#[derive(Clone)]
pub struct Tensor {
    pub(crate) storage: Arc<Storage>,
    pub shape: Vec<usize>,
    pub dtype: DType,
}

/// Where a tensor's bytes live: a buffer of its own from creation on, or (an activation) the pool
/// buffer the recorder's plan assigns when the recording finishes, or never (a placeholder, for
/// planning a recording without allocating it).
#[derive(Default)]
pub(crate) struct Storage {
    buffer: OnceLock<Arc<wgpu::Buffer>>,
}

impl Storage {
    fn of(buffer: Arc<wgpu::Buffer>) -> Arc<Storage> {
        Arc::new(Storage { buffer: OnceLock::from(buffer) })
    }

    pub(crate) fn get(&self) -> &Arc<wgpu::Buffer> {
        self.buffer.get().expect("tensor without storage: an activation used before its recorder finished, or a placeholder")
    }

    /// Gives an activation its planned buffer (once).
    pub(crate) fn assign(&self, buffer: Arc<wgpu::Buffer>) {
        assert!(self.buffer.set(buffer).is_ok(), "an activation is planned twice");
    }
}

/// A storage buffer of `bytes` (at least 4).
pub(crate) fn storage_buffer(gpu: &Gpu, bytes: u64, label: &str) -> Result<Arc<wgpu::Buffer>, GpuError> {
    gpu.check_binding(label, bytes)?;
    Ok(Arc::new(gpu.wgpu().create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(4),
        usage: STORAGE,
        mapped_at_creation: false,
    })))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DType {
    F32,
    F16,
    U32,
}

impl DType {
    pub fn size(self) -> usize {
        match self {
            DType::F16 => 2,
            DType::F32 | DType::U32 => 4,
        }
    }

    /// Bytes of `numel` elements, padded to whole 4-byte words (storage bindings are word-sized).
    pub fn padded_bytes(self, numel: usize) -> u64 {
        ((numel * self.size()).div_ceil(4) * 4) as u64
    }

    /// The element type as WGSL spells it.
    pub fn wgsl(self) -> &'static str {
        match self {
            DType::F32 => "f32",
            DType::F16 => "f16",
            DType::U32 => "u32",
        }
    }
}

/// f32 host data as `dtype` storage bytes; f32 is borrowed as it is (no copy on upload or per-step writes).
fn f32_bytes(data: &[f32], dtype: DType) -> Cow<'_, [u8]> {
    match dtype {
        DType::F16 => {
            let mut halves: Vec<half::f16> = data.iter().map(|&v| half::f16::from_f32(v)).collect();
            if halves.len() % 2 == 1 {
                halves.push(half::f16::ZERO);
            }
            Cow::Owned(bytemuck::cast_slice(&halves).to_vec())
        }
        DType::F32 => Cow::Borrowed(bytemuck::cast_slice(data)),
        DType::U32 => panic!("f32 data for a u32 tensor"),
    }
}

const STORAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_DST).union(wgpu::BufferUsages::COPY_SRC);

impl Tensor {
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// Bytes the tensor occupies (and binds), padded to whole words.
    pub fn bytes(&self) -> u64 {
        self.dtype.padded_bytes(self.numel())
    }

    /// Same storage, new shape of the same element count.
    pub fn reshape(&self, shape: &[usize]) -> Tensor {
        assert_eq!(shape.iter().product::<usize>(), self.numel(), "reshape {:?} -> {shape:?}", self.shape);
        Tensor { storage: self.storage.clone(), shape: shape.to_vec(), dtype: self.dtype }
    }

    /// Whether a buffer is assigned (not an activation still being recorded, nor a placeholder).
    pub(crate) fn has_storage(&self) -> bool {
        self.storage.buffer.get().is_some()
    }

    pub(crate) fn buffer(&self) -> &wgpu::Buffer {
        self.storage.get()
    }

    /// A tensor whose storage is assigned later (a recorder's activation).
    pub(crate) fn unplanned(shape: &[usize], dtype: DType) -> Tensor {
        Tensor { storage: Arc::default(), shape: shape.to_vec(), dtype }
    }

    /// A tensor that never gets storage: binds in a recording that is only planned
    /// (`Recorder::finish_plan`), e.g. weights and inputs of a memory plan made without uploading them.
    pub fn placeholder(shape: &[usize], dtype: DType) -> Tensor {
        Tensor::unplanned(shape, dtype)
    }

    pub(crate) fn wrapping(buffer: Arc<wgpu::Buffer>, shape: &[usize], dtype: DType) -> Tensor {
        Tensor { storage: Storage::of(buffer), shape: shape.to_vec(), dtype }
    }

    pub(crate) fn binding(&self) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer: self.buffer(),
            offset: 0,
            size: wgpu::BufferSize::new(self.bytes().max(4)),
        })
    }

    pub fn zeros(gpu: &Gpu, shape: &[usize], label: &str) -> Result<Tensor, GpuError> {
        let buffer = storage_buffer(gpu, DType::F32.padded_bytes(shape.iter().product()), label)?;
        Ok(Tensor::wrapping(buffer, shape, DType::F32))
    }

    pub fn from_f32(gpu: &Gpu, data: &[f32], shape: &[usize], label: &str) -> Result<Tensor, GpuError> {
        Tensor::from_f32_as(gpu, data, shape, DType::F32, label)
    }

    /// f32 host data stored as `dtype` (F32 or F16, rounded to nearest).
    pub fn from_f32_as(gpu: &Gpu, data: &[f32], shape: &[usize], dtype: DType, label: &str) -> Result<Tensor, GpuError> {
        assert_eq!(data.len(), shape.iter().product::<usize>(), "{label}: data does not match shape {shape:?}");
        Tensor::from_bytes(gpu, &f32_bytes(data, dtype), shape, dtype, label)
    }

    pub fn from_u32(gpu: &Gpu, data: &[u32], shape: &[usize], label: &str) -> Result<Tensor, GpuError> {
        Tensor::from_bytes(gpu, bytemuck::cast_slice(data), shape, DType::U32, label)
    }

    /// A tensor holding `bytes` as they are (`dtype` storage, padded to whole words).
    pub fn from_bytes(gpu: &Gpu, bytes: &[u8], shape: &[usize], dtype: DType, label: &str) -> Result<Tensor, GpuError> {
        assert_eq!(bytes.len() as u64, dtype.padded_bytes(shape.iter().product()), "{label}: data does not match shape {shape:?}");
        gpu.check_binding(label, bytes.len() as u64)?;
        let contents: &[u8] = if bytes.is_empty() { &[0; 4] } else { bytes };
        let buffer = gpu.wgpu().create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage: STORAGE });
        Ok(Tensor::wrapping(Arc::new(buffer), shape, dtype))
    }

    /// Overwrites the tensor's contents (queued; takes effect at the next submit).
    pub fn write_f32(&self, gpu: &Gpu, data: &[f32]) {
        assert_eq!(data.len(), self.numel(), "write of {} values into {:?}", data.len(), self.shape);
        gpu.queue().write_buffer(self.buffer(), 0, &f32_bytes(data, self.dtype));
    }

    /// Overwrites the tensor's storage with `bytes` as they are (a host-written struct).
    pub fn write_bytes(&self, gpu: &Gpu, bytes: &[u8]) {
        assert_eq!(bytes.len() as u64, self.bytes(), "write of {} bytes into {:?} {:?}", bytes.len(), self.dtype, self.shape);
        gpu.queue().write_buffer(self.buffer(), 0, bytes);
    }

    /// Encodes a device-side copy of `count` elements, from element `from` of `self` to element `to`
    /// of `dst` (same dtype, word-aligned): chains stages without a trip through the host.
    pub fn copy_to(&self, encoder: &mut wgpu::CommandEncoder, from: usize, dst: &Tensor, to: usize, count: usize) {
        assert_eq!(self.dtype, dst.dtype, "copy between dtypes");
        assert!(from + count <= self.numel() && to + count <= dst.numel(), "copy of {count} from {from} into {to} out of range");
        let size = self.dtype.size() as u64;
        let (from, to, bytes) = (from as u64 * size, to as u64 * size, count as u64 * size);
        assert!(from % 4 == 0 && to % 4 == 0 && bytes % 4 == 0, "copies move whole words");
        encoder.copy_buffer_to_buffer(self.buffer(), from, dst.buffer(), to, bytes);
    }

    /// The values as f32 (f16 widened exactly).
    pub fn read_f32(&self, gpu: &Gpu) -> Result<Vec<f32>, GpuError> {
        let bytes = self.read_bytes(gpu)?;
        Ok(match self.dtype {
            DType::F16 => bytes.chunks_exact(2).take(self.numel()).map(|h| half::f16::from_le_bytes([h[0], h[1]]).to_f32()).collect(),
            DType::F32 => bytemuck::cast_slice(&bytes).to_vec(),
            DType::U32 => panic!("read_f32 of a u32 tensor"),
        })
    }

    pub fn read_u32(&self, gpu: &Gpu) -> Result<Vec<u32>, GpuError> {
        Ok(bytemuck::cast_slice(&self.read_bytes(gpu)?).to_vec())
    }

    fn read_bytes(&self, gpu: &Gpu) -> Result<Vec<u8>, GpuError> {
        let size = self.bytes();
        let staging = gpu.wgpu().create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: size.max(4),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = gpu.wgpu().create_command_encoder(&Default::default());
        encoder.copy_buffer_to_buffer(self.buffer(), 0, &staging, 0, size);
        gpu.queue().submit([encoder.finish()]);
        let slice = staging.slice(..size);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        gpu.wait()?;
        rx.recv().map_err(|_| GpuError::MapLost)??;
        let view = slice.get_mapped_range()?;
        Ok(view.to_vec())
    }
}
