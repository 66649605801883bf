//! The agent–environment factorization of the paper, frame by frame: `env` (I_env, the frame with
//! the agent inpainted away), `agent` (I_agent, the agent's pixels on black with an alpha mask),
//! `mask` (M_agent, the dilated binary mask that was inpainted) and the agent-agnostic abstraction
//! g(I_agent): the agent's top-most point, drawn as a dot on `env`.
//!
//! A [`Factorizer`] wraps one [`Inpainter`] (VIDM, the single-frame LDM baseline of `diffusion.rs`, or
//! the weight-free temporal baseline), loaded once and reused for any number of clips and streams.
//!
//! ```
//! use vidm::gpu::AdapterRequest;
//! use vidm::pipeline::factor::Factorizer;
//! use vidm::pipeline::factor::temporal::TemporalInpainter;
//! use vidm::pipeline::demo::synth::{SynthClip, SynthOptions};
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
//! use vidm::pipeline::factor::diffusion::{DiffusionInpainter, Sampling};
//! use vidm::pipeline::{Engine, EngineOptions};
//! use std::path::Path;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let engine = Engine::from_file(Path::new("nohands_weights.ckpt"), None, &EngineOptions::default())?;
//! let mut factorizer = Factorizer::new(Box::new(DiffusionInpainter::vidm(engine, Sampling::default())));
//! let clip = factorizer.load_clip(Path::new("clip/raw"), Path::new("clip/masks"))?;
//! let frame = factorizer.factorize(&clip, clip.frames.len() - 1, 30.0)?;
//! # Ok(())
//! # }
//! ```
//!
//! Frames alone: a factorizer [`with_segmenter`](Factorizer::with_segmenter) makes the masks
//! itself ([`Factorizer::load_frames`], [`Factorizer::clip_from_frames`],
//! [`stream::Stream::push_frame`]); its masks then take exactly the path given masks take.
//!
//! ```no_run
//! # use vidm::pipeline::factor::Factorizer;
//! # use vidm::pipeline::segment::Segmenter;
//! # use std::path::Path;
//! # fn run(factorizer: Factorizer, segmenter: Segmenter) -> Result<(), Box<dyn std::error::Error>> {
//! let mut factorizer = factorizer.with_segmenter(segmenter);
//! let clip = factorizer.load_frames(Path::new("clip/raw"))?;
//! let all = factorizer.factorize_clip(&clip, 30.0, &mut |_, _| {})?;
//! let report = factorizer.take_report().expect("the segmenter's time at least");
//! println!("{} frames, segmenting took {:?}", all.len(), report.times.segment);
//! # Ok(())
//! # }
//! ```

pub mod batch;
pub mod context;
pub mod diffusion;
pub mod draw;
mod error;
pub mod export;
mod factored;
mod full;
pub mod inpainter;
pub mod inputs;
pub mod label;
pub mod pipeline;
mod segmented;
pub mod settings;
pub mod source;
pub mod stream;
pub mod temporal;
pub mod window;

pub use crate::pipeline::image::{Mask, Point};
pub use context::{clip_order, context_gap, video_order, CONTEXT_SPACING_S};
pub use draw::{draw_dot, AgentLayer, DotStyle};
pub use error::ErrorKind;
pub use error::FactorError;
pub use factored::Factored;

use super::cancel::Cancel;
use super::clip::{list_images, FRAME_EXTENSIONS};
use super::engine::FrameKeys;
use super::image::Rgb8;
use super::preprocess::{prepare_frame, FullFrame, PreparedFrame, DEFAULT_DILATION};
use super::segment::Segmenter;
use super::{Clip, RunReport};
use inpainter::Inpainter;
use std::path::Path;
use std::time::Duration;

/// An inpainter loaded once, with the factorization's settings, and optionally a segmenter that
/// makes the masks from the frames (see [`Factorizer::with_segmenter`]).
pub struct Factorizer {
    inpainter: Box<dyn Inpainter>,
    segmenter: Option<Segmenter>,
    /// The segmenter's work since the last report: frames and time.
    segmented: (usize, Duration),
    pub dot: DotStyle,
    /// Side of the square mask dilation kernel (the demo's `--dilation`).
    pub dilation: usize,
    /// Whole frames at their own resolution (`--full-frame`, [`crate::pipeline::preprocess::windows`])
    /// instead of the demo's centre crop at the inpainter's size: clips loaded or made from images
    /// from then on are whole.
    pub full_frame: bool,
    /// Polled between the inpainter's steps by every call (clips, single targets, stream pushes):
    /// when requested, the call fails with `EngineError::Cancelled` and returns no results.
    pub cancel: Option<Cancel>,
    /// What `FactorizerSettings::build` took (None for one made with `new`).
    built: Option<settings::BuildReport>,
}

impl Factorizer {
    pub fn new(inpainter: Box<dyn Inpainter>) -> Factorizer {
        Factorizer {
            inpainter,
            segmenter: None,
            segmented: (0, Duration::ZERO),
            dot: DotStyle::default(),
            dilation: DEFAULT_DILATION,
            full_frame: false,
            cancel: None,
            built: None,
        }
    }

    pub fn inpainter(&self) -> &dyn Inpainter {
        self.inpainter.as_ref()
    }

    /// What building it took: its time, the warm-up's share, and a tuning phase's outcome.
    pub fn built(&self) -> Option<&settings::BuildReport> {
        self.built.as_ref()
    }

    /// Records and compiles what requests run (`FactorizerSettings::build` does it), so the first
    /// request takes the time of the later ones.
    pub fn warm_up(&mut self) -> Result<(), FactorError> {
        Ok(self.inpainter.warm_up()?)
    }

    /// The device the inpainter runs on, if it runs on one.
    pub fn inpainter_gpu(&self) -> Option<&std::sync::Arc<crate::gpu::Gpu>> {
        self.inpainter.gpu()
    }

    /// The report of the work since the last call: the engine's (see [`Inpainter::take_report`])
    /// with the segmenter's frames and time in it; None when neither ran.
    pub fn take_report(&mut self) -> Option<RunReport> {
        let mut report = self.inpainter.take_report();
        let (frames, time) = std::mem::take(&mut self.segmented);
        if frames > 0 {
            let report = report.get_or_insert_with(RunReport::default);
            report.segmented_frames += frames;
            report.times.segment += time;
        }
        report
    }

    /// Frames per sample: the context frames plus the target.
    pub fn frames_per_sample(&self) -> usize {
        self.inpainter.frames_per_sample()
    }

    /// Crops, resizes and dilates a frame and its mask (of its size) for the inpainter; None: the
    /// segmenter's mask (a factorizer with a segmenter takes no masks, one without needs them).
    pub fn prepare(&mut self, rgb: &Rgb8, mask: Option<&Rgb8>) -> Result<PreparedFrame, FactorError> {
        match mask {
            Some(mask) => {
                self.no_segmenter()?;
                self.prepare_pair(rgb, mask)
            }
            None => {
                let mask = self.segment(rgb)?;
                self.prepare_pair(rgb, &mask)
            }
        }
    }

    /// Masks come from the caller or the segmenter, never both.
    fn no_segmenter(&self) -> Result<(), FactorError> {
        match self.segmenter {
            Some(_) => Err(FactorError::MasksAndSegmenter),
            None => Ok(()),
        }
    }

    /// [`Self::prepare`] whoever made the mask.
    fn prepare_pair(&self, rgb: &Rgb8, mask: &Rgb8) -> Result<PreparedFrame, FactorError> {
        self.check_pair(rgb, mask)?;
        Ok(prepare_frame(rgb, mask, self.inpainter.image_size(), self.dilation))
    }

    /// A frame and its mask whole, with their windows for the inpainter; they must share a size.
    fn prepare_full(&self, rgb: &Rgb8, mask: &Rgb8) -> Result<FullFrame, FactorError> {
        self.check_pair(rgb, mask)?;
        Ok(FullFrame::prepare(rgb, mask, self.inpainter.image_size(), self.dilation)?)
    }

    fn check_pair(&self, rgb: &Rgb8, mask: &Rgb8) -> Result<(), FactorError> {
        rgb.check().map_err(|source| FactorError::Image { what: "frame", source })?;
        mask.check().map_err(|source| FactorError::Image { what: "mask", source })?;
        if (rgb.width, rgb.height) != (mask.width, mask.height) || rgb.width == 0 || rgb.height == 0 {
            return Err(FactorError::SizeMismatch {
                frame_width: rgb.width,
                frame_height: rgb.height,
                mask_width: mask.width,
                mask_height: mask.height,
            });
        }
        Ok(())
    }

    /// Loads a clip folder pair (see [`Clip::load_as`], whole with [`Self::full_frame`]); fewer
    /// frames than one sample is an error.
    pub fn load_clip(&self, frames: &Path, masks: &Path) -> Result<Clip, FactorError> {
        self.no_segmenter()?;
        let clip = Clip::load_as(frames, masks, self.inpainter.image_size(), self.dilation, self.full_frame)?;
        self.check_length(&clip, Some(frames))?;
        Ok(clip)
    }

    /// A clip from images in memory, as [`Self::load_clip`] from files.
    pub fn clip_from_images(&self, names: Vec<String>, frames: &[Rgb8], masks: &[Rgb8]) -> Result<Clip, FactorError> {
        self.no_segmenter()?;
        self.clip_of_pairs(names, frames, masks)
    }

    /// [`Self::clip_from_images`] whoever made the masks.
    pub(crate) fn clip_of_pairs(&self, names: Vec<String>, frames: &[Rgb8], masks: &[Rgb8]) -> Result<Clip, FactorError> {
        let clip = self.prepare_clip(names, frames, masks)?;
        self.check_length(&clip, None)?;
        Ok(clip)
    }

    /// Each frame with its mask, cropped or whole as [`Self::full_frame`] says; a frame's problem
    /// named by its frame.
    fn prepare_clip(&self, names: Vec<String>, frames: &[Rgb8], masks: &[Rgb8]) -> Result<Clip, FactorError> {
        if names.len() != frames.len() || frames.len() != masks.len() {
            return Err(FactorError::Pairing { names: names.len(), frames: frames.len(), masks: masks.len() });
        }
        let named = |n: &str, e| FactorError::Frame { name: n.to_string(), source: Box::new(e) };
        let pairs = || frames.iter().zip(masks).zip(&names);
        Ok(if self.full_frame {
            let full = pairs().map(|((f, m), n)| self.prepare_full(f, m).map_err(|e| named(n, e))).collect::<Result<Vec<_>, _>>()?;
            full::check_sizes(&full)?;
            Clip { names, frames: Vec::new(), full, sources: Vec::new() }
        } else {
            let frames = pairs().map(|((f, m), n)| self.prepare_pair(f, m).map_err(|e| named(n, e))).collect::<Result<_, _>>()?;
            Clip { names, frames, full: Vec::new(), sources: Vec::new() }
        })
    }

    /// Fewer frames than one sample is an error naming them (their files when from `folder`).
    fn check_length(&self, clip: &Clip, folder: Option<&Path>) -> Result<(), FactorError> {
        let need = self.frames_per_sample();
        if clip.len() >= need {
            return Ok(());
        }
        let (place, frames) = match folder.map(|f| (f, list_images(f, FRAME_EXTENSIONS))) {
            Some((f, Ok(files))) => (f.display().to_string(), files.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")),
            _ => ("the clip".to_string(), clip.names.join(", ")),
        };
        Err(FactorError::TooFewFrames { place, count: clip.len(), frames, need })
    }

    /// Frame `target` of `clip`, its context chosen by [`clip_order`] (`fps` is the video's frame
    /// rate; a clip of exactly one sample's frames ignores it).
    pub fn factorize(&mut self, clip: &Clip, target: usize, fps: f64) -> Result<Factored, FactorError> {
        let fps = crate::limits::fps(fps)?;
        if target >= clip.len() {
            return Err(FactorError::Target { target, frames: clip.len() });
        }
        let order = clip_order(clip.len(), target, fps, self.frames_per_sample());
        Ok(self.factorize_clip_orders(clip, &[order], &mut |_, _| {})?.remove(0))
    }

    /// Every frame of `clip`, each with its context chosen by [`clip_order`], in as few inpainter
    /// calls as its batching allows (each frame is encoded once). `progress(done, total)`.
    pub fn factorize_clip(&mut self, clip: &Clip, fps: f64, progress: &mut dyn FnMut(usize, usize)) -> Result<Vec<Factored>, FactorError> {
        let fps = crate::limits::fps(fps)?;
        let n = clip.len();
        let orders: Vec<Vec<usize>> = (0..n).map(|t| clip_order(n, t, fps, self.frames_per_sample())).collect();
        self.factorize_clip_orders(clip, &orders, progress)
    }

    fn factorize_clip_orders(
        &mut self,
        clip: &Clip,
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Factored>, FactorError> {
        if clip.is_full_frame() {
            self.factorize_full_orders(&clip.full, orders, progress)
        } else {
            self.factorize_orders(&clip.frames, orders, progress)
        }
    }

    /// The factorization of the last frame of each order (indices into `frames`, context first).
    /// Targets with an empty mask are returned unchanged without running the inpainter.
    pub fn factorize_orders(
        &mut self,
        frames: &[PreparedFrame],
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Factored>, FactorError> {
        self.factorize_keyed(frames, None, orders, progress)
    }

    /// [`Self::factorize_orders`] of frames that later calls take again, named by `keys` (see
    /// [`Inpainter::inpaint_keyed`]): a stream's ring, a clip's window.
    pub(crate) fn factorize_keyed(
        &mut self,
        frames: &[PreparedFrame],
        keys: Option<FrameKeys>,
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Factored>, FactorError> {
        let size = self.inpainter.image_size();
        if let Some(f) = frames.iter().position(|f| f.size() != size || f.rgb.height != size) {
            return Err(FactorError::FrameSize { frame: f, width: frames[f].rgb.width, height: frames[f].rgb.height, size });
        }
        self.check_orders(frames.len(), orders)?;
        let masks: Vec<Mask> = orders.iter().map(|o| Mask::from_image(&frames[*o.last().expect("checked length")].mask)).collect();
        let to_inpaint: Vec<Vec<usize>> = orders.iter().zip(&masks).filter(|(_, m)| m.count() > 0).map(|(o, _)| o.clone()).collect();
        let cancel = self.cancel.as_ref();
        let inpainted = match keys {
            Some(keys) => self.inpainter.inpaint_keyed(frames, keys, &to_inpaint, progress, cancel)?,
            None => self.inpainter.inpaint(frames, &to_inpaint, progress, cancel)?,
        };
        let mut inpainted = inpainted.into_iter();
        let mut out = Vec::with_capacity(orders.len());
        for (order, mask) in orders.iter().zip(masks) {
            let raw = frames[*order.last().expect("checked length")].rgb.clone();
            let env = if mask.count() > 0 {
                inpainted.next().ok_or_else(|| FactorError::TooFewResults(self.inpainter.name()))?
            } else {
                raw.clone()
            };
            out.push(self.factored(order, raw, env, mask));
        }
        Ok(out)
    }

    /// Every order holds one sample's indices into `frames` frames.
    fn check_orders(&self, frames: usize, orders: &[Vec<usize>]) -> Result<(), FactorError> {
        let per_sample = self.frames_per_sample();
        match orders.iter().find(|o| o.len() != per_sample || o.iter().any(|&i| i >= frames)) {
            Some(o) => Err(FactorError::Order { order: o.clone(), per_sample, frames }),
            None => Ok(()),
        }
    }

    /// A target's factorization from its frame, I_env and M_agent.
    fn factored(&self, order: &[usize], raw: Rgb8, env: Rgb8, mask: Mask) -> Factored {
        let point = mask.top_point();
        let abstraction = match point {
            Some(p) => draw_dot(&env, p, self.dot),
            None => env.clone(),
        };
        Factored { order: order.to_vec(), agent: AgentLayer::new(&raw, &mask), raw, env, mask, point, abstraction }
    }
}
