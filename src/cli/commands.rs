//! The subcommands and their own arguments.

use super::args::{InpaintArgs, InpainterArgs, VideoArgs};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use vidm::pipeline::demo::synth::SynthOptions;
use vidm::pipeline::factor::batch::Shard;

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
        inpainter: InpainterArgs,
    },
    /// Agent-environment factorization of a clip: env/, agent/, mask/, grid/ and points.csv.
    Factor {
        /// Folder of frames (PNG/JPEG, any size), sorted by name.
        #[arg(long)]
        frames: PathBuf,
        /// Folder of masks (PNG, 1/3/4 channels, > 10 = agent), paired with the frames by name.
        #[arg(long)]
        masks: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        video: VideoArgs,
        #[command(flatten)]
        inpainter: InpainterArgs,
    },
    /// Factorize the clips of a manifest (`FRAMES_DIR MASKS_DIR [NAME]` per line) into --out/NAME/,
    /// one shard of them; finished clips are skipped, failures listed at the end.
    Batch {
        #[arg(long)]
        manifest: PathBuf,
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
    /// Time the kernels at the model's shapes and whole U-Net evaluations (FLOPs, bytes, the
    /// adapter's best GEMM rate); see BENCHMARKS.md.
    Bench(vidm::bench::BenchOptions),
    /// Print the adapter the engine would use, its features and limits.
    Info {
        #[arg(long)]
        adapter: Option<String>,
    },
    /// Inpaint the masked agent out of a clip's target frame(s).
    ///
    /// With no arguments it runs the bundled tiny example (synthetic frames, random weights).
    Inpaint(InpaintArgs),
}
