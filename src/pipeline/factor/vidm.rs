//! VIDM as an [`Inpainter`]: the engine with its DDIM settings.

use crate::pipeline::factor::inpainter::Inpainter;
use crate::pipeline::factor::FactorError;
use crate::pipeline::preprocess::{PreparedFrame, Rgb8};
use crate::pipeline::Engine;
use crate::rng::Normal;
use crate::sampler::NoiseInput;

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
