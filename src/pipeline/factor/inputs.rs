//! The calls a front end makes with images in memory (the C ABI and the Python package translate
//! to these and nothing else): frames handed over in any [`PixelEncoding`], with their masks or for
//! the segmenter to mask, copied in once, factorized as a clip, one target, or a stream's next
//! frame, with the call's per-stage times.
//!
//! [`PixelEncoding`]: crate::pipeline::pixels::PixelEncoding

use super::stream::StreamRing;
use super::{FactorError, Factored, Factorizer};
use crate::gpu::tune::TableId;
use crate::pipeline::image::Rgb8;
use crate::pipeline::pixels::{PixelLayout, PixelView};
use crate::pipeline::Clip;
use crate::setting::Setting;
use std::time::{Duration, Instant};

/// Frames and their masks (None: the segmenter makes them), copied into the library's RGB.
pub struct FrameInputs {
    frames: Vec<Rgb8>,
    masks: Option<Vec<Rgb8>>,
    /// The copy's time, part of the call's pre-processing.
    copied: Duration,
}

impl FrameInputs {
    /// Copies `frames` and `masks` (one per frame, of its size; None for the segmenter) in, once
    /// every image's layout (checked by [`PixelView::new`]) and the copies' total against the
    /// machine's available memory are known good: nothing is allocated for a call that cannot run.
    pub fn copy(frames: &[PixelView], masks: Option<&[PixelView]>) -> Result<FrameInputs, FactorError> {
        let started = Instant::now();
        if frames.is_empty() {
            return Err(FactorError::NoFrames);
        }
        if let Some(masks) = masks.filter(|m| m.len() != frames.len()) {
            return Err(FactorError::Pairing { names: frames.len(), frames: frames.len(), masks: masks.len() });
        }
        Self::check_copy(frames.len(), frames.iter().chain(masks.unwrap_or_default()).map(PixelView::layout))?;
        let convert = |views: &[PixelView]| views.iter().map(PixelView::to_rgb8).collect::<Vec<_>>();
        Ok(FrameInputs { frames: convert(frames), masks: masks.map(convert), copied: started.elapsed() })
    }

    /// The copies of `frames` frames' images of `layouts` (frames and masks) against the
    /// machine's available memory: for callers that check before they can make the views.
    pub fn check_copy(frames: usize, layouts: impl IntoIterator<Item = PixelLayout>) -> Result<(), FactorError> {
        let bytes = layouts.into_iter().fold(0u64, |sum, l| sum.saturating_add(l.rgb8_bytes()));
        crate::limits::host_memory(Setting::Frames, frames, "the frames and masks, copied as RGB,", bytes)
            .map_err(FactorError::InputsTooLarge)
    }

    /// Frames already in the library's RGB.
    pub fn of_rgb(frames: Vec<Rgb8>, masks: Option<Vec<Rgb8>>) -> FrameInputs {
        FrameInputs { frames, masks, copied: Duration::ZERO }
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}

/// Per-stage wall-clock times of one call, as every front end reports them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CallTimes {
    /// Copying, cropping, resizing and dilating: the call's work before the inpainter, less the
    /// segmenter's.
    pub preprocess: Duration,
    /// The segmenter's masks (zero when masks were given).
    pub segment: Duration,
    /// The inpainter's stages (zero for the temporal baseline, which reports none).
    pub encode: Duration,
    pub sample: Duration,
    pub decode: Duration,
    /// Frames the VQ encoder ran on.
    pub encoded_frames: usize,
    /// The schedule table the inpainter recorded with (as `vidm info` names it).
    pub schedules: TableId,
}

/// `d` in milliseconds, as every front end reports times.
pub fn millis(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

impl CallTimes {
    /// Each stage's name and milliseconds, in the order the call runs them.
    pub fn stages_ms(&self) -> [(&'static str, f64); 5] {
        [
            ("preprocess", millis(self.preprocess)),
            ("segment", millis(self.segment)),
            ("encode", millis(self.encode)),
            ("sample", millis(self.sample)),
            ("decode", millis(self.decode)),
        ]
    }
}

/// A call's result and its times.
#[derive(Clone, Debug)]
pub struct Timed<T> {
    pub value: T,
    pub times: CallTimes,
}

impl Factorizer {
    /// The factorization of frame `target` of the clip `inputs` make, its context chosen as
    /// [`Factorizer::factorize`] chooses it.
    pub fn factorize_inputs(&mut self, inputs: FrameInputs, target: usize, fps: f64) -> Result<Timed<Factored>, FactorError> {
        self.timed(inputs, |f, clip| f.factorize(clip, target, fps))
    }

    /// Every frame of the clip `inputs` make, as [`Factorizer::factorize_clip`].
    pub fn factorize_clip_inputs(&mut self, inputs: FrameInputs, fps: f64) -> Result<Timed<Vec<Factored>>, FactorError> {
        self.timed(inputs, |f, clip| f.factorize_clip(clip, fps, &mut |_, _| {}))
    }

    /// `work` on the clip of `inputs`, with the times of both.
    fn timed<T>(
        &mut self,
        inputs: FrameInputs,
        work: impl FnOnce(&mut Self, &Clip) -> Result<T, FactorError>,
    ) -> Result<Timed<T>, FactorError> {
        // A call's times are its own: what ran before it is not counted.
        self.take_report();
        let started = Instant::now();
        let names = (0..inputs.len()).map(|i| format!("frame {i}")).collect();
        let clip = match &inputs.masks {
            Some(masks) => self.clip_from_images(names, &inputs.frames, masks)?,
            None => self.clip_from_frames(names, &inputs.frames)?,
        };
        let prepared = started.elapsed();
        let value = work(self, &clip)?;
        Ok(Timed { value, times: self.call_times(inputs.copied + prepared) })
    }

    /// The times of the call whose work before the inpainter took `before`: the reports since
    /// the last, with the segmenter's share taken out of `before`.
    pub(super) fn call_times(&mut self, before: Duration) -> CallTimes {
        let report = self.take_report().unwrap_or_default();
        let t = report.times;
        CallTimes {
            preprocess: before.saturating_sub(t.segment),
            segment: t.segment,
            encode: t.encode,
            sample: t.sample,
            decode: t.decode,
            encoded_frames: report.encoded_frames,
            schedules: self.inpainter_gpu().map(|g| g.tuner.table_id()).unwrap_or_default(),
        }
    }
}

impl StreamRing {
    /// Adds the next frame of `inputs` (exactly one, with its mask or for the segmenter) and
    /// factorizes it on `factorizer`, with the push's times.
    pub fn push_inputs(&mut self, factorizer: &mut Factorizer, inputs: FrameInputs) -> Result<Timed<Factored>, FactorError> {
        if inputs.len() != 1 {
            return Err(FactorError::StreamTakesOne { given: inputs.len() });
        }
        factorizer.take_report(); // the push's times are its own
        let started = Instant::now();
        let mask = inputs.masks.as_ref().map(|m| &m[0]);
        let prepared = factorizer.prepare(&inputs.frames[0], mask).map_err(|e| self.at_frame(e))?;
        let before = inputs.copied + started.elapsed();
        let value = self.push_prepared(factorizer, prepared)?;
        Ok(Timed { value, times: factorizer.call_times(before) })
    }
}
