//! The `vidm` command line: a thin layer over the library.

use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use vidm::gpu::{AdapterRequest, Device};
use vidm::model::weights::{SafetensorsFile, TensorSource};
use vidm::model::ModelConfig;
use vidm::pipeline::batch::{read_manifest, run_batch, ClipOutcome, Shard};
use vidm::pipeline::bundled::bundled_file as bundled;
use vidm::pipeline::factor::{DotStyle, Factorizer};
use vidm::pipeline::inpainter::{Inpainter, Sampling, TemporalInpainter, VidmInpainter};
use vidm::pipeline::output::{dump_taps, grid, mask_image, save_png, save_safetensors, DumpTensor};
use vidm::pipeline::preprocess::DEFAULT_DILATION;
use vidm::pipeline::synth::SynthOptions;
use vidm::pipeline::{Clip, Engine, EngineOptions, Inpainted, Precision};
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
        /// List every adapter found, marking the one the engine would use.
        #[arg(long)]
        all: bool,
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
        /// U-Net weights and activations: f32, or f16 (f32 accumulation; needs SHADER_F16).
        #[arg(long, value_enum, default_value = "f32")]
        precision: Precision,
        #[arg(long)]
        adapter: Option<String>,
    },
}

type Failure = Box<dyn std::error::Error>;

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
    precision: Precision,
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
    let opts = EngineOptions { adapter: AdapterRequest::from_arg_or_env(adapter), tap_every_op: dump_ops.is_some(), precision };
    let mut engine = Engine::from_file(&weights, cfg, &opts)?;
    eprintln!("adapter: {}", engine.gpu.device.describe());
    eprintln!(
        "weights: {} ({} U-Net, {:.1} MB on the device)",
        weights.display(),
        if engine.uses_ema() { "EMA" } else { "raw" },
        engine.weight_bytes() as f64 / 1e6
    );
    let clip = Clip::load(&frames, &masks, engine.cfg.image_size(), dilation)?;
    let t = engine.cfg.unet.frames;
    if clip.frames.len() != t {
        return Err(format!(
            "{}: {} frames, the model takes exactly {t} (3 context frames + the target)",
            frames.display(),
            clip.frames.len()
        )
        .into());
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
        let schedule_len = engine.schedule(steps, eta)?.len();
        let batch = engine.batch_that_fits(targets.len(), schedule_len)?;
        let sampler = engine.sampler(batch, schedule_len)?;
        eprintln!(
            "U-Net step: batches of {batch}, {} dispatches in one pass, {:.1} MB of activations",
            sampler.dispatches(),
            sampler.activation_bytes as f64 / 1e6
        );
        let bar = ProgressBar::new((schedule_len * targets.len().div_ceil(batch)) as u64);
        bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} steps, {elapsed} (eta {eta})")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_message("sampling");
        let started = std::time::Instant::now();
        let rows = engine.inpaint(&clip.frames, &targets, steps, eta, noise, &mut |i| bar.set_position(i as u64))?;
        bar.finish();
        eprintln!("{} target(s) in {:.2} s", targets.len(), started.elapsed().as_secs_f64());
        rows
    };
    let mut tiles = Vec::new();
    let masks_img: Vec<_> = clip.frames.iter().map(|f| mask_image(&f.mask)).collect();
    for (k, frame) in clip.frames.iter().enumerate() {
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
        let batch = engine.batch_that_fits(targets.len().max(1), steps)?;
        let unet_taps = engine.sampler(batch, steps)?.taps().to_vec();
        let groups = [
            ("vq_encoder", engine.encoder().taps.as_slice()),
            ("unet", unet_taps.as_slice()),
            ("vq_decoder", engine.decoder().taps.as_slice()),
        ];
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
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} tensors, {elapsed}").expect("valid template").progress_chars("=> "),
    );
    bar.set_message("converting");
    let started = std::time::Instant::now();
    let report = vidm::pipeline::convert::convert(input, output, &cfg, half, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish();
    let mb = |b: u64| b as f64 / 1e6;
    eprintln!(
        "{}: {} tensors; wrote {} ({} U-Net, VQ, schedule buffers), {:.1} MB of {} tensors, {:.1} MB file, in {:.2} s",
        input.display(),
        report.source_tensors,
        report.tensors,
        if report.uses_ema { "EMA" } else { "raw" },
        mb(report.tensor_bytes),
        if half { "f16" } else { "f32" },
        mb(report.file_bytes),
        started.elapsed().as_secs_f64()
    );
    if half {
        eprintln!(
            "--half saved {:.1} MB ({:.0}% of the f32 size)",
            mb(report.bytes_saved),
            100.0 * report.bytes_saved as f64 / (report.tensor_bytes + report.bytes_saved) as f64
        );
    }
    if report.overflowed > 0 {
        eprintln!("warning: {} weights exceed the f16 range and became infinite", report.overflowed);
    }
    println!("{}", output.display());
    Ok(())
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
enum InpainterKind {
    /// The VIDM diffusion model (needs --weights).
    Vidm,
    /// The weight-free temporal baseline: context pixels copied, the rest filled smoothly.
    Temporal,
}

#[derive(clap::Args)]
struct VideoArgs {
    /// The clip's frame rate: context frames are round(0.72 s * fps) frames apart (a clip of exactly
    /// 4 frames is one sample, each frame with the other three as context, and ignores it).
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
}

#[derive(clap::Args)]
struct InpainterArgs {
    /// What inpaints [default: vidm when --weights is given].
    #[arg(long, value_enum)]
    inpainter: Option<InpainterKind>,
    /// VIDM weights: the authors' .ckpt or a safetensors state dict.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// VIDM model config (the authors' YAML); default: embedded in the weights, else the built-in.
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long, default_value_t = Sampling::default().steps)]
    steps: usize,
    #[arg(long, default_value_t = Sampling::default().eta)]
    eta: f64,
    #[arg(long, default_value_t = Sampling::default().seed)]
    seed: u64,
    /// VIDM targets sampled together.
    #[arg(long, default_value_t = Sampling::default().batch)]
    batch: usize,
    /// Frame side of the temporal baseline (VIDM takes its model's).
    #[arg(long, default_value_t = 256)]
    size: usize,
    #[arg(long, default_value_t = DEFAULT_DILATION)]
    dilation: usize,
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

/// The factorizer the arguments ask for; with neither --inpainter nor --weights, the temporal
/// baseline when `baseline_by_default`, else an error.
fn factorizer(args: &InpainterArgs, baseline_by_default: bool) -> Result<Factorizer, Failure> {
    let kind = match (args.inpainter, &args.weights) {
        (Some(kind), _) => kind,
        (None, Some(_)) => InpainterKind::Vidm,
        (None, None) if baseline_by_default => InpainterKind::Temporal,
        (None, None) => {
            return Err("give --weights W [--config C] to run VIDM, or --inpainter temporal for the weight-free baseline".into())
        }
    };
    if args.size == 0 {
        return Err("--size must be at least 1".into());
    }
    let adapter = AdapterRequest::from_arg_or_env(args.adapter.clone());
    let inpainter: Box<dyn Inpainter> = match kind {
        InpainterKind::Temporal => {
            if args.weights.is_some() {
                return Err("--weights is for VIDM; --inpainter temporal uses no weights".into());
            }
            let baseline = TemporalInpainter::new(&adapter, args.size)?;
            eprintln!("adapter: {}", baseline.gpu().device.describe());
            Box::new(baseline)
        }
        InpainterKind::Vidm => {
            let weights = args
                .weights
                .as_ref()
                .ok_or("--inpainter vidm needs --weights (the authors' checkpoint; tests/fixtures/vidm-tiny/ has a tiny random one)")?;
            let cfg = args.config.as_ref().map(|c| ModelConfig::from_file(c)).transpose()?;
            let engine = Engine::from_file(weights, cfg, &EngineOptions { adapter, tap_every_op: false, precision: args.precision })?;
            eprintln!("adapter: {}", engine.gpu.device.describe());
            let sampling = Sampling { steps: args.steps, eta: args.eta, seed: args.seed, batch: args.batch };
            Box::new(VidmInpainter::new(engine, sampling))
        }
    };
    eprintln!("inpainter: {}", inpainter.describe());
    let mut factorizer = Factorizer::new(inpainter);
    factorizer.dot = DotStyle { radius: args.dot_radius, colour: args.dot_colour };
    factorizer.dilation = args.dilation;
    Ok(factorizer)
}

fn progress_bar(unit: &str) -> ProgressBar {
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(&format!("{{msg}} [{{bar:40}}] {{pos}}/{{len}} {unit}, {{elapsed}} (eta {{eta}})"))
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
}

/// A `progress(done, total)` callback driving `bar`.
fn advance(bar: &ProgressBar) -> impl FnMut(usize, usize) + '_ {
    |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    }
}

fn factor(frames: &Path, masks: &Path, out: &Path, fps: f64, args: &InpainterArgs) -> Result<(), Failure> {
    let mut factorizer = factorizer(args, false)?;
    let clip = factorizer.load_clip(frames, masks)?;
    let (n, per_sample) = (clip.frames.len(), factorizer.frames_per_sample());
    if n == per_sample {
        eprintln!("{n} frames: one sample, each frame inpainted with the other {} as context", n - 1);
    } else {
        eprintln!(
            "{n} frames at {fps} fps: context frames {} apart, frame 0 standing in before the start",
            vidm::pipeline::factor::context_gap(fps)
        );
    }
    let bar = progress_bar("work units");
    bar.set_message("factorizing");
    let started = std::time::Instant::now();
    let factored = factorizer.factorize_clip(&clip, fps, &mut advance(&bar))?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    eprintln!("{n} frames in {seconds:.2} s ({:.1} ms per frame)", 1e3 * seconds / n as f64);
    for f in &factored {
        if let Some(notice) = f.notice() {
            eprintln!("{}: {notice}", clip.names[f.target()]);
        }
    }
    let inpainter = factorizer.inpainter();
    vidm::pipeline::export::write_factored(out, &clip.names, &factored, inpainter.name(), &inpainter.describe())?;
    println!("{}", out.display());
    Ok(())
}

fn batch(manifest: &Path, shard: Shard, out: &Path, fps: f64, args: &InpainterArgs) -> Result<(), Failure> {
    let entries = read_manifest(manifest)?;
    let mine = shard.select(&entries);
    eprintln!("shard {shard}: {} of the manifest's {} clips", mine.len(), entries.len());
    let mut factorizer = factorizer(args, false)?;
    let bar = progress_bar("clips");
    bar.set_length(mine.len() as u64);
    let summary = run_batch(&mut factorizer, &mine, shard, out, fps, &mut |entry, outcome| {
        bar.suspend(|| match outcome {
            ClipOutcome::Failed(e) => eprintln!("failed: {} ({}:{}): {e}", entry.name, manifest.display(), entry.line),
            ClipOutcome::Done { notices, .. } => notices.iter().for_each(|n| eprintln!("{}: {n}", entry.name)),
            ClipOutcome::Skipped => {}
        });
        bar.set_message(entry.name.clone());
        bar.inc(1);
    });
    bar.finish_and_clear();
    let summary_path = shard.summary_path(out);
    summary.write_json(&summary_path)?;
    eprintln!(
        "shard {shard}: {} done, {} skipped (already finished), {} failed; summary {}",
        summary.done.len(),
        summary.skipped.len(),
        summary.failed.len(),
        summary_path.display()
    );
    for f in &summary.failed {
        eprintln!("  failed: {} ({}:{}): {}", f.clip, manifest.display(), f.line, f.error);
    }
    if summary.failed.is_empty() {
        Ok(())
    } else {
        Err(format!("{} of the shard's {} clips failed (listed above)", summary.failed.len(), mine.len()).into())
    }
}

fn eval(pred: &Path, gt: &Path, masks: &Path, json: Option<&Path>) -> Result<(), Failure> {
    let report = vidm::pipeline::eval::evaluate_dirs(pred, gt, masks)?;
    print!("{report}");
    if let Some(path) = json {
        report.write_json(path)?;
        println!("{}", path.display());
    }
    Ok(())
}

fn demo(out: &Path, frames: usize, scene_seed: u64, args: &InpainterArgs) -> Result<(), Failure> {
    let mut factorizer = factorizer(args, true)?;
    let opts = SynthOptions { size: factorizer.inpainter().image_size().max(SynthOptions::default().size), frames, seed: scene_seed };
    eprintln!("synthetic clip: {frames} frames of {0}x{0}, scene seed {scene_seed}", opts.size);
    let bar = progress_bar("work units");
    bar.set_message("factorizing");
    let report = vidm::pipeline::demo::run_demo(&mut factorizer, &opts, out, &mut advance(&bar))?;
    bar.finish_and_clear();
    eprintln!("{frames} frames in {:.2} s ({:.1} ms per frame)", report.seconds, 1e3 * report.seconds / frames as f64);
    print!("{}", report.eval);
    let m = &report.eval.mean;
    let show = |v: Option<f64>, digits: usize| v.map_or("-".to_string(), |v| format!("{v:.digits$}"));
    println!(
        "{}: inside the masks PSNR {} dB, SSIM {}; whole frames PSNR {:.2} dB, SSIM {:.4}",
        factorizer.inpainter().describe(),
        show(m.psnr_masked, 2),
        show(m.ssim_masked, 4),
        m.psnr,
        m.ssim
    );
    println!("{}", report.overview.display());
    println!("{}", report.metrics.display());
    Ok(())
}

fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Demo { out, frames, scene_seed, inpainter } => demo(&out, frames, scene_seed, &inpainter),
        Command::Factor { frames, masks, out, video, inpainter } => factor(&frames, &masks, &out, video.fps, &inpainter),
        Command::Batch { manifest, shard, out, video, inpainter } => batch(&manifest, shard, &out, video.fps, &inpainter),
        Command::Eval { pred, gt, masks, json } => eval(&pred, &gt, &masks, json.as_deref()),
        Command::Convert { input, output, config, half } => convert(&input, &output, config, half),
        Command::Bench(opts) => Ok(vidm::bench::main(&opts)?),
        Command::Info { adapter, all } => {
            let request = AdapterRequest::from_arg_or_env(adapter);
            let report = if all { vidm::gpu::adapters_report(&request)? } else { Device::new(&request)?.report() };
            print!("{report}");
            Ok(())
        }
        Command::Inpaint {
            config,
            weights,
            frames,
            masks,
            out,
            steps,
            eta,
            seed,
            target,
            noise,
            noise_prefix,
            dump,
            dump_ops,
            dilation,
            precision,
            adapter,
        } => inpaint(
            config,
            weights,
            frames,
            masks,
            &out,
            steps,
            eta,
            seed,
            target,
            noise,
            noise_prefix,
            dump,
            dump_ops,
            dilation,
            precision,
            adapter,
        ),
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
