//! Shared by the op tests: one device for the whole test binary, random inputs, element-wise checks.

use crate::gpu::{AdapterRequest, DType, Gpu, GpuError, Tensor};
use crate::rng::Normal;
use std::sync::{Arc, OnceLock};

pub fn gpu() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| Gpu::new(&AdapterRequest::from_arg_or_env(None)).unwrap_or_else(|e| panic!("{e}"))).clone()
}

pub fn random(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Normal::new(seed);
    (0..n).map(|_| rng.sample()).collect()
}

/// The storage types every op is tested in: f32, and f16 where the adapter has it.
pub fn dtypes(gpu: &Gpu) -> Vec<DType> {
    let f16 = gpu.device.features.contains(wgpu::Features::SHADER_F16);
    [DType::F32].into_iter().chain(f16.then_some(DType::F16)).collect()
}

/// The values as a `dtype` tensor holds them (what the reference must see).
pub fn stored(v: &[f32], dtype: DType) -> Vec<f32> {
    match dtype {
        DType::F16 => v.iter().map(|&x| half::f16::from_f32(x).to_f32()).collect(),
        _ => v.to_vec(),
    }
}

/// `v` uploaded as `dtype`, and the values it holds.
pub fn upload(gpu: &Gpu, v: &[f32], shape: &[usize], dtype: DType) -> Result<(Tensor, Vec<f32>), GpuError> {
    Ok((Tensor::from_f32_as(gpu, v, shape, dtype, "input")?, stored(v, dtype)))
}

/// Tolerance (atol, rtol) of an f32-accumulated result stored as `dtype`: `f32` as given, f16
/// adds its rounding of the output (half an ulp is 2^-11 relative) with a margin.
pub fn tolerance(dtype: DType, f32: (f32, f32)) -> (f32, f32) {
    match dtype {
        DType::F16 => (f32.0 + 1e-4, f32.1 + 1e-3),
        _ => f32,
    }
}

/// Every element within `atol + rtol * |want|`; reports the worst element.
pub fn assert_close(got: &[f32], want: &[f32], atol: f32, rtol: f32, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let excess = |i: usize| {
        let e = (got[i] - want[i]).abs() - (atol + rtol * want[i].abs());
        if e.is_nan() {
            f32::INFINITY
        } else {
            e
        }
    };
    let worst = (0..got.len()).max_by(|&a, &b| excess(a).total_cmp(&excess(b)));
    if let Some(i) = worst.filter(|&i| excess(i) > 0.0) {
        panic!("{what}[{i}]: got {}, want {} (tolerance {atol} + {rtol}*|want|)", got[i], want[i]);
    }
}

/// The tensor's values as bit patterns (an f16's 16 bits, widened), to compare results exactly.
pub fn read_bits(gpu: &Gpu, t: &Tensor) -> Vec<u32> {
    let values = t.read_f32(gpu).unwrap_or_else(|e| panic!("{e}"));
    match t.dtype {
        // f16 -> f32 -> f16 is the identity on every f16 bit pattern but NaN payloads.
        DType::F16 => values.iter().map(|&v| u32::from(half::f16::from_f32(v).to_bits())).collect(),
        _ => values.iter().map(|v| v.to_bits()).collect(),
    }
}

/// The same bits at every element; reports the first difference and how many there are.
pub fn assert_same_bits(got: &[u32], want: &[u32], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let differ = got.iter().zip(want).filter(|(g, w)| g != w).count();
    if let Some(i) = (0..got.len()).find(|&i| got[i] != want[i]) {
        panic!("{what}: {differ} of {} elements differ, the first [{i}]: bits {:#x}, want {:#x}", got.len(), got[i], want[i]);
    }
}
