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

/// The engine request of `orders` of `frames` (named by `keys` for the engine's kept latents), with
/// `cancel` polled between steps; [`sample_rows`] gives it its sampling.
pub(super) fn rows_request<'a>(
    frames: &'a [PreparedFrame],
    keys: Option<FrameKeys>,
    orders: &[Vec<usize>],
    cancel: Option<&Cancel>,
) -> InpaintRequest<'a> {
    InpaintRequest { cancel: cancel.cloned(), keys, ..InpaintRequest::new(frames, orders.to_vec()) }
}

/// One engine request for all rows of `request` with `sampling`; each row's noise is the seed's
/// one-row draw, so a frame's result does not depend on its batch. The run's report is added to
/// `report`.
pub(super) fn sample_rows(
    engine: &mut Engine,
    sampling: &Sampling,
    report: &mut Option<RunReport>,
    request: InpaintRequest,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<Rgb8>, InpaintError> {
    let Sampling { steps, eta, seed, batch } = *sampling;
    let request = InpaintRequest { steps, eta, noise: Noise::SharedSeed(seed), max_batch: Some(batch.max(1)), ..request };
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
        sample_rows(&mut self.engine, &self.sampling, &mut self.report, rows_request(frames, None, orders, cancel), progress)
    }

    fn inpaint_keyed(
        &mut self,
        frames: &[PreparedFrame],
        keys: FrameKeys,
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
        cancel: Option<&Cancel>,
    ) -> Result<Vec<Rgb8>, InpaintError> {
        sample_rows(&mut self.engine, &self.sampling, &mut self.report, rows_request(frames, Some(keys), orders, cancel), progress)
    }

    fn take_report(&mut self) -> Option<RunReport> {
        self.report.take()
    }
}
