//! A program is a list of dispatches recorded once and replayed into one compute pass per run.
//!
//! WebGPU command buffers cannot be resubmitted, so "replay" re-encodes the prebuilt list: pipelines,
//! bind groups and parameter buffers all exist already, and encoding costs a few µs per dispatch.
//! The recorder also owns the activation plan. While recording, an activation is only a size and a
//! list of the dispatches that bind it; `finish` derives each one's live interval (first to last
//! dispatch that binds it; to the end for taps and for tensors the caller still holds, which may be
//! read after a run), packs them into pool buffers (`MemoryPlan`), then creates the buffers, pipelines
//! and bind groups. Nothing is allocated during replay, and no model code says when a buffer dies.

use super::plan::{Lifetime, MemoryPlan};
use super::tensor::{storage_buffer, Storage};
use super::{DType, Gpu, GpuError, Kernel, KernelParams, Tensor};
use std::collections::HashMap;
use std::sync::Arc;
use wgpu::util::DeviceExt;

/// Workgroup counts for `threads` invocations in groups of `wg`, folded into y when x would exceed
/// the 65535 limit. Shaders rebuild the flat index with `flat_id` (shaders/common.wgsl).
pub fn grid_1d(threads: usize, wg: u32) -> [u32; 3] {
    let groups = threads.div_ceil(wg as usize).max(1);
    let x = groups.min(65535);
    [x as u32, groups.div_ceil(x) as u32, 1]
}

/// What a dispatch does, as the op recording it counts it: FLOPs count multiply-adds as 2 and
/// nothing else (bias, normalization, softmax and other elementwise work are excluded, as in
/// VIDM-SPEC §8); bytes are every input, weight and output read or written once, at its storage
/// width. `pixels`: output pixels per image (H·W of one frame; the token count for ops on token rows).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Cost {
    pub flops: f64,
    pub bytes_read: f64,
    pub bytes_written: f64,
    pub pixels: usize,
}

impl Cost {
    /// `flops` over `pixels`, reading `reads` and writing `writes` whole.
    pub fn of(flops: f64, pixels: usize, reads: &[&Tensor], writes: &[&Tensor]) -> Cost {
        let bytes = |ts: &[&Tensor]| ts.iter().map(|t| t.bytes() as f64).sum();
        Cost { flops, bytes_read: bytes(reads), bytes_written: bytes(writes), pixels }
    }

    pub fn bytes(&self) -> f64 {
        self.bytes_read + self.bytes_written
    }
}

/// A recorded dispatch, before any device object exists for it.
pub struct Op {
    pub label: String,
    pub kernel: Kernel,
    pub groups: [u32; 3],
    pub cost: Cost,
    uniform: Vec<u8>,
    bindings: Vec<(u32, Bound)>,
}

enum Bound {
    /// A tensor with storage of its own (weights, inputs, another program's outputs).
    Fixed(Tensor),
    /// Activation `id` of this recording, bound whole (`bytes`).
    Activation { id: usize, bytes: u64 },
}

/// The device objects of one op.
struct Dispatch {
    pipeline: Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
}

/// What a recording is without a device: its ops and memory plan (`Recorder::finish_plan`).
pub struct Recording {
    pub ops: Vec<Op>,
    pub plan: MemoryPlan,
}

pub struct Program {
    pub recording: Recording,
    dispatches: Vec<Dispatch>,
}

impl Program {
    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        let mut current: Option<&Arc<wgpu::ComputePipeline>> = None;
        for (op, d) in self.recording.ops.iter().zip(&self.dispatches) {
            if current.is_none_or(|p| !Arc::ptr_eq(p, &d.pipeline)) {
                pass.set_pipeline(&d.pipeline);
                current = Some(&d.pipeline);
            }
            pass.set_bind_group(0, &d.bind_group, &[]);
            let [x, y, z] = op.groups;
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

    pub fn is_empty(&self) -> bool {
        self.dispatches.is_empty()
    }

    pub fn plan(&self) -> &MemoryPlan {
        &self.recording.plan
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
        for (i, (op, d)) in self.recording.ops.iter().zip(&self.dispatches).enumerate() {
            let writes = wgpu::ComputePassTimestampWrites {
                query_set: &queries,
                beginning_of_pass_write_index: Some(2 * i as u32),
                end_of_pass_write_index: Some(2 * i as u32 + 1),
            };
            let mut pass =
                encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(&op.label), timestamp_writes: Some(writes) });
            pass.set_pipeline(&d.pipeline);
            pass.set_bind_group(0, &d.bind_group, &[]);
            let [x, y, z] = op.groups;
            pass.dispatch_workgroups(x, y, z);
        }
        encoder.resolve_query_set(&queries, 0..2 * n, &resolved, 0);
        let ticks = Tensor::wrapping(Arc::new(resolved), &[4 * n as usize], DType::U32);
        gpu.queue().submit([encoder.finish()]);
        let words = ticks.read_u32(gpu)?;
        let period = gpu.queue().get_timestamp_period() as f64;
        let stamp = |i: usize| (words[2 * i] as u64 | (words[2 * i + 1] as u64) << 32) as f64;
        Ok(Some(
            self.recording
                .ops
                .iter()
                .enumerate()
                .map(|(i, op)| (op.label.clone(), (stamp(2 * i + 1) - stamp(2 * i)) * period / 1e6))
                .collect(),
        ))
    }
}

/// An activation while recording: its storage (assigned by the plan), size and binding history.
struct Activation {
    storage: Arc<Storage>,
    label: String,
    bytes: u64,
    first: Option<usize>,
    last: usize,
    tapped: bool,
}

/// A finished recording before anything exists on the device: the ops and their plan, every
/// activation, the ids of those the plan places, and the taps.
struct Planned {
    recording: Recording,
    activations: Vec<Activation>,
    planned: Vec<usize>,
    taps: Vec<(String, Tensor)>,
}

/// Records dispatches and plans the activation buffers they use.
pub struct Recorder<'g> {
    pub gpu: &'g Gpu,
    ops: Vec<Op>,
    activations: Vec<Activation>,
    /// Activation id by storage address (the recorder holds every activation's storage alive).
    ids: HashMap<*const Storage, usize>,
    taps: Vec<(String, Tensor)>,
    /// Keep every op's output (the bisect mode): nothing is reused, every output is a tap.
    tap_every_op: bool,
    /// Element type of the activations `alloc` hands out.
    activations_dtype: DType,
}

impl<'g> Recorder<'g> {
    pub fn new(gpu: &'g Gpu) -> Recorder<'g> {
        Recorder {
            gpu,
            ops: Vec::new(),
            activations: Vec::new(),
            ids: HashMap::new(),
            taps: Vec::new(),
            tap_every_op: false,
            activations_dtype: DType::F32,
        }
    }

    /// Activations stored as `dtype` (F32 or F16); kernels still compute in f32.
    pub fn with_activations(mut self, dtype: DType) -> Self {
        assert!(dtype != DType::U32, "activations are floating point");
        self.activations_dtype = dtype;
        self
    }

    pub fn tapping_every_op(mut self) -> Self {
        self.tap_every_op = true;
        self
    }

    /// An empty recorder on the same device with the same activation type (the tuner's timing runs).
    pub fn scratch(&self) -> Recorder<'g> {
        Recorder::new(self.gpu).with_activations(self.activations_dtype)
    }

    /// `t` where it has storage (weights, inputs), else a zero-filled activation of its shape and
    /// type: what a scratch recording binds in place of another recording's activation.
    pub fn scratch_input(&mut self, t: &Tensor) -> Result<Tensor, GpuError> {
        if t.has_storage() {
            return Ok(t.clone());
        }
        self.alloc_typed(&t.shape, t.dtype, "scratch")
    }

    /// Whether this is the bisect mode: ops that fuse away an intermediate record it instead.
    pub fn taps_every_op(&self) -> bool {
        self.tap_every_op
    }

    /// An activation of `shape` in the recorder's activation type; its buffer is assigned when the
    /// recording finishes.
    pub fn alloc(&mut self, shape: &[usize], label: &str) -> Result<Tensor, GpuError> {
        self.alloc_typed(shape, self.activations_dtype, label)
    }

    /// An f32 activation whatever the activation type (reduction statistics).
    pub fn alloc_f32(&mut self, shape: &[usize], label: &str) -> Result<Tensor, GpuError> {
        self.alloc_typed(shape, DType::F32, label)
    }

    pub fn alloc_u32(&mut self, shape: &[usize], label: &str) -> Result<Tensor, GpuError> {
        self.alloc_typed(shape, DType::U32, label)
    }

    fn alloc_typed(&mut self, shape: &[usize], dtype: DType, label: &str) -> Result<Tensor, GpuError> {
        let t = Tensor::unplanned(shape, dtype);
        let bytes = t.bytes().max(4);
        self.gpu.check_binding(label, bytes)?;
        self.ids.insert(Arc::as_ptr(&t.storage), self.activations.len());
        self.activations.push(Activation { storage: t.storage.clone(), label: label.into(), bytes, first: None, last: 0, tapped: false });
        if self.tap_every_op {
            self.tap(label, &t);
        }
        Ok(t)
    }

    /// Keeps `t` readable after the run under `name` (live to the end of the program).
    pub fn tap(&mut self, name: &str, t: &Tensor) {
        if let Some(&id) = self.ids.get(&Arc::as_ptr(&t.storage)) {
            self.activations[id].tapped = true;
        }
        self.taps.push((name.to_string(), t.clone()));
    }

    /// Records a dispatch of `kernel`: `params` as the uniform at binding 0 (padded to 16 bytes),
    /// the tensors at their binding indices, `groups` workgroups; `cost` is what it computes.
    #[allow(clippy::too_many_arguments)]
    pub fn dispatch<P: KernelParams>(
        &mut self,
        kernel: &Kernel,
        label: impl Into<String>,
        params: &P,
        tensors: &[(u32, &Tensor)],
        groups: [u32; 3],
        cost: Cost,
    ) -> Result<(), GpuError> {
        let label = label.into();
        assert_eq!(P::FAMILY, kernel.family, "{label}: parameters of another kernel family");
        let max = self.gpu.device.limits.max_compute_workgroups_per_dimension;
        if let Some(&g) = groups.iter().find(|&&g| g > max) {
            return Err(GpuError::Limit { what: format!("{label}: workgroups per dimension"), needed: g as u64, allowed: max as u64 });
        }
        let index = self.ops.len();
        let mut bindings = Vec::with_capacity(tensors.len());
        for &(binding, t) in tensors {
            self.gpu.check_binding(&label, t.bytes())?;
            let bound = match self.ids.get(&Arc::as_ptr(&t.storage)) {
                Some(&id) => {
                    let a = &mut self.activations[id];
                    a.first.get_or_insert(index);
                    a.last = index;
                    Bound::Activation { id, bytes: t.bytes().max(4) }
                }
                None => Bound::Fixed(t.clone()),
            };
            bindings.push((binding, bound));
        }
        let mut uniform = bytemuck::bytes_of(params).to_vec();
        uniform.resize(uniform.len().div_ceil(16).max(1) * 16, 0);
        self.ops.push(Op { label, kernel: kernel.clone(), groups, cost, uniform, bindings });
        Ok(())
    }

    /// The ops and the derived memory plan; creates nothing on the device (placeholder tensors may
    /// be bound: see `Tensor::placeholder`).
    pub fn finish_plan(self) -> Result<Recording, GpuError> {
        Ok(self.split()?.recording)
    }

    /// The live interval of every activation that needs storage, in recording order (with its
    /// activation id): taps live to the end; tensors still held outside the recorder (its only
    /// reference is `storage`) may be written before or read after a run, so they live throughout.
    fn split(self) -> Result<Planned, GpuError> {
        let n = self.ops.len();
        let mut lifetimes = Vec::new();
        let mut planned = Vec::new();
        let end = n.saturating_sub(1);
        for (id, a) in self.activations.iter().enumerate() {
            let held = Arc::strong_count(&a.storage) > 1 + self.taps_of(a);
            let (first, last) = match a.first {
                _ if held => (0, end),
                first if a.tapped => (first.unwrap_or(0), end),
                Some(first) => (first, a.last),
                None => continue,
            };
            lifetimes.push(Lifetime { label: a.label.clone(), bytes: a.bytes, first, last });
            planned.push(id);
        }
        let plan = MemoryPlan::new(lifetimes, n);
        plan.check()?;
        Ok(Planned { recording: Recording { ops: self.ops, plan }, activations: self.activations, planned, taps: self.taps })
    }

    /// How many taps reference `a`'s storage.
    fn taps_of(&self, a: &Activation) -> usize {
        self.taps.iter().filter(|(_, t)| Arc::ptr_eq(&t.storage, &a.storage)).count()
    }

    /// Plans the activations, creates the pool buffers, pipelines, parameter buffers and bind
    /// groups. Returns the program and its taps.
    pub fn finish(self) -> Result<(Program, Vec<(String, Tensor)>), GpuError> {
        let gpu = self.gpu;
        let Planned { recording, activations, planned, taps } = self.split()?;
        let plan = &recording.plan;
        let buffers = plan
            .buffer_bytes
            .iter()
            .enumerate()
            .map(|(b, &bytes)| storage_buffer(gpu, bytes, &format!("pool.{b}")))
            .collect::<Result<Vec<_>, _>>()?;
        let mut slot = vec![None; activations.len()];
        for (k, &id) in planned.iter().enumerate() {
            activations[id].storage.assign(buffers[plan.buffer[k]].clone());
            slot[id] = Some(plan.buffer[k]);
        }
        let mut dispatches = Vec::with_capacity(recording.ops.len());
        for op in &recording.ops {
            let pipeline = gpu.pipeline(&op.kernel)?;
            let uniform = gpu.wgpu().create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(&op.label),
                contents: &op.uniform,
                usage: wgpu::BufferUsages::UNIFORM,
            });
            let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() }];
            for (binding, bound) in &op.bindings {
                let resource = match bound {
                    Bound::Fixed(t) => t.binding(),
                    Bound::Activation { id, bytes } => {
                        let b = slot[*id].expect("a bound activation is planned");
                        wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                            buffer: &buffers[b],
                            offset: 0,
                            size: wgpu::BufferSize::new(*bytes),
                        })
                    }
                };
                entries.push(wgpu::BindGroupEntry { binding: *binding, resource });
            }
            let bind_group = gpu.wgpu().create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(&op.label),
                layout: &pipeline.get_bind_group_layout(0),
                entries: &entries,
            });
            dispatches.push(Dispatch { pipeline, bind_group });
        }
        Ok((Program { recording, dispatches }, taps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::resample::{resample, resample_ref, Resample};
    use crate::ops::testing::{assert_close, gpu, random};

    /// x -> a (2x up) -> b (pool) -> c (up) -> d (pool): a and c have the same size and disjoint
    /// lives, so they share a buffer, unless the caller keeps `a`, which must then survive the run.
    fn chain(keep_a: bool) -> (Vec<f32>, Option<Vec<f32>>, MemoryPlan) {
        let gpu = gpu();
        let shape = [1, 2, 1, 3, 5];
        let x = random(30, 3);
        let xt = Tensor::from_f32(&gpu, &x, &shape, "x").unwrap();
        let mut rec = Recorder::new(&gpu);
        let a = resample(&mut rec, &xt, Resample::Nearest2x, "a").unwrap();
        let b = resample(&mut rec, &a, Resample::AvgPool2x2, "b").unwrap();
        let c = resample(&mut rec, &b, Resample::Nearest2x, "c").unwrap();
        let d = resample(&mut rec, &c, Resample::AvgPool2x2, "d").unwrap();
        let kept = keep_a.then_some(a);
        drop((b, c));
        let (program, _) = rec.finish().unwrap();
        program.run(&gpu).unwrap();
        let plan = program.plan().clone();
        (d.read_f32(&gpu).unwrap(), kept.map(|a| a.read_f32(&gpu).unwrap()), plan)
    }

    #[test]
    fn the_plan_reuses_dead_activations_and_keeps_held_ones() {
        let x = random(30, 3);
        let up = resample_ref(&x, 2, 3, 5, Resample::Nearest2x);
        let want_d = resample_ref(
            &resample_ref(&resample_ref(&up, 2, 6, 10, Resample::AvgPool2x2), 2, 3, 5, Resample::Nearest2x),
            2,
            6,
            10,
            Resample::AvgPool2x2,
        );
        let (d, _, plan) = chain(false);
        assert_close(&d, &want_d, 0.0, 0.0, "d");
        let buffer = |label: &str| plan.buffer[plan.tensors.iter().position(|t| t.label == label).unwrap()];
        assert_eq!(buffer("a"), buffer("c"), "a is dead when c is written: {plan:?}");
        let (d, a, plan) = chain(true);
        assert_close(&d, &want_d, 0.0, 0.0, "d");
        assert_close(&a.unwrap(), &up, 0.0, 0.0, "a, held by the caller, is not overwritten by c");
        let buffer = |label: &str| plan.buffer[plan.tensors.iter().position(|t| t.label == label).unwrap()];
        assert_ne!(buffer("a"), buffer("c"));
    }
}
