//! Factorization of whole frames (`--full-frame`): every target's windows that hold agent pixels,
//! each with the same window of its context frames, go to the inpainter as rows of one call, and
//! their results are pasted back at the frame's resolution ([`FullFrame::paste`]).

use super::{FactorError, Factored, Factorizer};
use crate::pipeline::image::Rgb8;
use crate::pipeline::preprocess::{FullFrame, PreparedFrame};

/// The frames share one size, so a window means the same pixels in every frame of a sample.
pub(super) fn check_sizes(frames: &[FullFrame]) -> Result<(), FactorError> {
    let Some(first) = frames.first() else { return Ok(()) };
    let size = |f: &FullFrame| (f.raw.width, f.raw.height);
    match frames.iter().position(|f| size(f) != size(first)) {
        Some(frame) => Err(FactorError::FrameSizes {
            frame,
            width: frames[frame].raw.width,
            height: frames[frame].raw.height,
            first: 0,
            first_width: first.raw.width,
            first_height: first.raw.height,
        }),
        None => Ok(()),
    }
}

impl Factorizer {
    /// [`Self::factorize_orders`] for whole frames: the factorization of the last frame of each
    /// order at the frame's size. Targets whose M_agent is empty are returned unchanged.
    pub fn factorize_full_orders(
        &mut self,
        frames: &[FullFrame],
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Factored>, FactorError> {
        check_sizes(frames)?;
        self.check_orders(frames.len(), orders)?;
        let Some(first) = frames.first() else { return Ok(Vec::new()) };
        let size = self.inpainter.image_size();
        if let Some(f) = frames.iter().position(|f| f.windows.iter().any(|w| w.size() != size)) {
            let w = &frames[f].windows[0].rgb;
            return Err(FactorError::FrameSize { frame: f, width: w.width, height: w.height, size });
        }
        // Frame f's window i is input f * windows + i.
        let windows = first.plan.len();
        let inputs: Vec<PreparedFrame> = frames.iter().flat_map(|f| f.windows.iter().cloned()).collect();
        let (mut rows, mut owners) = (Vec::new(), Vec::new());
        for (k, order) in orders.iter().enumerate() {
            for i in frames[*order.last().expect("checked length")].agent_windows() {
                rows.push(order.iter().map(|&f| f * windows + i).collect::<Vec<_>>());
                owners.push((k, i));
            }
        }
        let results = self.inpainter.inpaint(&inputs, &rows, progress, self.cancel.as_ref())?;
        if results.len() != rows.len() {
            return Err(FactorError::TooFewResults(self.inpainter.name()));
        }
        let mut pasted: Vec<Vec<(usize, Rgb8)>> = vec![Vec::new(); orders.len()];
        for ((k, i), result) in owners.into_iter().zip(results) {
            pasted[k].push((i, result));
        }
        Ok(orders
            .iter()
            .zip(pasted)
            .map(|(order, results)| {
                let target = &frames[*order.last().expect("checked length")];
                let env = if results.is_empty() { target.raw.clone() } else { target.paste(&results) };
                self.factored(order, target.raw.clone(), env, target.mask.clone())
            })
            .collect())
    }
}
