//! VQ nearest-codebook quantisation and the segmenter's per-pixel argmax (shaders/quantize.wgsl).

use super::u32_of;
use crate::gpu::{grid_1d, Cost, FamilyLayout, GpuError, Kernel, KernelParams, Recorder, Tensor};

crate::kernel_params! {
    /// shaders/quantize.wgsl `Params`.
    pub struct QuantizeParams mirrors "quantize"::Params {
        positions: u32,
        codes: u32,
        channels: u32,
        plane: u32,
        /// 1.0, read at run time so that the compiler cannot fold z + (e - z) into e.
        one: f32,
    }
}

pub mod binding {
    crate::kernel_bindings! { Z = 1 => z, CODEBOOK = 2 => codebook, INDICES = 3 => indices, ZQ = 4 => zq }
}

pub const LAYOUT: FamilyLayout = FamilyLayout { family: "quantize", structs: &[QuantizeParams::LAYOUT], bindings: binding::ALL };

/// Returns (indices [B*h*w] u32, z_q shaped like z) for z (B, C, h, w) and a [codes, C] codebook.
pub fn quantize(rec: &mut Recorder, z: &Tensor, codebook: &Tensor, label: &str) -> Result<(Tensor, Tensor), GpuError> {
    let (b, c) = (z.shape[0], z.shape[1]);
    let plane: usize = z.shape[2..].iter().product();
    assert_eq!(codebook.shape[1], c, "{label}: codebook width");
    assert!(c <= 8, "{label}: at most 8 latent channels");
    let indices = rec.alloc_u32(&[b * plane], &format!("{label}.indices"))?;
    let zq = rec.alloc(&z.shape, label)?;
    let params = QuantizeParams {
        positions: u32_of(b * plane),
        codes: u32_of(codebook.shape[0]),
        channels: u32_of(c),
        plane: u32_of(plane),
        one: 1.0,
    };
    let bindings = [(binding::Z, z), (binding::CODEBOOK, codebook), (binding::INDICES, &indices), (binding::ZQ, &zq)];
    let cost = Cost::of(2.0 * (b * plane * codebook.shape[0] * c) as f64, plane, &[z, codebook], &[&indices, &zq]);
    rec.dispatch(&Kernel::new("quantize", "quantize"), label, &params, &bindings, grid_1d(b * plane, 64), cost)?;
    Ok((indices, zq))
}

/// The class of highest logit at each position of (B, classes, ...) logits: u32 [B * positions]
/// (the first on ties, as `torch.argmax`).
pub fn argmax_channels(rec: &mut Recorder, logits: &Tensor, label: &str) -> Result<Tensor, GpuError> {
    let (b, c) = (logits.shape[0], logits.shape[1]);
    let plane: usize = logits.shape[2..].iter().product();
    assert_eq!(logits.dtype, crate::gpu::DType::F32, "{label}: f32 logits");
    let indices = rec.alloc_u32(&[b * plane], label)?;
    let params = QuantizeParams { positions: u32_of(b * plane), codes: 0, channels: u32_of(c), plane: u32_of(plane), one: 1.0 };
    let bindings = [(binding::Z, logits), (binding::INDICES, &indices)];
    let cost = Cost::of((b * plane * c) as f64, plane, &[logits], &[&indices]);
    rec.dispatch(&Kernel::new("quantize", "argmax_channels"), label, &params, &bindings, grid_1d(b * plane, 64), cost)?;
    Ok(indices)
}

pub fn argmax_channels_ref(logits: &[f32], batch: usize, classes: usize) -> Vec<u32> {
    let plane = logits.len() / (batch * classes);
    (0..batch * plane)
        .map(|i| {
            let at = |c: usize| logits[((i / plane) * classes + c) * plane + i % plane];
            (1..classes).fold(0, |best, c| if at(c) > at(best) { c } else { best }) as u32
        })
        .collect()
}

/// CPU reference with the same f32 distance expression; first index wins ties.
pub fn quantize_ref(z: &[f32], batch: usize, c: usize, codebook: &[f32]) -> Vec<u32> {
    let plane = z.len() / (batch * c);
    let codes = codebook.len() / c;
    (0..batch * plane)
        .map(|i| {
            let v: Vec<f32> = (0..c).map(|ch| z[((i / plane) * c + ch) * plane + i % plane]).collect();
            let zz = v.iter().fold(0.0f32, |a, x| a + x * x);
            let dist = |k: usize| {
                let e = &codebook[k * c..(k + 1) * c];
                let ee = e.iter().fold(0.0f32, |a, x| a + x * x);
                let ze = v.iter().zip(e).fold(0.0f32, |a, (x, y)| a + x * y);
                (zz + ee) - 2.0 * ze
            };
            (0..codes).fold(0, |best, k| if dist(k) < dist(best) { k } else { best }) as u32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testing::{gpu, random};

    #[test]
    fn quantize_picks_nearest_and_lowest_on_ties() {
        let gpu = gpu();
        let mut rec = Recorder::new(&gpu);
        let (b, c, h, w, codes) = (2, 3, 5, 7, 37);
        let mut codebook = random(codes * c, 51);
        // Codes 7 and 20 are identical: the lower index must win.
        let dup: Vec<f32> = codebook[7 * c..8 * c].to_vec();
        codebook[20 * c..21 * c].copy_from_slice(&dup);
        let mut z: Vec<f32> = random(b * c * h * w, 52).iter().map(|v| v * 2.0).collect();
        for ch in 0..c {
            z[ch * h * w] = dup[ch];
        }
        let zt = Tensor::from_f32(&gpu, &z, &[b, c, h, w], "z").unwrap();
        let cb = Tensor::from_f32(&gpu, &codebook, &[codes, c], "cb").unwrap();
        let (idx, zq) = quantize(&mut rec, &zt, &cb, "q").unwrap();
        rec.finish().unwrap().0.run(&gpu).unwrap();
        let got = idx.read_u32(&gpu).unwrap();
        assert_eq!(got, quantize_ref(&z, b, c, &codebook));
        assert_eq!(got[0], 7);
        let zq = zq.read_f32(&gpu).unwrap();
        for (i, &k) in got.iter().enumerate() {
            for ch in 0..c {
                let at = ((i / (h * w)) * c + ch) * h * w + i % (h * w);
                assert_eq!(zq[at], z[at] + (codebook[k as usize * c + ch] - z[at]));
            }
        }
    }

    #[test]
    fn argmax_over_odd_class_counts_takes_the_first_on_ties() {
        let gpu = gpu();
        for (b, classes, h, w) in [(2, 21, 5, 7), (1, 2, 9, 3), (1, 1, 3, 3)] {
            let mut rec = Recorder::new(&gpu);
            let mut logits = random(b * classes * h * w, 53);
            // Position 0: classes 0 and the last tie at the maximum.
            logits[0] = 10.0;
            logits[(classes - 1) * h * w] = 10.0;
            let lt = Tensor::from_f32(&gpu, &logits, &[b, classes, h, w], "logits").unwrap();
            let idx = argmax_channels(&mut rec, &lt, "argmax").unwrap();
            rec.finish().unwrap().0.run(&gpu).unwrap();
            let got = idx.read_u32(&gpu).unwrap();
            assert_eq!(got, argmax_channels_ref(&logits, b, classes), "{classes} classes");
            assert_eq!(got[0], 0);
        }
    }
}
