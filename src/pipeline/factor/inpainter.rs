//! What fills the agent's pixels: VIDM (the engine), or the weight-free temporal baseline.

use crate::gpu::{AdapterRequest, Gpu, GpuError, Program, Recorder, Tensor};
use crate::ops::temporal::temporal_fill;
use crate::pipeline::factor::{FactorError, Mask};
use crate::pipeline::preprocess::{PreparedFrame, Rgb8, CHANNELS};
use crate::pipeline::Engine;
use crate::rng::Normal;
use crate::sampler::NoiseInput;
use std::collections::HashMap;
use std::sync::Arc;

/// Inpaints target frames from their context frames. `Send`, so a factorizer can move to a worker thread.
pub trait Inpainter: Send {
    /// Short id for files and logs: `vidm`, `temporal-baseline`.
    fn name(&self) -> &'static str;
    /// One line for people: what it is and how it runs.
    fn describe(&self) -> String;
    /// Side of the square frames it takes.
    fn image_size(&self) -> usize;
    /// Frames per sample: context frames, then the target.
    fn frames_per_sample(&self) -> usize;
    /// The last frame of each order (`frames_per_sample` indices into `frames`, context oldest
    /// first) with its dilated mask filled in and its own pixels elsewhere. `progress(done, total)`.
    fn inpaint(
        &mut self,
        frames: &[PreparedFrame],
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Rgb8>, FactorError>;
}

/// DDIM settings of a VIDM run.
#[derive(Clone, Debug, PartialEq)]
pub struct Sampling {
    pub steps: usize,
    pub eta: f64,
    pub seed: u64,
    /// Targets sampled together.
    pub batch: usize,
}

impl Default for Sampling {
    /// The paper's 200 steps with eta 1; batches of 4 as in the authors' demo.
    fn default() -> Self {
        Sampling { steps: 200, eta: 1.0, seed: 0, batch: 4 }
    }
}

pub struct VidmInpainter {
    engine: Engine,
    sampling: Sampling,
}

impl VidmInpainter {
    pub fn new(engine: Engine, sampling: Sampling) -> VidmInpainter {
        VidmInpainter { engine, sampling }
    }

    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// One row's noise (x_T, then every step's draw) from the seed, repeated for every row, so a
    /// frame's result does not depend on its batch, and whole clips and streams agree.
    fn shared_noise(&self, rows: usize, steps: usize) -> NoiseInput {
        let row = self.engine.cfg.unet.out_channels * self.engine.cfg.latent_size().pow(2);
        let mut rng = Normal::new(self.sampling.seed);
        let x_t = rng.fill(row);
        let noise = rng.fill(steps * row);
        NoiseInput::Given { x_t: x_t.repeat(rows), noise: noise.chunks_exact(row).flat_map(|step| step.repeat(rows)).collect() }
    }
}

impl Inpainter for VidmInpainter {
    fn name(&self) -> &'static str {
        "vidm"
    }

    fn describe(&self) -> String {
        let s = &self.sampling;
        format!("VIDM, {} DDIM steps, eta {}, seed {}", s.steps, s.eta, s.seed)
    }

    fn image_size(&self) -> usize {
        self.engine.cfg.image_size()
    }

    fn frames_per_sample(&self) -> usize {
        self.engine.cfg.unet.frames
    }

    fn inpaint(
        &mut self,
        frames: &[PreparedFrame],
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Rgb8>, FactorError> {
        let Sampling { steps, eta, batch, .. } = self.sampling;
        let schedule_len = self.engine.schedule(steps, eta)?.len();
        let mut encoded = vec![Vec::new(); frames.len()];
        for &f in orders.iter().flatten() {
            if encoded[f].is_empty() {
                encoded[f] = self.engine.encode(&frames[f].hand_image())?;
            }
        }
        // Chunks the engine runs whole (its binding limits may allow less than `batch`).
        let fit = self.engine.batch_that_fits(batch.max(1).min(orders.len().max(1)), schedule_len)?;
        let chunks: Vec<&[Vec<usize>]> = orders.chunks(fit).collect();
        let total = chunks.len() * schedule_len;
        let mut out = Vec::with_capacity(orders.len());
        for (i, chunk) in chunks.into_iter().enumerate() {
            let noise = self.shared_noise(chunk.len(), schedule_len);
            let rows = self
                .engine
                .inpaint_orders(frames, &encoded, chunk.to_vec(), steps, eta, noise, &mut |s| progress(i * schedule_len + s, total))?;
            out.extend(rows.into_iter().map(|r| r.result));
        }
        Ok(out)
    }
}

/// The temporal fill recorded for one batch size, with its input and output tensors.
struct FillProgram {
    program: Program,
    frames: Tensor,
    masks: Tensor,
    out: Tensor,
}

/// The weight-free baseline (not VIDM): each masked pixel of the target takes the value of the
/// nearest context frame that shows it (same position; no motion compensation), and what no frame
/// shows is filled smoothly from its border (a harmonic fill). WGSL kernels, `ops::temporal`.
pub struct TemporalInpainter {
    gpu: Arc<Gpu>,
    size: usize,
    frames_per_sample: usize,
    /// Red-black Gauss-Seidel sweeps per pyramid level.
    pub sweeps: usize,
    /// Targets filled per submit.
    pub batch: usize,
    programs: HashMap<usize, FillProgram>,
}

impl TemporalInpainter {
    /// Takes `size` x `size` frames, 4 per sample (as VIDM).
    pub fn new(adapter: &AdapterRequest, size: usize) -> Result<TemporalInpainter, GpuError> {
        Ok(TemporalInpainter::on(Gpu::new(adapter)?, size))
    }

    pub fn on(gpu: Arc<Gpu>, size: usize) -> TemporalInpainter {
        TemporalInpainter { gpu, size, frames_per_sample: 4, sweeps: 8, batch: 8, programs: HashMap::new() }
    }

    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    fn program(&mut self, rows: usize) -> Result<&FillProgram, GpuError> {
        if !self.programs.contains_key(&rows) {
            let (t, s) = (self.frames_per_sample, self.size);
            let frames = Tensor::zeros(&self.gpu, &[rows, t, CHANNELS, s, s], "temporal.frames")?;
            let masks = Tensor::zeros(&self.gpu, &[rows, t, s, s], "temporal.masks")?;
            let mut rec = Recorder::new(&self.gpu);
            let out = temporal_fill(&mut rec, &frames, &masks, self.sweeps, "temporal")?;
            let program = rec.finish().0;
            self.programs.insert(rows, FillProgram { program, frames, masks, out });
        }
        Ok(&self.programs[&rows])
    }
}

impl Inpainter for TemporalInpainter {
    fn name(&self) -> &'static str {
        "temporal-baseline"
    }

    fn describe(&self) -> String {
        "temporal baseline (not VIDM)".into()
    }

    fn image_size(&self) -> usize {
        self.size
    }

    fn frames_per_sample(&self) -> usize {
        self.frames_per_sample
    }

    fn inpaint(
        &mut self,
        frames: &[PreparedFrame],
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Rgb8>, FactorError> {
        let plane = self.size * self.size;
        let chunks: Vec<&[Vec<usize>]> = orders.chunks(self.batch.max(1)).collect();
        let total = chunks.len();
        let mut out = Vec::with_capacity(orders.len());
        for (i, chunk) in chunks.into_iter().enumerate() {
            let slots = || chunk.iter().flatten().map(|&f| &frames[f]);
            let chw: Vec<f32> = slots()
                .flat_map(|f| (0..CHANNELS).flat_map(move |c| f.rgb.data.chunks_exact(CHANNELS).map(move |p| f32::from(p[c]))))
                .collect();
            let masks: Vec<f32> =
                slots().flat_map(|f| Mask::from_image(&f.mask).data.into_iter().map(|m| f32::from(u8::from(m)))).collect();
            let gpu = self.gpu.clone();
            let fill = self.program(chunk.len())?;
            fill.frames.write_f32(&gpu, &chw);
            fill.masks.write_f32(&gpu, &masks);
            fill.program.run(&gpu)?;
            let values = fill.out.read_f32(&gpu)?;
            for row in values.chunks_exact(CHANNELS * plane) {
                let data =
                    (0..plane).flat_map(|p| (0..CHANNELS).map(move |c| row[c * plane + p].round().clamp(0.0, 255.0) as u8)).collect();
                out.push(Rgb8 { width: self.size, height: self.size, data });
            }
            progress(i + 1, total);
        }
        Ok(out)
    }
}
