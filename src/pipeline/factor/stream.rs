//! Factorization of a live video (a robot's camera): frames and masks arrive one at a time.
//!
//! Each new frame is factorized with context frames [`context_gap`]`(fps)` frames apart going back
//! from it (about 0.72 s, as the model was trained), so the stream keeps only the last
//! `(frames_per_sample - 1) * gap + 1` frames in a ring buffer: memory stays bounded however long
//! it runs. At the start of the video, while fewer past frames exist than the context reaches back,
//! frame 0 stands in for the missing ones (see [`video_order`]); the very first frame is its own
//! context, so the inpainter sees no other view of what the agent hides there.
//!
//! ```no_run
//! # use vidm::pipeline::{factor::{Factorizer, stream::Stream}, image::Rgb8};
//! # fn camera() -> impl Iterator<Item = (Rgb8, Rgb8)> { std::iter::empty() }
//! # fn run(factorizer: &mut Factorizer) -> Result<(), vidm::pipeline::factor::FactorError> {
//! let mut stream = Stream::new(factorizer, 30.0)?;
//! for (frame, mask) in camera() {
//!     let factored = stream.push(&frame, &mask)?;
//!     println!("frame {}: agent top {:?}", factored.target(), factored.point);
//! }
//! # Ok(())
//! # }
//! ```
//!
//! [`StreamRing`] is the same stream without the borrow, for owners that hold the factorizer some
//! other way (the Python binding shares it behind a lock): each push is handed the factorizer.
//!
//! With a segmenter on the factorizer, [`Stream::push_frame`] takes the frame alone.

use crate::pipeline::engine::FrameKeys;
use crate::pipeline::factor::inputs::{FrameInputs, Timed};
use crate::pipeline::factor::{context_gap, video_order, FactorError, Factored, Factorizer};
use crate::pipeline::image::Rgb8;
use crate::pipeline::preprocess::PreparedFrame;
use std::collections::VecDeque;

/// A stream on a factorizer it borrows for its lifetime.
pub struct Stream<'f> {
    factorizer: &'f mut Factorizer,
    ring: StreamRing,
}

impl<'f> Stream<'f> {
    /// A stream of a video at `fps` frames per second.
    pub fn new(factorizer: &'f mut Factorizer, fps: f64) -> Result<Stream<'f>, FactorError> {
        let ring = StreamRing::new(factorizer, fps)?;
        Ok(Stream { factorizer, ring })
    }

    /// Frames between context frames.
    pub fn gap(&self) -> usize {
        self.ring.gap()
    }

    /// The most frames the ring buffer holds.
    pub fn capacity(&self) -> usize {
        self.ring.capacity()
    }

    /// Frames held now.
    pub fn buffered(&self) -> usize {
        self.ring.buffered()
    }

    /// Frames pushed so far.
    pub fn frames_seen(&self) -> usize {
        self.ring.frames_seen()
    }

    /// The factorizer the stream runs on (to prepare frames or take its engine's report between pushes).
    pub fn factorizer(&mut self) -> &mut Factorizer {
        self.factorizer
    }

    /// Adds the next frame and its mask (any size, the same for both) and factorizes it.
    pub fn push(&mut self, frame: &Rgb8, mask: &Rgb8) -> Result<Factored, FactorError> {
        self.ring.push(self.factorizer, frame, mask)
    }

    /// Adds the next frame alone (any size) and factorizes it; its mask is the factorizer's
    /// segmenter's (see [`Factorizer::with_segmenter`]).
    pub fn push_frame(&mut self, frame: &Rgb8) -> Result<Factored, FactorError> {
        self.ring.push_frame(self.factorizer, frame)
    }

    /// [`Self::push`] for a frame already prepared at the inpainter's size.
    pub fn push_prepared(&mut self, frame: PreparedFrame) -> Result<Factored, FactorError> {
        self.ring.push_prepared(self.factorizer, frame)
    }

    /// [`StreamRing::push_inputs`]: the next frame as a front end hands it over, with the push's times.
    pub fn push_inputs(&mut self, inputs: FrameInputs) -> Result<Timed<Factored>, FactorError> {
        self.ring.push_inputs(self.factorizer, inputs)
    }
}

/// A stream's state: the ring buffer of the last frames that are context, and the frame count.
/// Each push takes the factorizer the ring was made for (its frames per sample and size). The
/// ring's frames are a keyed sequence ([`FrameKeys`]): the inpainter keeps their latents while the
/// ring holds them, so a push encodes its own frame only.
pub struct StreamRing {
    gap: usize,
    per_sample: usize,
    ring: VecDeque<PreparedFrame>,
    /// Index of the next frame pushed.
    next: usize,
    /// The ring's [`FrameKeys::sequence`]: frame indices are the stream's.
    sequence: u64,
}

impl StreamRing {
    /// The state of a stream of a video at `fps` frames per second on `factorizer`.
    pub fn new(factorizer: &Factorizer, fps: f64) -> Result<StreamRing, FactorError> {
        // Before anything sized by it: the ring holds (frames per sample - 1) * context_gap(fps) frames.
        let fps = crate::limits::fps(fps)?;
        if factorizer.full_frame {
            return Err(FactorError::StreamFullFrame);
        }
        let (gap, per_sample) = (context_gap(fps), factorizer.frames_per_sample());
        let capacity = (per_sample - 1) * gap + 1;
        Ok(StreamRing { gap, per_sample, ring: VecDeque::with_capacity(capacity), next: 0, sequence: FrameKeys::new_sequence() })
    }

    /// Frames between context frames.
    pub fn gap(&self) -> usize {
        self.gap
    }

    /// The most frames the ring buffer holds.
    pub fn capacity(&self) -> usize {
        (self.per_sample - 1) * self.gap + 1
    }

    /// Frames held now.
    pub fn buffered(&self) -> usize {
        self.ring.len()
    }

    /// Frames pushed so far.
    pub fn frames_seen(&self) -> usize {
        self.next
    }

    /// Adds the next frame and its mask (any size, the same for both) and factorizes it on `factorizer`.
    pub fn push(&mut self, factorizer: &mut Factorizer, frame: &Rgb8, mask: &Rgb8) -> Result<Factored, FactorError> {
        let prepared = factorizer.prepare(frame, Some(mask)).map_err(|e| self.at_frame(e))?;
        self.push_prepared(factorizer, prepared)
    }

    /// Adds the next frame alone (any size) and factorizes it on `factorizer`; its mask is the
    /// factorizer's segmenter's (see [`Factorizer::with_segmenter`]).
    pub fn push_frame(&mut self, factorizer: &mut Factorizer, frame: &Rgb8) -> Result<Factored, FactorError> {
        let prepared = factorizer.prepare(frame, None).map_err(|e| self.at_frame(e))?;
        self.push_prepared(factorizer, prepared)
    }

    /// `e` named by the frame being pushed.
    pub(super) fn at_frame(&self, e: FactorError) -> FactorError {
        FactorError::StreamFrame { index: self.next, source: Box::new(e) }
    }

    /// [`Self::push`] for a frame already prepared at the inpainter's size.
    pub fn push_prepared(&mut self, factorizer: &mut Factorizer, frame: PreparedFrame) -> Result<Factored, FactorError> {
        let size = factorizer.inpainter().image_size();
        if (frame.rgb.width, frame.rgb.height) != (size, size) {
            return Err(self.at_frame(FactorError::FrameSize { frame: self.next, width: frame.rgb.width, height: frame.rgb.height, size }));
        }
        let evicted = if self.ring.len() == self.capacity() { self.ring.pop_front() } else { None };
        self.ring.push_back(frame);
        let target = self.next;
        let order = video_order(target, self.gap, self.per_sample);
        let oldest = target + 1 - self.ring.len();
        let local: Vec<usize> = order.iter().map(|&f| f - oldest).collect();
        let keys = FrameKeys { sequence: self.sequence, first: oldest };
        // A factorizer of another frames-per-sample than the ring's is refused there (FactorError::Order).
        match factorizer.factorize_keyed(self.ring.make_contiguous(), Some(keys), &[local], &mut |_, _| {}) {
            Ok(mut results) => {
                self.next += 1;
                let mut factored = results.remove(0);
                factored.order = order;
                Ok(factored)
            }
            // A failed (or cancelled) push leaves the stream as it was: the frame was not seen (and
            // the inpainter kept no latent of it).
            Err(e) => {
                self.ring.pop_back();
                if let Some(oldest) = evicted {
                    self.ring.push_front(oldest);
                }
                Err(e)
            }
        }
    }
}
