//! The adapter's ceilings (shaders/peak.wgsl): a register-only FMA kernel (its arithmetic peak) and
//! a vec4 copy (its streaming peak), the yardsticks `vidm bench` sets every row against.

use super::u32_of;
use crate::gpu::{grid_1d, Cost, FamilyLayout, GpuError, Kernel, KernelParams, Recorder, Tensor};

crate::kernel_params! {
    /// shaders/peak.wgsl `Params`.
    pub struct PeakParams mirrors "peak"::Params {
        count: u32,
        rounds: u32,
        mul: f32,
        add: f32,
    }
}

pub mod binding {
    crate::kernel_bindings! { X = 1 => x, Y = 2 => y }
}

pub const LAYOUT: FamilyLayout = FamilyLayout { family: "peak", structs: &[PeakParams::LAYOUT], bindings: binding::ALL };

/// Independent vec4 FMA chains per invocation of `fma_peak`.
pub const CHAINS: usize = 8;
/// Each round's a = a * MUL + ADD: a power of two, so the product is exact and a fused or unfused
/// FMA gives the same result; the chains settle at 2 * ADD, far from overflow or denormals.
const MUL: f32 = 0.5;
const ADD: f32 = 1.0;
const WG: u32 = 64;

/// `invocations` x `rounds` rounds of [`CHAINS`] vec4 FMAs -> (invocations, 4): the sum of each
/// invocation's chains.
pub fn fma_peak(rec: &mut Recorder, invocations: usize, rounds: usize, label: &str) -> Result<Tensor, GpuError> {
    let y = rec.alloc(&[invocations, 4], label)?;
    let params = PeakParams { count: u32_of(invocations), rounds: u32_of(rounds), mul: MUL, add: ADD };
    let flops = 2.0 * (invocations * rounds * CHAINS * 4) as f64;
    rec.dispatch(
        &Kernel::new("peak", "fma_peak"),
        label,
        &params,
        &[(binding::Y, &y)],
        grid_1d(invocations, WG),
        Cost::of(flops, invocations, &[], &[&y]),
    )?;
    Ok(y)
}

/// What [`fma_peak`] computes, in the shader's order of operations.
pub fn fma_peak_ref(invocations: usize, rounds: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(4 * invocations);
    for i in 0..invocations {
        for lane in 0..4 {
            let start = (i % 256) as f32 + 0.25 * lane as f32;
            let a: Vec<f32> = (0..CHAINS).map(|k| (0..rounds).fold(start + 4.0 * k as f32, |a, _| a * MUL + ADD)).collect();
            out.push(((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7])));
        }
    }
    out
}

/// A copy of `x` (f32, a multiple of 4 elements) through vec4 loads and stores.
pub fn copy_peak(rec: &mut Recorder, x: &Tensor, label: &str) -> Result<Tensor, GpuError> {
    assert!(x.numel().is_multiple_of(4), "{label}: {} elements are not whole vec4s", x.numel());
    let vec4s = x.numel() / 4;
    let y = rec.alloc(&x.shape, label)?;
    let params = PeakParams { count: u32_of(vec4s), rounds: 0, mul: 0.0, add: 0.0 };
    rec.dispatch(
        &Kernel::new("peak", "copy_peak"),
        label,
        &params,
        &[(binding::X, x), (binding::Y, &y)],
        grid_1d(vec4s, WG),
        Cost::of(0.0, vec4s, &[x], &[&y]),
    )?;
    Ok(y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testing::{assert_close, gpu, random};

    #[test]
    fn fma_peak_computes_every_chain() {
        let gpu = gpu();
        // Odd sizes: a partial last workgroup, invocations past 256 (the start wraps), few rounds so
        // the chains have not settled yet.
        for (invocations, rounds) in [(1, 0), (300, 1), (517, 5)] {
            let mut rec = Recorder::new(&gpu);
            let y = fma_peak(&mut rec, invocations, rounds, "fma").unwrap();
            rec.finish().unwrap().0.run(&gpu).unwrap();
            assert_close(&y.read_f32(&gpu).unwrap(), &fma_peak_ref(invocations, rounds), 0.0, 0.0, &format!("fma {invocations}x{rounds}"));
        }
    }

    #[test]
    fn copy_peak_copies_every_element() {
        let gpu = gpu();
        for n in [4, 4 * 65, 4 * 1000] {
            let x = random(n, n as u64);
            let xt = Tensor::from_f32(&gpu, &x, &[n], "x").unwrap();
            let mut rec = Recorder::new(&gpu);
            let y = copy_peak(&mut rec, &xt, "copy").unwrap();
            rec.finish().unwrap().0.run(&gpu).unwrap();
            assert_close(&y.read_f32(&gpu).unwrap(), &x, 0.0, 0.0, &format!("copy of {n}"));
        }
    }
}
