//! A program is a list of dispatches recorded once and replayed into one compute pass per run.
//!
//! WebGPU command buffers cannot be resubmitted, so "replay" re-encodes the prebuilt list: pipelines,
//! bind groups and parameter buffers all exist already, and encoding costs a few µs per dispatch.
//! The recorder also owns the activation plan: buffers come from a pool while recording, are returned
//! when the model code releases them, and are never allocated again during replay.

use super::{DType, Gpu, GpuError, Kernel, KernelParams, Tensor};
use std::sync::Arc;
use wgpu::util::DeviceExt;

pub struct Dispatch {
    pub label: String,
    pipeline: Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
    groups: [u32; 3],
}

/// Workgroup counts for `threads` invocations in groups of `wg`, folded into y when x would exceed
/// the 65535 limit. Shaders rebuild the flat index with `flat_id` (shaders/common.wgsl).
pub fn grid_1d(threads: usize, wg: u32) -> [u32; 3] {
    let groups = threads.div_ceil(wg as usize).max(1);
    let x = groups.min(65535);
    [x as u32, groups.div_ceil(x) as u32, 1]
}

impl Dispatch {
    /// Binds `params` (as a uniform at binding 0, padded to 16 bytes) and the tensors at their
    /// binding indices.
    pub fn new<P: KernelParams>(
        gpu: &Gpu,
        kernel: &Kernel,
        label: impl Into<String>,
        params: &P,
        tensors: &[(u32, &Tensor)],
        groups: [u32; 3],
    ) -> Result<Dispatch, GpuError> {
        let label = label.into();
        assert_eq!(P::FAMILY, kernel.family, "{label}: parameters of another kernel family");
        let max = gpu.device.limits.max_compute_workgroups_per_dimension;
        if let Some(&g) = groups.iter().find(|&&g| g > max) {
            return Err(GpuError::Limit { what: format!("{label}: workgroups per dimension"), needed: g as u64, allowed: max as u64 });
        }
        for (_, t) in tensors {
            gpu.check_binding(&label, t.bytes())?;
        }
        let pipeline = gpu.pipeline(kernel)?;
        let mut bytes = bytemuck::bytes_of(params).to_vec();
        bytes.resize(bytes.len().div_ceil(16).max(1) * 16, 0);
        let uniform = gpu.wgpu().create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(&label),
            contents: &bytes,
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() }];
        entries.extend(tensors.iter().map(|(i, t)| wgpu::BindGroupEntry { binding: *i, resource: t.binding() }));
        let bind_group = gpu.wgpu().create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(&label),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        Ok(Dispatch { label, pipeline, bind_group, groups })
    }
}

#[derive(Default)]
pub struct Program {
    pub dispatches: Vec<Dispatch>,
}

impl Program {
    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        let mut current: Option<&Arc<wgpu::ComputePipeline>> = None;
        for d in &self.dispatches {
            if current.is_none_or(|p| !Arc::ptr_eq(p, &d.pipeline)) {
                pass.set_pipeline(&d.pipeline);
                current = Some(&d.pipeline);
            }
            pass.set_bind_group(0, &d.bind_group, &[]);
            let [x, y, z] = d.groups;
            pass.dispatch_workgroups(x, y, z);
        }
    }

    /// Encodes the programs into one compute pass and submits it once.
    pub fn submit(gpu: &Gpu, programs: &[&Program]) {
        let mut encoder = gpu.wgpu().create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("vidm") });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("vidm"), timestamp_writes: None });
            for p in programs {
                p.encode(&mut pass);
            }
        }
        gpu.queue().submit([encoder.finish()]);
    }

    pub fn run(&self, gpu: &Gpu) -> Result<(), GpuError> {
        Program::submit(gpu, &[self]);
        gpu.wait()
    }

    pub fn len(&self) -> usize {
        self.dispatches.len()
    }

    /// GPU time of each dispatch in ms, from timestamps around one pass per dispatch; None when the
    /// adapter has no timestamp queries.
    pub fn profile(&self, gpu: &Gpu) -> Result<Option<Vec<(String, f64)>>, GpuError> {
        if !gpu.device.features.contains(wgpu::Features::TIMESTAMP_QUERY) || self.dispatches.is_empty() {
            return Ok(None);
        }
        let n = self.dispatches.len() as u32;
        let queries =
            gpu.wgpu().create_query_set(&wgpu::QuerySetDescriptor { label: Some("profile"), ty: wgpu::QueryType::Timestamp, count: 2 * n });
        let resolved = gpu.wgpu().create_buffer(&wgpu::BufferDescriptor {
            label: Some("profile"),
            size: 16 * n as u64,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let mut encoder = gpu.wgpu().create_command_encoder(&Default::default());
        for (i, d) in self.dispatches.iter().enumerate() {
            let writes = wgpu::ComputePassTimestampWrites {
                query_set: &queries,
                beginning_of_pass_write_index: Some(2 * i as u32),
                end_of_pass_write_index: Some(2 * i as u32 + 1),
            };
            let mut pass =
                encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(&d.label), timestamp_writes: Some(writes) });
            pass.set_pipeline(&d.pipeline);
            pass.set_bind_group(0, &d.bind_group, &[]);
            let [x, y, z] = d.groups;
            pass.dispatch_workgroups(x, y, z);
        }
        encoder.resolve_query_set(&queries, 0..2 * n, &resolved, 0);
        let ticks = Tensor { buffer: std::sync::Arc::new(resolved), shape: vec![4 * n as usize], dtype: super::DType::U32 };
        gpu.queue().submit([encoder.finish()]);
        let words = ticks.read_u32(gpu)?;
        let period = gpu.queue().get_timestamp_period() as f64;
        let stamp = |i: usize| (words[2 * i] as u64 | (words[2 * i + 1] as u64) << 32) as f64;
        Ok(Some(
            self.dispatches.iter().enumerate().map(|(i, d)| (d.label.clone(), (stamp(2 * i + 1) - stamp(2 * i)) * period / 1e6)).collect(),
        ))
    }

    pub fn is_empty(&self) -> bool {
        self.dispatches.is_empty()
    }
}

/// Records dispatches and plans the activation buffers they use.
pub struct Recorder<'g> {
    pub gpu: &'g Gpu,
    program: Program,
    free: Vec<Arc<wgpu::Buffer>>,
    owned: Vec<Arc<wgpu::Buffer>>,
    pinned: Vec<Arc<wgpu::Buffer>>,
    taps: Vec<(String, Tensor)>,
    /// Keep every op's output (the bisect mode): nothing is reused, every output is a tap.
    tap_every_op: bool,
    /// Element type of the activations `alloc` hands out.
    activations: DType,
    allocated_bytes: u64,
}

impl<'g> Recorder<'g> {
    pub fn new(gpu: &'g Gpu) -> Recorder<'g> {
        Recorder {
            gpu,
            program: Program::default(),
            free: Vec::new(),
            owned: Vec::new(),
            pinned: Vec::new(),
            taps: Vec::new(),
            tap_every_op: false,
            activations: DType::F32,
            allocated_bytes: 0,
        }
    }

    /// Activations stored as `dtype` (F32 or F16); kernels still compute in f32.
    pub fn with_activations(mut self, dtype: DType) -> Self {
        assert!(dtype != DType::U32, "activations are floating point");
        self.activations = dtype;
        self
    }

    pub fn tapping_every_op(mut self) -> Self {
        self.tap_every_op = true;
        self
    }

    /// Whether this is the bisect mode: ops that fuse away an intermediate record it instead.
    pub fn taps_every_op(&self) -> bool {
        self.tap_every_op
    }

    /// An activation buffer of `shape` (in the recorder's activation type): a released one when
    /// one is big enough.
    pub fn alloc(&mut self, shape: &[usize], label: &str) -> Result<Tensor, GpuError> {
        self.alloc_typed(shape, self.activations, label)
    }

    /// An f32 buffer whatever the activation type (reduction statistics).
    pub fn alloc_f32(&mut self, shape: &[usize], label: &str) -> Result<Tensor, GpuError> {
        self.alloc_typed(shape, DType::F32, label)
    }

    pub fn alloc_u32(&mut self, shape: &[usize], label: &str) -> Result<Tensor, GpuError> {
        self.alloc_typed(shape, DType::U32, label)
    }

    fn alloc_typed(&mut self, shape: &[usize], dtype: DType, label: &str) -> Result<Tensor, GpuError> {
        let bytes = dtype.padded_bytes(shape.iter().product()).max(4);
        let best = self
            .free
            .iter()
            .enumerate()
            .filter(|(_, b)| b.size() >= bytes && b.size() <= 2 * bytes)
            .min_by_key(|(_, b)| b.size())
            .map(|(i, _)| i);
        let t = match best {
            Some(i) => Tensor { buffer: self.free.swap_remove(i), shape: shape.to_vec(), dtype },
            None => {
                self.allocated_bytes += bytes;
                let t = Tensor::with_capacity(self.gpu, shape, dtype, bytes, label)?;
                self.owned.push(t.buffer.clone());
                t
            }
        };
        if self.tap_every_op {
            self.tap(label, &t);
        }
        Ok(t)
    }

    /// Gives an activation buffer back for later ops; the caller must not use `t` (or views of it)
    /// after this point. Buffers the recorder did not allocate, and tapped ones, are kept.
    pub fn release(&mut self, t: Tensor) {
        let has = |list: &[Arc<wgpu::Buffer>]| list.iter().any(|b| Arc::ptr_eq(b, &t.buffer));
        if has(&self.owned) && !has(&self.pinned) && !has(&self.free) {
            self.free.push(t.buffer);
        }
    }

    /// Keeps `t` readable after the run under `name` (never reused).
    pub fn tap(&mut self, name: &str, t: &Tensor) {
        if !self.pinned.iter().any(|b| Arc::ptr_eq(b, &t.buffer)) {
            self.pinned.push(t.buffer.clone());
        }
        self.taps.push((name.to_string(), t.clone()));
    }

    pub fn push(&mut self, d: Dispatch) {
        self.program.dispatches.push(d);
    }

    pub fn allocated_bytes(&self) -> u64 {
        self.allocated_bytes
    }

    pub fn finish(self) -> (Program, Vec<(String, Tensor)>) {
        (self.program, self.taps)
    }
}
