//! The DDIM loop on the device (§5.5). The whole step (input assembly, U-Net, update) is recorded
//! once per batch size; each iteration writes the step scalars and submits the same program.

use super::{DdimSchedule, StepScalars};
use crate::gpu::{DType, Gpu, GpuError, Program, Recorder, Recording, Tensor};
use crate::model::unet::{timestep_embedding, UNet};
use crate::model::weights::DeviceWeights;
use crate::ops::sampler::{assemble_input, ddim_step};
use std::ops::ControlFlow;
use std::sync::Arc;

/// What `DdimSampler::prepare` rejects: inputs of another batch, size or step count.
#[derive(Debug, thiserror::Error)]
pub enum SamplerError {
    #[error("cond has {got} values, the sampler expects {shape:?} ({want} values)")]
    Cond { got: usize, want: usize, shape: Vec<usize> },
    #[error("noise needs x_T of {x_shape:?} and noise of {noise_shape:?} ({want_x} and {want_noise} values), got {got_x} and {got_noise}")]
    Noise { x_shape: Vec<usize>, noise_shape: Vec<usize>, want_x: usize, want_noise: usize, got_x: usize, got_noise: usize },
}

/// Where x_T and the per-step noise come from.
pub enum NoiseInput {
    /// Drawn from `rng::Normal`: x_T first, then one (B, C, h, w) draw per step.
    Seed(u64),
    /// Given tensors: x_T (B, C, h, w) and noise (steps, B, C, h, w), as the fixtures record them.
    Given { x_t: Vec<f32>, noise: Vec<f32> },
}

impl NoiseInput {
    /// (x_T, noise) for a batch of `n` latent values and `steps` steps; given tensors as they are.
    pub fn draws(self, n: usize, steps: usize) -> (Vec<f32>, Vec<f32>) {
        match self {
            NoiseInput::Seed(seed) => {
                let mut rng = crate::rng::Normal::new(seed);
                (rng.fill(n), rng.fill(steps * n))
            }
            NoiseInput::Given { x_t, noise } => (x_t, noise),
        }
    }
}

/// Records one whole step: input assembly, the U-Net (reading the timestep embedding from `step`
/// after its header), the update of `x` in place.
fn record_step(
    rec: &mut Recorder,
    unet: &UNet,
    weights: &DeviceWeights,
    step: &Tensor,
    x: &Tensor,
    cond: &Tensor,
    noise: &Tensor,
) -> Result<(), GpuError> {
    let xc = assemble_input(rec, x, cond, "xc")?;
    let eps = unet.forward(rec, weights, step, StepScalars::WORDS, &xc)?;
    ddim_step(rec, step, x, &eps, noise, "ddim_step")
}

/// The step's inputs for `batch` rows of an `[h, w]` latent and `steps` iterations: (step buffer,
/// x, cond, noise), made by `make`.
fn step_inputs<E>(
    unet: &UNet,
    batch: usize,
    [h, w]: [usize; 2],
    steps: usize,
    mut make: impl FnMut(&[usize], &str) -> Result<Tensor, E>,
) -> Result<[Tensor; 4], E> {
    let cfg = &unet.cfg;
    let c = cfg.out_channels;
    Ok([
        make(&[StepScalars::WORDS + cfg.model_channels], "step")?,
        make(&[batch, c, h, w], "x")?,
        make(&[batch, cfg.frames, cfg.in_channels - c, h, w], "cond")?,
        make(&[steps, batch, c, h, w], "noise")?,
    ])
}

pub struct DdimSampler {
    gpu: Arc<Gpu>,
    pub batch: usize,
    pub steps: usize,
    latent: [usize; 3],
    program: Program,
    step: Tensor,
    x: Tensor,
    cond: Tensor,
    noise: Tensor,
    taps: Vec<(String, Tensor)>,
    temb_dim: usize,
    /// Bytes of activation buffers the recorded step uses (its whole memory plan).
    pub activation_bytes: u64,
}

impl DdimSampler {
    /// Records one step for `batch` rows of an `[h, w]` latent and `steps` iterations, the
    /// U-Net's activations stored as `activations` (x, cond and noise stay f32). `tap_every_op`
    /// keeps every op's output readable (the bisect mode).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        gpu: &Arc<Gpu>,
        unet: &UNet,
        weights: &DeviceWeights,
        batch: usize,
        [h, w]: [usize; 2],
        steps: usize,
        tap_every_op: bool,
        activations: DType,
    ) -> Result<DdimSampler, GpuError> {
        let cfg = &unet.cfg;
        let c = cfg.out_channels;
        let temb_dim = cfg.model_channels;
        let mut rec = Recorder::new(gpu).with_activations(activations);
        if tap_every_op {
            rec = rec.tapping_every_op();
        }
        let [step, x, cond, noise] = step_inputs(unet, batch, [h, w], steps, |shape, label| Tensor::zeros(gpu, shape, label))?;
        record_step(&mut rec, unet, weights, &step, &x, &cond, &noise)?;
        let (program, taps) = rec.finish()?;
        let activation_bytes = program.plan().bytes() + [&step, &x, &cond, &noise].iter().map(|t| t.bytes()).sum::<u64>();
        Ok(DdimSampler {
            gpu: gpu.clone(),
            batch,
            steps,
            latent: [c, h, w],
            program,
            step,
            x,
            cond,
            noise,
            taps,
            temb_dim,
            activation_bytes,
        })
    }

    /// One step's recording for `batch` rows of an `[h, w]` latent (its ops with their costs, and
    /// its memory plan) with nothing allocated: `weights` and the inputs may be placeholders
    /// (`Tensor::placeholder`).
    pub fn plan(
        gpu: &Gpu,
        unet: &UNet,
        weights: &DeviceWeights,
        batch: usize,
        latent: [usize; 2],
        activations: DType,
    ) -> Result<Recording, GpuError> {
        let mut rec = Recorder::new(gpu).with_activations(activations);
        let [step, x, cond, noise] =
            step_inputs(unet, batch, latent, 1, |shape, _| Ok::<_, GpuError>(Tensor::placeholder(shape, DType::F32)))?;
        record_step(&mut rec, unet, weights, &step, &x, &cond, &noise)?;
        rec.finish_plan()
    }

    pub fn dispatches(&self) -> usize {
        self.program.len()
    }

    /// GPU time per dispatch of one step (see `Program::profile`).
    pub fn profile(&self, gpu: &Gpu) -> Result<Option<Vec<(String, f64)>>, GpuError> {
        self.program.profile(gpu)
    }

    fn row_len(&self) -> usize {
        self.latent.iter().product()
    }

    /// Sets the conditioning (B, T, cond_ch, h, w) and x; draws or checks the noise.
    pub fn prepare(&self, cond: &[f32], noise: NoiseInput) -> Result<(), SamplerError> {
        if cond.len() != self.cond.numel() {
            return Err(SamplerError::Cond { got: cond.len(), want: self.cond.numel(), shape: self.cond.shape.clone() });
        }
        self.set_noise(noise)?;
        self.cond.write_f32(&self.gpu, cond);
        Ok(())
    }

    /// Sets x (to x_T) and the per-step noise; draws or checks them. The conditioning is left as it is.
    pub fn set_noise(&self, noise: NoiseInput) -> Result<(), SamplerError> {
        let n = self.batch * self.row_len();
        let (x_t, z) = noise.draws(n, self.steps);
        if x_t.len() != n || z.len() != self.steps * n {
            return Err(SamplerError::Noise {
                x_shape: self.x.shape.clone(),
                noise_shape: self.noise.shape.clone(),
                want_x: n,
                want_noise: self.steps * n,
                got_x: x_t.len(),
                got_noise: z.len(),
            });
        }
        self.x.write_f32(&self.gpu, &x_t);
        self.noise.write_f32(&self.gpu, &z);
        Ok(())
    }

    /// The conditioning input (B, T, cond_ch, h, w), for filling on the device.
    pub fn cond(&self) -> &Tensor {
        &self.cond
    }

    /// The latent x (B, C, h, w): x_T before the loop, the sample after it.
    pub fn x(&self) -> &Tensor {
        &self.x
    }

    /// Runs one recorded step with the given scalars (one submit).
    pub fn step(&self, scalars: &StepScalars) {
        self.step.write_bytes(&self.gpu, &scalars.with_embedding(&timestep_embedding(scalars.t, self.temb_dim)));
        Program::submit(&self.gpu, &[&self.program]);
    }

    /// All iterations of `schedule`; `progress(i)` after each submit. Returns the final x.
    pub fn run(&self, schedule: &DdimSchedule, progress: &mut dyn FnMut(usize)) -> Result<Vec<f32>, GpuError> {
        let _always_continues = self.iterate(schedule, &mut |i| {
            progress(i);
            ControlFlow::Continue(())
        })?;
        self.x.read_f32(&self.gpu)
    }

    /// [`Self::run`] leaving the final x on the device ([`Self::x`]). `after_step(i)` after each
    /// step; `Break` stops before the next one (x is then a partial sample: the caller discards it).
    pub fn iterate(
        &self,
        schedule: &DdimSchedule,
        after_step: &mut dyn FnMut(usize) -> ControlFlow<()>,
    ) -> Result<ControlFlow<()>, GpuError> {
        assert_eq!(schedule.len(), self.steps, "sampler recorded for {} steps", self.steps);
        for i in 0..self.steps {
            self.step(&schedule.step(i));
            self.gpu.wait()?;
            if after_step(i + 1).is_break() {
                return Ok(ControlFlow::Break(()));
            }
        }
        Ok(ControlFlow::Continue(()))
    }

    /// A tapped tensor by name (block outputs; every op in the bisect mode).
    pub fn tap(&self, name: &str) -> Option<&Tensor> {
        self.taps.iter().find(|(n, _)| n == name).map(|(_, t)| t)
    }

    pub fn taps(&self) -> &[(String, Tensor)] {
        &self.taps
    }
}
