//! A clip's frames arriving one at a time, factorized a batch of targets per inpainter call, holding
//! only the frames a later target can still take as context: at most `reach + targets + 1` of them
//! (`reach = (frames_per_sample - 1) * gap`), however long the clip. The targets and their context
//! are those [`Factorizer::factorize_clip`] chooses ([`clip_order`]), so the results are the same.
//!
//! The window's frames are a keyed sequence ([`FrameKeys`]): the inpainter keeps the latents of the
//! frames the window holds between calls, so each frame is encoded once (VIDM's VQ encoder).

use crate::pipeline::engine::FrameKeys;
use crate::pipeline::factor::{clip_order, context_gap, FactorError, Factored, Factorizer};
use crate::pipeline::preprocess::PreparedFrame;
use std::collections::VecDeque;

/// The fewest targets per inpainter call: enough for the engine's batches (more when the context
/// reaches further back, see above).
pub const TARGETS_PER_CALL: usize = 8;

pub struct Window {
    per_sample: usize,
    fps: f64,
    /// How far back a target's context goes, in frames.
    reach: usize,
    /// Targets per inpainter call: `max(TARGETS_PER_CALL, reach)`.
    targets: usize,
    /// Held frames; `frames[0]` is the clip's frame `first`.
    frames: VecDeque<PreparedFrame>,
    first: usize,
    /// Frames pushed so far.
    seen: usize,
    /// The first frame not yet factorized.
    next_target: usize,
    /// The window's [`FrameKeys::sequence`]: frame indices are the clip's.
    sequence: u64,
}

impl Window {
    pub fn new(per_sample: usize, fps: f64) -> Result<Window, FactorError> {
        let fps = crate::limits::fps(fps)?;
        let reach = (per_sample - 1) * context_gap(fps);
        let targets = TARGETS_PER_CALL.max(reach);
        let sequence = FrameKeys::new_sequence();
        Ok(Window { per_sample, fps, reach, targets, frames: VecDeque::new(), first: 0, seen: 0, next_target: 0, sequence })
    }

    pub fn push(&mut self, frame: PreparedFrame) {
        self.frames.push_back(frame);
        self.seen += 1;
    }

    /// Frames pushed so far.
    pub fn seen(&self) -> usize {
        self.seen
    }

    /// Frames held now.
    pub fn held(&self) -> usize {
        self.frames.len()
    }

    /// Whether a batch of targets can be factorized now: enough of them wait, and the clip is known
    /// to be longer than one sample (a clip of exactly one sample takes the demo's rotation).
    pub fn ready(&self) -> bool {
        self.seen > self.per_sample && self.seen - self.next_target >= self.targets
    }

    /// Factorizes the waiting targets; `last` when the clip has ended (then all of them, with the
    /// clip's length known). Frames no later target needs are dropped.
    pub fn factorize(&mut self, factorizer: &mut Factorizer, last: bool) -> Result<Vec<Factored>, FactorError> {
        if self.next_target == self.seen {
            return Ok(Vec::new());
        }
        // While the clip goes on its length is unknown but above one sample: the video's order.
        let len = if last { self.seen } else { usize::MAX };
        let orders: Vec<Vec<usize>> = (self.next_target..self.seen).map(|t| clip_order(len, t, self.fps, self.per_sample)).collect();
        let local: Vec<Vec<usize>> = orders.iter().map(|o| o.iter().map(|&i| i - self.first).collect()).collect();
        let keys = FrameKeys { sequence: self.sequence, first: self.first };
        let mut factored = factorizer.factorize_keyed(self.frames.make_contiguous(), Some(keys), &local, &mut |_, _| {})?;
        for (f, order) in factored.iter_mut().zip(orders) {
            f.order = order;
        }
        self.next_target = self.seen;
        let keep_from = self.next_target.saturating_sub(self.reach);
        while self.first < keep_from {
            self.frames.pop_front();
            self.first += 1;
        }
        Ok(factored)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::factor::inpainter::{InpaintError, Inpainter};
    use crate::pipeline::image::Rgb8;

    /// Fills nothing: returns each target as it is, recording the orders it was given.
    struct Echo(std::sync::Arc<std::sync::Mutex<Vec<Vec<usize>>>>);

    impl Inpainter for Echo {
        fn name(&self) -> &'static str {
            "echo"
        }
        fn describe(&self) -> String {
            "echo".into()
        }
        fn image_size(&self) -> usize {
            2
        }
        fn frames_per_sample(&self) -> usize {
            4
        }
        fn inpaint(
            &mut self,
            frames: &[PreparedFrame],
            orders: &[Vec<usize>],
            _: &mut dyn FnMut(usize, usize),
            _: Option<&crate::pipeline::cancel::Cancel>,
        ) -> Result<Vec<Rgb8>, InpaintError> {
            self.0.lock().unwrap().extend(orders.iter().cloned());
            Ok(orders.iter().map(|o| frames[*o.last().unwrap()].rgb.clone()).collect())
        }
    }

    /// Frame `i`: its index in the red channel of a 2x2 frame, the mask set.
    fn frame(i: usize) -> PreparedFrame {
        PreparedFrame {
            rgb: Rgb8 { width: 2, height: 2, data: [i as u8, 0, 0].repeat(4) },
            mask: Rgb8 { width: 2, height: 2, data: vec![1; 12] },
        }
    }

    #[test]
    fn streamed_targets_take_the_whole_clips_context_and_the_window_stays_small() {
        for (len, fps) in [(4, 30.0), (5, 2.8), (37, 5.0), (60, 10.0)] {
            let calls = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
            let mut factorizer = Factorizer::new(Box::new(Echo(calls.clone())));
            let mut window = Window::new(4, fps).unwrap();
            let (mut out, mut most) = (Vec::new(), 0);
            for i in 0..len {
                window.push(frame(i));
                most = most.max(window.held());
                if window.ready() {
                    out.extend(window.factorize(&mut factorizer, false).unwrap());
                }
            }
            out.extend(window.factorize(&mut factorizer, true).unwrap());
            let want: Vec<Vec<usize>> = (0..len).map(|t| clip_order(len, t, fps, 4)).collect();
            assert_eq!(out.iter().map(|f| f.order.clone()).collect::<Vec<_>>(), want, "{len} frames at {fps} fps");
            assert!(out.iter().all(|f| f.env.data[0] as usize == f.target()), "each target is its own frame");
            let reach = 3 * context_gap(fps);
            assert!(most <= reach + TARGETS_PER_CALL.max(reach) + 1, "{len} frames: held {most}");
            // The inpainter saw local indices into the window, not clip indices, once the clip outgrew it.
            if len == 60 {
                assert!(calls.lock().unwrap().iter().flatten().all(|&i| i < most));
            }
        }
    }
}
