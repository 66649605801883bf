//! The diffusion models as an [`Inpainter`]: the engine with its DDIM settings, running VIDM (the
//! target with its context frames) or the single-frame LDM baseline (CompVis inpainting_big: each
//! target on its own, the paper's Tables 1-3 baseline). The config the engine was loaded with
//! decides which; everything else is the same request.

use crate::model::config::ModelKind;
use crate::pipeline::cancel::Cancel;
use crate::pipeline::engine::{EngineError, FrameKeys, InpaintRequest, Noise, RunReport};
use crate::pipeline::factor::inpainter::{InpaintError, Inpainter};
use crate::pipeline::factor::settings::InpainterKind;
use crate::pipeline::image::Rgb8;
use crate::pipeline::preprocess::PreparedFrame;
use crate::pipeline::Engine;

/// DDIM settings of a run.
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

pub struct DiffusionInpainter {
    engine: Engine,
    sampling: Sampling,
    /// Side of the square frames: VIDM's config's, the LDM's as recorded.
    size: usize,
    report: Option<RunReport>,
}

impl DiffusionInpainter {
    /// VIDM on `engine` (loaded with a VIDM config), at its config's frame size.
    pub fn vidm(engine: Engine, sampling: Sampling) -> DiffusionInpainter {
        let size = engine.cfg.image_size();
        DiffusionInpainter { engine, sampling, size, report: None }
    }

    /// The LDM baseline on `engine` (loaded with an LDM config); frames are `size` x `size` (a
    /// multiple of the config's [`crate::model::ModelConfig::side_multiple`]; 256 is what
    /// inpainting_big was trained at).
    pub fn ldm(mut engine: Engine, sampling: Sampling, size: usize) -> Result<DiffusionInpainter, InpaintError> {
        if engine.cfg.kind != ModelKind::Ldm {
            return Err(InpaintError::Engine(EngineError::NotLdm { kind: engine.cfg.kind.describe() }));
        }
        let m = engine.cfg.side_multiple();
        if size == 0 || !size.is_multiple_of(m) {
            let below = (size / m * m).max(m);
            return Err(EngineError::SizeMultiple { size, multiple: m, below, above: below.max(size.next_multiple_of(m)) }.into());
        }
        engine.record_for(size, size)?;
        engine.schedule(sampling.steps, sampling.eta)?;
        Ok(DiffusionInpainter { engine, sampling, size, report: None })
    }

    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// One engine request for all `orders` of `frames` (named by `keys` for the engine's kept
    /// latents); each row's noise is the seed's one-row draw, so a frame's result does not depend
    /// on its batch, and whole clips and streams agree. The run's report is added to the
    /// inpainter's; `cancel` is polled between steps.
    fn sample_rows(
        &mut self,
        frames: &[PreparedFrame],
        keys: Option<FrameKeys>,
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
        cancel: Option<&Cancel>,
    ) -> Result<Vec<Rgb8>, InpaintError> {
        let Sampling { steps, eta, seed, batch } = self.sampling;
        let request = InpaintRequest {
            steps,
            eta,
            noise: Noise::SharedSeed(seed),
            max_batch: Some(batch.max(1)),
            cancel: cancel.cloned(),
            keys,
            ..InpaintRequest::new(frames, orders.to_vec())
        };
        let (rows, run) = self.engine.run(&request, progress)?;
        self.report.get_or_insert_with(RunReport::default).absorb(&run);
        Ok(rows.into_iter().map(|r| r.result).collect())
    }
}

impl Inpainter for DiffusionInpainter {
    fn name(&self) -> &'static str {
        match self.engine.cfg.kind {
            ModelKind::Vidm => InpainterKind::Vidm.name(),
            ModelKind::Ldm => InpainterKind::Ldm.name(),
        }
    }

    fn adapter(&self) -> Option<String> {
        Some(self.engine.gpu.device.describe())
    }

    fn gpu(&self) -> Option<&std::sync::Arc<crate::gpu::Gpu>> {
        Some(&self.engine.gpu)
    }

    fn describe(&self) -> String {
        let s = &self.sampling;
        let model = match self.engine.cfg.kind {
            ModelKind::Vidm => "VIDM",
            ModelKind::Ldm => "LDM single-frame baseline (no context)",
        };
        format!("{model}, {} DDIM steps, eta {}, seed {}", s.steps, s.eta, s.seed)
    }

    fn image_size(&self) -> usize {
        self.size
    }

    /// VIDM's context frames and target; 1 for the LDM.
    fn frames_per_sample(&self) -> usize {
        self.engine.cfg.unet.frames
    }

    fn inpaint(
        &mut self,
        frames: &[PreparedFrame],
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
        cancel: Option<&Cancel>,
    ) -> Result<Vec<Rgb8>, InpaintError> {
        self.sample_rows(frames, None, orders, progress, cancel)
    }

    fn inpaint_keyed(
        &mut self,
        frames: &[PreparedFrame],
        keys: FrameKeys,
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
        cancel: Option<&Cancel>,
    ) -> Result<Vec<Rgb8>, InpaintError> {
        self.sample_rows(frames, Some(keys), orders, progress, cancel)
    }

    fn take_report(&mut self) -> Option<RunReport> {
        self.report.take()
    }

    /// The samplers of a full batch and of one row (a stream push, a clip's last target), compiled.
    fn warm_up(&mut self) -> Result<(), InpaintError> {
        let Sampling { steps, eta, batch, .. } = self.sampling;
        let batches = if batch > 1 { vec![batch, 1] } else { vec![1] };
        Ok(self.engine.warm_up(&batches, steps, eta)?)
    }
}
