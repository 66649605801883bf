//! Joint multi-head attention over all frames' tokens (shaders/attention.wgsl), flash style.

use super::u32_of;
use crate::gpu::tune::time_recording;
use crate::gpu::{Cost, FamilyLayout, GpuError, Kernel, KernelParams, Recorder, Tensor};

crate::kernel_params! {
    /// shaders/attention.wgsl `Params`.
    pub struct AttentionParams mirrors "attention"::Params {
        batch: u32,
        heads: u32,
        tokens: u32,
        /// d^-1/4, applied to q and k each.
        scale: f32,
    }
}

pub mod binding {
    crate::kernel_bindings! { QKV = 1 => qkv, OUT = 2 => out }
}

pub const LAYOUT: FamilyLayout = FamilyLayout { family: "attention", structs: &[AttentionParams::LAYOUT], bindings: binding::ALL };

/// How the attention kernel maps queries to invocations (shaders/attention.wgsl's QT and TILE_K).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AttentionSchedule {
    /// One query per invocation, key by key: every query reads each K/V vec4 from workgroup memory.
    PerQuery,
    /// Four queries per invocation, register-blocked: scores in 4 x 2 blocks (queries x keys),
    /// values with one head vec4's accumulators held across a tile's keys; each K/V vec4 read from
    /// workgroup memory serves all four.
    QueryTile4,
    /// Eight queries per invocation, scores in 8 x 1 blocks.
    QueryTile8,
}

impl AttentionSchedule {
    pub const ALL: [AttentionSchedule; 3] = [AttentionSchedule::PerQuery, AttentionSchedule::QueryTile4, AttentionSchedule::QueryTile8];

    pub fn name(self) -> &'static str {
        match self {
            AttentionSchedule::PerQuery => "per_query",
            AttentionSchedule::QueryTile4 => "query_tile4",
            AttentionSchedule::QueryTile8 => "query_tile8",
        }
    }

    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// The schedule before anything is measured (and past the tuner's budget). CPU adapters: eight
    /// queries per invocation (lavapipe, L4096 d64 h8: 0.60 of the best GEMM against per_query's
    /// 0.26). GPUs: one query, as 8 queries x d128 hold 2048 f32 of queries and accumulators per
    /// invocation, far past a GPU thread's registers; the tuner times the others there.
    pub fn default_for(device_type: wgpu::DeviceType) -> AttentionSchedule {
        match device_type {
            wgpu::DeviceType::Cpu => AttentionSchedule::QueryTile8,
            _ => AttentionSchedule::PerQuery,
        }
    }

    /// Every schedule, the device type's default first.
    pub fn candidates(device_type: wgpu::DeviceType) -> Vec<AttentionSchedule> {
        let first = AttentionSchedule::default_for(device_type);
        std::iter::once(first).chain(AttentionSchedule::ALL.into_iter().filter(|&s| s != first)).collect()
    }

    /// The kernel at head dim `d`, its storage types still to be given (`QKV_T`, `OUT_T`).
    pub fn kernel(self, d: usize) -> Kernel {
        Kernel::new("attention", "attention")
            .u32("HEAD_DIM", d as u32)
            .u32("QT", self.queries() as u32)
            .u32("TILE_K", self.key_tile() as u32)
            .flag("BLOCKED", self.key_block().is_some())
            .u32("KEY_BLOCK", self.key_block().unwrap_or(1) as u32)
    }

    /// Queries per invocation (QT).
    fn queries(self) -> usize {
        match self {
            AttentionSchedule::PerQuery => 1,
            AttentionSchedule::QueryTile4 => 4,
            AttentionSchedule::QueryTile8 => 8,
        }
    }

    /// Keys per score block of the blocked loop orders (divides `key_tile`); None: key by key.
    fn key_block(self) -> Option<usize> {
        match self {
            AttentionSchedule::PerQuery => None,
            AttentionSchedule::QueryTile4 => Some(2),
            AttentionSchedule::QueryTile8 => Some(1),
        }
    }

    /// Keys per workgroup-memory tile: K and V take 2 * TILE_K * 4 bytes per head channel.
    fn key_tile(self) -> usize {
        16
    }
}

impl std::fmt::Display for AttentionSchedule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Invocations per workgroup (shaders/attention.wgsl `WG`).
const WG: usize = 64;

/// qkv (B, 3C, L) in the legacy head-major layout -> (B, C, L), in the schedule the device's table
/// holds for the shape (in a tuning phase, timed on a zero-filled stand-in the first time it is seen).
pub fn attention(rec: &mut Recorder, qkv: &Tensor, heads: usize, label: &str) -> Result<Tensor, GpuError> {
    let (b, c3, l) = (qkv.shape[0], qkv.shape[1], qkv.shape[2]);
    let shape = format!("L{l} d{} h{heads} {}", c3 / 3 / heads.max(1), qkv.dtype.wgsl());
    let flops = 4.0 * (b * l * l * c3 / 3) as f64;
    let candidates = AttentionSchedule::candidates(rec.gpu.device.info.device_type);
    let time = |schedule| {
        time_recording(rec, |s| {
            let qkv = s.scratch_input(qkv)?;
            attention_scheduled(s, &qkv, heads, schedule, "tuning").map(|_| ())
        })
    };
    let schedule = rec.gpu.tuner.choose("attention", &shape, &candidates, |s| s.name().into(), flops, time)?;
    attention_scheduled(rec, qkv, heads, schedule, label)
}

/// `attention` with the given schedule (every schedule gives the same bits: only their loop
/// nesting differs, not the operations of a query, shaders/attention.wgsl).
pub fn attention_scheduled(
    rec: &mut Recorder,
    qkv: &Tensor,
    heads: usize,
    schedule: AttentionSchedule,
    label: &str,
) -> Result<Tensor, GpuError> {
    let (b, c3, l) = (qkv.shape[0], qkv.shape[1], qkv.shape[2]);
    let c = c3 / 3;
    assert_eq!(c % heads, 0, "{label}: {c} channels in {heads} heads");
    let d = c / heads;
    assert_eq!(d % 4, 0, "{label}: head dim {d} is not a multiple of 4 (the config check rejects such models)");
    let y = rec.alloc(&[b, c, l], label)?;
    let params = AttentionParams { batch: u32_of(b), heads: u32_of(heads), tokens: u32_of(l), scale: 1.0 / (d as f32).sqrt().sqrt() };
    let qt = schedule.queries();
    let kernel = schedule.kernel(d).ty("QKV_T", qkv.dtype).ty("OUT_T", y.dtype);
    let groups = [l.div_ceil(WG * qt) as u32, heads as u32, b as u32];
    // Scores q.k and the weighted sum of values: 2 * L² * C multiply-adds each per row.
    let cost = Cost::of(4.0 * (b * l * l * c) as f64, l, &[qkv], &[&y]);
    rec.dispatch(&kernel, label, &params, &[(binding::QKV, qkv), (binding::OUT, &y)], groups, cost)?;
    Ok(y)
}

/// CPU reference: explicit scores and softmax in f64.
pub fn attention_ref(qkv: &[f32], batch: usize, heads: usize, tokens: usize) -> Vec<f32> {
    let c = qkv.len() / (batch * 3 * tokens);
    let d = c / heads;
    let mut out = vec![0.0; batch * c * tokens];
    for b in 0..batch {
        for n in 0..heads {
            let row = |part: usize, j: usize, t: usize| qkv[((b * 3 * c) + n * 3 * d + part * d + j) * tokens + t] as f64;
            for t in 0..tokens {
                let scores: Vec<f64> =
                    (0..tokens).map(|s| (0..d).map(|j| row(0, j, t) * row(1, j, s)).sum::<f64>() / (d as f64).sqrt()).collect();
                let max = scores.iter().cloned().fold(f64::MIN, f64::max);
                let e: Vec<f64> = scores.iter().map(|s| (s - max).exp()).collect();
                let sum: f64 = e.iter().sum();
                for j in 0..d {
                    let v: f64 = (0..tokens).map(|s| e[s] * row(2, j, s)).sum();
                    out[(b * c + n * d + j) * tokens + t] = (v / sum) as f32;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testing::{assert_close, assert_same_bits, dtypes, gpu, random, read_bits, tolerance, upload};

    #[test]
    fn every_schedule_matches_softmax_reference() {
        let gpu = gpu();
        // Token counts straddle the 16-key tile and the 64/256/512-query workgroups (QT 1/4/8), odd
        // ones included; head dims include the model's 4/8/12/16 and the full sizes' 64 and 128.
        let shapes = [
            (1, 8, 4, 16, 1.0),
            (2, 3, 12, 77, 2.0),
            (1, 2, 16, 130, 3.0),
            (1, 1, 4, 257, 2.0),
            (1, 2, 12, 129, 1.0),
            (1, 1, 16, 255, 1.5),
            (1, 1, 4, 513, 1.0),
            (2, 1, 4, 1, 1.0),
            (1, 1, 64, 67, 1.0),
            (1, 1, 128, 33, 0.5),
        ];
        let candidates = AttentionSchedule::candidates(gpu.device.info.device_type);
        assert_eq!(candidates.len(), AttentionSchedule::ALL.len());
        for dtype in dtypes(&gpu) {
            // The full sizes' head dims in f32 only: their unrolled pipelines dominate the
            // test's time on a software adapter, and f16 storage takes the same code paths at d <= 16.
            for (b, heads, d, l, scale) in shapes.into_iter().filter(|s| s.2 <= 16 || dtype == crate::gpu::DType::F32) {
                let c = heads * d;
                let qkv: Vec<f32> = random(b * 3 * c * l, 61).iter().map(|v| v * scale).collect();
                let (t, qkv) = upload(&gpu, &qkv, &[b, 3 * c, l], dtype).unwrap();
                let want = attention_ref(&qkv, b, heads, l);
                // Each schedule against the reference, and bit for bit against the device type's default.
                let mut default_bits = None;
                for &schedule in &candidates {
                    let mut rec = Recorder::new(&gpu).with_activations(dtype);
                    let y = attention_scheduled(&mut rec, &t, heads, schedule, "attn").unwrap();
                    rec.finish().unwrap().0.run(&gpu).unwrap();
                    let (atol, rtol) = tolerance(dtype, (2e-5, 1e-4));
                    let what = format!("attention {schedule} {dtype:?} b{b} h{heads} d{d} l{l}");
                    assert_close(&y.read_f32(&gpu).unwrap(), &want, atol, rtol, &what);
                    let bits = read_bits(&gpu, &y);
                    let default_bits = default_bits.get_or_insert_with(|| bits.clone());
                    assert_same_bits(&bits, default_bits, &format!("{what} against the default {}", candidates[0]));
                }
            }
        }
    }

    #[test]
    fn the_default_schedule_matches_softmax_reference() {
        let gpu = gpu();
        let (b, heads, d, l) = (1, 2, 16, 131);
        let mut rec = Recorder::new(&gpu);
        let (t, qkv) = upload(&gpu, &random(b * 3 * heads * d * l, 7), &[b, 3 * heads * d, l], crate::gpu::DType::F32).unwrap();
        let y = attention(&mut rec, &t, heads, "attn").unwrap();
        rec.finish().unwrap().0.run(&gpu).unwrap();
        assert_close(&y.read_f32(&gpu).unwrap(), &attention_ref(&qkv, b, heads, l), 2e-5, 1e-4, "attention default");
    }

    #[test]
    fn schedules_parse_their_names() {
        for s in AttentionSchedule::ALL {
            assert_eq!(AttentionSchedule::parse(s.name()), Some(s));
        }
        assert_eq!(AttentionSchedule::parse("nope"), None);
    }

    #[test]
    fn a_head_dim_past_the_workgroup_memory_is_a_named_error() {
        // Key and value tiles take 128 bytes per head channel: d = 512 needs 64 KiB, past every
        // adapter's 32 KiB (lavapipe, SwiftShader), which wgpu itself does not check.
        let gpu = gpu();
        let mut rec = Recorder::new(&gpu);
        let qkv = Tensor::from_f32_as(&gpu, &vec![0.0; 3 * 512 * 4], &[1, 3 * 512, 4], crate::gpu::DType::F32, "qkv").unwrap();
        // Pipelines are created when the recording finishes: the check fires there at the latest.
        let recorded = attention(&mut rec, &qkv, 1, "attn").and_then(|_| rec.finish().map(|_| ()));
        match recorded {
            Err(GpuError::Limit { what, needed: 65536, allowed }) if allowed < 65536 => {
                assert!(what.contains("attention::attention: workgroup memory"), "{what}")
            }
            Err(e) => panic!("{e}"),
            Ok(_) => panic!("recorded attention with head dim 512"),
        }
    }
}
