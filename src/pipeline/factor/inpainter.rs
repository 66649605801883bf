//! What fills the agent's pixels: the trait that the diffusion models (`diffusion.rs`) and the
//! weight-free temporal baseline (`temporal.rs`) implement.

use crate::gpu::GpuError;
use crate::pipeline::cancel::Cancel;
use crate::pipeline::engine::{EngineError, FrameKeys, RunReport};
use crate::pipeline::image::Rgb8;
use crate::pipeline::preprocess::PreparedFrame;
use crate::setting::{Worded, Words};
use std::fmt;

/// Why an inpainter failed.
#[derive(Debug, thiserror::Error)]
pub enum InpaintError {
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    Limit(#[from] crate::limits::LimitError),
}

impl Worded for InpaintError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InpaintError::Engine(e) => e.write_in(words, f),
            InpaintError::Limit(e) => e.write_in(words, f),
            other => fmt::Display::fmt(other, f),
        }
    }
}

/// Inpaints target frames from their context frames. `Send`, so a factorizer can move to a worker thread.
pub trait Inpainter: Send {
    /// Short id for files and logs: its [`InpainterKind`](super::settings::InpainterKind)'s name,
    /// as every front end takes it (`vidm`, `temporal`, `ldm`).
    fn name(&self) -> &'static str;
    /// One line for people: what it is and how it runs.
    fn describe(&self) -> String;
    /// Side of the square frames it takes.
    fn image_size(&self) -> usize;
    /// Frames per sample: context frames, then the target.
    fn frames_per_sample(&self) -> usize;
    /// The last frame of each order (`frames_per_sample` indices into `frames`, context oldest
    /// first) with its dilated mask filled in and its own pixels elsewhere. `progress(done, total)`
    /// after each step; then a requested `cancel` stops it with `EngineError::Cancelled`.
    fn inpaint(
        &mut self,
        frames: &[PreparedFrame],
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
        cancel: Option<&Cancel>,
    ) -> Result<Vec<Rgb8>, InpaintError>;
    /// [`Self::inpaint`] of frames that later calls take again, named by `keys` (a stream's ring, a
    /// clip's window): an inpainter that encodes frames keeps their latents between calls, so each
    /// frame is encoded once. The results are [`Self::inpaint`]'s, bit for bit.
    fn inpaint_keyed(
        &mut self,
        frames: &[PreparedFrame],
        _keys: FrameKeys,
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
        cancel: Option<&Cancel>,
    ) -> Result<Vec<Rgb8>, InpaintError> {
        self.inpaint(frames, orders, progress, cancel)
    }
    /// Records and compiles what its requests will run, so the first request is as fast as the
    /// later ones (an inpainter with nothing to prepare does nothing).
    fn warm_up(&mut self) -> Result<(), InpaintError> {
        Ok(())
    }
    /// The device it runs on; None for one on no device.
    fn gpu(&self) -> Option<&std::sync::Arc<crate::gpu::Gpu>> {
        None
    }
    /// How the calls since the last `take_report` ran, for inpainters that run the engine.
    fn take_report(&mut self) -> Option<RunReport> {
        None
    }
    /// The device it runs on, for people (`vidm info`'s words); None for one on no device.
    fn adapter(&self) -> Option<String> {
        None
    }
}
