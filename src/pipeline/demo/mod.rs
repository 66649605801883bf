//! `vidm demo`: factorize a synthetic clip with known ground truth and score it.

pub mod synth;

use super::eval::{evaluate_frame, EvalReport};
use super::factor::export::{self, factor_grid, save_labelled_rgb, write_factored};
use super::factor::{FactorError, Factorizer};
use super::image::Rgb8;
use super::output::{grid, save_png};
use super::preprocess::maximal_crop_to_shape;
use super::run_files::RunFiles;
use std::path::{Path, PathBuf};
use std::time::Instant;
use synth::{SynthClip, SynthOptions};

pub struct DemoReport {
    /// env against the ground truth, inside M_agent and over whole frames.
    pub eval: EvalReport,
    /// Every frame's grid stacked, top to bottom.
    pub overview: PathBuf,
    pub metrics: PathBuf,
    /// Seconds the factorization took (inpainting included, file writing not).
    pub seconds: f64,
}

/// The demo clip's frame width for frames `height` high: square, or 16:9 for a full-frame factorizer
/// (whose outputs keep the frame's size).
pub fn frame_width(full_frame: bool, height: usize) -> usize {
    if full_frame {
        (height * 16).div_ceil(9)
    } else {
        height
    }
}

/// The demo's folders of inputs for `vidm factor` and of ground truth.
const INPUT_DIRS: [(&str, &str); 3] = [("raw", "synthetic frame"), ("masks", "synthetic mask"), ("gt", "ground truth")];
const OVERVIEW_FILE: &str = "grid.png";
const METRICS_FILE: &str = "metrics.json";

/// Adds the files [`run_demo`] writes under `out` for a clip of `frames` frames to `files`' outputs.
pub fn outputs(files: &mut RunFiles, out: &Path, frames: usize) {
    let names: Vec<String> = (0..frames).map(synth::frame_name).collect();
    for name in &names {
        INPUT_DIRS.iter().for_each(|&(dir, role)| _ = files.output(role, out.join(dir).join(format!("{name}.png"))));
    }
    export::outputs(files, out, &names, false);
    files.output("overview grid", out.join(OVERVIEW_FILE)).output("metrics", out.join(METRICS_FILE));
}

/// Synthesises the clip of `opts` ([`frame_width`] wide) and writes under `out`: its inputs (`raw/`,
/// `masks/` at the synthetic size, for `vidm factor`; with the factorizer's segmenter, its masks),
/// `gt/` (the ground truth at the output size, for `vidm eval`), the factorization (the `export`
/// layout), `grid.png` and `metrics.json`.
pub fn run_demo(
    factorizer: &mut Factorizer,
    opts: &SynthOptions,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<DemoReport, FactorError> {
    crate::limits::demo_frames(opts.frames, factorizer.frames_per_sample())?;
    let width = frame_width(factorizer.full_frame, opts.size);
    crate::limits::clip(opts.frames, width)?;
    let synth = SynthClip::generate_wide(opts, width);
    let size = factorizer.inpainter().image_size();
    let full_frame = factorizer.full_frame;
    // The ground truth as the outputs are: whole, or cropped as the frames were.
    let gt_of = |gt: &Rgb8| if full_frame { gt.clone() } else { maximal_crop_to_shape(gt, size) };
    // With a segmenter, its masks of the raw frames replace the ground-truth ones.
    let masks = match factorizer.segmenter() {
        Some(_) => factorizer.masks_of(&synth.names, &synth.raw)?,
        None => synth.masks.clone(),
    };
    let clip = factorizer.clip_of_pairs(synth.names.clone(), &synth.raw, &masks)?;
    let mut files = RunFiles::new();
    outputs(&mut files, out, opts.frames);
    files.check()?;
    for (i, name) in synth.names.iter().enumerate() {
        let file = format!("{name}.png");
        let [raw, mask, gt] = INPUT_DIRS.map(|(dir, _)| out.join(dir).join(&file));
        save_png(&raw, &synth.raw[i])?;
        save_png(&mask, &masks[i])?;
        save_png(&gt, &gt_of(&synth.gt[i]))?;
    }
    let started = Instant::now();
    let factored = factorizer.factorize_clip(&clip, synth.fps, progress)?;
    let seconds = started.elapsed().as_secs_f64();
    let (name, description) = (factorizer.inpainter().name(), factorizer.inpainter().describe());
    write_factored(out, &clip, &factored, name, &description)?;
    let frames = factored
        .iter()
        .map(|f| {
            let frame = &synth.names[f.target()];
            evaluate_frame(frame, &f.env, &gt_of(&synth.gt[f.target()]), &f.mask)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let eval = EvalReport::new(frames, Some(description.clone()));
    let metrics = out.join(METRICS_FILE);
    eval.write_json(&metrics)?;
    let grids: Vec<_> = factored.iter().map(|f| factor_grid(f, &synth.names[f.target()], &description)).collect();
    let overview = grid(&grids.iter().map(|g| vec![g]).collect::<Vec<_>>());
    let overview_path = out.join(OVERVIEW_FILE);
    save_labelled_rgb(&overview_path, &overview, &description)?;
    Ok(DemoReport { eval, overview: overview_path, metrics, seconds })
}
