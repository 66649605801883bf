//! The single-frame LDM inpainting baseline (CompVis inpainting_big) as an [`Inpainter`]: each
//! target on its own, no context frames (the paper's Tables 1-3 baseline, and what a still image
//! or the first frames of a stream need).

use crate::model::config::ModelKind;
use crate::pipeline::cancel::Cancel;
use crate::pipeline::engine::{EngineError, FrameKeys, RunReport};
use crate::pipeline::factor::inpainter::{InpaintError, Inpainter};
use crate::pipeline::factor::vidm::{rows_request, sample_rows, Sampling};
use crate::pipeline::image::Rgb8;
use crate::pipeline::preprocess::PreparedFrame;
use crate::pipeline::Engine;

pub struct LdmInpainter {
    engine: Engine,
    sampling: Sampling,
    size: usize,
    report: Option<RunReport>,
}

impl LdmInpainter {
    /// `engine` loaded with an LDM config; frames are `size` x `size` (a multiple of the config's
    /// [`crate::model::ModelConfig::side_multiple`]; 256 is what inpainting_big was trained at).
    pub fn new(mut engine: Engine, sampling: Sampling, size: usize) -> Result<LdmInpainter, InpaintError> {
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
        Ok(LdmInpainter { engine, sampling, size, report: None })
    }

    pub fn engine(&self) -> &Engine {
        &self.engine
    }
}

impl Inpainter for LdmInpainter {
    fn name(&self) -> &'static str {
        "ldm-single-frame"
    }

    fn adapter(&self) -> Option<String> {
        Some(self.engine.gpu.device.describe())
    }

    fn describe(&self) -> String {
        let s = &self.sampling;
        format!("LDM single-frame baseline (no context), {} DDIM steps, eta {}, seed {}", s.steps, s.eta, s.seed)
    }

    fn image_size(&self) -> usize {
        self.size
    }

    fn frames_per_sample(&self) -> usize {
        1
    }

    /// One engine request for all targets; each row's noise is the seed's one-row draw, so a
    /// frame's result does not depend on its batch.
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
