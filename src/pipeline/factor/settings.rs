//! The factorizer `vidm factor`'s inpainter flags describe, as plain settings for front ends that
//! are not the command line (the C and Python bindings build theirs here).

use crate::gpu::AdapterRequest;
use crate::model::config::{ConfigError, ModelConfig, ModelKind};
use crate::pipeline::bundled::{BundledError, Example};
use crate::pipeline::engine::EngineError;
use crate::pipeline::factor::inpainter::{InpaintError, Inpainter};
use crate::pipeline::factor::ldm::LdmInpainter;
use crate::pipeline::factor::temporal::TemporalInpainter;
use crate::pipeline::factor::vidm::{Sampling, VidmInpainter};
use crate::pipeline::factor::Factorizer;
use crate::pipeline::segment::{SegmentError, Segmenter};
use crate::pipeline::{Engine, EngineOptions, Precision};
use std::path::PathBuf;

/// What inpaints.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum InpainterKind {
    #[default]
    Vidm,
    /// The weight-free temporal baseline.
    Temporal,
    /// The single-frame LDM baseline (CompVis inpainting_big: its weights and config).
    Ldm,
}

/// The segmenter that makes the masks from the frames (`--segmenter`, `--seg-size`, `--agent-class`).
#[derive(Clone, Debug)]
pub struct SegmenterSettings {
    /// A torchvision DeepLabV3 state dict.
    pub weights: PathBuf,
    /// The pre-processing's shorter side (torchvision's 520).
    pub size: usize,
    /// Agent classes; empty: the model's default (1 of 2 classes, 15 = person of 21).
    pub agent_classes: Vec<usize>,
}

/// A factorizer's settings; the defaults are `vidm factor`'s.
#[derive(Clone, Debug)]
pub struct FactorizerSettings {
    pub inpainter: InpainterKind,
    /// VIDM weights; None: the bundled tiny example model (and its config unless `config` is given).
    pub weights: Option<PathBuf>,
    /// The model's YAML config; None: embedded in the weights, else the built-in.
    pub config: Option<PathBuf>,
    pub adapter: AdapterRequest,
    pub precision: Precision,
    pub sampling: Sampling,
    /// Frame side of the temporal and LDM baselines (VIDM takes its model's).
    pub size: usize,
    /// None: the caller gives every frame's mask.
    pub segmenter: Option<SegmenterSettings>,
}

#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    /// A setting out of range (steps, eta, batch, size).
    #[error(transparent)]
    Limit(#[from] crate::limits::LimitError),
    #[error("weights are for VIDM; the temporal inpainter uses no weights")]
    WeightsForTemporal,
    #[error(transparent)]
    Bundled(#[from] BundledError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// The DDIM schedule of these steps and eta cannot be made.
    #[error("{0}")]
    Schedule(EngineError),
    #[error(transparent)]
    Inpaint(#[from] InpaintError),
    #[error("the LDM baseline needs its weights and config (CompVis inpainting_big's last.ckpt and config.yaml)")]
    LdmNeedsFiles,
    #[error("{0}: not an LDM config (cond_stage_key: masked_image); VIDM's config goes with the vidm inpainter")]
    NotLdmConfig(PathBuf),
    #[error("segmenter: {0}")]
    Segment(#[from] SegmentError),
}

impl SettingsError {
    /// Whether the settings themselves are wrong (rather than the files, the adapter or the GPU).
    pub fn is_argument(&self) -> bool {
        matches!(
            self,
            SettingsError::Limit(_)
                | SettingsError::WeightsForTemporal
                | SettingsError::Schedule(_)
                | SettingsError::LdmNeedsFiles
                | SettingsError::Segment(
                    SegmentError::AgentClassRequired { .. } | SegmentError::AgentClassOutOfRange { .. } | SegmentError::Size(_)
                )
        )
    }
}

impl Default for FactorizerSettings {
    /// VIDM with the paper's sampling (the bundled model), the temporal baseline at 256.
    fn default() -> Self {
        FactorizerSettings {
            inpainter: InpainterKind::Vidm,
            weights: None,
            config: None,
            adapter: AdapterRequest::default(),
            precision: Precision::F32,
            sampling: Sampling::default(),
            size: 256,
            segmenter: None,
        }
    }
}

impl FactorizerSettings {
    /// Loads the weights, opens the adapter and records the model's programs (slow: build once, reuse).
    pub fn build(&self) -> Result<Factorizer, SettingsError> {
        let s = &self.sampling;
        let flags = crate::limits::Flags {
            steps: Some(s.steps),
            eta: Some(s.eta),
            batch: Some(s.batch),
            size: Some(self.size),
            ..Default::default()
        };
        flags.check()?;
        let inpainter: Box<dyn Inpainter> = match self.inpainter {
            InpainterKind::Temporal if self.weights.is_some() => return Err(SettingsError::WeightsForTemporal),
            InpainterKind::Temporal => Box::new(TemporalInpainter::new(&self.adapter, self.size)?),
            InpainterKind::Vidm => {
                let (weights, config) = match &self.weights {
                    Some(w) => (w.clone(), self.config.clone()),
                    None => {
                        let example = Example::unpack()?;
                        (example.weights, self.config.clone().or(Some(example.config)))
                    }
                };
                let cfg = config.map(|c| ModelConfig::from_file(&c)).transpose()?;
                let options = EngineOptions { adapter: self.adapter.clone(), tap_every_op: false, precision: self.precision };
                let engine = Engine::from_file(&weights, cfg, &options)?;
                engine.schedule(s.steps, s.eta).map_err(SettingsError::Schedule)?;
                Box::new(VidmInpainter::new(engine, s.clone()))
            }
            InpainterKind::Ldm => {
                let (Some(weights), Some(config)) = (&self.weights, &self.config) else { return Err(SettingsError::LdmNeedsFiles) };
                let cfg = ModelConfig::from_file(config)?;
                if cfg.kind != ModelKind::Ldm {
                    return Err(SettingsError::NotLdmConfig(config.clone()));
                }
                let options = EngineOptions { adapter: self.adapter.clone(), tap_every_op: false, precision: self.precision };
                Box::new(LdmInpainter::new(Engine::from_file(weights, Some(cfg), &options)?, s.clone(), self.size)?)
            }
        };
        let factorizer = Factorizer::new(inpainter);
        let Some(seg) = &self.segmenter else { return Ok(factorizer) };
        let gpu = crate::gpu::Gpu::new(&self.adapter).map_err(|e| SettingsError::Segment(e.into()))?;
        Ok(factorizer.with_segmenter(Segmenter::open(gpu, &seg.weights, seg.size, &seg.agent_classes)?))
    }
}
