//! Why the engine could not be built or could not run a request.

use crate::gpu::GpuError;
use crate::model::config::ConfigError;
use crate::model::weights::WeightsError;
use crate::setting::{Setting, Worded, Words};
use std::fmt;

#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("{origin}: alphas_cumprod has shape {shape:?}, the config has {timesteps} timesteps")]
    ScheduleBuffer { origin: String, shape: Vec<usize>, timesteps: usize },
    #[error("{}", self.in_words(Words::Rust))]
    NoShaderF16 { adapter: String },
    #[error(transparent)]
    Limit(#[from] crate::limits::LimitError),
    #[error(transparent)]
    DdimSchedule(#[from] crate::sampler::DdimScheduleError),
    #[error("frame {frame} is {width}x{height}, the model takes {size}x{size}")]
    FrameSize { frame: usize, width: usize, height: usize, size: usize },
    /// `what` names the image: its file, or the request's images.
    #[error(
        "{what} is {width}x{height}; the LDM model takes sides that are multiples of {multiple} (pad or crop it first: \
         padding changes what the model sees, so it is not done silently)"
    )]
    SideMultiple { what: String, width: usize, height: usize, multiple: usize },
    #[error("{}", self.in_words(Words::Rust))]
    SizeMultiple { size: usize, multiple: usize, below: usize, above: usize },
    #[error("frame {frame} is {width}x{height}, frame 0 {width0}x{height0}: one request takes images of one size")]
    MixedSizes { frame: usize, width: usize, height: usize, width0: usize, height0: usize },
    #[error("frame {frame} is {width}x{height}, its mask {mask_width}x{mask_height}")]
    MaskSize { frame: usize, width: usize, height: usize, mask_width: usize, mask_height: usize },
    #[error("the LDM single-frame inpainter needs an LDM config (cond_stage_key: masked_image); this one is {kind}")]
    NotLdm { kind: &'static str },

    #[error(
        "row {row}: frame order {order:?} must be {per_sample} indices into the {frames} frames (the model takes {per_sample} frames)"
    )]
    Order { row: usize, order: Vec<usize>, per_sample: usize, frames: usize },
    #[error("max_batch 0: at least one row must be sampled at a time")]
    ZeroBatch,
    #[error("the given noise has {x_t} x_T and {noise} noise values; {rows} row(s) of {steps} steps need {want_x_t} and {want_noise}")]
    NoiseShape { x_t: usize, noise: usize, rows: usize, steps: usize, want_x_t: usize, want_noise: usize },
    #[error(transparent)]
    Sampler(#[from] crate::sampler::SamplerError),
    /// The request's [`crate::pipeline::cancel::Cancel`] was requested between two work units (frame
    /// encodings and DDIM steps; the temporal baseline's batches).
    #[error("cancelled by the caller ({done} of {total} {unit} done)")]
    Cancelled { done: usize, total: usize, unit: &'static str },
    #[error("{}", self.in_words(Words::Rust))]
    NonFinite { precision: super::Precision },
}

impl Worded for EngineError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EngineError::Limit(e) => e.write_in(words, f),
            EngineError::DdimSchedule(e) => e.write_in(words, f),
            EngineError::NoShaderF16 { adapter } => write!(
                f,
                "{} needs an adapter with SHADER_F16; {adapter} has none (use {})",
                Setting::Precision.given(words, "f16"),
                Setting::Precision.given(words, "f32")
            ),
            EngineError::SizeMultiple { size, multiple, below, above } => write!(
                f,
                "{}: the LDM model takes frame sides that are multiples of {multiple} (e.g. {below} or {above})",
                Setting::Size.given(words, size)
            ),
            EngineError::NonFinite { precision } => match precision {
                super::Precision::F16 => write!(
                    f,
                    "the sampled latent has non-finite values: an f16 activation overflowed (|x| > 65504); run with {}",
                    Setting::Precision.given(words, "f32")
                ),
                super::Precision::F32 => write!(f, "the sampled latent has non-finite values: check the weights file"),
            },
            other => fmt::Display::fmt(other, f),
        }
    }
}
