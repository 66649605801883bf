//! PSNR and SSIM of inpainted frames against ground truth, inside the masks (the paper's Table 1
//! protocol: metrics over the masked pixels) and over whole frames.
//!
//! * PSNR = 10 log10(255² / MSE), the MSE over the selected pixels and all 3 channels; identical
//!   pixels give infinity. In JSON a PSNR is a number, the string `"inf"` for identical pixels, and
//!   `null` only when there is nothing to measure (no masked pixels, or no frames).
//! * SSIM: the map of Wang et al. (2004): an 11x11 Gaussian window with sigma 1.5, C1 = (0.01·255)²,
//!   C2 = (0.03·255)², per channel, averaged over the channels. The map covers the whole frame (the
//!   window cut at the image edge and renormalised), and is averaged over the selected pixels, so
//!   the masked SSIM sees the context around the mask as the whole-frame SSIM does.
//! * Means are over frames; frames with an empty mask have no masked metrics and do not count there.
//!   The mean PSNR is over the frames with a finite PSNR (an infinite one would make every mean
//!   infinite); the frames left out are counted (`perfect_frames`, `perfect_masked_frames`), and when
//!   every frame is perfect the mean is infinite (`"inf"`).

use super::clip::{list_images, ClipError};
use super::image::Mask;
use super::image::Rgb8;
use super::output::{write_atomically, WriteError};
use super::preprocess::{binarise, load_frame, load_mask, PreprocessError};
use crate::setting::{Worded, Words};
use serde::Serialize;
use std::fmt;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Folder(#[from] ClipError),
    #[error(transparent)]
    Image(#[from] PreprocessError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error("{name}: prediction {}x{}, ground truth {}x{} and mask {}x{} differ in size", pred.0, pred.1, gt.0, gt.1, mask.0, mask.1)]
    SizeMismatch { name: String, pred: (usize, usize), gt: (usize, usize), mask: (usize, usize) },
    #[error("{name}: the images are empty")]
    Empty { name: String },
    #[error("{}: no {what} for {name} (files pair by name)", dir.display())]
    Unpaired { dir: PathBuf, what: &'static str, name: String },
    /// A frame's problem, with the three files it came from.
    #[error("{}", self.in_words(Words::Rust))]
    Files { pred: PathBuf, gt: PathBuf, mask: PathBuf, source: Box<EvalError> },
}

impl Worded for EvalError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EvalError::Folder(e) => e.write_in(words, f),
            EvalError::Files { pred, gt, mask, source } => {
                write!(f, "{} ({}, {}, {})", source.in_words(words), pred.display(), gt.display(), mask.display())
            }
            other => fmt::Display::fmt(other, f),
        }
    }
}

const WINDOW: usize = 11;
const SIGMA: f64 = 1.5;
const C1: f64 = (0.01 * 255.0) * (0.01 * 255.0);
const C2: f64 = (0.03 * 255.0) * (0.03 * 255.0);

/// PSNR over the pixels `mask` selects (all when None); None when it selects none.
pub fn psnr(pred: &Rgb8, gt: &Rgb8, mask: Option<&Mask>) -> Option<f64> {
    let (mut sum, mut n) = (0f64, 0usize);
    for (p, (a, b)) in pred.data.chunks_exact(3).zip(gt.data.chunks_exact(3)).enumerate() {
        if mask.is_none_or(|m| m.data[p]) {
            sum += a.iter().zip(b).map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2)).sum::<f64>();
            n += 3;
        }
    }
    (n > 0).then(|| 10.0 * (255.0f64 * 255.0 / (sum / n as f64)).log10())
}

/// The normalised 1-D Gaussian taps, offsets -5..=5.
fn gaussian() -> [f64; WINDOW] {
    let mut taps = [0f64; WINDOW];
    for (i, t) in taps.iter_mut().enumerate() {
        let d = i as f64 - (WINDOW / 2) as f64;
        *t = (-d * d / (2.0 * SIGMA * SIGMA)).exp();
    }
    taps
}

/// Gaussian-weighted local mean of a plane, the window cut at the edges and renormalised (separable:
/// the cut 2-D window is a rectangle).
fn local_mean(plane: &[f64], w: usize, h: usize) -> Vec<f64> {
    let taps = gaussian();
    let half = WINDOW / 2;
    let pass = |src: &[f64], along_x: bool| -> Vec<f64> {
        let (len, at) = if along_x { (w, 1) } else { (h, w) };
        (0..w * h)
            .map(|i| {
                let pos = if along_x { i % w } else { i / w };
                let (mut sum, mut weight) = (0.0, 0.0);
                for (k, &t) in taps.iter().enumerate() {
                    if let Some(q) = (pos + k).checked_sub(half).filter(|&q| q < len) {
                        sum += t * src[i - pos * at + q * at];
                        weight += t;
                    }
                }
                sum / weight
            })
            .collect()
    };
    pass(&pass(plane, true), false)
}

/// The SSIM map (one value per pixel, the mean over the 3 channels).
pub fn ssim_map(pred: &Rgb8, gt: &Rgb8) -> Vec<f64> {
    let (w, h) = (pred.width, pred.height);
    let mut map = vec![0f64; w * h];
    for c in 0..3 {
        let x: Vec<f64> = pred.data.chunks_exact(3).map(|p| f64::from(p[c])).collect();
        let y: Vec<f64> = gt.data.chunks_exact(3).map(|p| f64::from(p[c])).collect();
        let product = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).collect::<Vec<f64>>();
        let (mx, my) = (local_mean(&x, w, h), local_mean(&y, w, h));
        let (mxx, myy, mxy) = (local_mean(&product(&x, &x), w, h), local_mean(&product(&y, &y), w, h), local_mean(&product(&x, &y), w, h));
        for i in 0..w * h {
            let (vx, vy, cov) = (mxx[i] - mx[i] * mx[i], myy[i] - my[i] * my[i], mxy[i] - mx[i] * my[i]);
            let s = ((2.0 * mx[i] * my[i] + C1) * (2.0 * cov + C2)) / ((mx[i] * mx[i] + my[i] * my[i] + C1) * (vx + vy + C2));
            map[i] += s / 3.0;
        }
    }
    map
}

/// SSIM averaged over the pixels `mask` selects (all when None); None when it selects none.
pub fn ssim(pred: &Rgb8, gt: &Rgb8, mask: Option<&Mask>) -> Option<f64> {
    masked_mean(&ssim_map(pred, gt), mask)
}

fn masked_mean(map: &[f64], mask: Option<&Mask>) -> Option<f64> {
    mean(map.iter().enumerate().filter(|(p, _)| mask.is_none_or(|m| m.data[*p])).map(|(_, &v)| v))
}

/// A PSNR in JSON: a number; `"inf"` for identical pixels (JSON has no infinity); `null` when there
/// is nothing to measure.
fn psnr_json<S: serde::Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    match v {
        Some(v) if *v == f64::INFINITY => s.serialize_str("inf"),
        Some(v) if v.is_finite() => s.serialize_f64(*v),
        _ => s.serialize_none(),
    }
}

fn psnr_json_f64<S: serde::Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    psnr_json(&Some(*v), s)
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct FrameMetrics {
    pub name: String,
    pub masked_pixels: usize,
    /// None when the mask is empty; infinite when the masked pixels are identical.
    #[serde(serialize_with = "psnr_json")]
    pub psnr_masked: Option<f64>,
    pub ssim_masked: Option<f64>,
    /// Infinite when the frames are identical.
    #[serde(serialize_with = "psnr_json_f64")]
    pub psnr: f64,
    pub ssim: f64,
}

/// Means over frames (masked ones over the frames with a mask); PSNR means over the frames with a
/// finite PSNR, the perfect ones counted apart (see the module doc).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct MeanMetrics {
    pub frames: usize,
    #[serde(serialize_with = "psnr_json")]
    pub psnr_masked: Option<f64>,
    pub ssim_masked: Option<f64>,
    #[serde(serialize_with = "psnr_json_f64")]
    pub psnr: f64,
    pub ssim: f64,
    /// Frames whose masked pixels are identical to the ground truth (left out of `psnr_masked`).
    pub perfect_masked_frames: usize,
    /// Frames identical to the ground truth (left out of `psnr`).
    pub perfect_frames: usize,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EvalReport {
    /// What made the predictions, when known (the demo sets it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inpainter: Option<String>,
    pub protocol: &'static str,
    pub frames: Vec<FrameMetrics>,
    pub mean: MeanMetrics,
}

pub const PROTOCOL: &str = "PSNR (peak 255) and SSIM (11x11 Gaussian window, sigma 1.5, map on the whole frame) averaged over the masked pixels, and over whole frames";

/// Metrics of one frame; the three images must share a size.
pub fn evaluate_frame(name: &str, pred: &Rgb8, gt: &Rgb8, mask: &Mask) -> Result<FrameMetrics, EvalError> {
    if (pred.width, pred.height) != (gt.width, gt.height) || (pred.width, pred.height) != (mask.width, mask.height) {
        return Err(EvalError::SizeMismatch {
            name: name.to_string(),
            pred: (pred.width, pred.height),
            gt: (gt.width, gt.height),
            mask: (mask.width, mask.height),
        });
    }
    if pred.data.is_empty() {
        return Err(EvalError::Empty { name: name.to_string() });
    }
    let map = ssim_map(pred, gt);
    Ok(FrameMetrics {
        name: name.to_string(),
        masked_pixels: mask.count(),
        psnr_masked: psnr(pred, gt, Some(mask)),
        ssim_masked: masked_mean(&map, Some(mask)),
        psnr: psnr(pred, gt, None).expect("a non-empty frame"),
        ssim: masked_mean(&map, None).expect("a non-empty frame"),
    })
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let v: Vec<f64> = values.collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The mean PSNR over the finite values, and how many were infinite (perfect); infinite when all
/// are; None when there are none.
fn mean_psnr(values: impl Iterator<Item = f64>) -> (Option<f64>, usize) {
    let v: Vec<f64> = values.collect();
    let perfect = v.iter().filter(|p| p.is_infinite()).count();
    let finite = mean(v.iter().copied().filter(|p| p.is_finite()));
    (finite.or((perfect > 0).then_some(f64::INFINITY)), perfect)
}

impl EvalReport {
    pub fn new(frames: Vec<FrameMetrics>, inpainter: Option<String>) -> EvalReport {
        let (psnr_masked, perfect_masked_frames) = mean_psnr(frames.iter().filter_map(|f| f.psnr_masked));
        let (psnr, perfect_frames) = mean_psnr(frames.iter().map(|f| f.psnr));
        let mean = MeanMetrics {
            frames: frames.len(),
            psnr_masked,
            ssim_masked: mean(frames.iter().filter_map(|f| f.ssim_masked)),
            psnr: psnr.unwrap_or(f64::NAN),
            ssim: mean(frames.iter().map(|f| f.ssim)).unwrap_or(f64::NAN),
            perfect_masked_frames,
            perfect_frames,
        };
        EvalReport { inpainter, protocol: PROTOCOL, frames, mean }
    }

    pub fn write_json(&self, path: &Path) -> Result<(), WriteError> {
        let json = serde_json::to_string_pretty(self).expect("metrics serialise");
        write_atomically(path, |tmp| Ok(std::fs::write(tmp, json + "\n")?))
    }
}

fn cell(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(v) if v.is_infinite() => "inf".into(),
        Some(v) => format!("{v:.digits$}"),
        None => "-".into(),
    }
}

impl fmt::Display for EvalReport {
    /// A table: one row per frame, then the mean.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(i) = &self.inpainter {
            writeln!(f, "inpainter: {i}")?;
        }
        let width = self.frames.iter().map(|m| m.name.len()).chain([5]).max().unwrap_or(5);
        writeln!(f, "{:<width$}  {:>9}  {:>10}  {:>10}  {:>8}  {:>8}", "frame", "masked px", "PSNR mask", "SSIM mask", "PSNR", "SSIM")?;
        let row = |f: &mut fmt::Formatter<'_>, name: &str, px: String, pm: Option<f64>, sm: Option<f64>, p: f64, s: f64| {
            writeln!(
                f,
                "{name:<width$}  {px:>9}  {:>10}  {:>10}  {:>8}  {:>8}",
                cell(pm, 2),
                cell(sm, 4),
                cell(Some(p), 2),
                cell(Some(s), 4)
            )
        };
        for m in &self.frames {
            row(f, &m.name, m.masked_pixels.to_string(), m.psnr_masked, m.ssim_masked, m.psnr, m.ssim)?;
        }
        let m = &self.mean;
        row(f, "mean", String::new(), m.psnr_masked, m.ssim_masked, m.psnr, m.ssim)?;
        if m.perfect_frames + m.perfect_masked_frames > 0 {
            writeln!(
                f,
                "(identical to the ground truth, infinite PSNR, left out of the PSNR means: {} frames, {} inside the masks)",
                m.perfect_frames, m.perfect_masked_frames
            )?;
        }
        Ok(())
    }
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

/// `dir`'s file with the stem `name` (any image extension).
fn paired(files: &[PathBuf], name: &str, dir: &Path, what: &'static str) -> Result<PathBuf, EvalError> {
    files.iter().find(|p| stem(p) == name).cloned().ok_or_else(|| EvalError::Unpaired {
        dir: dir.to_path_buf(),
        what,
        name: name.to_string(),
    })
}

/// Evaluates every prediction in `pred` against the same-named ground truth in `gt`, inside the
/// same-named mask in `masks` (> 10 = agent, no dilation: pass the masks that were inpainted, such
/// as `vidm factor`'s `mask/`).
pub fn evaluate_dirs(pred: &Path, gt: &Path, masks: &Path) -> Result<EvalReport, EvalError> {
    let exts = &["png", "jpg", "jpeg"];
    let (pred_files, gt_files, mask_files) = (list_images(pred, exts)?, list_images(gt, exts)?, list_images(masks, &["png"])?);
    let mut frames = Vec::with_capacity(pred_files.len());
    for p in &pred_files {
        let name = stem(p);
        let g = paired(&gt_files, &name, gt, "ground truth")?;
        let m = paired(&mask_files, &name, masks, "mask")?;
        let mask = Mask::from_image(&binarise(&load_mask(&m)?));
        let metrics = evaluate_frame(&name, &load_frame(p)?, &load_frame(&g)?, &mask).map_err(|e| EvalError::Files {
            pred: p.clone(),
            gt: g.clone(),
            mask: m.clone(),
            source: Box::new(e),
        })?;
        frames.push(metrics);
    }
    Ok(EvalReport::new(frames, None))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(w: usize, h: usize, v: u8) -> Rgb8 {
        Rgb8 { width: w, height: h, data: vec![v; w * h * 3] }
    }

    #[test]
    fn local_mean_of_a_constant_is_the_constant() {
        let m = local_mean(&vec![3.0; 7 * 4], 7, 4);
        assert!(m.iter().all(|v| (v - 3.0).abs() < 1e-12));
    }

    #[test]
    fn gaussian_is_symmetric_and_peaks_at_the_centre() {
        let g = gaussian();
        assert_eq!(g[5], 1.0);
        assert!((0..5).all(|i| g[i] == g[10 - i] && g[i] < g[i + 1]));
    }

    #[test]
    fn report_means_skip_frames_without_a_mask() {
        let a = flat(2, 2, 0);
        let none = Mask { width: 2, height: 2, data: vec![false; 4] };
        let report = EvalReport::new(vec![evaluate_frame("x", &a, &flat(2, 2, 10), &none).unwrap()], None);
        assert_eq!(report.mean.psnr_masked, None);
        assert!(report.to_string().contains("mean"));
    }
}
