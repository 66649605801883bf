//! The `vidm` command line: a thin layer over the library.

use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use vidm::gpu::{AdapterRequest, Device};
use vidm::model::weights::{SafetensorsFile, TensorSource};
use vidm::model::ModelConfig;
use vidm::pipeline::output::{dump_taps, grid, mask_image, save_png, save_safetensors, DumpTensor};
use vidm::pipeline::preprocess::DEFAULT_DILATION;
use vidm::pipeline::{Clip, Engine, EngineOptions, Inpainted};
use vidm::sampler::NoiseInput;

#[derive(Parser)]
#[command(name = "vidm", version, about = "VIDM video inpainting (agent-environment factorization) on wgpu")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
enum Target {
    /// The last frame, with the others as context.
    Last,
    /// Every frame in turn (the demo's rotations), one batch.
    All,
}

#[derive(Subcommand)]
enum Command {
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
    Inpaint {
        /// Model config (the authors' YAML); default: embedded in the weights file, else the built-in
        /// configs/inpaint_4frame.yaml.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Weights: the authors' .ckpt or a safetensors state dict.
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Folder of frames (PNG/JPEG), sorted by name.
        #[arg(long)]
        frames: Option<PathBuf>,
        /// Folder of masks (PNG, > 10 = agent), paired with the frames by name.
        #[arg(long)]
        masks: Option<PathBuf>,
        #[arg(long, default_value = "out")]
        out: PathBuf,
        #[arg(long, default_value_t = 200)]
        steps: usize,
        #[arg(long, default_value_t = 1.0)]
        eta: f64,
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
        #[arg(long, default_value_t = DEFAULT_DILATION)]
        dilation: usize,
        #[arg(long)]
        adapter: Option<String>,
    },
}

type Failure = Box<dyn std::error::Error>;

fn bundled(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/vidm-tiny").join(name)
}

fn read_noise(path: &Path, prefix: Option<&str>) -> Result<NoiseInput, Failure> {
    let file = SafetensorsFile::open(path)?;
    let candidates: Vec<String> = match prefix {
        Some(p) => vec![format!("{p}.")],
        None => vec![String::new(), "ddim.".into()],
    };
    for p in candidates {
        let (xk, nk) = (format!("{p}x_T"), format!("{p}noise"));
        if file.shape(&xk).is_some() && file.shape(&nk).is_some() {
            return Ok(NoiseInput::Given { x_t: file.read_f32(&xk)?, noise: file.read_f32(&nk)? });
        }
    }
    Err(format!("{}: no `x_T` and `noise` tensors (with prefix {prefix:?})", path.display()).into())
}

fn dump(path: &Path, rows: &[Inpainted], cfg: &ModelConfig) -> Result<(), Failure> {
    let (b, t, h, s) = (rows.len(), cfg.unet.frames, cfg.latent_size(), cfg.image_size());
    let e = cfg.vq.embed_dim;
    let cat = |f: &dyn Fn(&Inpainted) -> Vec<f32>| rows.iter().flat_map(f).collect::<Vec<f32>>();
    let tensors = vec![
        ("cond".to_string(), DumpTensor::F32(cat(&|r| r.cond.clone()), vec![b, t, e + 1, h, h])),
        ("samples".to_string(), DumpTensor::F32(cat(&|r| r.latent.clone()), vec![b, e, h, h])),
        ("indices".to_string(), DumpTensor::I64(rows.iter().flat_map(|r| r.codes.iter().map(|&c| c as i64)).collect(), vec![b * h * h])),
        ("decode.image".to_string(), DumpTensor::F32(cat(&|r| r.decoded.clone()), vec![b, 3, s, s])),
        ("rgb_paste".to_string(), DumpTensor::U8(rows.iter().flat_map(|r| r.result.data.clone()).collect(), vec![b, s, s, 3])),
    ];
    Ok(save_safetensors(path, &tensors)?)
}

#[allow(clippy::too_many_arguments)]
fn inpaint(
    config: Option<PathBuf>,
    weights: Option<PathBuf>,
    frames: Option<PathBuf>,
    masks: Option<PathBuf>,
    out: &Path,
    steps: usize,
    eta: f64,
    seed: u64,
    target: Target,
    noise: Option<PathBuf>,
    noise_prefix: Option<String>,
    dump_to: Option<PathBuf>,
    dump_ops: Option<PathBuf>,
    dilation: usize,
    adapter: Option<String>,
) -> Result<(), Failure> {
    let example = weights.is_none();
    let weights = weights.unwrap_or_else(|| bundled("model.safetensors"));
    let config = config.or_else(|| example.then(|| bundled("config.yaml")));
    let frames = frames.unwrap_or_else(|| bundled("inputs/raw"));
    let masks = masks.unwrap_or_else(|| bundled("inputs/masks"));
    if example {
        eprintln!("no --weights: running the bundled tiny example (random weights; the output is not a real inpainting)");
    }
    let cfg = config.map(|c| ModelConfig::from_file(&c)).transpose()?;
    let opts = EngineOptions { adapter: AdapterRequest::from_arg_or_env(adapter), tap_every_op: dump_ops.is_some() };
    let mut engine = Engine::from_file(&weights, cfg, &opts)?;
    eprintln!("adapter: {}", engine.gpu.device.describe());
    eprintln!("weights: {} ({} U-Net, {:.1} MB on the device)", weights.display(), if engine.uses_ema() { "EMA" } else { "raw" }, engine.weight_bytes() as f64 / 1e6);
    let clip = Clip::load(&frames, &masks, engine.cfg.image_size(), dilation)?;
    let t = engine.cfg.unet.frames;
    if clip.frames.len() != t {
        return Err(format!("{}: {} frames, the model takes exactly {t} (3 context frames + the target)", frames.display(), clip.frames.len()).into());
    }
    let wanted: Vec<usize> = match target {
        Target::Last => vec![t - 1],
        Target::All => (0..t).collect(),
    };
    let (targets, empty): (Vec<usize>, Vec<usize>) = wanted.into_iter().partition(|&k| clip.frames[k].has_mask());
    for &k in &empty {
        eprintln!("{}: the mask is empty, nothing to inpaint; the frame is written unchanged", clip.names[k]);
    }
    let noise = match noise {
        Some(p) => read_noise(&p, noise_prefix.as_deref())?,
        None => NoiseInput::Seed(seed),
    };
    let rows = if targets.is_empty() {
        Vec::new()
    } else {
        let bar = ProgressBar::new(engine.schedule(steps, eta)?.len() as u64);
        bar.set_style(ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} steps, {elapsed} (eta {eta})").expect("valid template").progress_chars("=> "));
        bar.set_message("sampling");
        let sampler = engine.sampler(targets.len(), engine.schedule(steps, eta)?.len())?;
        eprintln!("U-Net step: {} dispatches in one pass, {:.1} MB of activations", sampler.dispatches(), sampler.activation_bytes as f64 / 1e6);
        let started = std::time::Instant::now();
        let rows = engine.inpaint(&clip.frames, &targets, steps, eta, noise, &mut |i| bar.set_position(i as u64))?;
        bar.finish();
        eprintln!("{} target(s) in {:.2} s", targets.len(), started.elapsed().as_secs_f64());
        rows
    };
    let mut tiles = Vec::new();
    let masks_img: Vec<_> = clip.frames.iter().map(|f| mask_image(&f.mask)).collect();
    for k in 0..t {
        let frame = &clip.frames[k];
        let result = match targets.iter().position(|&x| x == k) {
            Some(r) => &rows[r].result,
            None if empty.contains(&k) => &frame.rgb,
            None => continue,
        };
        let path = out.join(format!("{}.png", clip.names[k]));
        save_png(&path, result)?;
        println!("{}", path.display());
        tiles.push(vec![&frame.rgb, &masks_img[k], result]);
    }
    let grid_path = out.join("grid.png");
    save_png(&grid_path, &grid(&tiles))?;
    println!("{}", grid_path.display());
    if let Some(path) = dump_to {
        dump(&path, &rows, &engine.cfg)?;
        println!("{}", path.display());
    }
    if let Some(path) = dump_ops {
        let steps = engine.schedule(steps, eta)?.len();
        let batch = targets.len().max(1);
        let unet_taps = engine.sampler(batch, steps)?.taps().to_vec();
        let groups = [("vq_encoder", engine.encoder().taps.as_slice()), ("unet", unet_taps.as_slice()), ("vq_decoder", engine.decoder().taps.as_slice())];
        dump_taps(&engine.gpu, &path, &groups)?;
        println!("{}", path.display());
    }
    Ok(())
}

fn convert(input: &Path, output: &Path, config: Option<PathBuf>, half: bool) -> Result<(), Failure> {
    let cfg = match config {
        Some(c) => ModelConfig::from_file(&c)?,
        None => match vidm::model::weights::open_weights(input)?.embedded_config() {
            Some(yaml) => ModelConfig::from_yaml(&yaml, &format!("{} (embedded config)", input.display()))?,
            None => ModelConfig::default_full(),
        },
    };
    let bar = ProgressBar::new(0);
    bar.set_style(ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} tensors, {elapsed}").expect("valid template").progress_chars("=> "));
    bar.set_message("converting");
    let started = std::time::Instant::now();
    let report = vidm::pipeline::convert::convert(input, output, &cfg, half, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish();
    let mb = |b: u64| b as f64 / 1e6;
    eprintln!("{}: {} tensors; wrote {} ({} U-Net, VQ, schedule buffers), {:.1} MB of {} tensors, {:.1} MB file, in {:.2} s", input.display(), report.source_tensors, report.tensors, if report.uses_ema { "EMA" } else { "raw" }, mb(report.tensor_bytes), if half { "f16" } else { "f32" }, mb(report.file_bytes), started.elapsed().as_secs_f64());
    if half {
        eprintln!("--half saved {:.1} MB ({:.0}% of the f32 size)", mb(report.bytes_saved), 100.0 * report.bytes_saved as f64 / (report.tensor_bytes + report.bytes_saved) as f64);
    }
    if report.overflowed > 0 {
        eprintln!("warning: {} weights exceed the f16 range and became infinite", report.overflowed);
    }
    println!("{}", output.display());
    Ok(())
}

fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Convert { input, output, config, half } => convert(&input, &output, config, half),
        Command::Bench(opts) => Ok(vidm::bench::main(&opts)?),
        Command::Info { adapter } => {
            let device = Device::new(&AdapterRequest::from_arg_or_env(adapter))?;
            print!("{}", device.report());
            Ok(())
        }
        Command::Inpaint { config, weights, frames, masks, out, steps, eta, seed, target, noise, noise_prefix, dump, dump_ops, dilation, adapter } => {
            inpaint(config, weights, frames, masks, &out, steps, eta, seed, target, noise, noise_prefix, dump, dump_ops, dilation, adapter)
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
