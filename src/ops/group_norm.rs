//! GroupNorm with statistics over channels-in-group x all frames x H x W (shaders/group_norm.wgsl),
//! optionally fused with SiLU. The statistics are an op of their own so that a conv consuming the
//! normalized activation can normalize on load instead (`conv::InputNorm`).

use super::u32_of;
use crate::gpu::{grid_1d, Cost, FamilyLayout, GpuError, Kernel, KernelParams, Recorder, Tensor};

crate::kernel_params! {
    /// shaders/group_norm.wgsl `Params`.
    pub struct GroupNormParams mirrors "group_norm"::Params {
        groups: u32,
        channels: u32,
        /// Elements per channel of a row (T * H * W).
        spatial: u32,
        total: u32,
        eps: f32,
        /// First-stage chunks per group.
        chunks: u32,
    }
}

pub mod binding {
    crate::kernel_bindings! {
        X = 1 => x,
        PARTIALS = 2 => partials,
        GAMMA = 3 => gamma,
        BETA = 4 => beta,
        NORM = 5 => norm,
        Y = 6 => y,
    }
}

pub const LAYOUT: FamilyLayout = FamilyLayout { family: "group_norm", structs: &[GroupNormParams::LAYOUT], bindings: binding::ALL };

pub struct GroupNormWeights {
    pub groups: usize,
    pub eps: f32,
    pub gamma: Tensor,
    pub beta: Tensor,
}

/// Elements per first-stage invocation (shaders/group_norm.wgsl `CHUNK`).
const CHUNK: usize = 256;

/// y = GN(x) (then SiLU when `silu`), x of shape (B, C, ...): statistics, then the apply.
pub fn group_norm(rec: &mut Recorder, x: &Tensor, gn: &GroupNormWeights, silu: bool, label: &str) -> Result<Tensor, GpuError> {
    let stats = group_norm_stats(rec, x, gn, label)?;
    group_norm_apply(rec, x, &stats, silu, label)
}

/// GN(x)'s per-channel parameters, shape [B * C, 4]: for channel c of batch row b, the (mean, rstd)
/// of its group and (gamma[c], beta[c]). A conv can normalize its input on load from these
/// (`conv::InputNorm`); `group_norm_apply` writes the normalized activation.
pub fn group_norm_stats(rec: &mut Recorder, x: &Tensor, gn: &GroupNormWeights, label: &str) -> Result<Tensor, GpuError> {
    let (b, c) = (x.shape[0], x.shape[1]);
    assert_eq!(c % gn.groups, 0, "{label}: {c} channels in {} groups", gn.groups);
    assert_eq!(gn.gamma.numel(), c, "{label}: affine size");
    let groups = b * gn.groups;
    let chunks = (x.numel() / groups).div_ceil(CHUNK);
    let params = params(x, gn.groups, gn.eps, chunks);
    let partials = rec.alloc_f32(&[groups * chunks, 2], &format!("{label}.partials"))?;
    let stats = rec.alloc_f32(&[b * c, 4], &format!("{label}.stats"))?;
    let kernel = |entry| Kernel::new("group_norm", entry).flag("APPLY", false).ty("X_T", x.dtype);
    rec.dispatch(
        &kernel("group_norm_partials"),
        format!("{label}.partials"),
        &params,
        &[(binding::X, x), (binding::PARTIALS, &partials)],
        grid_1d(groups * chunks, 64),
        Cost::of(0.0, 0, &[x], &[&partials]),
    )?;
    let combine = [(binding::PARTIALS, &partials), (binding::GAMMA, &gn.gamma), (binding::BETA, &gn.beta), (binding::NORM, &stats)];
    rec.dispatch(
        &kernel("group_norm_combine"),
        format!("{label}.stats"),
        &params,
        &combine,
        grid_1d(groups, 64),
        Cost::of(0.0, 0, &[&partials, &gn.gamma, &gn.beta], &[&stats]),
    )?;
    Ok(stats)
}

/// y = GN(x) (then SiLU when `silu`) from `stats = group_norm_stats(x)`.
pub fn group_norm_apply(rec: &mut Recorder, x: &Tensor, stats: &Tensor, silu: bool, label: &str) -> Result<Tensor, GpuError> {
    let (b, c) = (x.shape[0], x.shape[1]);
    assert_eq!(stats.shape, [b * c, 4], "{label}: statistics of another tensor");
    // The apply reads neither the group count, eps nor the chunks.
    let params = params(x, 1, 0.0, 1);
    let y = rec.alloc(&x.shape, label)?;
    let kernel = Kernel::new("group_norm", "group_norm_apply").flag("APPLY", true).flag("SILU", silu).ty("X_T", x.dtype).ty("Y_T", y.dtype);
    rec.dispatch(
        &kernel,
        label,
        &params,
        &[(binding::X, x), (binding::NORM, stats), (binding::Y, &y)],
        grid_1d(x.numel(), 64),
        Cost::of(0.0, 0, &[x, stats], &[&y]),
    )?;
    Ok(y)
}

fn params(x: &Tensor, groups: usize, eps: f32, chunks: usize) -> GroupNormParams {
    let spatial: usize = x.shape[2..].iter().product();
    GroupNormParams {
        groups: u32_of(groups),
        channels: u32_of(x.shape[1]),
        spatial: u32_of(spatial),
        total: u32_of(x.numel()),
        eps,
        chunks: u32_of(chunks),
    }
}

/// CPU reference, f64 statistics.
#[allow(clippy::too_many_arguments)]
pub fn group_norm_ref(
    x: &[f32],
    batch: usize,
    channels: usize,
    groups: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
    silu: bool,
) -> Vec<f32> {
    let spatial = x.len() / (batch * channels);
    let n = channels / groups * spatial;
    let mut y = vec![0.0; x.len()];
    for (g, block) in x.chunks(n).enumerate() {
        let mean = block.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        let var = block.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
        let rstd = 1.0 / (var + eps as f64).sqrt();
        for (i, &v) in block.iter().enumerate() {
            let c = (g % groups) * (channels / groups) + i / spatial;
            let out = (v as f64 - mean) * rstd * gamma[c] as f64 + beta[c] as f64;
            y[g * n + i] = if silu { (out / (1.0 + (-out).exp())) as f32 } else { out as f32 };
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::DType;
    use crate::ops::testing::{assert_close, dtypes, gpu, random, tolerance, upload};

    fn check(shape: &[usize], groups: usize, eps: f32, silu: bool, offset: f32, seed: u64) {
        for dtype in dtypes(&gpu()) {
            check_stored(shape, groups, eps, silu, offset, seed, dtype);
        }
    }

    fn check_stored(shape: &[usize], groups: usize, eps: f32, silu: bool, offset: f32, seed: u64, dtype: DType) {
        let gpu = gpu();
        let mut rec = Recorder::new(&gpu).with_activations(dtype);
        let (b, c) = (shape[0], shape[1]);
        let x: Vec<f32> = random(shape.iter().product(), seed).iter().map(|v| v * 3.0 + offset).collect();
        let (xt, x) = upload(&gpu, &x, shape, dtype).unwrap();
        let gamma = random(c, seed + 1);
        let beta = random(c, seed + 2);
        let gn = GroupNormWeights {
            groups,
            eps,
            gamma: Tensor::from_f32(&gpu, &gamma, &[c], "g").unwrap(),
            beta: Tensor::from_f32(&gpu, &beta, &[c], "b").unwrap(),
        };
        let y = group_norm(&mut rec, &xt, &gn, silu, "gn").unwrap();
        rec.finish().unwrap().0.run(&gpu).unwrap();
        let want = group_norm_ref(&x, b, c, groups, &gamma, &beta, eps, silu);
        let (atol, rtol) = tolerance(dtype, (2e-5, 2e-5));
        assert_close(&y.read_f32(&gpu).unwrap(), &want, atol, rtol, &format!("gn {dtype:?} {shape:?}/{groups}"));
    }

    #[test]
    fn group_norm_spans_frames() {
        check(&[2, 6, 3, 5, 7], 3, 1e-5, false, 0.0, 11);
        check(&[1, 12, 4, 3, 3], 4, 1e-6, true, 0.0, 12);
    }

    #[test]
    fn group_norm_large_mean_and_multi_chunk_groups() {
        // A large offset checks the variance merge; groups of 3 * 2 * 33 * 41 elements span 32 chunks
        // with a ragged last one.
        check(&[2, 9, 2, 33, 41], 3, 1e-5, true, 200.0, 13);
        check(&[1, 2, 3, 67, 61], 1, 1e-6, false, -50.0, 14);
    }
}
