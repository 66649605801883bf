//! A tensor is a storage buffer of 4-byte words (f32 or u32) plus a row-major shape.

use super::{Gpu, GpuError};
use std::sync::Arc;
use wgpu::util::DeviceExt;

#[derive(Clone)]
pub struct Tensor {
    pub(crate) buffer: Arc<wgpu::Buffer>,
    pub shape: Vec<usize>,
    pub dtype: DType,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DType {
    F32,
    U32,
}

const STORAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_DST)
    .union(wgpu::BufferUsages::COPY_SRC);

impl Tensor {
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn bytes(&self) -> u64 {
        (self.numel() * 4) as u64
    }

    /// Same storage, new shape of the same element count.
    pub fn reshape(&self, shape: &[usize]) -> Tensor {
        assert_eq!(shape.iter().product::<usize>(), self.numel(), "reshape {:?} -> {shape:?}", self.shape);
        Tensor { buffer: self.buffer.clone(), shape: shape.to_vec(), dtype: self.dtype }
    }

    pub(crate) fn binding(&self) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer: &self.buffer,
            offset: 0,
            size: wgpu::BufferSize::new(self.bytes().max(4)),
        })
    }

    /// A zeroed tensor with room for at least `words` 4-byte elements.
    pub(crate) fn with_capacity(gpu: &Gpu, shape: &[usize], dtype: DType, words: usize, label: &str) -> Result<Tensor, GpuError> {
        gpu.check_binding(label, (words * 4) as u64)?;
        let buffer = gpu.wgpu().create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: (words.max(1) * 4) as u64,
            usage: STORAGE,
            mapped_at_creation: false,
        });
        Ok(Tensor { buffer: Arc::new(buffer), shape: shape.to_vec(), dtype })
    }

    pub fn zeros(gpu: &Gpu, shape: &[usize], label: &str) -> Result<Tensor, GpuError> {
        Tensor::with_capacity(gpu, shape, DType::F32, shape.iter().product(), label)
    }

    pub fn from_f32(gpu: &Gpu, data: &[f32], shape: &[usize], label: &str) -> Result<Tensor, GpuError> {
        Tensor::from_words(gpu, bytemuck::cast_slice(data), shape, DType::F32, label)
    }

    pub fn from_u32(gpu: &Gpu, data: &[u32], shape: &[usize], label: &str) -> Result<Tensor, GpuError> {
        Tensor::from_words(gpu, bytemuck::cast_slice(data), shape, DType::U32, label)
    }

    fn from_words(gpu: &Gpu, bytes: &[u8], shape: &[usize], dtype: DType, label: &str) -> Result<Tensor, GpuError> {
        assert_eq!(bytes.len(), shape.iter().product::<usize>() * 4, "{label}: data does not match shape {shape:?}");
        gpu.check_binding(label, bytes.len() as u64)?;
        let contents: &[u8] = if bytes.is_empty() { &[0; 4] } else { bytes };
        let buffer = gpu.wgpu().create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents,
            usage: STORAGE,
        });
        Ok(Tensor { buffer: Arc::new(buffer), shape: shape.to_vec(), dtype })
    }

    /// Overwrites the tensor's contents (queued; takes effect at the next submit).
    pub fn write_f32(&self, gpu: &Gpu, data: &[f32]) {
        assert_eq!(data.len(), self.numel(), "write of {} values into {:?}", data.len(), self.shape);
        gpu.queue().write_buffer(&self.buffer, 0, bytemuck::cast_slice(data));
    }

    pub fn read_f32(&self, gpu: &Gpu) -> Result<Vec<f32>, GpuError> {
        Ok(bytemuck::cast_slice(&self.read_bytes(gpu)?).to_vec())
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
        encoder.copy_buffer_to_buffer(&self.buffer, 0, &staging, 0, size);
        gpu.queue().submit([encoder.finish()]);
        let slice = staging.slice(..size);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        gpu.wait()?;
        rx.recv()
            .map_err(|e| GpuError::Readback(e.to_string()))?
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        let view = slice.get_mapped_range().map_err(|e| GpuError::Readback(e.to_string()))?;
        Ok(view.to_vec())
    }
}
