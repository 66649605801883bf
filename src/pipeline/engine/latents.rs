//! Frames that many calls share (a stream's ring, a clip's window): the caller names them by
//! [`FrameKeys`], and the engine keeps each one's encoded latent on the device while the caller
//! still holds the frame, so each frame goes through the VQ encoder once, not once per call that
//! takes it as context. A kept latent is the encoder's own output for the frame, copied on the
//! device, so results are bit-identical to encoding it again.

use crate::gpu::Tensor;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};

/// A request's frames as frames of a sequence: `frames[i]` is the sequence's frame `first + i`.
/// A sequence never gives one index to two different frames (pixels or mask), and a request's
/// `first` says the caller no longer holds the frames before it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameKeys {
    pub sequence: u64,
    pub first: usize,
}

impl FrameKeys {
    /// A sequence id no other sequence of this process has.
    pub fn new_sequence() -> u64 {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        NEXT.fetch_add(1, Ordering::Relaxed)
    }
}

/// The kept latents of one sequence, by frame index, encoded at one frame size. One sequence at a
/// time: a call from another clears it, so latents never outlive their caller's frames.
#[derive(Default)]
pub(super) struct LatentRing {
    sequence: Option<u64>,
    /// [height, width] of the frames the latents were encoded from (an LDM engine re-records).
    frame: [usize; 2],
    latents: BTreeMap<usize, Tensor>,
}

impl LatentRing {
    /// The kept latent of `frames[slot]` of a request keyed `keys`, at frame size `frame`.
    pub(super) fn get(&self, keys: FrameKeys, frame: [usize; 2], slot: usize) -> Option<&Tensor> {
        let ours = self.sequence == Some(keys.sequence) && self.frame == frame;
        ours.then(|| self.latents.get(&(keys.first + slot))).flatten()
    }

    /// After a call succeeded (a failed one keeps nothing, so a frame index its caller hands out
    /// again is encoded again): keeps its freshly encoded latents, by request slot, and drops those
    /// of frames before `keys.first`.
    pub(super) fn keep(&mut self, keys: FrameKeys, frame: [usize; 2], fresh: Vec<(usize, Tensor)>) {
        if self.sequence != Some(keys.sequence) || self.frame != frame {
            self.latents.clear();
            (self.sequence, self.frame) = (Some(keys.sequence), frame);
        }
        self.latents = self.latents.split_off(&keys.first);
        self.latents.extend(fresh.into_iter().map(|(slot, latent)| (keys.first + slot, latent)));
    }

    /// Latents kept now.
    #[cfg(test)]
    fn len(&self) -> usize {
        self.latents.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::{AdapterRequest, Gpu};

    #[test]
    fn latents_are_kept_per_sequence_and_dropped_with_the_callers_frames() {
        let gpu = Gpu::new(&AdapterRequest::from_arg_or_env(None)).unwrap();
        let latent = || Tensor::zeros(&gpu, &[1], "latent").unwrap();
        let (a, b) = (FrameKeys::new_sequence(), FrameKeys::new_sequence());
        assert_ne!(a, b);
        let mut ring = LatentRing::default();
        let at = |first| FrameKeys { sequence: a, first };
        ring.keep(at(0), [8, 8], vec![(0, latent()), (1, latent())]);
        ring.keep(at(1), [8, 8], vec![(1, latent())]);
        assert_eq!(ring.len(), 2, "frame 0 dropped, frames 1 and 2 kept");
        assert!(ring.get(at(1), [8, 8], 0).is_some() && ring.get(at(1), [8, 8], 1).is_some());
        assert!(ring.get(at(1), [8, 8], 2).is_none(), "frame 3 was never encoded");
        assert!(ring.get(at(0), [8, 8], 0).is_none(), "frame 0 was dropped");
        assert!(ring.get(at(1), [16, 16], 0).is_none(), "latents of another frame size");
        assert!(ring.get(FrameKeys { sequence: b, first: 1 }, [8, 8], 0).is_none(), "another sequence's");
        ring.keep(FrameKeys { sequence: b, first: 0 }, [8, 8], vec![(0, latent())]);
        assert_eq!(ring.len(), 1, "another sequence's call clears the ring");
    }
}
