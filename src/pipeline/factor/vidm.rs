//! VIDM as an [`Inpainter`]: the engine with its DDIM settings.

use crate::pipeline::cancel::Cancel;
use crate::pipeline::engine::{FrameKeys, InpaintRequest, Noise, RunReport};
use crate::pipeline::factor::inpainter::{InpaintError, Inpainter};
use crate::pipeline::image::Rgb8;
use crate::pipeline::preprocess::PreparedFrame;
use crate::pipeline::Engine;

/// DDIM settings of a VIDM run.
#[derive(Clone, Debug, PartialEq)]
pub struct Sampling {
    pub steps: usize,
    pub eta: f64,
    pub seed: u64,
    /// Targets sampled together.
    pub batch: usize,
}

/// One engine request for all `orders` with `sampling`; each row's noise is the seed's one-row
/// draw, so a frame's result does not depend on its batch. The run's report is added to `report`;
/// `cancel` is polled between steps; `keys` name the frames for the engine's kept latents.
pub(super) fn sample_rows(
    engine: &mut Engine,
    sampling: &Sampling,
    report: &mut Option<RunReport>,
    frames: &[PreparedFrame],
    keys: Option<FrameKeys>,
    orders: &[Vec<usize>],
    progress: &mut dyn FnMut(usize, usize),
    cancel: Option<&Cancel>,
) -> Result<Vec<Rgb8>, InpaintError> {
    let Sampling { steps, eta, seed, batch } = *sampling;
    let request = InpaintRequest {
        steps,
        eta,
        noise: Noise::SharedSeed(seed),
        max_batch: Some(batch.max(1)),
        cancel: cancel.cloned(),
        keys,
        ..InpaintRequest::new(frames, orders.to_vec())
    };
    let (rows, run) = engine.run(&request, progress)?;
    report.get_or_insert_with(RunReport::default).absorb(&run);
    Ok(rows.into_iter().map(|r| r.result).collect())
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
    report: Option<RunReport>,
}

impl VidmInpainter {
    pub fn new(engine: Engine, sampling: Sampling) -> VidmInpainter {
        VidmInpainter { engine, sampling, report: None }
    }

    pub fn engine(&self) -> &Engine {
        &self.engine
    }
}

impl Inpainter for VidmInpainter {
    fn name(&self) -> &'static str {
        "vidm"
    }

    fn adapter(&self) -> Option<String> {
        Some(self.engine.gpu.device.describe())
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

    /// One engine request for all orders; each row's noise is the seed's one-row draw, so a
    /// frame's result does not depend on its batch, and whole clips and streams agree.
    fn inpaint(
        &mut self,
        frames: &[PreparedFrame],
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
        cancel: Option<&Cancel>,
    ) -> Result<Vec<Rgb8>, InpaintError> {
        sample_rows(&mut self.engine, &self.sampling, &mut self.report, frames, None, orders, progress, cancel)
    }

    fn inpaint_keyed(
        &mut self,
        frames: &[PreparedFrame],
        keys: FrameKeys,
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
        cancel: Option<&Cancel>,
    ) -> Result<Vec<Rgb8>, InpaintError> {
        sample_rows(&mut self.engine, &self.sampling, &mut self.report, frames, Some(keys), orders, progress, cancel)
    }

    fn take_report(&mut self) -> Option<RunReport> {
        self.report.take()
    }
}
