//! `vidm inpaint`: a clip folder pair of exactly the model's frames through one engine request to
//! PNGs (`<frame>.png`, `grid.png`) and, on request, the intermediates (`--dump`) and every op's
//! output (`--dump-ops`).

use super::engine::{Engine, EngineError, EngineOptions, InpaintRequest, Inpainted, Noise, RunReport};
use super::image::{mask_image, Rgb8};
use super::output::{check_writable, check_writable_dir, dump_taps, grid, save_png, save_safetensors, DumpError, DumpTensor, WriteError};
use super::{Clip, ClipError};
use crate::model::config::ConfigError;
use crate::model::weights::{SafetensorsFile, TensorSource, WeightsError};
use crate::model::ModelConfig;
use std::path::{Path, PathBuf};

/// Which frames of the clip are inpainted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Targets {
    /// The last frame, with the others as context.
    Last,
    /// Every frame in turn (the demo's rotations).
    All,
}

/// Everything `vidm inpaint` is asked for.
#[derive(Clone, Debug)]
pub struct InpaintJob {
    pub weights: PathBuf,
    /// None: the config embedded in the weights file, else the built-in one.
    pub config: Option<PathBuf>,
    pub frames: PathBuf,
    pub masks: PathBuf,
    pub out: PathBuf,
    pub steps: usize,
    pub eta: f64,
    pub seed: u64,
    pub targets: Targets,
    /// Replay noise from this safetensors file, with this tensor-name prefix.
    pub noise: Option<(PathBuf, Option<String>)>,
    pub dump: Option<PathBuf>,
    pub dump_ops: Option<PathBuf>,
    pub dilation: usize,
    pub engine: EngineOptions,
}

#[derive(Debug, thiserror::Error)]
pub enum InpaintJobError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error(transparent)]
    Clip(#[from] ClipError),
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Dump(#[from] DumpError),
    #[error("{}: {count} frames, the model takes exactly {need} ({} context frames + the target)", folder.display(), need - 1)]
    FrameCount { folder: PathBuf, count: usize, need: usize },
    #[error(transparent)]
    Limit(#[from] crate::limits::LimitError),
    #[error("{}: no `x_T` and `noise` tensors (with prefix {prefix:?})", path.display())]
    NoNoise { path: PathBuf, prefix: Option<String> },
}

/// What a job did.
pub struct InpaintOutcome {
    /// `weights: <file> (EMA U-Net, 1.2 MB on the device)`
    pub weights: String,
    /// The engine's report; None when no target had a mask.
    pub report: Option<RunReport>,
    /// Frames written unchanged because their mask is empty.
    pub empty: Vec<String>,
    /// Files written, in order.
    pub written: Vec<PathBuf>,
}

/// Reads replay noise: `<prefix>.x_T` and `<prefix>.noise`, or with no prefix the bare names, then
/// the fixtures' `ddim.` ones.
fn read_noise(path: &Path, prefix: Option<&str>) -> Result<Noise, InpaintJobError> {
    let file = SafetensorsFile::open(path)?;
    let candidates: Vec<String> = match prefix {
        Some(p) => vec![format!("{p}.")],
        None => vec![String::new(), "ddim.".into()],
    };
    for p in candidates {
        let (xk, nk) = (format!("{p}x_T"), format!("{p}noise"));
        if file.shape(&xk).is_some() && file.shape(&nk).is_some() {
            return Ok(Noise::Given { x_t: file.read_f32(&xk)?, noise: file.read_f32(&nk)? });
        }
    }
    Err(InpaintJobError::NoNoise { path: path.to_path_buf(), prefix: prefix.map(str::to_string) })
}

/// `--dump`: the intermediates of every row as the reference names them.
fn dump(path: &Path, rows: &[Inpainted], cfg: &ModelConfig) -> Result<(), WriteError> {
    let (b, t, h, s) = (rows.len(), cfg.unet.frames, cfg.latent_size(), cfg.image_size());
    let e = cfg.vq.embed_dim;
    let kept = |r: &Inpainted| r.kept.clone().expect("--dump keeps the intermediates");
    let cat = |f: &dyn Fn(&Inpainted) -> Vec<f32>| rows.iter().flat_map(f).collect::<Vec<f32>>();
    let tensors = vec![
        ("cond".to_string(), DumpTensor::F32(cat(&|r| kept(r).cond), vec![b, t, e + 1, h, h])),
        ("samples".to_string(), DumpTensor::F32(cat(&|r| kept(r).latent), vec![b, e, h, h])),
        (
            "indices".to_string(),
            DumpTensor::I64(rows.iter().flat_map(|r| kept(r).codes.into_iter().map(i64::from)).collect(), vec![b * h * h]),
        ),
        ("decode.image".to_string(), DumpTensor::F32(cat(&|r| kept(r).decoded), vec![b, 3, s, s])),
        ("rgb_paste".to_string(), DumpTensor::U8(rows.iter().flat_map(|r| r.result.data.clone()).collect(), vec![b, s, s, 3])),
    ];
    save_safetensors(path, &tensors)
}

/// Runs the job; `progress(done, total)` counts DDIM steps.
impl InpaintJob {
    /// The checks that need no adapter: numeric flags and output paths.
    pub fn check(&self) -> Result<(), InpaintJobError> {
        crate::limits::Flags { steps: Some(self.steps), eta: Some(self.eta), dilation: Some(self.dilation), ..Default::default() }
            .check()?;
        check_writable_dir(&self.out)?;
        [&self.dump, &self.dump_ops].into_iter().flatten().try_for_each(|p| check_writable(p))?;
        Ok(())
    }
}

/// `job.check()` runs before the adapter is opened, the schedule's check right after the model
/// loads: a bad run fails at once, not after sampling.
pub fn run(job: &InpaintJob, progress: &mut dyn FnMut(usize, usize)) -> Result<InpaintOutcome, InpaintJobError> {
    job.check()?;
    let cfg = job.config.as_deref().map(ModelConfig::from_file).transpose()?;
    let mut engine = Engine::from_file(&job.weights, cfg, &job.engine)?;
    engine.schedule(job.steps, job.eta)?;
    let weights = format!(
        "weights: {} ({} U-Net, {:.1} MB on the device)",
        job.weights.display(),
        if engine.uses_ema() { "EMA" } else { "raw" },
        engine.weight_bytes() as f64 / 1e6
    );
    let clip = Clip::load(&job.frames, &job.masks, engine.cfg.image_size(), job.dilation)?;
    let t = engine.cfg.unet.frames;
    if clip.frames.len() != t {
        return Err(InpaintJobError::FrameCount { folder: job.frames.clone(), count: clip.frames.len(), need: t });
    }
    let wanted: Vec<usize> = match job.targets {
        Targets::Last => vec![t - 1],
        Targets::All => (0..t).collect(),
    };
    let (targets, empty): (Vec<usize>, Vec<usize>) = wanted.into_iter().partition(|&k| clip.frames[k].has_mask());
    let noise = match &job.noise {
        Some((path, prefix)) => read_noise(path, prefix.as_deref())?,
        None => Noise::Seed(job.seed),
    };
    let request = InpaintRequest {
        steps: job.steps,
        eta: job.eta,
        noise,
        keep_intermediates: job.dump.is_some(),
        ..InpaintRequest::targets(&clip.frames, &targets)
    };
    let (rows, report) = if targets.is_empty() {
        (Vec::new(), None)
    } else {
        let (rows, report) = engine.run(&request, progress)?;
        (rows, Some(report))
    };
    let mut written = Vec::new();
    let mut tiles: Vec<Vec<&Rgb8>> = Vec::new();
    let masks: Vec<Rgb8> = clip.frames.iter().map(|f| mask_image(&f.mask)).collect();
    for (k, frame) in clip.frames.iter().enumerate() {
        let result = match targets.iter().position(|&x| x == k) {
            Some(r) => &rows[r].result,
            None if empty.contains(&k) => &frame.rgb,
            None => continue,
        };
        let path = job.out.join(format!("{}.png", clip.names[k]));
        save_png(&path, result)?;
        written.push(path);
        tiles.push(vec![&frame.rgb, &masks[k], result]);
    }
    let grid_path = job.out.join("grid.png");
    save_png(&grid_path, &grid(&tiles))?;
    written.push(grid_path);
    if let Some(path) = &job.dump {
        dump(path, &rows, &engine.cfg)?;
        written.push(path.clone());
    }
    if let Some(path) = &job.dump_ops {
        let steps = engine.schedule(job.steps, job.eta)?.len();
        let batch = report.as_ref().and_then(|r| r.batches.first().copied()).unwrap_or(1);
        let unet_taps = engine.sampler(batch, steps).map_err(EngineError::Gpu)?.taps().to_vec();
        let groups = [
            ("vq_encoder", engine.encoder().taps.as_slice()),
            ("unet", unet_taps.as_slice()),
            ("vq_decoder", engine.decoder().taps.as_slice()),
        ];
        dump_taps(&engine.gpu, path, &groups)?;
        written.push(path.clone());
    }
    Ok(InpaintOutcome { weights, report, empty: empty.iter().map(|&k| clip.names[k].clone()).collect(), written })
}
