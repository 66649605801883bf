//! The per-step kernels around the U-Net (shaders/sampler.wgsl): input assembly and the DDIM update.
//! `step` is the host-written step buffer: a [`StepScalars`], then the timestep embedding.

use super::u32_of;
use crate::gpu::{grid_1d, Cost, FamilyLayout, GpuError, Kernel, KernelParams, Recorder, Tensor};

crate::kernel_params! {
    /// shaders/sampler.wgsl `Params`.
    pub struct SamplerParams mirrors "sampler"::Params {
        batch: u32,
        frames: u32,
        latent: u32,
        cond: u32,
        plane: u32,
    }
}

crate::kernel_params! {
    /// The scalars of one DDIM step as the reference's float32 `torch.full` tensors hold them, and
    /// the head of the per-step buffer the GPU reads (shaders/sampler.wgsl `Step`); the timestep
    /// embedding follows at word [`StepScalars::WORDS`]. `sampler::DdimSchedule::step` fills it.
    pub struct StepScalars mirrors "sampler"::Step {
        /// The DDPM timestep given to the U-Net.
        t: f32,
        sqrt_one_minus_a: f32,
        sqrt_a: f32,
        sqrt_a_prev: f32,
        /// sqrt(1 - a_prev - sigma^2)
        dir: f32,
        sigma: f32,
        /// Iteration number: which noise draw this step adds.
        index: u32,
    }
}

impl StepScalars {
    /// Words before the timestep embedding in the step buffer.
    pub const WORDS: usize = std::mem::size_of::<StepScalars>() / 4;

    /// The step buffer's bytes: the header, then `temb`.
    pub fn with_embedding(&self, temb: &[f32]) -> Vec<u8> {
        let mut bytes = bytemuck::bytes_of(self).to_vec();
        bytes.extend_from_slice(bytemuck::cast_slice(temb));
        bytes
    }

    /// One element of the update, in the reference's f32 expression order (the CPU reference of
    /// `ddim_step`).
    pub fn update(&self, x: f32, eps: f32, z: f32) -> f32 {
        let x0 = (x - self.sqrt_one_minus_a * eps) / self.sqrt_a;
        self.sqrt_a_prev * x0 + self.dir * eps + self.sigma * z
    }
}

pub mod binding {
    crate::kernel_bindings! { STEP = 1 => step, A = 2 => a, B = 3 => b, Y = 4 => y }
}

pub const LAYOUT: FamilyLayout =
    FamilyLayout { family: "sampler", structs: &[SamplerParams::LAYOUT, StepScalars::LAYOUT], bindings: binding::ALL };

/// xc (B, latent + cond_ch, T, h, w) from x (B, latent, h, w) and cond (B, T, cond_ch, h, w).
pub fn assemble_input(rec: &mut Recorder, x: &Tensor, cond: &Tensor, label: &str) -> Result<Tensor, GpuError> {
    let (b, latent, h, w) = (x.shape[0], x.shape[1], x.shape[2], x.shape[3]);
    let (frames, cond_ch) = (cond.shape[1], cond.shape[2]);
    assert_eq!(cond.shape, vec![b, frames, cond_ch, h, w], "{label}: cond");
    let y = rec.alloc(&[b, latent + cond_ch, frames, h, w], label)?;
    let params =
        SamplerParams { batch: u32_of(b), frames: u32_of(frames), latent: u32_of(latent), cond: u32_of(cond_ch), plane: u32_of(h * w) };
    let bindings = [(binding::A, x), (binding::B, cond), (binding::Y, &y)];
    rec.dispatch(
        &Kernel::new("sampler", "assemble_input").ty("A_T", x.dtype).ty("B_T", cond.dtype).ty("Y_T", y.dtype),
        label,
        &params,
        &bindings,
        grid_1d(y.numel(), 64),
        Cost::of(0.0, h * w, &[x, cond], &[&y]),
    )?;
    Ok(y)
}

/// x <- DDIM update of x with eps and noise[step index] (in place).
pub fn ddim_step(rec: &mut Recorder, step: &Tensor, x: &Tensor, eps: &Tensor, noise: &Tensor, label: &str) -> Result<(), GpuError> {
    assert_eq!(x.shape, eps.shape, "{label}: eps");
    assert_eq!(noise.shape[1..], x.shape[..], "{label}: noise {:?} for x {:?}", noise.shape, x.shape);
    let (b, latent) = (x.shape[0], x.shape[1]);
    let params = SamplerParams { batch: u32_of(b), frames: 1, latent: u32_of(latent), cond: 0, plane: u32_of(x.numel() / (b * latent)) };
    let bindings = [(binding::STEP, step), (binding::A, eps), (binding::B, noise), (binding::Y, x)];
    // One noise draw of the steps' and the header of the step buffer are read.
    let mut cost = Cost::of(0.0, x.numel() / (b * latent), &[eps, x], &[x]);
    cost.bytes_read += (x.numel() * noise.dtype.size() + std::mem::size_of::<StepScalars>()) as f64;
    rec.dispatch(
        &Kernel::new("sampler", "ddim_step").ty("A_T", eps.dtype).ty("B_T", noise.dtype).ty("Y_T", x.dtype),
        label,
        &params,
        &bindings,
        grid_1d(x.numel(), 64),
        cost,
    )?;
    Ok(())
}

pub fn assemble_input_ref(x: &[f32], cond: &[f32], batch: usize, latent: usize, frames: usize, cond_ch: usize) -> Vec<f32> {
    let plane = x.len() / (batch * latent);
    let mut out = Vec::with_capacity(batch * (latent + cond_ch) * frames * plane);
    for b in 0..batch {
        for c in 0..latent + cond_ch {
            for f in 0..frames {
                for s in 0..plane {
                    out.push(if c < latent {
                        x[(b * latent + c) * plane + s]
                    } else {
                        cond[((b * frames + f) * cond_ch + c - latent) * plane + s]
                    });
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::DType;
    use crate::ops::testing::{assert_close, dtypes, gpu, random, stored, upload};

    /// x, cond and noise are f32 whatever the U-Net's activation type: xc is stored in it, eps read from it.
    #[test]
    fn assemble_and_step() {
        for dtype in dtypes(&gpu()) {
            assemble_and_step_with(dtype);
        }
    }

    fn assemble_and_step_with(dtype: DType) {
        let gpu = gpu();
        let mut rec = Recorder::new(&gpu).with_activations(dtype);
        let (b, latent, frames, cond_ch, h, w, steps) = (2, 3, 4, 4, 5, 3, 3);
        let x = random(b * latent * h * w, 71);
        let cond = random(b * frames * cond_ch * h * w, 72);
        let (et, eps) = upload(&gpu, &random(x.len(), 73), &[b, latent, h, w], dtype).unwrap();
        let noise = random(steps * x.len(), 74);
        let scalars = StepScalars { t: 501.0, sqrt_one_minus_a: 0.9, sqrt_a: 0.43, sqrt_a_prev: 0.45, dir: 0.8, sigma: 0.2, index: 2 };
        let step = Tensor::from_bytes(&gpu, &scalars.with_embedding(&[]), &[StepScalars::WORDS], DType::F32, "step").unwrap();
        let xt = Tensor::from_f32(&gpu, &x, &[b, latent, h, w], "x").unwrap();
        let ct = Tensor::from_f32(&gpu, &cond, &[b, frames, cond_ch, h, w], "cond").unwrap();
        let nt = Tensor::from_f32(&gpu, &noise, &[steps, b, latent, h, w], "noise").unwrap();
        let xc = assemble_input(&mut rec, &xt, &ct, "xc").unwrap();
        ddim_step(&mut rec, &step, &xt, &et, &nt, "ddim").unwrap();
        rec.finish().unwrap().0.run(&gpu).unwrap();
        assert_close(
            &xc.read_f32(&gpu).unwrap(),
            &stored(&assemble_input_ref(&x, &cond, b, latent, frames, cond_ch), dtype),
            0.0,
            0.0,
            "assemble",
        );
        let n = x.len();
        let want: Vec<f32> = (0..n).map(|i| scalars.update(x[i], eps[i], noise[2 * n + i])).collect();
        assert_close(&xt.read_f32(&gpu).unwrap(), &want, 1e-6, 1e-6, &format!("ddim step, eps {dtype:?}"));
    }
}
