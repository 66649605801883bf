//! The argument groups the subcommands share, and what they build.

use clap::ValueEnum;
use std::path::{Path, PathBuf};
use vidm::gpu::{AdapterRequest, SchedulePolicy};
use vidm::pipeline::factor::pipeline::PipelineOptions;
use vidm::pipeline::factor::settings::{FactorizerSettings, InpainterKind, ModelWeights, SegmenterSettings, DEFAULT_FPS};
use vidm::pipeline::factor::source::ClipInput;
use vidm::pipeline::factor::{DotStyle, FactorError, Factorizer};
use vidm::pipeline::inpaint::{InpaintJob, Targets};
use vidm::pipeline::preprocess::DEFAULT_DILATION;
use vidm::pipeline::run_files::RunFiles;
use vidm::pipeline::segment::SegmentSize;
use vidm::pipeline::video::VideoRange;
use vidm::pipeline::{EngineOptions, Precision};
use vidm::setting::{Setting, Worded, Words};

pub use super::failure::Failure;

/// How kernel schedules are picked (`--schedules`).
#[derive(clap::Args, Clone, Default)]
pub struct SchedulesArg {
    /// Kernel schedules: cached (the table `vidm tune` wrote for this adapter, else each family's
    /// default; nothing is timed), default, tune[:SECONDS] (time them at build, then save the
    /// table), or family=schedule[,...] (e.g. conv=tiled) [default: VIDM_SCHEDULE, else cached].
    #[arg(long, value_parser = |s: &str| SchedulePolicy::parse(s).map_err(|e| e.render(Words::Cli)))]
    pub schedules: Option<SchedulePolicy>,
}

impl SchedulesArg {
    /// `--adapter` and `--schedules` as one request.
    pub fn request(&self, adapter: Option<String>) -> AdapterRequest {
        AdapterRequest { schedules: self.schedules.clone(), ..AdapterRequest::from_arg_or_env(adapter) }
    }
}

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
    #[arg(long, value_enum, default_value = FactorizerSettings::default().precision.name())]
    precision: Precision,
    #[arg(long)]
    adapter: Option<String>,
    #[command(flatten)]
    schedules: SchedulesArg,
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
                adapter: self.schedules.request(self.adapter),
                tap_every_op: self.dump_ops.is_some(),
                precision: self.precision,
            },
            dump_ops: self.dump_ops,
            dilation: self.dilation,
        };
        Ok((job, inputs.example_weights))
    }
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
    pub fn folder_fps(&self) -> f64 {
        self.fps.unwrap_or(DEFAULT_FPS)
    }

    pub fn range(&self) -> VideoRange {
        VideoRange { start: self.start, end: self.end, every: self.every }
    }

    /// The video range, checked before any work (--fps is the factorizer settings').
    pub fn check(&self) -> Result<(), Failure> {
        Ok(self.range().check()?)
    }

    /// Whether a flag that only a video takes is given.
    pub fn video_only_flags(&self) -> bool {
        self.range() != VideoRange::default() || self.out_video
    }

    /// `run_files`: the whole run's own files, checked with each clip's.
    pub fn pipeline(&self, factorizer: &Factorizer, run_files: RunFiles) -> Result<PipelineOptions, FactorError> {
        PipelineOptions::of(factorizer, self.range(), self.fps, self.out_video, run_files)
    }
}

/// Agent masks from a DeepLabV3 instead of --masks.
#[derive(clap::Args)]
pub struct SegmenterArgs {
    /// A torchvision DeepLabV3 state dict (.pth): its masks of the frames replace --masks.
    #[arg(long)]
    pub segmenter: Option<PathBuf>,
    /// The segmenter's pre-processing resizes the shorter side to this.
    #[arg(long, default_value_t = SegmenterSettings::default_size().side)]
    pub seg_size: usize,
    /// The segmenter's agent classes (default: 1 of a 2-class model, 15 = person of a 21-class one).
    #[arg(long, value_delimiter = ',')]
    pub agent_class: Vec<usize>,
}

impl SegmenterArgs {
    fn size(&self) -> SegmentSize {
        SegmentSize { side: self.seg_size, setting: Setting::SegmenterSize }
    }

    /// The segmenter's settings, if one is given.
    pub fn settings(&self) -> Option<SegmenterSettings> {
        let weights = self.segmenter.clone()?;
        Some(SegmenterSettings { weights, size: self.size(), agent_classes: self.agent_class.clone() })
    }

    /// `--masks` or the segmenter, exactly one (the library's check, before a model is loaded).
    pub fn clip_input(&self, frames: &Path, masks: Option<PathBuf>) -> Result<ClipInput, FactorError> {
        let input = ClipInput { frames: frames.to_path_buf(), masks };
        input.check_masks(self.segmenter.is_some())?;
        Ok(input)
    }
}

#[derive(clap::Args)]
pub struct InpainterArgs {
    /// What inpaints: vidm (the VIDM diffusion model; needs --weights), temporal (the weight-free
    /// baseline: context pixels copied, the rest filled smoothly) or ldm (CompVis inpainting_big,
    /// each frame on its own at --size; needs --weights and an LDM --config) [default: vidm when
    /// --weights is given].
    #[arg(long, value_parser = |s: &str| InpainterKind::parse(s).map_err(|e| e.render(Words::Cli)))]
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
    #[arg(long, default_value_t = FactorizerSettings::default().seed)]
    seed: u64,
    /// VIDM targets sampled together.
    #[arg(long, default_value_t = FactorizerSettings::default().batch)]
    batch: usize,
    /// Frame side of the temporal and LDM baselines (VIDM takes its model's).
    #[arg(long, default_value_t = FactorizerSettings::default().size)]
    size: usize,
    #[arg(long, default_value_t = FactorizerSettings::default().dilation)]
    dilation: usize,
    /// Whole frames at their own resolution: square windows of the shorter side cover the frame, those
    /// holding the agent are inpainted and pasted back inside the mask (default: the demo's centre crop).
    #[arg(long)]
    full_frame: bool,
    /// VIDM U-Net weights and activations: f32, or f16 (f32 accumulation; needs SHADER_F16).
    #[arg(long, value_enum, default_value = FactorizerSettings::default().precision.name())]
    precision: Precision,
    /// Radius in pixels of the dot at the agent's top-most point.
    #[arg(long, default_value_t = FactorizerSettings::default().dot.radius)]
    dot_radius: usize,
    /// Colour of the dot as R,G,B [default: the paper's green].
    #[arg(long, value_parser = parse_colour)]
    dot_colour: Option<[u8; 3]>,
    #[arg(long)]
    adapter: Option<String>,
    #[command(flatten)]
    schedules: SchedulesArg,
}

fn parse_colour(s: &str) -> Result<[u8; 3], String> {
    let parts: Vec<Result<u8, _>> = s.split(',').map(|p| p.trim().parse::<u8>()).collect();
    match parts[..] {
        [Ok(r), Ok(g), Ok(b)] => Ok([r, g, b]),
        _ => Err(format!("{s:?}: expected R,G,B with each 0..=255, e.g. 0,255,0")),
    }
}

impl InpainterArgs {
    /// `vidm tune`'s settings: the flags', the bundled model where neither --inpainter nor --weights is given.
    pub fn tune_settings(&self, segmenter: Option<SegmenterSettings>) -> Result<FactorizerSettings, Failure> {
        let settings = self.settings(true, None, segmenter)?;
        if self.inpainter.is_some() || self.weights.is_some() {
            return Ok(settings);
        }
        Ok(FactorizerSettings { inpainter: InpainterKind::Vidm, weights: ModelWeights::Bundled, ..settings })
    }

    /// `--full-frame`: whole frames, read clip by clip from frame folders.
    pub fn full_frame(&self) -> bool {
        self.full_frame
    }

    /// The settings the flags ask for, with the clip's `fps` and `segmenter`; with neither
    /// --inpainter nor --weights, the temporal baseline when `baseline_by_default`, else an error.
    /// The command line never falls back to the bundled model: VIDM needs --weights. Every other
    /// combination is the library's to refuse ([`FactorizerSettings::check`]).
    pub fn settings(
        &self,
        baseline_by_default: bool,
        fps: Option<f64>,
        segmenter: Option<SegmenterSettings>,
    ) -> Result<FactorizerSettings, Failure> {
        let inpainter = match (self.inpainter, &self.weights) {
            (Some(kind), _) => kind,
            (None, Some(_)) => InpainterKind::Vidm,
            (None, None) if baseline_by_default => InpainterKind::Temporal,
            (None, None) => {
                return Err("give --weights W [--config C] to run VIDM, or --inpainter temporal for the weight-free baseline".into())
            }
        };
        let weights = match (inpainter, &self.weights) {
            (InpainterKind::Vidm, None) => {
                return Err(
                    "--inpainter vidm needs --weights (the authors' checkpoint; tests/fixtures/vidm-tiny/ has a tiny random one)".into()
                )
            }
            (_, Some(w)) => ModelWeights::File(w.clone()),
            (_, None) => ModelWeights::Bundled,
        };
        Ok(FactorizerSettings {
            inpainter,
            weights,
            config: self.config.clone(),
            adapter: self.schedules.request(self.adapter.clone()),
            precision: self.precision,
            steps: self.steps,
            eta: self.eta,
            seed: self.seed,
            batch: self.batch,
            size: self.size,
            dilation: self.dilation,
            dot: DotStyle { radius: self.dot_radius, colour: self.dot_colour.unwrap_or(FactorizerSettings::default().dot.colour) },
            full_frame: self.full_frame,
            fps,
            segmenter,
        })
    }
}

#[cfg(test)]
mod tests {
    //! The command line's half of the front-end parity (issue 21): flags resolve to exactly the
    //! library's settings, so a default changed here and not in the library (or back) fails.
    use super::*;
    use crate::cli::commands::{Cli, Command};
    use clap::Parser;
    use vidm::model::config::ModelKind;

    fn factor_settings(flags: &[&str]) -> FactorizerSettings {
        let argv = [&["vidm", "factor", "--frames", "f", "--out", "o"], flags].concat();
        let Command::Factor { inpainter, segmenter, video, .. } = Cli::try_parse_from(argv).unwrap().command else {
            unreachable!("factor parses as factor")
        };
        inpainter.settings(false, video.fps, segmenter.settings()).unwrap()
    }

    #[test]
    fn flags_resolve_to_the_library_defaults() {
        let vidm = factor_settings(&["--weights", "w.ckpt"]);
        let expected = FactorizerSettings { weights: ModelWeights::File("w.ckpt".into()), ..FactorizerSettings::default() };
        assert_eq!(vidm, FactorizerSettings { adapter: vidm.adapter.clone(), ..expected.clone() });
        let sampling = vidm.sampling(ModelKind::Vidm);
        assert_eq!((sampling.steps, sampling.eta), (200, 1.0));

        let ldm = factor_settings(&["--inpainter", "ldm", "--weights", "last.ckpt", "--config", "c.yaml"]);
        let expected = FactorizerSettings {
            inpainter: InpainterKind::Ldm,
            weights: ModelWeights::File("last.ckpt".into()),
            config: Some("c.yaml".into()),
            adapter: ldm.adapter.clone(),
            ..FactorizerSettings::default()
        };
        assert_eq!(ldm, expected);
        let sampling = ldm.sampling(ModelKind::Ldm);
        assert_eq!((sampling.steps, sampling.eta), (50, 0.0), "CompVis's inpaint.py: 50 steps, eta 0");

        let temporal = factor_settings(&["--inpainter", "temporal", "--segmenter", "seg.pth", "--fps", "50"]);
        let expected = FactorizerSettings {
            inpainter: InpainterKind::Temporal,
            adapter: temporal.adapter.clone(),
            fps: Some(50.0),
            segmenter: Some(SegmenterSettings {
                size: SegmentSize { side: 520, setting: Setting::SegmenterSize },
                ..SegmenterSettings::new("seg.pth".into())
            }),
            ..FactorizerSettings::default()
        };
        assert_eq!(temporal, expected);
    }

    #[test]
    fn flags_reach_every_setting() {
        let given = factor_settings(&[
            "--weights",
            "w",
            "--steps",
            "9",
            "--eta",
            "0.5",
            "--seed",
            "3",
            "--batch",
            "2",
            "--size",
            "64",
            "--dilation",
            "3",
            "--dot-radius",
            "2",
            "--dot-colour",
            "1,2,3",
            "--full-frame",
            "--precision",
            "f16",
            "--segmenter",
            "s.pth",
            "--seg-size",
            "100",
            "--agent-class",
            "2,3",
        ]);
        let expected = FactorizerSettings {
            weights: ModelWeights::File("w".into()),
            steps: Some(9),
            eta: Some(0.5),
            seed: 3,
            batch: 2,
            size: 64,
            dilation: 3,
            dot: DotStyle { radius: 2, colour: [1, 2, 3] },
            full_frame: true,
            precision: Precision::F16,
            segmenter: Some(SegmenterSettings {
                weights: "s.pth".into(),
                size: SegmentSize { side: 100, setting: Setting::SegmenterSize },
                agent_classes: vec![2, 3],
            }),
            adapter: given.adapter.clone(),
            ..FactorizerSettings::default()
        };
        assert_eq!(given, expected);
    }
}
