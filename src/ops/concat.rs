//! Channel concatenation `cat([h, skip], dim=1)` (shaders/concat.wgsl).

use super::u32_of;
use crate::gpu::{grid_1d, Cost, FamilyLayout, GpuError, Kernel, KernelParams, Recorder, Tensor};

crate::kernel_params! {
    /// shaders/concat.wgsl `Params`.
    pub struct ConcatParams mirrors "concat"::Params {
        batch: u32,
        c1: u32,
        c2: u32,
        spatial: u32,
    }
}

pub mod binding {
    crate::kernel_bindings! { A = 1 => a, B = 2 => b, Y = 3 => y }
}

pub const LAYOUT: FamilyLayout = FamilyLayout { family: "concat", structs: &[ConcatParams::LAYOUT], bindings: binding::ALL };

pub fn concat_channels(rec: &mut Recorder, a: &Tensor, b: &Tensor, label: &str) -> Result<Tensor, GpuError> {
    assert_eq!(a.shape[0], b.shape[0], "{label}: batch");
    assert_eq!(a.shape[2..], b.shape[2..], "{label}: spatial shapes {:?} vs {:?}", a.shape, b.shape);
    let mut shape = a.shape.clone();
    shape[1] += b.shape[1];
    let y = rec.alloc(&shape, label)?;
    let spatial: usize = a.shape[2..].iter().product();
    let params = ConcatParams { batch: u32_of(a.shape[0]), c1: u32_of(a.shape[1]), c2: u32_of(b.shape[1]), spatial: u32_of(spatial) };
    rec.dispatch(
        &Kernel::new("concat", "concat_channels").ty("A_T", a.dtype).ty("B_T", b.dtype).ty("Y_T", y.dtype),
        label,
        &params,
        &[(binding::A, a), (binding::B, b), (binding::Y, &y)],
        grid_1d(y.numel(), 64),
        Cost::of(0.0, spatial, &[a, b], &[&y]),
    )?;
    Ok(y)
}

pub fn concat_ref(a: &[f32], b: &[f32], batch: usize) -> Vec<f32> {
    let (na, nb) = (a.len() / batch, b.len() / batch);
    (0..batch).flat_map(|r| a[r * na..(r + 1) * na].iter().chain(&b[r * nb..(r + 1) * nb]).copied()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testing::{assert_close, dtypes, gpu, random, upload};

    #[test]
    fn concat_odd_channels() {
        let gpu = gpu();
        for dtype in dtypes(&gpu) {
            let mut rec = Recorder::new(&gpu).with_activations(dtype);
            let (sa, sb) = ([3, 5, 2, 3, 7], [3, 4, 2, 3, 7]);
            let (at, a) = upload(&gpu, &random(sa.iter().product(), 41), &sa, dtype).unwrap();
            let (bt, b) = upload(&gpu, &random(sb.iter().product(), 42), &sb, dtype).unwrap();
            let y = concat_channels(&mut rec, &at, &bt, "cat").unwrap();
            rec.finish().unwrap().0.run(&gpu).unwrap();
            assert_eq!(y.shape, vec![3, 9, 2, 3, 7]);
            assert_close(&y.read_f32(&gpu).unwrap(), &concat_ref(&a, &b, 3), 0.0, 0.0, &format!("concat {dtype:?}"));
        }
    }
}
