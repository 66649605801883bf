//! The argument groups the subcommands share, and what they build.

use clap::ValueEnum;
use std::path::PathBuf;
use vidm::gpu::AdapterRequest;
use vidm::model::config::ModelKind;
use vidm::model::ModelConfig;
use vidm::pipeline::factor::inpainter::Inpainter;
use vidm::pipeline::factor::ldm::LdmInpainter;
use vidm::pipeline::factor::pipeline::PipelineOptions;
use vidm::pipeline::factor::source::ReadOptions;
use vidm::pipeline::factor::temporal::TemporalInpainter;
use vidm::pipeline::factor::vidm::{Sampling, VidmInpainter};
use vidm::pipeline::factor::{DotStyle, Factorizer};
use vidm::pipeline::inpaint::{InpaintJob, Targets};
use vidm::pipeline::preprocess::DEFAULT_DILATION;
use vidm::pipeline::segment::{SegmentSize, Segmenter};
use vidm::pipeline::video::VideoRange;
use vidm::pipeline::{Engine, EngineOptions, Precision};

pub type Failure = Box<dyn std::error::Error>;

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum Target {
    /// The last frame, with the others as context.
    Last,
    /// Every frame in turn (the demo's rotations), one batch.
    All,
}

#[derive(clap::Args)]
pub struct InpaintArgs {
    /// Model config (the authors' YAML); default: embedded in the weights file, else the built-in
    /// configs/inpaint_4frame.yaml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Weights: the authors' .ckpt or a safetensors state dict.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Folder of frames (PNG/JPEG), sorted by name; with an LDM config, still images of any size
    /// whose sides are multiples of 32, each inpainted on its own.
    #[arg(long)]
    frames: Option<PathBuf>,
    /// Folder of masks (PNG, > 10 = agent; LDM: grey >= 128), paired with the frames by name.
    #[arg(long)]
    masks: Option<PathBuf>,
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// DDIM steps [default: 200 for VIDM, 50 for an LDM config, as their scripts run them].
    #[arg(long)]
    steps: Option<usize>,
    /// DDIM eta [default: 1 for VIDM, 0 for an LDM config].
    #[arg(long)]
    eta: Option<f64>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, value_enum, default_value = "last")]
    target: Target,
    /// Replay given noise: a safetensors file with `x_T` [B,3,h,w] and `noise` [steps,B,3,h,w]
    /// (or `<prefix>.x_T` / `<prefix>.noise`, see --noise-prefix).
    #[arg(long)]
    noise: Option<PathBuf>,
    /// Tensor-name prefix in the --noise file (default: none, then `ddim`).
    #[arg(long)]
    noise_prefix: Option<String>,
    /// Write the intermediates (cond, final latent, VQ codes, decoded image) as safetensors.
    #[arg(long)]
    dump: Option<PathBuf>,
    /// Bisect mode: write every op's output (VQ encoder of the last frame, the U-Net's last step,
    /// the decoder of the last target) as safetensors, named by op.
    #[arg(long)]
    dump_ops: Option<PathBuf>,
    /// Side of the mask's dilation kernel (VIDM; an LDM config inpaints the mask as given, as its script does).
    #[arg(long, default_value_t = DEFAULT_DILATION)]
    dilation: usize,
    /// U-Net weights and activations: f32, or f16 (f32 accumulation; needs SHADER_F16).
    #[arg(long, value_enum, default_value = "f32")]
    precision: Precision,
    #[arg(long)]
    adapter: Option<String>,
}

impl InpaintArgs {
    /// The job, and whether its weights are the bundled tiny example's (no --weights); the
    /// example's clip stands in only when neither --frames nor --masks is given.
    pub fn job(self) -> Result<(InpaintJob, bool), Failure> {
        let inputs = vidm::pipeline::bundled::inpaint_inputs(self.weights, self.config, self.frames, self.masks)?;
        let job = InpaintJob {
            weights: inputs.weights,
            config: inputs.config,
            frames: inputs.frames,
            masks: inputs.masks,
            out: self.out,
            steps: self.steps,
            eta: self.eta,
            seed: self.seed,
            targets: match self.target {
                Target::Last => Targets::Last,
                Target::All => Targets::All,
            },
            noise: self.noise.map(|p| (p, self.noise_prefix)),
            dump: self.dump,
            engine: EngineOptions {
                adapter: AdapterRequest::from_arg_or_env(self.adapter),
                tap_every_op: self.dump_ops.is_some(),
                precision: self.precision,
            },
            dump_ops: self.dump_ops,
            dilation: self.dilation,
        };
        Ok((job, inputs.example_weights))
    }
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum InpainterKind {
    /// The VIDM diffusion model (needs --weights).
    Vidm,
    /// The weight-free temporal baseline: context pixels copied, the rest filled smoothly.
    Temporal,
    /// The single-frame LDM inpainting baseline (CompVis inpainting_big; needs --weights and an
    /// LDM --config): each frame on its own, no context, at --size.
    Ldm,
}

#[derive(clap::Args)]
pub struct VideoArgs {
    /// The clip's frame rate: context frames are round(0.72 s * fps) frames apart (a clip of exactly
    /// 4 frames is one sample, each frame with the other three as context, and ignores it)
    /// [default: a video's own rate; 30 for a frame folder].
    #[arg(long)]
    pub fps: Option<f64>,
    /// Video only: start this many seconds in.
    #[arg(long, default_value_t = 0.0)]
    pub start: f64,
    /// Video only: stop this many seconds in [default: the end].
    #[arg(long)]
    pub end: Option<f64>,
    /// Video only: keep every N-th decoded frame (the frame rate divided by N).
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    /// Also write env.mp4 and grid.mp4 (H.264, libx264) beside the PNG folders.
    #[arg(long)]
    pub out_video: bool,
}

impl VideoArgs {
    /// A frame folder's rate without --fps.
    pub const FOLDER_FPS: f64 = 30.0;

    pub fn folder_fps(&self) -> f64 {
        self.fps.unwrap_or(Self::FOLDER_FPS)
    }

    pub fn range(&self) -> VideoRange {
        VideoRange { start: self.start, end: self.end, every: self.every }
    }

    /// The flags checked before any work: --fps's range and the video range.
    pub fn check(&self) -> Result<(), Failure> {
        if let Some(fps) = self.fps {
            vidm::limits::fps(fps)?;
        }
        Ok(self.range().check()?)
    }

    /// Whether a flag that only a video takes is given.
    pub fn video_only_flags(&self) -> bool {
        self.range() != VideoRange::default()
    }

    pub fn pipeline(&self, factorizer: &Factorizer) -> PipelineOptions {
        let (size, dilation) = (factorizer.inpainter().image_size(), factorizer.dilation);
        let read = ReadOptions { range: self.range(), fps: self.fps, folder_fps: Self::FOLDER_FPS, size, dilation };
        PipelineOptions { read, out_video: self.out_video }
    }
}

/// Agent masks from a DeepLabV3 instead of --masks.
#[derive(clap::Args)]
pub struct SegmenterArgs {
    /// A torchvision DeepLabV3 state dict (.pth): its masks of the frames replace --masks.
    #[arg(long)]
    pub segmenter: Option<PathBuf>,
    /// The segmenter's pre-processing resizes the shorter side to this.
    #[arg(long, default_value_t = vidm::model::deeplab::preset::DEFAULT_SIZE)]
    pub seg_size: usize,
    /// The segmenter's agent classes (default: 1 of a 2-class model, 15 = person of a 21-class one).
    #[arg(long, value_delimiter = ',')]
    pub agent_class: Vec<usize>,
}

/// Where a factorization's masks come from.
pub enum MaskSource {
    Folder(PathBuf),
    Segmenter(Box<Segmenter>),
}

impl SegmenterArgs {
    /// The segmenter, opened on `adapter`, if one is given.
    pub fn open(&self, adapter: Option<String>) -> Result<Option<Box<Segmenter>>, Failure> {
        let Some(weights) = &self.segmenter else { return Ok(None) };
        let gpu = vidm::gpu::Gpu::new(&AdapterRequest::from_arg_or_env(adapter))?;
        let segmenter = Segmenter::open(gpu, weights, SegmentSize { side: self.seg_size, setting: "--seg-size" }, &self.agent_class)?;
        eprintln!("segmenter: {}, agent class(es) {:?}", segmenter.model().architecture(), segmenter.agent_classes());
        Ok(Some(Box::new(segmenter)))
    }

    /// `--masks` or the segmenter: exactly one.
    pub fn masks(&self, masks: Option<PathBuf>, adapter: Option<String>) -> Result<MaskSource, Failure> {
        match (masks, self.segmenter.is_some()) {
            (Some(_), true) => Err("--masks and --segmenter: give one (the segmenter makes the masks from the frames)".into()),
            (Some(dir), false) => Ok(MaskSource::Folder(dir)),
            (None, true) => Ok(MaskSource::Segmenter(self.open(adapter)?.expect("a segmenter is given"))),
            (None, false) => Err("give --masks DIR, or --segmenter W.pth to segment the frames".into()),
        }
    }
}

#[derive(clap::Args)]
pub struct InpainterArgs {
    /// What inpaints [default: vidm when --weights is given].
    #[arg(long, value_enum)]
    inpainter: Option<InpainterKind>,
    /// VIDM weights: the authors' .ckpt or a safetensors state dict (LDM: inpainting_big's).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Model config (the authors' YAML; LDM: inpainting_big's); default: embedded in the weights, else the built-in.
    #[arg(long)]
    config: Option<PathBuf>,
    /// DDIM steps [default: 200 for VIDM, 50 for LDM, as their scripts run them].
    #[arg(long)]
    steps: Option<usize>,
    /// DDIM eta [default: 1 for VIDM, 0 for LDM].
    #[arg(long)]
    eta: Option<f64>,
    #[arg(long, default_value_t = Sampling::default().seed)]
    seed: u64,
    /// VIDM targets sampled together.
    #[arg(long, default_value_t = Sampling::default().batch)]
    batch: usize,
    /// Frame side of the temporal and LDM baselines (VIDM takes its model's).
    #[arg(long, default_value_t = 256)]
    size: usize,
    #[arg(long, default_value_t = DEFAULT_DILATION)]
    dilation: usize,
    /// Whole frames at their own resolution: square windows of the shorter side cover the frame, those
    /// holding the agent are inpainted and pasted back inside the mask (default: the demo's centre crop).
    #[arg(long)]
    full_frame: bool,
    /// VIDM U-Net weights and activations: f32, or f16 (f32 accumulation; needs SHADER_F16).
    #[arg(long, value_enum, default_value = "f32")]
    precision: Precision,
    /// Radius in pixels of the dot at the agent's top-most point.
    #[arg(long, default_value_t = DotStyle::default().radius)]
    dot_radius: usize,
    /// Colour of the dot as R,G,B.
    #[arg(long, default_value = "0,255,0", value_parser = parse_colour)]
    dot_colour: [u8; 3],
    #[arg(long)]
    adapter: Option<String>,
}

fn parse_colour(s: &str) -> Result<[u8; 3], String> {
    let parts: Vec<Result<u8, _>> = s.split(',').map(|p| p.trim().parse::<u8>()).collect();
    match parts[..] {
        [Ok(r), Ok(g), Ok(b)] => Ok([r, g, b]),
        _ => Err(format!("{s:?}: expected R,G,B with each 0..=255, e.g. 0,255,0")),
    }
}

impl InpainterArgs {
    /// The DDIM settings, with the model's defaults where --steps / --eta are not given.
    fn sampling(&self, steps: usize, eta: f64) -> Sampling {
        Sampling { steps: self.steps.unwrap_or(steps), eta: self.eta.unwrap_or(eta), seed: self.seed, batch: self.batch }
    }

    /// `--adapter` (the segmenter runs on the same one).
    pub fn adapter(&self) -> Option<String> {
        self.adapter.clone()
    }

    fn flags(&self) -> vidm::limits::Flags {
        vidm::limits::Flags {
            steps: self.steps,
            eta: self.eta,
            batch: Some(self.batch),
            size: Some(self.size),
            dilation: Some(self.dilation),
            dot_radius: Some(self.dot_radius),
            ..Default::default()
        }
    }

    /// The factorizer the arguments ask for, and its adapter; with neither --inpainter nor
    /// --weights, the temporal baseline when `baseline_by_default`, else an error.
    pub fn factorizer(&self, baseline_by_default: bool) -> Result<(Factorizer, String), Failure> {
        let kind = match (self.inpainter, &self.weights) {
            (Some(kind), _) => kind,
            (None, Some(_)) => InpainterKind::Vidm,
            (None, None) if baseline_by_default => InpainterKind::Temporal,
            (None, None) => {
                return Err("give --weights W [--config C] to run VIDM, or --inpainter temporal for the weight-free baseline".into())
            }
        };
        self.flags().check()?;
        let adapter = AdapterRequest::from_arg_or_env(self.adapter.clone());
        let (inpainter, adapter): (Box<dyn Inpainter>, String) = match kind {
            InpainterKind::Temporal => {
                if self.weights.is_some() {
                    return Err("--weights is for VIDM; --inpainter temporal uses no weights".into());
                }
                let baseline = TemporalInpainter::new(&adapter, self.size)?;
                let name = baseline.gpu().device.describe();
                (Box::new(baseline), name)
            }
            InpainterKind::Vidm => {
                let weights = self
                    .weights
                    .as_ref()
                    .ok_or("--inpainter vidm needs --weights (the authors' checkpoint; tests/fixtures/vidm-tiny/ has a tiny random one)")?;
                let cfg = self.config.as_ref().map(|c| ModelConfig::from_file(c)).transpose()?;
                let engine = Engine::from_file(weights, cfg, &EngineOptions { adapter, tap_every_op: false, precision: self.precision })?;
                if engine.cfg.kind == ModelKind::Ldm {
                    return Err("these are LDM weights and config: use --inpainter ldm for the single-frame baseline".into());
                }
                let sampling = self.sampling(200, 1.0);
                engine.schedule(sampling.steps, sampling.eta)?;
                let name = engine.gpu.device.describe();
                (Box::new(VidmInpainter::new(engine, sampling)), name)
            }
            InpainterKind::Ldm => {
                let (Some(weights), Some(config)) = (&self.weights, &self.config) else {
                    return Err("--inpainter ldm needs --weights and --config (CompVis inpainting_big's last.ckpt and config.yaml; \
                                tests/fixtures/ldm-tiny/ has a tiny random pair)"
                        .into());
                };
                let cfg = ModelConfig::from_file(config)?;
                if cfg.kind != ModelKind::Ldm {
                    return Err(format!("{}: --inpainter ldm needs an LDM config (cond_stage_key: masked_image)", config.display()).into());
                }
                let engine =
                    Engine::from_file(weights, Some(cfg), &EngineOptions { adapter, tap_every_op: false, precision: self.precision })?;
                let name = engine.gpu.device.describe();
                (Box::new(LdmInpainter::new(engine, self.sampling(50, 0.0), self.size)?), name)
            }
        };
        let mut factorizer = Factorizer::new(inpainter);
        factorizer.dot = DotStyle { radius: self.dot_radius, colour: self.dot_colour };
        factorizer.dilation = self.dilation;
        factorizer.full_frame = self.full_frame;
        Ok((factorizer, adapter))
    }
}
