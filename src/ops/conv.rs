//! Per-frame 2-D convolution (shaders/conv.wgsl): the U-Net's (1,3,3) and (1,1,1) Conv3d, the
//! attention qkv / proj_out 1x1s, the time-join conv and every VQ conv.

use super::{dims5, u32s};
use crate::gpu::{grid_1d, DType, Dispatch, GpuError, Kernel, Recorder, Tensor};

/// Kernel size, stride and zero padding before (top/left) and after (bottom/right).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConvGeometry {
    pub k: usize,
    pub stride: usize,
    pub pad_before: usize,
    pub pad_after: usize,
}

impl ConvGeometry {
    /// 3x3, stride 1, padding 1.
    pub const SAME3: ConvGeometry = ConvGeometry { k: 3, stride: 1, pad_before: 1, pad_after: 1 };
    pub const POINTWISE: ConvGeometry = ConvGeometry { k: 1, stride: 1, pad_before: 0, pad_after: 0 };
    /// The VQ encoder's downsample: pad right/bottom by one, 3x3 stride 2.
    pub const DOWN3: ConvGeometry = ConvGeometry { k: 3, stride: 2, pad_before: 0, pad_after: 1 };

    pub fn output(&self, size: usize) -> usize {
        (size + self.pad_before + self.pad_after - self.k) / self.stride + 1
    }
}

/// A conv's weights on the device: repacked [ci][ky][kx][cout rounded up to 4], and the bias.
pub struct ConvWeights {
    pub cin: usize,
    pub cout: usize,
    pub k: usize,
    pub packed: Tensor,
    pub bias: Tensor,
}

/// [cout][cin][k][k] -> [ci][ky][kx][cout4 * 4], zero-filled past cout.
pub fn pack_weight(w: &[f32], cout: usize, cin: usize, k: usize) -> Vec<f32> {
    assert_eq!(w.len(), cout * cin * k * k);
    let c4 = cout.div_ceil(4) * 4;
    let mut out = vec![0.0; cin * k * k * c4];
    for co in 0..cout {
        for tap in 0..cin * k * k {
            out[tap * c4 + co] = w[co * cin * k * k + tap];
        }
    }
    out
}

impl ConvWeights {
    /// Packs and uploads `w` ([cout][cin][k][k]) stored as `dtype`; the bias stays f32.
    #[allow(clippy::too_many_arguments)]
    pub fn upload(rec: &Recorder, w: &[f32], bias: &[f32], cout: usize, cin: usize, k: usize, dtype: DType, label: &str) -> Result<ConvWeights, GpuError> {
        let packed = pack_weight(w, cout, cin, k);
        let shape = [cin * k * k, cout.div_ceil(4) * 4];
        Ok(ConvWeights {
            cin,
            cout,
            k,
            packed: Tensor::from_f32_as(rec.gpu, &packed, &shape, dtype, label)?,
            bias: Tensor::from_f32(rec.gpu, bias, &[cout], label)?,
        })
    }
}

/// How the implicit GEMM is scheduled (shaders/conv.wgsl).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvSchedule {
    /// Register blocks, no workgroup memory: CPU adapters.
    Register,
    /// Workgroup-memory tiles: GPUs.
    Tiled,
}

impl ConvSchedule {
    /// `VIDM_CONV=register|tiled` overrides the choice by device type.
    pub fn for_device(device_type: wgpu::DeviceType) -> ConvSchedule {
        match std::env::var("VIDM_CONV").as_deref() {
            Ok("register") => ConvSchedule::Register,
            Ok("tiled") => ConvSchedule::Tiled,
            _ if device_type == wgpu::DeviceType::Cpu => ConvSchedule::Register,
            _ => ConvSchedule::Tiled,
        }
    }
}

/// y = conv(x) + bias [+ emb[co]] [+ residual], x and y (B, C, T, H, W), scheduled for the device.
pub fn conv2d(
    rec: &mut Recorder,
    x: &Tensor,
    w: &ConvWeights,
    geo: ConvGeometry,
    emb: Option<&Tensor>,
    residual: Option<&Tensor>,
    label: &str,
) -> Result<Tensor, GpuError> {
    let schedule = ConvSchedule::for_device(rec.gpu.device.info.device_type);
    conv2d_scheduled(rec, x, w, geo, emb, residual, schedule, label)
}

#[allow(clippy::too_many_arguments)]
pub fn conv2d_scheduled(
    rec: &mut Recorder,
    x: &Tensor,
    w: &ConvWeights,
    geo: ConvGeometry,
    emb: Option<&Tensor>,
    residual: Option<&Tensor>,
    schedule: ConvSchedule,
    label: &str,
) -> Result<Tensor, GpuError> {
    let [b, cin, t, h, wd] = dims5(&x.shape);
    assert_eq!(cin, w.cin, "{label}: input has {cin} channels, weights {}", w.cin);
    assert_eq!(geo.k, w.k, "{label}: kernel size");
    let (ho, wo) = (geo.output(h), geo.output(wd));
    let out_shape = [b, w.cout, t, ho, wo];
    if let Some(e) = emb {
        assert_eq!(e.numel(), w.cout, "{label}: embedding {:?}", e.shape);
    }
    if let Some(r) = residual {
        assert_eq!(r.shape, out_shape, "{label}: residual");
    }
    let y = rec.alloc(&out_shape, label)?;
    for addend in emb.iter().chain(residual.iter()) {
        assert_eq!(addend.dtype, y.dtype, "{label}: epilogue addends are stored like the output");
    }
    let (entry, groups) = match schedule {
        ConvSchedule::Register => ("conv2d", grid_1d(wo.div_ceil(4) * ho * w.cout.div_ceil(8) * b * t, 64)),
        ConvSchedule::Tiled => ("conv2d_tiled", [(ho * wo).div_ceil(64) as u32, w.cout.div_ceil(64) as u32, (b * t) as u32]),
    };
    let kernel = Kernel::new("conv", entry)
        .u32("KSIZE", geo.k as u32)
        .u32("STRIDE", geo.stride as u32)
        .flag("HAS_EMB", emb.is_some())
        .flag("HAS_RESIDUAL", residual.is_some())
        .ty("X_T", x.dtype)
        .ty("W_T", w.packed.dtype)
        .ty("Y_T", y.dtype);
    let params = u32s(&[b, t, cin, h, wd, w.cout, ho, wo, geo.pad_before, w.cout.div_ceil(4)]);
    let mut bindings = vec![(1, x), (2, &w.packed), (3, &w.bias), (4, &y)];
    bindings.extend(emb.map(|e| (5, e)));
    bindings.extend(residual.map(|r| (6, r)));
    rec.push(Dispatch::new(rec.gpu, &kernel, label, &params, &bindings, groups)?);
    Ok(y)
}

/// CPU reference: `w` as [cout][cin][k][k], x (B, C, T, H, W); accumulates in f64.
pub fn conv2d_ref(x: &[f32], shape: [usize; 5], w: &[f32], bias: &[f32], cout: usize, geo: ConvGeometry) -> Vec<f32> {
    let [b, cin, t, h, wd] = shape;
    let (ho, wo, k) = (geo.output(h), geo.output(wd), geo.k);
    let mut y = vec![0.0; b * cout * t * ho * wo];
    for bi in 0..b {
        for co in 0..cout {
            for f in 0..t {
                for oy in 0..ho {
                    for ox in 0..wo {
                        let mut acc = bias[co] as f64;
                        for ci in 0..cin {
                            for ky in 0..k {
                                for kx in 0..k {
                                    let iy = (oy * geo.stride + ky) as isize - geo.pad_before as isize;
                                    let ix = (ox * geo.stride + kx) as isize - geo.pad_before as isize;
                                    if iy < 0 || ix < 0 || iy >= h as isize || ix >= wd as isize {
                                        continue;
                                    }
                                    let xv = x[(((bi * cin + ci) * t + f) * h + iy as usize) * wd + ix as usize];
                                    acc += xv as f64 * w[((co * cin + ci) * k + ky) * k + kx] as f64;
                                }
                            }
                        }
                        y[(((bi * cout + co) * t + f) * ho + oy) * wo + ox] = acc as f32;
                    }
                }
            }
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testing::{assert_close, dtypes, gpu, random, stored, tolerance, upload};

    fn check(shape: [usize; 5], cout: usize, geo: ConvGeometry, with_emb: bool, with_residual: bool, seed: u64) {
        for dtype in dtypes(&gpu()) {
            for schedule in [ConvSchedule::Register, ConvSchedule::Tiled] {
                check_scheduled(shape, cout, geo, with_emb, with_residual, seed, schedule, dtype);
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn check_scheduled(shape: [usize; 5], cout: usize, geo: ConvGeometry, with_emb: bool, with_residual: bool, seed: u64, schedule: ConvSchedule, dtype: DType) {
        let gpu = gpu();
        let mut rec = Recorder::new(&gpu).with_activations(dtype);
        let [b, cin, t, h, wd] = shape;
        let out_shape = [b, cout, t, geo.output(h), geo.output(wd)];
        let (xt, x) = upload(&gpu, &random(shape.iter().product(), seed), &shape, dtype).unwrap();
        let w = random(cout * cin * geo.k * geo.k, seed + 1);
        let bias = random(cout, seed + 2);
        let (et, emb) = upload(&gpu, &random(cout, seed + 3), &[cout], dtype).unwrap();
        let (rt, res) = upload(&gpu, &random(out_shape.iter().product(), seed + 4), &out_shape, dtype).unwrap();
        let mut want = conv2d_ref(&x, shape, &stored(&w, dtype), &bias, cout, geo);
        let plane = out_shape[2] * out_shape[3] * out_shape[4];
        for (i, v) in want.iter_mut().enumerate() {
            if with_emb {
                *v += emb[(i / plane) % cout];
            }
            if with_residual {
                *v += res[i];
            }
        }
        let wt = ConvWeights::upload(&rec, &w, &bias, cout, cin, geo.k, dtype, "w").unwrap();
        let y = conv2d_scheduled(&mut rec, &xt, &wt, geo, with_emb.then_some(&et), with_residual.then_some(&rt), schedule, "conv").unwrap();
        let (program, _) = rec.finish();
        program.run(&gpu).unwrap();
        assert_eq!(y.shape, out_shape);
        let (atol, rtol) = tolerance(dtype, (1e-4, 1e-5));
        assert_close(&y.read_f32(&gpu).unwrap(), &want, atol, rtol, &format!("{schedule:?} {dtype:?} conv {shape:?}->{cout} {geo:?}"));
    }

    #[test]
    fn conv3x3_odd_sizes() {
        check([2, 5, 3, 9, 11], 7, ConvGeometry::SAME3, false, false, 1);
        check([1, 13, 1, 6, 5], 3, ConvGeometry::SAME3, true, true, 2);
    }

    #[test]
    fn conv1x1_with_epilogues() {
        check([2, 9, 2, 5, 7], 6, ConvGeometry::POINTWISE, false, true, 3);
        check([1, 4, 3, 3, 3], 5, ConvGeometry::POINTWISE, true, false, 4);
    }

    #[test]
    fn conv_spans_several_tiles() {
        // 70 output channels and 9 x 11 x 3 frames span more than one 64 x 64 tile; K = 21 * 9 is ragged.
        check([1, 21, 3, 9, 11], 70, ConvGeometry::SAME3, true, true, 7);
    }

    #[test]
    fn conv_stride2_asymmetric_pad() {
        check([1, 6, 1, 10, 14], 5, ConvGeometry::DOWN3, false, false, 5);
        check([2, 3, 1, 7, 9], 9, ConvGeometry::DOWN3, false, false, 6);
    }
}
