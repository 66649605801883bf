//! Per-frame 2x2 average pooling and nearest 2x upsampling (shaders/resample.wgsl).

use super::{dims5, u32_of};
use crate::gpu::{grid_1d, Cost, FamilyLayout, GpuError, Kernel, KernelParams, Recorder, Tensor};

crate::kernel_params! {
    /// shaders/resample.wgsl `Params`: the input's plane count and size.
    pub struct ResampleParams mirrors "resample"::Params {
        planes: u32,
        hin: u32,
        win: u32,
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
    let [b, c, t, h, w] = dims5(&x.shape);
    let shape = [b, c, t, mode.output(h), mode.output(w)];
    let y = rec.alloc(&shape, label)?;
    let entry = match mode {
        Resample::AvgPool2x2 => "avg_pool2x2",
        Resample::Nearest2x => "upsample_nearest2x",
    };
    let params = ResampleParams { planes: u32_of(b * c * t), hin: u32_of(h), win: u32_of(w) };
    rec.dispatch(
        &Kernel::new("resample", entry).ty("X_T", x.dtype).ty("Y_T", y.dtype),
        label,
        &params,
        &[(binding::X, x), (binding::Y, &y)],
        grid_1d(y.numel(), 64),
        Cost::of(0.0, shape[3] * shape[4], &[x], &[&y]),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testing::{assert_close, dtypes, gpu, random, stored, upload};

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
}
