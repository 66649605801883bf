//! The agent–environment factorization of the paper, frame by frame: `env` (I_env, the frame with
//! the agent inpainted away), `agent` (I_agent, the agent's pixels on black with an alpha mask),
//! `mask` (M_agent, the dilated binary mask that was inpainted) and the agent-agnostic abstraction
//! g(I_agent): the agent's top-most point, drawn as a dot on `env`.
//!
//! A [`Factorizer`] wraps one [`Inpainter`] (VIDM, or the weight-free temporal baseline), loaded
//! once and reused for any number of clips and streams.
//!
//! ```
//! use vidm::gpu::AdapterRequest;
//! use vidm::pipeline::factor::Factorizer;
//! use vidm::pipeline::inpainter::TemporalInpainter;
//! use vidm::pipeline::synth::{SynthClip, SynthOptions};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let baseline = TemporalInpainter::new(&AdapterRequest::from_arg_or_env(None), 64)?;
//! let mut factorizer = Factorizer::new(Box::new(baseline));
//! let synth = SynthClip::generate(&SynthOptions { size: 64, frames: 6, seed: 1 });
//! let clip = factorizer.clip_from_images(synth.names.clone(), &synth.raw, &synth.masks)?;
//! let all = factorizer.factorize_clip(&clip, synth.fps, &mut |_, _| {})?;
//! let last = &all[5];
//! assert_eq!(last.env.width, 64);
//! if let Some(p) = last.point {
//!     println!("the agent's top is at ({}, {}); context frames {:?}", p.x, p.y, last.order);
//! }
//! # Ok(())
//! # }
//! ```
//!
//! With the authors' weights (or the tiny test model) VIDM does the inpainting:
//!
//! ```no_run
//! use vidm::pipeline::factor::Factorizer;
//! use vidm::pipeline::inpainter::{Sampling, VidmInpainter};
//! use vidm::pipeline::{Engine, EngineOptions};
//! use std::path::Path;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let engine = Engine::from_file(Path::new("nohands_weights.ckpt"), None, &EngineOptions::default())?;
//! let mut factorizer = Factorizer::new(Box::new(VidmInpainter::new(engine, Sampling::default())));
//! let clip = factorizer.load_clip(Path::new("clip/raw"), Path::new("clip/masks"))?;
//! let frame = factorizer.factorize(&clip, clip.frames.len() - 1, 30.0)?;
//! # Ok(())
//! # }
//! ```

pub mod batch;
pub mod export;
pub mod inpainter;
pub mod label;
pub mod stream;

use super::clip::{list_images, FRAME_EXTENSIONS};
use super::inpainter::Inpainter;
use super::output::WriteError;
use super::preprocess::{prepare_frame, PreparedFrame, Rgb8, DEFAULT_DILATION};
use super::{frame_order, Clip, ClipError, EngineError};
use crate::gpu::GpuError;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum FactorError {
    #[error(transparent)]
    Clip(#[from] ClipError),
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error("{0}")]
    Input(String),
}

/// Seconds between context frames: the model was trained on frames 36 apart at EPIC-KITCHENS' 50 fps.
pub const CONTEXT_SPACING_S: f64 = 0.72;

/// Frames between context frames of a video at `fps`: round(0.72 s * fps), at least 1.
pub fn context_gap(fps: f64) -> usize {
    ((CONTEXT_SPACING_S * fps).round() as usize).max(1)
}

/// The sample of frame `target` of a video: `per_sample - 1` context frames `gap` apart going
/// back from the target, oldest first, then the target. Near the start of the video, where a
/// context frame would fall before frame 0, frame 0 (the oldest there is) takes its place, so the
/// very first frame is its own context.
pub fn video_order(target: usize, gap: usize, per_sample: usize) -> Vec<usize> {
    (0..per_sample).rev().map(|k| target.saturating_sub(k * gap)).collect()
}

/// The sample of frame `target` of a clip of `len` frames. A clip of exactly `per_sample` frames is
/// one sample, as in the authors' demo: the other frames ascending, then the target. A longer clip is
/// a video at `fps`, sampled as [`video_order`] (and [`super::stream::Stream`]) does.
pub fn clip_order(len: usize, target: usize, fps: f64, per_sample: usize) -> Vec<usize> {
    if len == per_sample {
        frame_order(len, target)
    } else {
        video_order(target, context_gap(fps), per_sample)
    }
}

/// A binary per-pixel mask, row-major; true = agent.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    pub width: usize,
    pub height: usize,
    pub data: Vec<bool>,
}

/// A pixel position: column `x`, row `y`, from the top-left corner.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Point {
    pub x: usize,
    pub y: usize,
}

impl Mask {
    /// The pixels where any channel of `img` is non-zero (a prepared 0/1 mask, or a binarised one).
    pub fn from_image(img: &Rgb8) -> Mask {
        Mask { width: img.width, height: img.height, data: img.data.chunks_exact(3).map(|p| p.iter().any(|&v| v != 0)).collect() }
    }

    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&m| m).count()
    }

    pub fn is_full(&self) -> bool {
        self.data.iter().all(|&m| m)
    }

    /// The top-most mask pixel: the first row holding one, at the median of that row's mask columns
    /// (the lower median of an even count), so a flat fingertip gives its middle, not its left edge.
    pub fn top_point(&self) -> Option<Point> {
        let y = self.data.chunks_exact(self.width.max(1)).position(|row| row.contains(&true))?;
        let row = &self.data[y * self.width..(y + 1) * self.width];
        let columns: Vec<usize> = (0..self.width).filter(|&x| row[x]).collect();
        Some(Point { x: columns[(columns.len() - 1) / 2], y })
    }

    /// White on black, as the demo's `mask * 255` column.
    pub fn to_image(&self) -> Rgb8 {
        Rgb8 { width: self.width, height: self.height, data: self.data.iter().flat_map(|&m| [if m { 255 } else { 0 }; 3]).collect() }
    }
}

/// How the abstraction's dot is drawn: a filled disc.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DotStyle {
    pub radius: usize,
    pub colour: [u8; 3],
}

impl Default for DotStyle {
    /// The paper's green dot.
    fn default() -> Self {
        DotStyle { radius: 5, colour: [0, 255, 0] }
    }
}

/// `img` with a disc of `style` centred on `p`, clipped to the image.
pub fn draw_dot(img: &Rgb8, p: Point, style: DotStyle) -> Rgb8 {
    let mut out = img.clone();
    // A disc larger than the image covers it; clamping keeps the arithmetic in range.
    let r = style.radius.min(img.width + img.height);
    for y in p.y.saturating_sub(r)..(p.y + r + 1).min(img.height) {
        for x in p.x.saturating_sub(r)..(p.x + r + 1).min(img.width) {
            if x.abs_diff(p.x).pow(2) + y.abs_diff(p.y).pow(2) <= r * r {
                out.data[(y * img.width + x) * 3..][..3].copy_from_slice(&style.colour);
            }
        }
    }
    out
}

/// I_agent: the agent's pixels on black, and its alpha (255 on the agent, 0 elsewhere).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AgentLayer {
    pub rgb: Rgb8,
    pub alpha: Vec<u8>,
}

impl AgentLayer {
    pub fn new(raw: &Rgb8, mask: &Mask) -> AgentLayer {
        let rgb = raw.data.chunks_exact(3).zip(&mask.data).flat_map(|(p, &m)| if m { [p[0], p[1], p[2]] } else { [0; 3] }).collect();
        AgentLayer {
            rgb: Rgb8 { width: raw.width, height: raw.height, data: rgb },
            alpha: mask.data.iter().map(|&m| if m { 255 } else { 0 }).collect(),
        }
    }

    /// Interleaved RGBA bytes.
    pub fn to_rgba(&self) -> Vec<u8> {
        self.rgb.data.chunks_exact(3).zip(&self.alpha).flat_map(|(p, &a)| [p[0], p[1], p[2], a]).collect()
    }
}

/// One frame's factorization.
#[derive(Clone, Debug)]
pub struct Factored {
    /// The sample's frame indices in the clip or stream: context oldest first, then this frame.
    pub order: Vec<usize>,
    /// The frame as the inpainter saw it (cropped and resized).
    pub raw: Rgb8,
    /// I_env: `raw` with the agent inpainted away; `raw` itself outside `mask`.
    pub env: Rgb8,
    /// I_agent.
    pub agent: AgentLayer,
    /// M_agent: the dilated binary mask that was inpainted.
    pub mask: Mask,
    /// The agent's top-most point ([`Mask::top_point`]); None when the mask is empty.
    pub point: Option<Point>,
    /// The agent-agnostic abstraction: `env` with a dot at `point`.
    pub abstraction: Rgb8,
}

impl Factored {
    /// This frame's index (the last of `order`).
    pub fn target(&self) -> usize {
        *self.order.last().expect("an order ends with its target")
    }

    /// A line for the user when the mask is empty or covers the whole frame.
    pub fn notice(&self) -> Option<&'static str> {
        if self.point.is_none() {
            Some("the mask is empty: nothing to inpaint, env is the frame unchanged")
        } else if self.mask.is_full() {
            Some("warning: the mask covers the whole frame, so env shows nothing of this frame (all of it is inpainted)")
        } else {
            None
        }
    }
}

/// An inpainter loaded once, with the factorization's settings.
pub struct Factorizer {
    inpainter: Box<dyn Inpainter>,
    pub dot: DotStyle,
    /// Side of the square mask dilation kernel (the demo's `--dilation`).
    pub dilation: usize,
}

impl Factorizer {
    pub fn new(inpainter: Box<dyn Inpainter>) -> Factorizer {
        Factorizer { inpainter, dot: DotStyle::default(), dilation: DEFAULT_DILATION }
    }

    pub fn inpainter(&self) -> &dyn Inpainter {
        self.inpainter.as_ref()
    }

    /// Frames per sample: the context frames plus the target.
    pub fn frames_per_sample(&self) -> usize {
        self.inpainter.frames_per_sample()
    }

    /// Crops, resizes and dilates a frame and its mask for the inpainter; they must share a size.
    pub fn prepare(&self, rgb: &Rgb8, mask: &Rgb8) -> Result<PreparedFrame, FactorError> {
        if (rgb.width, rgb.height) != (mask.width, mask.height) || rgb.width == 0 || rgb.height == 0 {
            return Err(FactorError::Input(format!(
                "the frame is {}x{} and its mask {}x{}: they must share a non-empty size",
                rgb.width, rgb.height, mask.width, mask.height
            )));
        }
        Ok(prepare_frame(rgb, mask, self.inpainter.image_size(), self.dilation))
    }

    /// Loads a clip folder pair (see [`Clip::load`]); fewer frames than one sample is an error.
    pub fn load_clip(&self, frames: &Path, masks: &Path) -> Result<Clip, FactorError> {
        let clip = Clip::load(frames, masks, self.inpainter.image_size(), self.dilation)?;
        self.check_length(&clip, Some(frames))?;
        Ok(clip)
    }

    /// A clip from images in memory, as [`Self::load_clip`] from files.
    pub fn clip_from_images(&self, names: Vec<String>, frames: &[Rgb8], masks: &[Rgb8]) -> Result<Clip, FactorError> {
        if names.len() != frames.len() || frames.len() != masks.len() {
            return Err(FactorError::Input(format!(
                "{} names, {} frames and {} masks: they must pair up",
                names.len(),
                frames.len(),
                masks.len()
            )));
        }
        let prepared = frames
            .iter()
            .zip(masks)
            .zip(&names)
            .map(|((f, m), n)| self.prepare(f, m).map_err(|e| FactorError::Input(format!("{n}: {e}"))))
            .collect::<Result<_, _>>()?;
        let clip = Clip { names, frames: prepared };
        self.check_length(&clip, None)?;
        Ok(clip)
    }

    /// Fewer frames than one sample is an error naming them (their files when from `folder`).
    fn check_length(&self, clip: &Clip, folder: Option<&Path>) -> Result<(), FactorError> {
        let need = self.frames_per_sample();
        if clip.frames.len() >= need {
            return Ok(());
        }
        let (source, frames) = match folder.map(|f| (f, list_images(f, FRAME_EXTENSIONS))) {
            Some((f, Ok(files))) => (f.display().to_string(), files.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")),
            _ => ("the clip".to_string(), clip.names.join(", ")),
        };
        Err(FactorError::Input(format!(
            "{source}: {} frame(s) ({frames}); the model needs at least {need} ({} context frames + the target)",
            clip.frames.len(),
            need - 1
        )))
    }

    /// Frame `target` of `clip`, its context chosen by [`clip_order`] (`fps` is the video's frame
    /// rate; a clip of exactly one sample's frames ignores it).
    pub fn factorize(&mut self, clip: &Clip, target: usize, fps: f64) -> Result<Factored, FactorError> {
        if target >= clip.frames.len() {
            return Err(FactorError::Input(format!("target frame {target}: the clip has {} frames", clip.frames.len())));
        }
        let order = clip_order(clip.frames.len(), target, fps, self.frames_per_sample());
        Ok(self.factorize_orders(&clip.frames, &[order], &mut |_, _| {})?.remove(0))
    }

    /// Every frame of `clip`, each with its context chosen by [`clip_order`], in as few inpainter
    /// calls as its batching allows (each frame is encoded once). `progress(done, total)`.
    pub fn factorize_clip(&mut self, clip: &Clip, fps: f64, progress: &mut dyn FnMut(usize, usize)) -> Result<Vec<Factored>, FactorError> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(FactorError::Input(format!("fps must be a positive number, got {fps}")));
        }
        let n = clip.frames.len();
        let orders: Vec<Vec<usize>> = (0..n).map(|t| clip_order(n, t, fps, self.frames_per_sample())).collect();
        self.factorize_orders(&clip.frames, &orders, progress)
    }

    /// The factorization of the last frame of each order (indices into `frames`, context first).
    /// Targets with an empty mask are returned unchanged without running the inpainter.
    pub fn factorize_orders(
        &mut self,
        frames: &[PreparedFrame],
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Factored>, FactorError> {
        let (size, per_sample) = (self.inpainter.image_size(), self.frames_per_sample());
        if let Some(f) = frames.iter().position(|f| f.size() != size || f.rgb.height != size) {
            return Err(FactorError::Input(format!(
                "frame {f} is {}x{}, the inpainter takes {size}x{size}",
                frames[f].rgb.width, frames[f].rgb.height
            )));
        }
        if let Some(o) = orders.iter().find(|o| o.len() != per_sample || o.iter().any(|&i| i >= frames.len())) {
            return Err(FactorError::Input(format!("frame order {o:?}: needs {per_sample} indices into the {} frames", frames.len())));
        }
        let masks: Vec<Mask> = orders.iter().map(|o| Mask::from_image(&frames[*o.last().expect("checked length")].mask)).collect();
        let to_inpaint: Vec<Vec<usize>> = orders.iter().zip(&masks).filter(|(_, m)| m.count() > 0).map(|(o, _)| o.clone()).collect();
        let mut inpainted = self.inpainter.inpaint(frames, &to_inpaint, progress)?.into_iter();
        let mut out = Vec::with_capacity(orders.len());
        for (order, mask) in orders.iter().zip(masks) {
            let raw = frames[*order.last().expect("checked length")].rgb.clone();
            let env = if mask.count() > 0 {
                inpainted
                    .next()
                    .ok_or_else(|| FactorError::Input(format!("the {} inpainter returned too few frames", self.inpainter.name())))?
            } else {
                raw.clone()
            };
            let point = mask.top_point();
            let abstraction = match point {
                Some(p) => draw_dot(&env, p, self.dot),
                None => env.clone(),
            };
            out.push(Factored { order: order.clone(), agent: AgentLayer::new(&raw, &mask), raw, env, mask, point, abstraction });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(width: usize, rows: &[&str]) -> Mask {
        Mask { width, height: rows.len(), data: rows.iter().flat_map(|r| r.chars().map(|c| c == '#')).collect() }
    }

    #[test]
    fn top_point_is_the_median_of_the_first_masked_row() {
        assert_eq!(mask(5, &[".....", ".###.", "#####"]).top_point(), Some(Point { x: 2, y: 1 }));
        assert_eq!(mask(4, &["....", "#..#"]).top_point(), Some(Point { x: 0, y: 1 }), "lower median of an even count");
        assert_eq!(mask(3, &["...", "..."]).top_point(), None);
    }

    #[test]
    fn context_goes_back_in_gaps_and_repeats_frame_0_at_the_start() {
        assert_eq!(context_gap(50.0), 36);
        assert_eq!(context_gap(30.0), 22);
        assert_eq!(context_gap(0.1), 1);
        assert_eq!(video_order(100, 22, 4), vec![34, 56, 78, 100]);
        assert_eq!(video_order(30, 22, 4), vec![0, 0, 8, 30]);
        assert_eq!(video_order(0, 22, 4), vec![0, 0, 0, 0]);
        assert_eq!(clip_order(4, 1, 30.0, 4), vec![0, 2, 3, 1], "one sample: the demo's rotation");
        assert_eq!(clip_order(5, 4, 2.8, 4), vec![0, 0, 2, 4], "a video: gap round(0.72 * 2.8) = 2");
    }

    #[test]
    fn dot_is_a_clipped_disc() {
        let img = Rgb8 { width: 5, height: 4, data: vec![9; 60] };
        let out = draw_dot(&img, Point { x: 0, y: 0 }, DotStyle { radius: 1, colour: [0, 255, 0] });
        let green: Vec<usize> = (0..20).filter(|&p| out.data[p * 3..p * 3 + 3] == [0, 255, 0]).collect();
        assert_eq!(green, vec![0, 1, 5]);
    }

    #[test]
    fn agent_layer_keeps_only_the_agent() {
        let raw = Rgb8 { width: 2, height: 1, data: vec![1, 2, 3, 4, 5, 6] };
        let layer = AgentLayer::new(&raw, &mask(2, &[".#"]));
        assert_eq!(layer.to_rgba(), vec![0, 0, 0, 0, 4, 5, 6, 255]);
    }
}
