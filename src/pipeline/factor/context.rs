//! Which frames are a target's context: the demo's rotation for a clip of one sample, frames
//! about 0.72 s apart going back from the target for a video.

use crate::pipeline::frame_order;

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
