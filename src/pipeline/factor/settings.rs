//! The one description of a factorizer, for every front end: the CLI converts its flags into
//! [`FactorizerSettings`], the C ABI its `vidm_options`, the Python package its keywords, and all
//! of them build through [`FactorizerSettings::build`], so defaults and checks cannot drift.

use crate::gpu::tune::{SaveError, TableId};
use crate::gpu::{AdapterRequest, Gpu, GpuError, SchedulePolicy, TuneReport};
use crate::model::config::{ConfigError, ModelConfig, ModelKind};
use crate::model::parts::unet_kind;
use crate::model::weights::{open_weights, TensorSource, WeightsError};
use crate::pipeline::bundled::{BundledError, Example};
use crate::pipeline::engine::EngineError;
use crate::pipeline::factor::diffusion::{DiffusionInpainter, Sampling};
use crate::pipeline::factor::inpainter::{InpaintError, Inpainter};
use crate::pipeline::factor::temporal::TemporalInpainter;
use crate::pipeline::factor::{DotStyle, ErrorKind, Factorizer};
use crate::pipeline::preprocess::DEFAULT_DILATION;
use crate::pipeline::run_files::RunFiles;
use crate::pipeline::segment::{SegmentError, SegmentSize, Segmenter};
use crate::pipeline::{Engine, EngineOptions, Precision};
use crate::setting::{Setting, Worded, Words};
use std::fmt;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The frame rate of a clip that does not carry one (a frame folder, frames from memory).
pub const DEFAULT_FPS: f64 = 30.0;
/// The frame side of the temporal and LDM baselines (what inpainting_big was trained at).
pub const DEFAULT_BASELINE_SIZE: usize = 256;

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

impl InpainterKind {
    /// The names every front end takes ("vidm", "temporal", "ldm").
    pub const NAMES: [(&'static str, InpainterKind); 3] =
        [("vidm", InpainterKind::Vidm), ("temporal", InpainterKind::Temporal), ("ldm", InpainterKind::Ldm)];

    /// The inpainter named `name`, an unknown name an error naming the setting and the names.
    pub fn parse(name: &str) -> Result<InpainterKind, SettingsError> {
        parse_name(Setting::Inpainter, name, &Self::NAMES)
    }

    pub fn name(self) -> &'static str {
        name_of(self, &Self::NAMES)
    }

    /// The diffusion model this inpainter runs; None for the weight-free baseline.
    pub fn model(self) -> Option<ModelKind> {
        match self {
            InpainterKind::Vidm => Some(ModelKind::Vidm),
            InpainterKind::Ldm => Some(ModelKind::Ldm),
            InpainterKind::Temporal => None,
        }
    }
}

/// Where the diffusion model's weights come from.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum ModelWeights {
    /// The bundled tiny VIDM example (random weights: for trying the API, not for results).
    #[default]
    Bundled,
    /// The authors' `.ckpt`, a safetensors state dict, or CompVis inpainting_big's `last.ckpt`.
    File(PathBuf),
}

/// The segmenter that makes the masks from the frames (`--segmenter`, `--seg-size`, `--agent-class`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SegmenterSettings {
    /// A torchvision DeepLabV3 state dict.
    pub weights: PathBuf,
    /// The pre-processing's shorter side (torchvision's 520), named as the front end calls it.
    pub size: SegmentSize,
    /// Agent classes; empty: the model's default (1 of 2 classes, 15 = person of 21).
    pub agent_classes: Vec<usize>,
}

impl SegmenterSettings {
    pub fn new(weights: PathBuf) -> SegmenterSettings {
        SegmenterSettings { weights, size: Self::default_size(), agent_classes: Vec::new() }
    }

    /// The pre-processing side every front end defaults to (torchvision's 520).
    pub fn default_size() -> SegmentSize {
        crate::model::deeplab::preset::DEFAULT_SIZE.into()
    }
}

/// A factorizer's settings. `Default` is what every front end starts from.
#[derive(Clone, Debug, PartialEq)]
pub struct FactorizerSettings {
    pub inpainter: InpainterKind,
    pub weights: ModelWeights,
    /// The model's YAML config; None: embedded in the weights, else the bundled example's (bundled
    /// weights) or the built-in `inpaint_4frame.yaml`.
    pub config: Option<PathBuf>,
    pub adapter: AdapterRequest,
    pub precision: Precision,
    /// DDIM steps; None: the model's own (see [`ModelKind::default_sampling`]).
    pub steps: Option<usize>,
    /// DDIM eta; None: the model's own.
    pub eta: Option<f64>,
    pub seed: u64,
    /// Targets sampled together.
    pub batch: usize,
    /// Frame side of the temporal and LDM baselines (VIDM takes its model's).
    pub size: usize,
    /// Side of the square mask dilation kernel.
    pub dilation: usize,
    pub dot: DotStyle,
    /// Whole frames at their own resolution instead of the demo's centre crop.
    pub full_frame: bool,
    /// The clips' frame rate; None: a video's own, else [`DEFAULT_FPS`].
    pub fps: Option<f64>,
    /// None: the caller gives every frame's mask.
    pub segmenter: Option<SegmenterSettings>,
}

impl Default for FactorizerSettings {
    fn default() -> Self {
        let sampling = Sampling::default();
        FactorizerSettings {
            inpainter: InpainterKind::Vidm,
            weights: ModelWeights::Bundled,
            config: None,
            adapter: AdapterRequest::default(),
            precision: Precision::F32,
            steps: None,
            eta: None,
            seed: sampling.seed,
            batch: sampling.batch,
            size: DEFAULT_BASELINE_SIZE,
            dilation: DEFAULT_DILATION,
            dot: DotStyle::default(),
            full_frame: false,
            fps: None,
            segmenter: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    /// A setting out of range (steps, eta, batch, size, dilation, dot radius, fps).
    #[error(transparent)]
    Limit(#[from] crate::limits::LimitError),
    #[error("{}", self.in_words(Words::Rust))]
    WeightsForTemporal,
    #[error(transparent)]
    Bundled(#[from] BundledError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// The DDIM schedule of these steps and eta cannot be made.
    #[error(transparent)]
    DdimSchedule(EngineError),
    #[error(transparent)]
    Inpaint(#[from] InpaintError),
    #[error("{}", self.in_words(Words::Rust))]
    LdmNeedsFiles,
    /// The config or the weights hold another model than the inpainter runs.
    #[error("{}", self.in_words(Words::Rust))]
    WrongModel { origin: String, inpainter: &'static str, found: ModelKind, wanted: ModelKind },
    #[error("{}", self.in_words(Words::Rust))]
    Segment(#[from] SegmentError),
    #[error(transparent)]
    SaveSchedules(#[from] SaveError),
    /// Frame sizes to warm the segmenter up on, and no segmenter.
    #[error("{}", self.in_words(Words::Rust))]
    WarmUpWithoutSegmenter,
    /// A name that is none of the setting's (an inpainter, a precision).
    #[error("{}", self.in_words(Words::Rust))]
    UnknownName { setting: Setting, given: String, expected: Vec<&'static str> },
}

impl Worded for SettingsError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use SettingsError::*;
        let inpainter = |name| Setting::Inpainter.given(words, name);
        match self {
            Limit(e) => e.write_in(words, f),
            Bundled(e) => e.write_in(words, f),
            Engine(e) | DdimSchedule(e) => e.write_in(words, f),
            Inpaint(e) => e.write_in(words, f),
            WeightsForTemporal => write!(f, "{}: the temporal inpainter uses no {}", inpainter("temporal"), Setting::Weights.word(words)),
            LdmNeedsFiles => write!(
                f,
                "{} needs {} and {} (CompVis inpainting_big's last.ckpt and config.yaml)",
                inpainter("ldm"),
                Setting::Weights.word(words),
                Setting::Config.word(words)
            ),
            WrongModel { origin, inpainter: running, found, wanted } => {
                write!(f, "{origin} holds the {} model, but the {running} inpainter runs {}", found.describe(), wanted.describe())?;
                match found {
                    ModelKind::Ldm => write!(f, "; use {} for the single-frame baseline", inpainter("ldm")),
                    ModelKind::Vidm => {
                        write!(f, "; use {} ({} needs an LDM config, cond_stage_key: masked_image)", inpainter("vidm"), inpainter("ldm"))
                    }
                }
            }
            Segment(e) => write!(f, "{}: {}", Setting::Segmenter.word(words), e.in_words(words)),
            WarmUpWithoutSegmenter => {
                write!(f, "{} is the segmenter's: give {} too", Setting::WarmUpFrame.word(words), Setting::Segmenter.word(words))
            }
            UnknownName { setting, given, expected } => write!(f, "{} {given:?}: expected {}", setting.word(words), quoted(expected)),
            other => fmt::Display::fmt(other, f),
        }
    }
}

/// `"a"`, `"a" or "b"`, `"a", "b" or "c"`.
fn quoted(names: &[&str]) -> String {
    let quoted: Vec<String> = names.iter().map(|n| format!("{n:?}")).collect();
    match quoted.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
        _ => quoted.concat(),
    }
}

fn name_of<T: PartialEq>(value: T, names: &[(&'static str, T)]) -> &'static str {
    names.iter().find(|(_, v)| *v == value).map(|&(n, _)| n).expect("every value has a name")
}

/// The value named `given` of `setting`, whose names are `names`.
pub fn parse_name<T: Copy>(setting: Setting, given: &str, names: &[(&'static str, T)]) -> Result<T, SettingsError> {
    names.iter().find(|(n, _)| *n == given).map(|&(_, v)| v).ok_or_else(|| SettingsError::UnknownName {
        setting,
        given: given.to_string(),
        expected: names.iter().map(|&(n, _)| n).collect(),
    })
}

impl SettingsError {
    /// Whose fault it is: the settings' (an argument), or the files', the adapter's or the GPU's.
    pub fn kind(&self) -> ErrorKind {
        if self.is_argument() {
            ErrorKind::Argument
        } else {
            ErrorKind::Engine
        }
    }

    fn is_argument(&self) -> bool {
        matches!(
            self,
            SettingsError::Limit(_)
                | SettingsError::UnknownName { .. }
                | SettingsError::WeightsForTemporal
                | SettingsError::DdimSchedule(_)
                | SettingsError::LdmNeedsFiles
                | SettingsError::WarmUpWithoutSegmenter
                | SettingsError::WrongModel { .. }
                | SettingsError::Segment(
                    SegmentError::AgentClassRequired { .. } | SegmentError::AgentClassOutOfRange { .. } | SegmentError::Size(_)
                )
        )
    }
}

impl Precision {
    /// The precision named `name` ("f32", "f16"), an unknown name an error naming the setting.
    pub fn parse(name: &str) -> Result<Precision, SettingsError> {
        parse_name(Setting::Precision, name, &Precision::NAMES)
    }

    pub fn name(self) -> &'static str {
        name_of(self, &Precision::NAMES)
    }
}

impl ModelKind {
    /// DDIM steps and eta as the model's own scripts run it: VIDM 200 at eta 1 (the paper's),
    /// LDM 50 at eta 0 (CompVis `scripts/inpaint.py`).
    pub fn default_sampling(self) -> (usize, f64) {
        match self {
            ModelKind::Vidm => (200, 1.0),
            ModelKind::Ldm => (50, 0.0),
        }
    }
}

impl FactorizerSettings {
    /// The files the models are read from (weights, config, the segmenter's), as a run's inputs.
    pub fn model_files(&self) -> RunFiles {
        let mut files = RunFiles::new();
        if let ModelWeights::File(w) = &self.weights {
            files.input(Setting::Weights, w);
        }
        if let Some(c) = &self.config {
            files.input(Setting::Config, c);
        }
        if let Some(seg) = &self.segmenter {
            files.input(Setting::Segmenter, &seg.weights);
        }
        files
    }

    /// The DDIM settings for `model`: the given steps and eta, else the model's own.
    pub fn sampling(&self, model: ModelKind) -> Sampling {
        let (steps, eta) = model.default_sampling();
        Sampling { steps: self.steps.unwrap_or(steps), eta: self.eta.unwrap_or(eta), seed: self.seed, batch: self.batch }
    }

    /// The clips' frame rate where a clip carries none.
    pub fn clip_fps(&self) -> f64 {
        self.fps.unwrap_or(DEFAULT_FPS)
    }

    /// Every check that needs no file: ranges and combinations.
    pub fn check(&self) -> Result<(), SettingsError> {
        let flags = crate::limits::Flags {
            steps: self.steps,
            eta: self.eta,
            batch: Some(self.batch),
            size: Some(self.size),
            fps: self.fps,
            dilation: Some(self.dilation),
            dot_radius: Some(self.dot.radius),
            ..Default::default()
        };
        flags.check()?;
        if let Some(seg) = &self.segmenter {
            Segmenter::checked(seg.size)?;
        }
        match (self.inpainter, &self.weights) {
            (InpainterKind::Temporal, ModelWeights::File(_)) => Err(SettingsError::WeightsForTemporal),
            (InpainterKind::Ldm, ModelWeights::Bundled) => Err(SettingsError::LdmNeedsFiles),
            (InpainterKind::Ldm, _) if self.config.is_none() => Err(SettingsError::LdmNeedsFiles),
            _ => Ok(()),
        }
    }

    /// The weights and config of `model`, opened (not loaded) and checked to hold that model.
    fn open_model(&self, model: ModelKind) -> Result<(Arc<dyn TensorSource>, ModelConfig), SettingsError> {
        let (weights, bundled_config) = match &self.weights {
            ModelWeights::File(w) => (w.clone(), None),
            ModelWeights::Bundled => {
                let example = Example::unpack()?;
                (example.weights, Some(example.config))
            }
        };
        let source = open_weights(&weights)?;
        let cfg = match self.config.as_ref().or(bundled_config.as_ref()) {
            Some(c) => ModelConfig::from_file(c)?,
            None => ModelConfig::of_weights(source.as_ref())?,
        };
        let inpainter = InpainterKind::NAMES.iter().find(|(_, k)| k.model() == Some(model)).map_or("", |(n, _)| *n);
        let wrong = |origin: String, found| SettingsError::WrongModel { origin, inpainter, found, wanted: model };
        if cfg.kind != model {
            let origin =
                self.config.as_ref().map_or_else(|| format!("{} (embedded config)", weights.display()), |c| c.display().to_string());
            return Err(wrong(origin, cfg.kind));
        }
        match unet_kind(source.as_ref()) {
            Some(found) if found != model => Err(wrong(weights.display().to_string(), found)),
            _ => Ok((source, cfg)),
        }
    }

    /// Checks everything, opens one device for the inpainter and the segmenter, loads the weights,
    /// records the model's programs and compiles them (`Factorizer::warm_up`), so the first request
    /// runs as fast as the later ones (slow: build once, reuse). With `SchedulePolicy::Tune` the
    /// build is a tuning phase, and the table is saved for later processes (a failure to save is
    /// logged, not fatal). [`Factorizer::built`] says what the build took.
    pub fn build(&self) -> Result<Factorizer, SettingsError> {
        match self.schedules() {
            Some(SchedulePolicy::Tune { budget_s }) => {
                let mut factorizer = self.tuned(budget_s, false, &[])?;
                if let Err(e) = save_table(&mut factorizer) {
                    log::warn!("{e}");
                }
                Ok(factorizer)
            }
            _ => self.assemble(None, &[]),
        }
    }

    /// Builds in a tuning phase of `budget_s` seconds (the table forgotten first when `fresh`),
    /// whatever the policy, and saves the table: what `vidm tune` runs. The segmenter records per
    /// frame size, so it is timed on a frame of each of `segmenter_frames` ([width, height]).
    pub fn tune(&self, budget_s: f64, fresh: bool, segmenter_frames: &[[usize; 2]]) -> Result<Factorizer, SettingsError> {
        let mut factorizer = self.tuned(budget_s, fresh, segmenter_frames)?;
        save_table(&mut factorizer)?;
        Ok(factorizer)
    }

    fn tuned(&self, budget_s: f64, fresh: bool, segmenter_frames: &[[usize; 2]]) -> Result<Factorizer, SettingsError> {
        crate::limits::tune_budget(budget_s)?;
        if !segmenter_frames.is_empty() && self.segmenter.is_none() {
            return Err(SettingsError::WarmUpWithoutSegmenter);
        }
        self.assemble(Some((budget_s, fresh)), segmenter_frames)
    }

    /// The policy the adapter request gives, if it gives one (else `VIDM_SCHEDULE` decides).
    fn schedules(&self) -> Option<SchedulePolicy> {
        match &self.adapter.schedules {
            Some(p) => Some(p.clone()),
            None => SchedulePolicy::from_env().ok(),
        }
    }

    /// `build`'s work; `tuning`: (budget, fresh) of a tuning phase around the recording; the
    /// segmenter is warmed up on a frame of each of `segmenter_frames`.
    fn assemble(&self, tuning: Option<(f64, bool)>, segmenter_frames: &[[usize; 2]]) -> Result<Factorizer, SettingsError> {
        let started = Instant::now();
        self.check()?;
        let model = self.inpainter.model().map(|m| self.open_model(m)).transpose()?;
        let gpu = Gpu::new(&self.adapter)?;
        let (built, tune) = match tuning {
            Some((budget_s, fresh)) => {
                let (built, report) = gpu.tuner.tuning(budget_s, fresh, || self.record(&gpu, model, segmenter_frames));
                (built, Some(TuneOutcome { report, saved: None }))
            }
            None => (self.record(&gpu, model, segmenter_frames), None),
        };
        let (mut factorizer, warm_up) = built?;
        let schedules = gpu.tuner.table_id();
        factorizer.built = Some(BuildReport { total: started.elapsed(), warm_up, tune, schedules });
        Ok(factorizer)
    }

    /// The factorizer on `gpu`, warmed up, and the warm-up's time.
    fn record(
        &self,
        gpu: &Arc<Gpu>,
        model: Option<(Arc<dyn TensorSource>, ModelConfig)>,
        segmenter_frames: &[[usize; 2]],
    ) -> Result<(Factorizer, Duration), SettingsError> {
        let engine = |(source, cfg)| {
            let options = EngineOptions { adapter: self.adapter.clone(), tap_every_op: false, precision: self.precision };
            Engine::on(gpu.clone(), source, cfg, &options, &mut |_, _| {})
        };
        let inpainter: Box<dyn Inpainter> = match (self.inpainter, model) {
            (InpainterKind::Vidm, Some(model)) => {
                let engine = engine(model)?;
                let sampling = self.sampling(ModelKind::Vidm);
                engine.schedule(sampling.steps, sampling.eta).map_err(SettingsError::DdimSchedule)?;
                Box::new(DiffusionInpainter::vidm(engine, sampling))
            }
            (InpainterKind::Ldm, Some(model)) => {
                Box::new(DiffusionInpainter::ldm(engine(model)?, self.sampling(ModelKind::Ldm), self.size)?)
            }
            _ => Box::new(TemporalInpainter::with_gpu(gpu.clone(), self.size)?),
        };
        let mut factorizer = Factorizer::new(inpainter);
        factorizer.dot = self.dot;
        factorizer.dilation = self.dilation;
        factorizer.full_frame = self.full_frame;
        if let Some(seg) = &self.segmenter {
            factorizer = factorizer.with_segmenter(Segmenter::open(gpu.clone(), &seg.weights, seg.size, &seg.agent_classes)?);
        }
        let started = Instant::now();
        factorizer.inpainter.warm_up()?;
        if let Some(segmenter) = factorizer.segmenter.as_mut() {
            for &[width, height] in segmenter_frames {
                segmenter.warm_up(width, height)?;
            }
        }
        Ok((factorizer, started.elapsed()))
    }
}

/// Saves the table a tuning build made, and where to its build report.
fn save_table(factorizer: &mut Factorizer) -> Result<(), SaveError> {
    let saved = factorizer.inpainter_gpu().map(|gpu| gpu.tuner.save()).transpose()?;
    factorizer.built.as_mut().and_then(|b| b.tune.as_mut()).expect("a tuned build").saved = saved;
    Ok(())
}

/// What building a factorizer took ([`Factorizer::built`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BuildReport {
    /// From the settings' checks to a factorizer ready for its first request.
    pub total: Duration,
    /// The part of it that recorded and compiled the requests' programs.
    pub warm_up: Duration,
    /// What a tuning phase did, where the build was one.
    pub tune: Option<TuneOutcome>,
    /// The schedule table its programs were recorded with.
    pub schedules: TableId,
}

/// A build's tuning phase.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TuneOutcome {
    pub report: TuneReport,
    /// The cache file the table was written to (None: not written; the warning says why).
    pub saved: Option<PathBuf>,
}

impl std::fmt::Display for BuildReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "built in {:.2} s ({:.2} s of it compiling the requests' programs; schedule table {})",
            self.total.as_secs_f64(),
            self.warm_up.as_secs_f64(),
            self.schedules
        )?;
        if let Some(TuneOutcome { report: r, saved }) = &self.tune {
            write!(
                f,
                "; tuned {} shapes in {:.1} s ({} already in the table, {} past the budget kept their default)",
                r.measured, r.spent_s, r.known, r.skipped
            )?;
            if let Some(file) = saved {
                write!(f, ", table saved to {}", file.display())?;
            }
        }
        Ok(())
    }
}
