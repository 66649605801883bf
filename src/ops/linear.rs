//! Small dense layers (shaders/linear.wgsl): the timestep MLP and the ResBlock embedding projections.

use super::u32_of;
use crate::gpu::{grid_1d, Cost, FamilyLayout, GpuError, Kernel, KernelParams, Recorder, Tensor};

crate::kernel_params! {
    /// shaders/linear.wgsl `Params`.
    pub struct LinearParams mirrors "linear"::Params {
        rows: u32,
        in_features: u32,
        out_features: u32,
        /// Element offset of row 0 in x.
        x_offset: u32,
    }
}

pub mod binding {
    crate::kernel_bindings! { X = 1 => x, W = 2 => w, BIAS = 3 => bias, Y = 4 => y }
}

pub const LAYOUT: FamilyLayout = FamilyLayout { family: "linear", structs: &[LinearParams::LAYOUT], bindings: binding::ALL };

pub struct LinearWeights {
    pub in_features: usize,
    pub out_features: usize,
    /// [out][in], as stored.
    pub weight: Tensor,
    pub bias: Tensor,
}

/// y[r] = W act(x[x_offset + r*in ..]) + b for `rows` rows; act = SiLU when `silu_input`.
pub fn linear(
    rec: &mut Recorder,
    x: &Tensor,
    x_offset: usize,
    rows: usize,
    lin: &LinearWeights,
    silu_input: bool,
    label: &str,
) -> Result<Tensor, GpuError> {
    assert!(x_offset + rows * lin.in_features <= x.numel(), "{label}: input {:?} too small", x.shape);
    let y = rec.alloc(&[rows, lin.out_features], label)?;
    let kernel =
        Kernel::new("linear", "linear").flag("SILU_INPUT", silu_input).ty("X_T", x.dtype).ty("W_T", lin.weight.dtype).ty("Y_T", y.dtype);
    let params = LinearParams {
        rows: u32_of(rows),
        in_features: u32_of(lin.in_features),
        out_features: u32_of(lin.out_features),
        x_offset: u32_of(x_offset),
    };
    let bindings = [(binding::X, x), (binding::W, &lin.weight), (binding::BIAS, &lin.bias), (binding::Y, &y)];
    // x is read only where its rows are (the step buffer holds more than the embedding).
    let x_bytes = (rows * lin.in_features * x.dtype.size()) as f64;
    let mut cost = Cost::of(2.0 * (rows * lin.in_features * lin.out_features) as f64, 0, &[&lin.weight, &lin.bias], &[&y]);
    cost.bytes_read += x_bytes;
    rec.dispatch(&kernel, label, &params, &bindings, grid_1d(rows * lin.out_features, 64), cost)?;
    Ok(y)
}

pub fn linear_ref(x: &[f32], w: &[f32], b: &[f32], in_features: usize, silu_input: bool) -> Vec<f32> {
    let act = |v: f32| if silu_input { v as f64 / (1.0 + (-v as f64).exp()) } else { v as f64 };
    let out = b.len();
    x.chunks(in_features)
        .flat_map(|row| {
            (0..out).map(move |o| (b[o] as f64 + (0..in_features).map(|i| w[o * in_features + i] as f64 * act(row[i])).sum::<f64>()) as f32)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testing::{assert_close, dtypes, gpu, random, tolerance, upload};

    #[test]
    fn linear_with_offset_and_silu() {
        let gpu = gpu();
        for dtype in dtypes(&gpu) {
            for (rows, inf, outf, off, silu) in [(1, 37, 23, 5, false), (3, 19, 41, 0, true)] {
                let mut rec = Recorder::new(&gpu).with_activations(dtype);
                let (xt, x) = upload(&gpu, &random(off + rows * inf, 21), &[off + rows * inf], dtype).unwrap();
                let (wt, w) = upload(&gpu, &random(outf * inf, 22), &[outf, inf], dtype).unwrap();
                let b = random(outf, 23);
                let lin = LinearWeights {
                    in_features: inf,
                    out_features: outf,
                    weight: wt,
                    bias: Tensor::from_f32(&gpu, &b, &[outf], "b").unwrap(),
                };
                let y = linear(&mut rec, &xt, off, rows, &lin, silu, "lin").unwrap();
                rec.finish().unwrap().0.run(&gpu).unwrap();
                let want = linear_ref(&x[off..], &w, &b, inf, silu);
                let (atol, rtol) = tolerance(dtype, (1e-5, 1e-5));
                assert_close(&y.read_f32(&gpu).unwrap(), &want, atol, rtol, &format!("linear {dtype:?}"));
            }
        }
    }
}
