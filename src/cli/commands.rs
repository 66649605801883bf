//! The subcommands and their own arguments.

use super::args::{InpaintArgs, InpainterArgs, SegmenterArgs, VideoArgs};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use vidm::pipeline::demo::synth::SynthOptions;
use vidm::pipeline::factor::batch::Shard;
use vidm::pipeline::Precision;

#[derive(Parser)]
#[command(name = "vidm", version, about = "VIDM video inpainting (agent-environment factorization) on wgpu")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Factorize a synthetic egocentric clip with known ground truth and print PSNR/SSIM against it;
    /// needs no files. Without --weights it runs the weight-free temporal baseline.
    Demo {
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        /// Frames of the synthetic clip.
        #[arg(long, default_value_t = SynthOptions::default().frames)]
        frames: usize,
        /// Seed of the synthetic scene.
        #[arg(long, default_value_t = SynthOptions::default().seed)]
        scene_seed: u64,
        #[command(flatten)]
        segmenter: SegmenterArgs,
        #[command(flatten)]
        inpainter: InpainterArgs,
    },
    /// Agent-environment factorization of a clip: env/, agent/, mask/, grid/ and points.csv.
    Factor {
        /// Folder of frames (PNG/JPEG, any size), sorted by name.
        #[arg(long, required_unless_present = "video_file")]
        frames: Option<PathBuf>,
        /// A video file (any FFmpeg decodes; needs the `ffmpeg` program), streamed frame by frame.
        #[arg(long = "video", id = "video_file", conflicts_with = "frames")]
        video_file: Option<PathBuf>,
        /// Folder of masks (PNG, 1/3/4 channels, > 10 = agent), paired with the frames by name; with
        /// --video, one mask per decoded frame in order, or a masks video.
        #[arg(long)]
        masks: Option<PathBuf>,
        #[command(flatten)]
        segmenter: SegmenterArgs,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        video: VideoArgs,
        #[command(flatten)]
        inpainter: InpainterArgs,
    },
    /// Agent masks from frames with torchvision's DeepLabV3 (ResNet-50/101 or MobileNetV3-Large,
    /// a `torch.save(model.state_dict())` file): out/<frame>.png (255 = agent, at the frame's
    /// size; the folder serves as --masks) and out/overlay/grid.png (frame | mask | overlay).
    Segment {
        /// The DeepLabV3 state dict (.pth).
        #[arg(long)]
        weights: PathBuf,
        /// Folder of frames (PNG/JPEG, any size).
        #[arg(long)]
        frames: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// The weights' pre-processing resizes the shorter side to this.
        #[arg(long, default_value_t = vidm::model::deeplab::preset::DEFAULT_SIZE)]
        size: usize,
        /// Agent classes (default: 1 for a 2-class model, 15 = person for a 21-class one).
        #[arg(long, value_delimiter = ',')]
        agent_class: Vec<usize>,
        /// Also write `input` [N,3,H,W] (normalised) and `logits` [N,classes,H,W] as safetensors.
        #[arg(long)]
        dump: Option<PathBuf>,
        #[arg(long)]
        adapter: Option<String>,
    },
    /// Factorize the clips of a manifest (`FRAMES MASKS [NAME]` per line: a frame folder or video,
    /// a mask folder or masks video; with --segmenter, `FRAMES [NAME]`) into --out/NAME/, one shard
    /// of them; finished clips are skipped, failures listed at the end, the throughput per stage printed.
    Batch {
        #[arg(long)]
        manifest: PathBuf,
        #[command(flatten)]
        segmenter: SegmenterArgs,
        /// I/N: the clips whose index is I modulo N (0-based; one shard per array task or pod).
        #[arg(long, default_value = "0/1")]
        shard: Shard,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        video: VideoArgs,
        #[command(flatten)]
        inpainter: InpainterArgs,
    },
    /// PSNR and SSIM of predictions against ground truth, inside the masks and over whole frames.
    Eval {
        /// Folder of predicted frames (e.g. `vidm factor`'s env/).
        #[arg(long)]
        pred: PathBuf,
        /// Folder of ground-truth frames, paired by name, the predictions' size.
        #[arg(long)]
        gt: PathBuf,
        /// Folder of masks (> 10 = inside), paired by name, e.g. `vidm factor`'s mask/.
        #[arg(long)]
        masks: PathBuf,
        /// Also write the metrics as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Convert a checkpoint (the authors' .ckpt, or safetensors) to the safetensors file inference
    /// reads: EMA U-Net under plain names, VQ model, schedule buffers, the config in the metadata.
    Convert {
        input: PathBuf,
        output: PathBuf,
        /// Model config (the authors' YAML); default: embedded in the input, else the built-in one.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Store the weights as f16 (the schedule buffers stay f32).
        #[arg(long)]
        half: bool,
    },
    /// Time every kernel schedule of every shape the factorizer records (its inpainter, at the
    /// batch sizes its requests use, and the segmenter) and save the fastest of each to this
    /// adapter's table, which later builds read (`--schedules cached`, the default). Requests never
    /// time anything; without --weights, the bundled tiny model is tuned.
    Tune {
        #[command(flatten)]
        segmenter: SegmenterArgs,
        #[command(flatten)]
        inpainter: InpainterArgs,
        /// Seconds to spend timing; shapes past it keep their default.
        #[arg(long, default_value_t = vidm::gpu::tune::DEFAULT_TUNE_BUDGET_S)]
        tune_budget: f64,
        /// Keep the shapes already in the table (time only new ones) instead of timing all anew.
        #[arg(long)]
        keep: bool,
        /// With --segmenter: the sizes of the frames it will see, as WxH (comma-separated); it
        /// records per frame size.
        #[arg(long, value_delimiter = ',', value_parser = parse_frame_size)]
        frame_size: Vec<[usize; 2]>,
    },
    /// Time the kernels at the model's shapes and whole U-Net evaluations (FLOPs, bytes, the
    /// adapter's best GEMM rate); see BENCHMARKS.md.
    Bench(BenchArgs),
    /// Print the adapter the engine would use, its features and limits; with --plan, the
    /// activation memory plan of each model part (recorded without weights); with --weights,
    /// which model a file holds.
    Info {
        #[arg(long)]
        adapter: Option<String>,
        /// List every adapter found, marking the one the engine would use.
        #[arg(long)]
        all: bool,
        /// Print the memory plan of the encoder, the decoder and one DDIM step.
        #[arg(long)]
        plan: bool,
        /// Say which model a weights file holds (VIDM or the single-frame LDM baseline), from its
        /// key names and shapes; opens no adapter.
        #[arg(long)]
        weights: Option<PathBuf>,
        /// With --plan: a preset (tiny, medium, full) or a config YAML.
        #[arg(long, default_value = "full")]
        config: String,
        /// With --plan: rows per DDIM step.
        #[arg(long, default_value_t = 1)]
        batch: usize,
        #[arg(long, value_enum, default_value = "f32")]
        precision: Precision,
    },
    /// Inpaint the masked agent out of a clip's target frame(s).
    ///
    /// With no arguments it runs the bundled tiny example (synthetic frames, random weights).
    Inpaint(InpaintArgs),
}

/// `vidm bench` flags (`vidm::bench::BenchOptions` documents them).
#[derive(clap::Args)]
pub struct BenchArgs {
    /// CI-sized: kernel rows at the medium config's shapes, tiny and medium U-Nets, one run each.
    #[arg(long)]
    short: bool,
    /// Only the per-kernel rows.
    #[arg(long)]
    kernels: bool,
    /// Only the whole-U-Net rows (plus the GEMM and streaming probes they are compared with).
    #[arg(long)]
    unet: bool,
    /// Only the segmenter rows: each DeepLabV3 per frame, and whole factorized frames (not run by default).
    #[arg(long)]
    segmenter: bool,
    /// Segmenter architectures, comma-separated [default: resnet50,resnet101,mobilenet_v3_large].
    #[arg(long, value_delimiter = ',')]
    seg_arch: Vec<String>,
    /// The segmenter rows' frame: its shorter side (the preset's resize size).
    #[arg(long, default_value_t = vidm::model::deeplab::preset::DEFAULT_SIZE)]
    seg_size: usize,
    /// Only the first-push rows: a stream's first push after its build against the median of the
    /// next --runs pushes (all of them, whatever --budget-s), for each --config (default: tiny, the
    /// bundled model's shapes, and medium).
    #[arg(long)]
    first_push: bool,
    /// DDIM steps of the factorized-frame and first-push rows; 0: no factorized-frame rows.
    #[arg(long, default_value_t = vidm::pipeline::factor::diffusion::Sampling::default().steps)]
    factor_steps: usize,
    /// U-Net presets to evaluate, comma-separated [default: tiny,medium,full,ldm-tiny,ldm-full (the
    /// single-frame LDM baseline at 256²); short: tiny,medium].
    #[arg(long, value_delimiter = ',')]
    config: Vec<String>,
    /// Preset whose layer shapes the kernel rows use [default: full; short: medium].
    #[arg(long)]
    shapes: Option<String>,
    /// Timed runs per row after the warm-up [default: 5; short: 1].
    #[arg(long)]
    runs: Option<usize>,
    /// A row stops taking runs once they have used this many seconds.
    #[arg(long, default_value_t = 10.0)]
    budget_s: f64,
    /// Also write the report as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Print the planned rows (cases, FLOPs, bytes) as JSON without running anything.
    #[arg(long)]
    list: bool,
    /// Only the selected rows whose name contains one of these, comma-separated (the GEMM and
    /// streaming probes and the adapter's peaks always run).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    #[arg(long)]
    adapter: Option<String>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Storage of the kernel rows' tensors and the U-Nets' weights and activations; bytes are
    /// counted at that width.
    #[arg(long, value_enum, default_value = "f32")]
    precision: Precision,
    /// Run the rows in a tuning phase (as `vidm tune`): this adapter's table forgotten, every shape
    /// the rows record timed, the table saved and printed; the rows then run the tuned schedules.
    #[arg(long)]
    tune: bool,
    /// Seconds `--tune` may spend timing; shapes past it keep their default.
    #[arg(long, default_value_t = vidm::gpu::tune::DEFAULT_TUNE_BUDGET_S)]
    tune_budget: f64,
    #[command(flatten)]
    schedules: super::args::SchedulesArg,
}

impl From<BenchArgs> for vidm::bench::BenchOptions {
    fn from(a: BenchArgs) -> Self {
        let BenchArgs {
            short,
            kernels,
            unet,
            segmenter,
            seg_arch,
            seg_size,
            first_push,
            factor_steps,
            config,
            shapes,
            runs,
            budget_s,
            json,
            list,
            only,
            adapter,
            seed,
            precision,
            tune,
            tune_budget,
            schedules,
        } = a;
        let seg_architectures = seg_arch;
        vidm::bench::BenchOptions {
            short,
            kernels,
            unet,
            segmenter,
            seg_architectures,
            seg_size,
            first_push,
            factor_steps,
            config,
            shapes,
            runs,
            budget_s,
            json,
            list,
            only,
            adapter,
            seed,
            precision,
            tune,
            tune_budget_s: tune_budget,
            schedules: schedules.schedules,
        }
    }
}

/// `WxH`, e.g. `1920x1080`.
fn parse_frame_size(s: &str) -> Result<[usize; 2], String> {
    let parsed = s.split_once('x').and_then(|(w, h)| Some([w.trim().parse().ok()?, h.trim().parse().ok()?]));
    parsed.ok_or_else(|| format!("{s:?}: expected WIDTHxHEIGHT, e.g. 1920x1080"))
}
