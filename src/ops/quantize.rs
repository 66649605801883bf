//! VQ nearest-codebook quantisation (shaders/quantize.wgsl).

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
}
