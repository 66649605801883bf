//! `vidm inpaint`: a clip folder pair of exactly the model's frames through one engine request to
//! PNGs (`<frame>.png`, `grid.png`) and, on request, the intermediates (`--dump`) and every op's
//! output (`--dump-ops`). With an LDM config the folders hold still images, each inpainted on its
//! own as CompVis `scripts/inpaint.py` does, one request per image size.

use super::clip::{paired_files, stem, FRAME, MASK};
use super::engine::{Engine, EngineError, EngineOptions, InpaintRequest, Inpainted, Noise, RunReport};
use super::image::{mask_image, Rgb8};
use super::output::{check_writable, check_writable_dir, dump_taps, grid, save_png, save_safetensors, DumpError, DumpTensor, WriteError};
use super::preprocess::PreparedFrame;
use super::run_files::{OverlapError, RunFiles};
use super::{Clip, ClipError};
use crate::model::config::ConfigError;
use crate::model::config::ModelKind;
use crate::model::weights::{SafetensorsFile, TensorSource, WeightsError};
use crate::model::ModelConfig;
use crate::setting::{Worded, Words};
use std::fmt;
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
    /// None: the model's default (VIDM 200, LDM 50, as their scripts run them).
    pub steps: Option<usize>,
    /// None: the model's default (VIDM 1, LDM 0).
    pub eta: Option<f64>,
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
    #[error(transparent)]
    Overlap(#[from] OverlapError),
    #[error("{}: {count} frames, the model takes exactly {need} ({} context frames + the target)", folder.display(), need - 1)]
    FrameCount { folder: PathBuf, count: usize, need: usize },
    #[error(transparent)]
    Limit(#[from] crate::limits::LimitError),
    #[error("{}: no `x_T` and `noise` tensors (with prefix {prefix:?})", path.display())]
    NoNoise { path: PathBuf, prefix: Option<String> },
    #[error("{}: `<image>.x_T` and `<image>.noise` of {name} have {x_t} and {noise} values; a {width}x{height} image of {steps} steps needs {want_x_t} and {want_noise}", path.display())]
    ImageNoise {
        path: PathBuf,
        name: String,
        x_t: usize,
        noise: usize,
        width: usize,
        height: usize,
        steps: usize,
        want_x_t: usize,
        want_noise: usize,
    },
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

/// Where frame `name`'s result goes under `out`.
fn frame_file(out: &Path, name: &str) -> PathBuf {
    out.join(format!("{name}.png"))
}

/// The grid of the images of one size, named by it when the stills have several.
fn grid_file(out: &Path, several_sizes: Option<[usize; 2]>) -> PathBuf {
    match several_sizes {
        None => out.join("grid.png"),
        Some([width, height]) => out.join(format!("grid-{width}x{height}.png")),
    }
}

impl InpaintJob {
    /// The checks that need no adapter: numeric flags, output paths, and the job's files
    /// ([`Self::files`]).
    pub fn check(&self) -> Result<(), InpaintJobError> {
        crate::limits::Flags { steps: self.steps, eta: self.eta, dilation: Some(self.dilation), ..Default::default() }.check()?;
        check_writable_dir(&self.out)?;
        [&self.dump, &self.dump_ops].into_iter().flatten().try_for_each(|p| check_writable(p))?;
        self.files()?.check()?;
        Ok(())
    }

    /// What the job reads and writes: its frames' results are planned as every frame's (a context
    /// frame's is not written, but an input there is a mistake all the same).
    pub fn files(&self) -> Result<RunFiles, InpaintJobError> {
        let mut files = RunFiles::new();
        files.input("--weights", &self.weights);
        self.config.iter().for_each(|c| _ = files.input("--config", c));
        self.noise.iter().for_each(|(n, _)| _ = files.input("--noise", n));
        for (frame, mask) in paired_files(&self.frames, &self.masks)? {
            files.output("inpainted frame", frame_file(&self.out, &stem(&frame))).input(FRAME, frame).input(MASK, mask);
        }
        files.output("grid", grid_file(&self.out, None));
        self.dump.iter().for_each(|d| _ = files.output("--dump", d));
        self.dump_ops.iter().for_each(|d| _ = files.output("--dump-ops", d));
        Ok(files)
    }
}

/// `job.check()` runs before the adapter is opened, the schedule's check right after the model
/// loads: a bad run fails at once, not after sampling.
pub fn run(job: &InpaintJob, progress: &mut dyn FnMut(usize, usize)) -> Result<InpaintOutcome, InpaintJobError> {
    job.check()?;
    let cfg = job.config.as_deref().map(ModelConfig::from_file).transpose()?;
    let mut engine = Engine::from_file(&job.weights, cfg, &job.engine)?;
    let (default_steps, default_eta) = engine.cfg.kind.default_sampling();
    let (steps, eta) = (job.steps.unwrap_or(default_steps), job.eta.unwrap_or(default_eta));
    engine.schedule(steps, eta)?;
    let weights = format!(
        "weights: {} ({}, {} U-Net, {:.1} MB on the device)",
        job.weights.display(),
        engine.cfg.kind.describe(),
        if engine.uses_ema() { "EMA" } else { "raw" },
        engine.weight_bytes() as f64 / 1e6
    );
    if engine.cfg.kind == ModelKind::Ldm {
        return run_stills(job, &mut engine, steps, eta, weights, progress);
    }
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
    let request =
        InpaintRequest { steps, eta, noise, keep_intermediates: job.dump.is_some(), ..InpaintRequest::targets(&clip.frames, &targets) };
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
        let path = frame_file(&job.out, &clip.names[k]);
        save_png(&path, result)?;
        written.push(path);
        tiles.push(vec![&frame.rgb, &masks[k], result]);
    }
    let grid_path = grid_file(&job.out, None);
    save_png(&grid_path, &grid(&tiles))?;
    written.push(grid_path);
    if let Some(path) = &job.dump {
        dump(path, &rows, &engine.cfg)?;
        written.push(path.clone());
    }
    if let Some(path) = &job.dump_ops {
        let batch = report.as_ref().and_then(|r| r.batches.first().copied()).unwrap_or(1);
        dump_ops(&mut engine, path, batch, steps, eta)?;
        written.push(path.clone());
    }
    Ok(InpaintOutcome { weights, report, empty: empty.iter().map(|&k| clip.names[k].clone()).collect(), written })
}

/// `--dump-ops`: every op's output of the encoder's, the last step's and the decoder's last run.
fn dump_ops(engine: &mut Engine, path: &Path, batch: usize, steps: usize, eta: f64) -> Result<(), InpaintJobError> {
    let steps = engine.schedule(steps, eta)?.len();
    let unet_taps = engine.sampler(batch, steps).map_err(EngineError::Gpu)?.taps().to_vec();
    let groups = [
        ("vq_encoder", engine.encoder().taps.as_slice()),
        ("unet", unet_taps.as_slice()),
        ("vq_decoder", engine.decoder().taps.as_slice()),
    ];
    dump_taps(&engine.gpu, path, &groups)?;
    Ok(())
}

/// Replay noise of the images `names` (all of one size, `row` latent values each), batched:
/// x_T (B, C, h, w) and noise (steps, B, C, h, w). Per image `<name>.x_T` / `<name>.noise`
/// when the file has them for every image (as the ldm-tiny fixture records them), else the
/// batch's own tensors as [`read_noise`] finds them.
fn read_image_noise(
    path: &Path,
    prefix: Option<&str>,
    names: &[&str],
    [width, height]: [usize; 2],
    row: usize,
    steps: usize,
) -> Result<Noise, InpaintJobError> {
    let file = SafetensorsFile::open(path)?;
    let per_image = names.iter().all(|n| file.shape(&format!("{n}.x_T")).is_some() && file.shape(&format!("{n}.noise")).is_some());
    if !per_image {
        return read_noise(path, prefix);
    }
    let mut x_t = Vec::with_capacity(names.len() * row);
    let mut draws = Vec::with_capacity(names.len());
    for name in names {
        let (x, z) = (file.read_f32(&format!("{name}.x_T"))?, file.read_f32(&format!("{name}.noise"))?);
        if x.len() != row || z.len() != steps * row {
            let (x_t, noise) = (x.len(), z.len());
            let name = name.to_string();
            return Err(InpaintJobError::ImageNoise {
                path: path.to_path_buf(),
                name,
                x_t,
                noise,
                width,
                height,
                steps,
                want_x_t: row,
                want_noise: steps * row,
            });
        }
        x_t.extend(x);
        draws.push(z);
    }
    // Step-major: every image's draw of step 0, then of step 1, ...
    let noise = (0..steps).flat_map(|s| draws.iter().flat_map(move |z| z[s * row..(s + 1) * row].iter().copied())).collect();
    Ok(Noise::Given { x_t, noise })
}

/// `vidm inpaint` with an LDM config: every image on its own, as it is, one engine request per
/// image size (in the order sizes first appear); `--dump` holds each image's stages under its
/// name, as the ldm-tiny fixture names them.
fn run_stills(
    job: &InpaintJob,
    engine: &mut Engine,
    steps: usize,
    eta: f64,
    weights: String,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<InpaintOutcome, InpaintJobError> {
    let clip = Clip::load_stills(&job.frames, &job.masks)?;
    let size = |k: usize| [clip.frames[k].rgb.width, clip.frames[k].rgb.height];
    // Every still fits the model, named by its file, before any is sampled.
    for (k, (file, _)) in paired_files(&job.frames, &job.masks)?.iter().enumerate() {
        let [width, height] = size(k);
        engine.check_sides(&file.display().to_string(), width, height)?;
    }
    let mut sizes: Vec<[usize; 2]> = Vec::new();
    (0..clip.frames.len()).for_each(|k| {
        if !sizes.contains(&size(k)) {
            sizes.push(size(k))
        }
    });
    let empty: Vec<usize> = (0..clip.frames.len()).filter(|&k| !clip.frames[k].has_mask()).collect();
    let total_rows = clip.frames.len() - empty.len();
    let mut results: Vec<Option<Inpainted>> = vec![None; clip.frames.len()];
    let mut report: Option<RunReport> = None;
    let mut done = 0;
    for &[width, height] in &sizes {
        let targets: Vec<usize> = (0..clip.frames.len()).filter(|&k| size(k) == [width, height] && !empty.contains(&k)).collect();
        if targets.is_empty() {
            continue;
        }
        let frames: Vec<PreparedFrame> = targets.iter().map(|&k| clip.frames[k].clone()).collect();
        let f = engine.cfg.vq_factor();
        let row = engine.cfg.unet.out_channels * (width / f) * (height / f);
        let noise = match &job.noise {
            Some((path, prefix)) => {
                let names: Vec<&str> = targets.iter().map(|&k| clip.names[k].as_str()).collect();
                read_image_noise(path, prefix.as_deref(), &names, [width, height], row, steps)?
            }
            None => Noise::Seed(job.seed),
        };
        let request = InpaintRequest {
            steps,
            eta,
            noise,
            keep_intermediates: job.dump.is_some(),
            ..InpaintRequest::new(&frames, (0..frames.len()).map(|k| vec![k]).collect())
        };
        let (rows, r) = engine.run(&request, &mut |d, _| progress(done + d, total_rows * steps))?;
        done += targets.len() * steps;
        report.get_or_insert_with(RunReport::default).absorb(&r);
        for (k, row) in targets.into_iter().zip(rows) {
            results[k] = Some(row);
        }
    }
    let mut written = Vec::new();
    let masks: Vec<Rgb8> = clip.frames.iter().map(|f| mask_image(&f.mask)).collect();
    let result = |k: usize| results[k].as_ref().map_or(&clip.frames[k].rgb, |r| &r.result);
    for k in 0..clip.frames.len() {
        let path = frame_file(&job.out, &clip.names[k]);
        save_png(&path, result(k))?;
        written.push(path);
    }
    for &[width, height] in &sizes {
        let tiles: Vec<Vec<&Rgb8>> = (0..clip.frames.len())
            .filter(|&k| size(k) == [width, height])
            .map(|k| vec![&clip.frames[k].rgb, &masks[k], result(k)])
            .collect();
        let path = grid_file(&job.out, (sizes.len() > 1).then_some([width, height]));
        save_png(&path, &grid(&tiles))?;
        written.push(path);
    }
    if let Some(path) = &job.dump {
        let (e, f) = (engine.cfg.vq.embed_dim, engine.cfg.vq_factor());
        let mut tensors = Vec::new();
        for (k, row) in results.iter().enumerate().filter_map(|(k, r)| r.as_ref().map(|r| (k, r))) {
            let [width, height] = size(k);
            let (h, w) = (height / f, width / f);
            let kept = row.kept.clone().expect("--dump keeps the intermediates");
            let name = &clip.names[k];
            tensors.push((format!("{name}.c"), DumpTensor::F32(kept.cond, vec![1, e + 1, h, w])));
            tensors.push((format!("{name}.samples"), DumpTensor::F32(kept.latent, vec![1, e, h, w])));
            tensors.push((format!("{name}.indices"), DumpTensor::I64(kept.codes.into_iter().map(i64::from).collect(), vec![h * w])));
            tensors.push((format!("{name}.x_samples"), DumpTensor::F32(kept.decoded, vec![1, 3, height, width])));
            tensors.push((format!("{name}.inpainted"), DumpTensor::U8(row.result.data.clone(), vec![height, width, 3])));
        }
        save_safetensors(path, &tensors)?;
        written.push(path.clone());
    }
    if let Some(path) = &job.dump_ops {
        let batch = report.as_ref().and_then(|r| r.batches.last().copied()).unwrap_or(1);
        dump_ops(engine, path, batch, steps, eta)?;
        written.push(path.clone());
    }
    Ok(InpaintOutcome { weights, report, empty: empty.iter().map(|&k| clip.names[k].clone()).collect(), written })
}

impl Worded for InpaintJobError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InpaintJobError::Engine(e) => e.write_in(words, f),
            InpaintJobError::Clip(e) => e.write_in(words, f),
            InpaintJobError::Overlap(e) => e.write_in(words, f),
            InpaintJobError::Limit(e) => e.write_in(words, f),
            other => fmt::Display::fmt(other, f),
        }
    }
}
