//! Whole frames at their own resolution (`--full-frame`): square windows that cover the frame, each
//! resampled to the inpainter's size, and the paste of their results back into the frame.
//!
//! A window's side is the frame's shorter side, so the model sees the scene at the scale it was
//! trained on and the demo's crop shows it (the centre square of the shorter side, resized): a
//! 1920x1080 frame is 2 windows of 1080x1080, 840 px apart, overlapping by 240 px. Windows of a fixed
//! native size (256 px of a 1080p frame) would show the model the scene about 4x magnified, a view it
//! never saw, and need 40 windows a frame instead of 2.
//!
//! The mask is binarised (`> 10`) and dilated once at the frame's resolution with the dilation scaled
//! to it ([`native_kernel`]: the same extent of the scene as the crop's kernel at the model's size).
//! That dilated mask is M_agent: a window's model mask marks every model pixel whose footprint holds
//! any of it ([`window_mask`]), so the model inpaints at least what is pasted. Each result is resized
//! back to the window's native side (`INTER_AREA`, OpenCV's up-scaling) and pasted inside M_agent only,
//! overlapping windows cross-faded linearly over their overlap ([`WindowPlan::weight`]); outside
//! M_agent every pixel is the frame's own.

use super::mask::MASK_THRESHOLD;
use super::resize::resize_inter_area;
use super::PreparedFrame;
use crate::limits::LimitError;
use crate::pipeline::image::{Mask, Rgb8, CHANNELS};

/// A square window: its top-left corner in the frame; its side is the plan's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub x: usize,
    pub y: usize,
}

/// The windows covering a `width` x `height` frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WindowPlan {
    pub width: usize,
    pub height: usize,
    /// Every window's side: the frame's shorter side.
    pub side: usize,
    /// Along the longer side, first at 0 and last at the far edge, evenly spread.
    pub windows: Vec<Window>,
}

/// Offsets of the fewest windows of `side` covering `length`, spread evenly (rounded down).
fn offsets(length: usize, side: usize) -> Vec<usize> {
    let n = length.div_ceil(side);
    if n <= 1 {
        return vec![0];
    }
    (0..n).map(|i| i * (length - side) / (n - 1)).collect()
}

impl WindowPlan {
    /// # Panics
    /// If the frame is empty.
    pub fn new(width: usize, height: usize) -> WindowPlan {
        assert!(width > 0 && height > 0, "an empty frame has no windows");
        let side = width.min(height);
        let windows = if width >= height {
            offsets(width, side).into_iter().map(|x| Window { x, y: 0 }).collect()
        } else {
            offsets(height, side).into_iter().map(|y| Window { x: 0, y }).collect()
        };
        WindowPlan { width, height, side, windows }
    }

    pub fn len(&self) -> usize {
        self.windows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.windows.is_empty()
    }

    /// Where window `i` starts along the longer side.
    fn start(&self, i: usize) -> usize {
        let w = self.windows[i];
        if self.width >= self.height {
            w.x
        } else {
            w.y
        }
    }

    /// Blend weight of pixel (`x`, `y`) of window `i` (window coordinates): 1, ramping linearly
    /// down to 0 across the overlap with each neighbour, so two windows' weights add up to 1 there.
    pub fn weight(&self, i: usize, x: usize, y: usize) -> f32 {
        let t = if self.width >= self.height { x } else { y } as f32 + 0.5;
        let mut w = 1f32;
        if i > 0 {
            let overlap = self.start(i - 1) + self.side - self.start(i);
            if overlap > 0 {
                w = w.min(t / overlap as f32);
            }
        }
        if i + 1 < self.len() {
            let overlap = self.start(i) + self.side - self.start(i + 1);
            if overlap > 0 {
                w = w.min((self.side as f32 - t) / overlap as f32);
            }
        }
        w
    }
}

/// The dilation kernel at a frame's resolution for `dilation` at the model's `size`, windows of
/// side `side`: the nearest to `dilation * side / size` (the same extent of the scene) with the
/// parity of `dilation` (an odd kernel stays centred).
pub fn native_kernel(dilation: usize, side: usize, size: usize) -> usize {
    if dilation <= 1 {
        return dilation;
    }
    let parity = dilation % 2;
    2 * ((dilation * side + size - parity * size) / (2 * size)) + parity
}

/// `cv2.dilate` of a binary mask with a `k` x `k` box (anchor `k/2`, outside pixels contribute
/// nothing), in time linear in the pixels whatever `k`: per row, then per column, the nearest set
/// pixel on either side.
pub fn dilate_binary(mask: &Mask, k: usize) -> Mask {
    if k <= 1 {
        return mask.clone();
    }
    let (w, h) = (mask.width, mask.height);
    // Pixel i is set when a source pixel lies in i - k/2 ..= i + (k - 1 - k/2).
    let (before, after) = (k / 2, k - 1 - k / 2);
    let line = |get: &dyn Fn(usize) -> bool, n: usize| -> Vec<bool> {
        let mut out = vec![false; n];
        let mut last: Option<usize> = None;
        for (i, o) in out.iter_mut().enumerate() {
            if get(i) {
                last = Some(i);
            }
            *o = last.is_some_and(|l| i - l <= before);
        }
        let mut next: Option<usize> = None;
        for i in (0..n).rev() {
            if get(i) {
                next = Some(i);
            }
            out[i] |= next.is_some_and(|s| s - i <= after);
        }
        out
    };
    let mut rows = vec![false; w * h];
    for y in 0..h {
        let src = &mask.data[y * w..(y + 1) * w];
        rows[y * w..(y + 1) * w].copy_from_slice(&line(&|x| src[x], w));
    }
    let mut out = vec![false; w * h];
    for x in 0..w {
        for (y, v) in line(&|y| rows[y * w + x], h).into_iter().enumerate() {
            out[y * w + x] = v;
        }
    }
    Mask { width: w, height: h, data: out }
}

/// The model pixels (`size` x `size`) whose footprint in a `side` x `side` window holds any pixel of
/// `native` (the window's part of M_agent): a superset of M_agent at the model's scale.
pub fn window_mask(native: &Mask, size: usize) -> Mask {
    let side = native.width;
    // Native pixel i covers model pixels floor(i*size/side) ..= ceil((i+1)*size/side) - 1.
    let cells = |i: usize| (i * size / side)..((i + 1) * size).div_ceil(side);
    let mut rows = vec![false; size * side];
    for y in 0..side {
        for x in (0..side).filter(|&x| native.data[y * side + x]) {
            cells(x).for_each(|c| rows[y * size + c] = true);
        }
    }
    let mut out = vec![false; size * size];
    for y in 0..side {
        for c in cells(y) {
            for x in 0..size {
                out[c * size + x] |= rows[y * size + x];
            }
        }
    }
    Mask { width: size, height: size, data: out }
}

/// `side` x `side` pixels of `img` from (`x0`, `y0`).
fn crop(img: &Rgb8, x0: usize, y0: usize, side: usize) -> Rgb8 {
    let data = (y0..y0 + side).flat_map(|y| img.row(y)[x0 * CHANNELS..(x0 + side) * CHANNELS].iter().copied()).collect();
    Rgb8 { width: side, height: side, data }
}

fn crop_mask(mask: &Mask, x0: usize, y0: usize, side: usize) -> Mask {
    let data = (y0..y0 + side).flat_map(|y| mask.data[y * mask.width + x0..y * mask.width + x0 + side].iter().copied()).collect();
    Mask { width: side, height: side, data }
}

/// A frame whole: itself, M_agent at its resolution, and its windows as the inpainter takes them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FullFrame {
    pub raw: Rgb8,
    /// M_agent: the mask binarised and dilated at the frame's resolution.
    pub mask: Mask,
    pub plan: WindowPlan,
    /// One per window of `plan`: its pixels resized to the inpainter's size and its model mask.
    pub windows: Vec<PreparedFrame>,
}

impl FullFrame {
    /// `rgb` and its `mask` (same size, checked by the caller) for an inpainter of `size` with the
    /// crop's `dilation`; a frame needing more windows than [`crate::limits::MAX_FULL_FRAME_WINDOWS`]
    /// is refused before any is made.
    ///
    /// # Panics
    /// If the images are empty, differ in size or their data does not match their size.
    pub fn prepare(rgb: &Rgb8, mask: &Rgb8, size: usize, dilation: usize) -> Result<FullFrame, LimitError> {
        rgb.assert_consistent();
        mask.assert_consistent();
        assert_eq!((rgb.width, rgb.height), (mask.width, mask.height), "a frame and its mask differ in size");
        crate::limits::full_frame_windows(rgb.width, rgb.height)?;
        let plan = WindowPlan::new(rgb.width, rgb.height);
        let binary = Mask {
            width: mask.width,
            height: mask.height,
            data: mask.data.chunks_exact(CHANNELS).map(|p| p.iter().any(|&v| v > MASK_THRESHOLD)).collect(),
        };
        let m = dilate_binary(&binary, native_kernel(dilation, plan.side, size));
        let windows = plan
            .windows
            .iter()
            .map(|w| {
                let model_mask = window_mask(&crop_mask(&m, w.x, w.y, plan.side), size);
                PreparedFrame {
                    rgb: resize_inter_area(&crop(rgb, w.x, w.y, plan.side), size, size),
                    mask: Rgb8 { width: size, height: size, data: model_mask.data.iter().flat_map(|&v| [u8::from(v); CHANNELS]).collect() },
                }
            })
            .collect();
        Ok(FullFrame { raw: rgb.clone(), mask: m, plan, windows })
    }

    /// The windows holding any pixel of M_agent: those to inpaint.
    pub fn agent_windows(&self) -> Vec<usize> {
        (0..self.plan.len()).filter(|&i| self.windows[i].has_mask()).collect()
    }

    /// I_env: the frame, with M_agent's pixels blended from `results` (window index, the inpainter's
    /// output at its size), which must cover [`Self::agent_windows`].
    ///
    /// # Panics
    /// If a pixel of M_agent lies in no window of `results`.
    pub fn paste(&self, results: &[(usize, Rgb8)]) -> Rgb8 {
        let (w, side) = (self.raw.width, self.plan.side);
        let mut sum = vec![0f32; self.raw.data.len()];
        let mut weight = vec![0f32; w * self.raw.height];
        for (i, result) in results {
            let up = resize_inter_area(result, side, side);
            let origin = self.plan.windows[*i];
            for y in 0..side {
                for x in 0..side {
                    let p = (origin.y + y) * w + origin.x + x;
                    if !self.mask.data[p] {
                        continue;
                    }
                    let k = self.plan.weight(*i, x, y);
                    weight[p] += k;
                    for c in 0..CHANNELS {
                        sum[p * CHANNELS + c] += k * f32::from(up.data[(y * side + x) * CHANNELS + c]);
                    }
                }
            }
        }
        let mut env = self.raw.clone();
        for (p, _) in self.mask.data.iter().enumerate().filter(|(_, &m)| m) {
            assert!(weight[p] > 0.0, "pixel {p} of M_agent is in no pasted window");
            for c in 0..CHANNELS {
                env.data[p * CHANNELS + c] = (sum[p * CHANNELS + c] / weight[p]).round().clamp(0.0, 255.0) as u8;
            }
        }
        env
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::preprocess::fixture::pattern;
    use crate::pipeline::preprocess::{binarise, dilate, prepare_frame};

    impl WindowPlan {
        fn holds(&self, i: usize, x: usize, y: usize) -> bool {
            let w = self.windows[i];
            (w.x..w.x + self.side).contains(&x) && (w.y..w.y + self.side).contains(&y)
        }
    }

    #[test]
    fn windows_cover_odd_sizes_with_the_fewest_squares() {
        for (w, h, n) in [(1920, 1080, 2), (101, 37, 3), (37, 101, 3), (50, 50, 1), (75, 50, 2), (100, 50, 2), (1, 9, 9), (7, 3, 3)] {
            let plan = WindowPlan::new(w, h);
            assert_eq!((plan.side, plan.len()), (w.min(h), n), "{w}x{h}");
            let last = plan.windows[n - 1];
            assert_eq!((plan.windows[0], last.x + plan.side, last.y + plan.side), (Window { x: 0, y: 0 }, w.max(plan.side), h), "{w}x{h}");
            for y in 0..h {
                for x in 0..w {
                    assert!((0..n).any(|i| plan.holds(i, x, y)), "{w}x{h}: pixel ({x}, {y}) uncovered");
                }
            }
        }
        assert_eq!(WindowPlan::new(1920, 1080).windows, [Window { x: 0, y: 0 }, Window { x: 840, y: 0 }]);
        assert_eq!(WindowPlan::new(101, 37).windows.iter().map(|w| w.x).collect::<Vec<_>>(), [0, 32, 64]);
    }

    #[test]
    fn blend_weights_are_positive_and_add_up_to_one() {
        for (w, h) in [(1920, 1080), (101, 37), (37, 101), (75, 50), (100, 50), (7, 3), (50, 50)] {
            let plan = WindowPlan::new(w, h);
            for y in 0..h {
                for x in 0..w {
                    let held: Vec<usize> = (0..plan.len()).filter(|&i| plan.holds(i, x, y)).collect();
                    let weights: Vec<f32> = held.iter().map(|&i| plan.weight(i, x - plan.windows[i].x, y - plan.windows[i].y)).collect();
                    assert!(weights.iter().all(|&k| k > 0.0 && k <= 1.0), "{w}x{h} ({x}, {y}): {weights:?}");
                    let total: f32 = weights.iter().sum();
                    assert!((total - 1.0).abs() < 1e-5, "{w}x{h} ({x}, {y}): weights {weights:?} add up to {total}");
                }
            }
        }
    }

    fn sparse_mask(w: usize, h: usize, seed: u32) -> Rgb8 {
        let mut m = pattern(w, h, seed);
        m.data.chunks_exact_mut(CHANNELS).for_each(|p| p.fill(if p[0] > 245 { 255 } else { 0 }));
        m
    }

    #[test]
    fn binary_dilation_matches_cv2_dilate_then_threshold() {
        for (w, h, k) in [(13, 9, 7), (5, 3, 7), (1, 1, 7), (11, 17, 3), (8, 6, 4), (9, 7, 1), (40, 23, 29), (6, 5, 0)] {
            let src = sparse_mask(w, h, (w * h + k) as u32);
            let want = Mask::from_image(&binarise(&dilate(&src, k)));
            assert_eq!(dilate_binary(&Mask::from_image(&binarise(&src)), k), want, "{w}x{h} k={k}");
        }
    }

    #[test]
    fn native_kernel_scales_the_extent_and_keeps_the_parity() {
        assert_eq!(native_kernel(7, 256, 256), 7);
        assert_eq!(native_kernel(7, 1080, 256), 29, "7 * 1080/256 = 29.53: the nearest odd is 29");
        assert_eq!(native_kernel(4, 512, 256), 8);
        assert_eq!(native_kernel(7, 64, 256), 1, "1.75: the nearest odd is 1");
        assert_eq!(native_kernel(6, 300, 256), 8, "7.03: the nearest even is 8");
        assert_eq!((native_kernel(0, 1080, 256), native_kernel(1, 1080, 256)), (0, 1));
    }

    #[test]
    fn window_mask_covers_every_native_pixel() {
        for (side, size) in [(37, 16), (16, 37), (100, 64), (64, 64), (9, 4)] {
            let native = Mask::from_image(&binarise(&sparse_mask(side, side, side as u32)));
            let model = window_mask(&native, size);
            let scale = size as f64 / side as f64;
            for y in 0..side {
                for x in (0..side).filter(|&x| native.data[y * side + x]) {
                    // The model pixel under the native pixel's centre is marked.
                    let (cx, cy) = (((x as f64 + 0.5) * scale) as usize, ((y as f64 + 0.5) * scale) as usize);
                    assert!(model.data[cy * size + cx], "{side}->{size}: ({x}, {y})");
                }
            }
            if side == size {
                assert_eq!(model, native);
            }
        }
    }

    #[test]
    fn a_square_frame_at_the_models_size_is_prepared_as_the_crop() {
        let (rgb, mask) = (pattern(24, 24, 5), sparse_mask(24, 24, 6));
        let full = FullFrame::prepare(&rgb, &mask, 24, 7).unwrap();
        let crop = prepare_frame(&rgb, &mask, 24, 7);
        assert_eq!(full.windows, std::slice::from_ref(&crop));
        assert_eq!(full.mask, Mask::from_image(&crop.mask));
    }

    #[test]
    fn paste_keeps_every_pixel_outside_the_mask_and_blends_inside() {
        for (w, h, size) in [(41, 23, 16), (23, 41, 32), (30, 30, 8)] {
            let (rgb, mask) = (pattern(w, h, 1), sparse_mask(w, h, 2));
            let full = FullFrame::prepare(&rgb, &mask, size, 3).unwrap();
            let agents = full.agent_windows();
            assert!(!agents.is_empty() && full.mask.count() > 0, "{w}x{h}");
            // Windows that all give one colour paste that colour; any outputs leave the rest alone.
            let flat: Vec<(usize, Rgb8)> =
                agents.iter().map(|&i| (i, Rgb8 { width: size, height: size, data: vec![77; size * size * 3] })).collect();
            let noisy: Vec<(usize, Rgb8)> = agents.iter().map(|&i| (i, pattern(size, size, 10 + i as u32))).collect();
            for (results, uniform) in [(flat, true), (noisy, false)] {
                let env = full.paste(&results);
                assert_eq!((env.width, env.height), (w, h));
                for (p, &m) in full.mask.data.iter().enumerate() {
                    let (got, raw) = (&env.data[p * 3..p * 3 + 3], &rgb.data[p * 3..p * 3 + 3]);
                    if !m {
                        assert_eq!(got, raw, "{w}x{h}: pixel {p} outside the mask changed");
                    } else if uniform {
                        assert_eq!(got, [77; 3], "{w}x{h}: pixel {p}");
                    }
                }
            }
        }
    }
}
