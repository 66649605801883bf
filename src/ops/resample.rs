//! Per-plane resampling (shaders/resample.wgsl): 2x2 average pooling and nearest 2x upsampling
//! (VIDM), 3x3/2 max pooling, global average pooling and bilinear resizing (DeepLabV3). The last two
//! axes of a tensor are its planes' height and width.

use super::{dims5, u32_of};
use crate::gpu::{grid_1d, Cost, FamilyLayout, GpuError, Kernel, KernelParams, Recorder, Tensor};

crate::kernel_params! {
    /// shaders/resample.wgsl `Params`: the plane count, the input's and the output's plane size.
    pub struct ResampleParams mirrors "resample"::Params {
        planes: u32,
        hin: u32,
        win: u32,
        hout: u32,
        wout: u32,
    }
}

pub mod binding {
    crate::kernel_bindings! { X = 1 => x, Y = 2 => y }
}

pub const LAYOUT: FamilyLayout = FamilyLayout { family: "resample", structs: &[ResampleParams::LAYOUT], bindings: binding::ALL };

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Resample {
    AvgPool2x2,
    Nearest2x,
}

impl Resample {
    pub fn output(self, size: usize) -> usize {
        match self {
            Resample::AvgPool2x2 => size / 2,
            Resample::Nearest2x => size * 2,
        }
    }
}

pub fn resample(rec: &mut Recorder, x: &Tensor, mode: Resample, label: &str) -> Result<Tensor, GpuError> {
    let [_, _, _, h, w] = dims5(&x.shape);
    let entry = match mode {
        Resample::AvgPool2x2 => "avg_pool2x2",
        Resample::Nearest2x => "upsample_nearest2x",
    };
    per_plane(rec, x, entry, mode.output(h), mode.output(w), label)
}

/// `nn.MaxPool2d(kernel_size=3, stride=2, padding=1)`.
pub fn max_pool3x3s2(rec: &mut Recorder, x: &Tensor, label: &str) -> Result<Tensor, GpuError> {
    let (h, w) = plane_dims(x);
    per_plane(rec, x, "max_pool3x3s2", max_pool_output(h), max_pool_output(w), label)
}

/// `nn.AdaptiveAvgPool2d(1)`: each plane's mean, as a 1x1 plane.
pub fn global_avg_pool(rec: &mut Recorder, x: &Tensor, label: &str) -> Result<Tensor, GpuError> {
    per_plane(rec, x, "global_avg_pool", 1, 1, label)
}

/// `F.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)`.
pub fn resize_bilinear(rec: &mut Recorder, x: &Tensor, h: usize, w: usize, label: &str) -> Result<Tensor, GpuError> {
    per_plane(rec, x, "resize_bilinear", h, w, label)
}

fn plane_dims(x: &Tensor) -> (usize, usize) {
    let n = x.shape.len();
    (x.shape[n - 2], x.shape[n - 1])
}

fn max_pool_output(size: usize) -> usize {
    (size + 2 - 3) / 2 + 1
}

/// Runs `entry` from every (h, w) plane of x to an (ho, wo) plane.
fn per_plane(rec: &mut Recorder, x: &Tensor, entry: &'static str, ho: usize, wo: usize, label: &str) -> Result<Tensor, GpuError> {
    let (h, w) = plane_dims(x);
    let planes = x.numel() / (h * w);
    let mut shape = x.shape.clone();
    let n = shape.len();
    (shape[n - 2], shape[n - 1]) = (ho, wo);
    let y = rec.alloc(&shape, label)?;
    let params = ResampleParams { planes: u32_of(planes), hin: u32_of(h), win: u32_of(w), hout: u32_of(ho), wout: u32_of(wo) };
    let threads = if entry == "global_avg_pool" { planes } else { y.numel() };
    rec.dispatch(
        &Kernel::new("resample", entry).ty("X_T", x.dtype).ty("Y_T", y.dtype),
        label,
        &params,
        &[(binding::X, x), (binding::Y, &y)],
        grid_1d(threads, 64),
        Cost::of(0.0, ho * wo, &[x], &[&y]),
    )?;
    Ok(y)
}

pub fn resample_ref(x: &[f32], planes: usize, h: usize, w: usize, mode: Resample) -> Vec<f32> {
    let (ho, wo) = (mode.output(h), mode.output(w));
    let at = |p: usize, y: usize, x_: usize| x[(p * h + y) * w + x_];
    let mut out = Vec::with_capacity(planes * ho * wo);
    for p in 0..planes {
        for oy in 0..ho {
            for ox in 0..wo {
                out.push(match mode {
                    Resample::AvgPool2x2 => {
                        (at(p, 2 * oy, 2 * ox) + at(p, 2 * oy, 2 * ox + 1) + at(p, 2 * oy + 1, 2 * ox) + at(p, 2 * oy + 1, 2 * ox + 1))
                            * 0.25
                    }
                    Resample::Nearest2x => at(p, oy / 2, ox / 2),
                });
            }
        }
    }
    out
}

pub fn max_pool3x3s2_ref(x: &[f32], planes: usize, h: usize, w: usize) -> Vec<f32> {
    let (ho, wo) = (max_pool_output(h), max_pool_output(w));
    let mut out = Vec::with_capacity(planes * ho * wo);
    for p in 0..planes {
        for oy in 0..ho {
            for ox in 0..wo {
                let mut best = f32::NEG_INFINITY;
                for iy in (2 * oy).saturating_sub(1)..(2 * oy + 2).min(h) {
                    for ix in (2 * ox).saturating_sub(1)..(2 * ox + 2).min(w) {
                        best = best.max(x[(p * h + iy) * w + ix]);
                    }
                }
                out.push(best);
            }
        }
    }
    out
}

/// Each plane's mean (summed in f64).
pub fn global_avg_pool_ref(x: &[f32], planes: usize) -> Vec<f32> {
    let n = x.len() / planes;
    x.chunks_exact(n).map(|plane| (plane.iter().map(|&v| f64::from(v)).sum::<f64>() / n as f64) as f32).collect()
}

/// PyTorch's `compute_source_index_and_lambda` (align_corners=False) along one axis: for each
/// output index (first input index, second input index, weight of the second).
pub fn bilinear_taps(input: usize, output: usize) -> Vec<(usize, usize, f32)> {
    let scale = input as f32 / output as f32;
    (0..output)
        .map(|o| {
            if input == output {
                return (o, o, 0.0);
            }
            let src = (scale * (o as f32 + 0.5) - 0.5).max(0.0);
            let i0 = (src.floor() as usize).min(input - 1);
            ((i0), (i0 + 1).min(input - 1), (src - i0 as f32).clamp(0.0, 1.0))
        })
        .collect()
}

pub fn resize_bilinear_ref(x: &[f32], planes: usize, h: usize, w: usize, ho: usize, wo: usize) -> Vec<f32> {
    let (ty, tx) = (bilinear_taps(h, ho), bilinear_taps(w, wo));
    let mut out = Vec::with_capacity(planes * ho * wo);
    for p in 0..planes {
        let at = |y: usize, x_: usize| x[(p * h + y) * w + x_];
        for &(y0, y1, wy) in &ty {
            for &(x0, x1, wx) in &tx {
                let top = at(y0, x0) * (1.0 - wx) + at(y0, x1) * wx;
                let bottom = at(y1, x0) * (1.0 - wx) + at(y1, x1) * wx;
                out.push(top * (1.0 - wy) + bottom * wy);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testing::{assert_close, dtypes, gpu, random, stored, tolerance, upload};

    #[test]
    fn pool_and_upsample_odd_planes() {
        let gpu = gpu();
        for dtype in dtypes(&gpu) {
            for (mode, shape) in [(Resample::AvgPool2x2, [2, 3, 5, 6, 10]), (Resample::Nearest2x, [1, 7, 3, 5, 3])] {
                let mut rec = Recorder::new(&gpu).with_activations(dtype);
                let (xt, x) = upload(&gpu, &random(shape.iter().product(), 31), &shape, dtype).unwrap();
                let y = resample(&mut rec, &xt, mode, "r").unwrap();
                rec.finish().unwrap().0.run(&gpu).unwrap();
                // Exact: the f32 result rounded once to the storage type.
                let want = stored(&resample_ref(&x, shape[0] * shape[1] * shape[2], shape[3], shape[4], mode), dtype);
                assert_close(&y.read_f32(&gpu).unwrap(), &want, 0.0, 0.0, &format!("{mode:?} {dtype:?}"));
            }
        }
    }

    #[test]
    fn max_pool_odd_and_even_planes() {
        let gpu = gpu();
        for dtype in dtypes(&gpu) {
            for shape in [[1, 3, 1, 9, 13], [2, 2, 1, 8, 6], [1, 1, 1, 1, 2]] {
                let mut rec = Recorder::new(&gpu).with_activations(dtype);
                let (xt, x) = upload(&gpu, &random(shape.iter().product(), 32), &shape, dtype).unwrap();
                let y = max_pool3x3s2(&mut rec, &xt, "pool").unwrap();
                rec.finish().unwrap().0.run(&gpu).unwrap();
                let (h, w) = (shape[3], shape[4]);
                assert_eq!(y.shape[3..], [max_pool_output(h), max_pool_output(w)]);
                // Exact: a max of stored values.
                let want = max_pool3x3s2_ref(&x, shape[0] * shape[1], h, w);
                assert_close(&y.read_f32(&gpu).unwrap(), &want, 0.0, 0.0, &format!("max pool {shape:?} {dtype:?}"));
            }
        }
    }

    #[test]
    fn global_average_of_odd_planes() {
        let gpu = gpu();
        for dtype in dtypes(&gpu) {
            let shape = [2, 5, 1, 13, 7];
            let mut rec = Recorder::new(&gpu).with_activations(dtype);
            let (xt, x) = upload(&gpu, &random(shape.iter().product(), 33), &shape, dtype).unwrap();
            let y = global_avg_pool(&mut rec, &xt, "gap").unwrap();
            rec.finish().unwrap().0.run(&gpu).unwrap();
            assert_eq!(y.shape, [2, 5, 1, 1, 1]);
            let want = stored(&global_avg_pool_ref(&x, 10), dtype);
            let (atol, rtol) = tolerance(dtype, (1e-6, 1e-5));
            assert_close(&y.read_f32(&gpu).unwrap(), &want, atol, rtol, &format!("global average {dtype:?}"));
        }
    }

    #[test]
    fn bilinear_resize_up_down_and_from_one_pixel() {
        let gpu = gpu();
        for dtype in dtypes(&gpu) {
            // Up by odd factors, down, one axis unchanged, and the ASPP pooling's 1x1 broadcast.
            for (shape, ho, wo) in [([1, 3, 1, 5, 7], 37, 41), ([2, 2, 1, 13, 11], 6, 11), ([1, 4, 1, 1, 1], 9, 5)] {
                let mut rec = Recorder::new(&gpu).with_activations(dtype);
                let (xt, x) = upload(&gpu, &random(shape.iter().product(), 34), &shape, dtype).unwrap();
                let y = resize_bilinear(&mut rec, &xt, ho, wo, "resize").unwrap();
                rec.finish().unwrap().0.run(&gpu).unwrap();
                assert_eq!(y.shape[3..], [ho, wo]);
                let want = stored(&resize_bilinear_ref(&x, shape[0] * shape[1], shape[3], shape[4], ho, wo), dtype);
                let (atol, rtol) = tolerance(dtype, (1e-6, 1e-6));
                assert_close(&y.read_f32(&gpu).unwrap(), &want, atol, rtol, &format!("resize {shape:?} -> {ho}x{wo} {dtype:?}"));
            }
        }
    }
}
