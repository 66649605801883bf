//! The mask operations of spec §1.3-1.4: `cv2.dilate` and the `> 10` threshold.

use crate::pipeline::image::{Rgb8, CHANNELS};

/// The demo's `--dilation` default: side of the square dilation kernel.
pub const DEFAULT_DILATION: usize = 7;
/// A dilated mask value above this marks a pixel to inpaint (`mask = dilated > 10`).
pub const MASK_THRESHOLD: u8 = 10;

/// `cv2.dilate(mask, np.ones((k, k)))`: per-channel `k` x `k` max filter with OpenCV's default
/// anchor (`k/2`, the centre for odd `k`); pixels outside the image contribute nothing.
/// `k` = 0 or 1 leaves the mask unchanged.
pub fn dilate(mask: &Rgb8, k: usize) -> Rgb8 {
    mask.assert_consistent();
    if k <= 1 {
        return mask.clone();
    }
    let (w, h) = (mask.width, mask.height);
    // Offsets -k/2 ..= k-1-k/2, clipped to the image; a rectangle's max is separable.
    let window = |i: usize, n: usize| i.saturating_sub(k / 2)..(i + k - k / 2).min(n);
    let mut rows = Rgb8::zeroed(w, h);
    for y in 0..h {
        let src = mask.row(y);
        for x in 0..w {
            for c in 0..CHANNELS {
                rows.data[(y * w + x) * CHANNELS + c] = window(x, w).map(|sx| src[sx * CHANNELS + c]).max().unwrap_or(0);
            }
        }
    }
    let mut out = Rgb8::zeroed(w, h);
    for y in 0..h {
        for i in 0..w * CHANNELS {
            out.data[y * w * CHANNELS + i] = window(y, h).map(|sy| rows.data[sy * w * CHANNELS + i]).max().unwrap_or(0);
        }
    }
    out
}

/// `mask > MASK_THRESHOLD` per channel, as 0/1 bytes.
pub fn binarise(mask: &Rgb8) -> Rgb8 {
    Rgb8 { width: mask.width, height: mask.height, data: mask.data.iter().map(|&v| u8::from(v > MASK_THRESHOLD)).collect() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::preprocess::fixture::*;

    #[test]
    fn fixture_dilation_and_threshold_are_bit_exact() {
        for i in 0..FRAMES {
            let dilated = dilate(&frame("prep.mask_resized", i), DEFAULT_DILATION);
            assert_eq!(dilated, frame("prep.mask_dilated", i), "prep.mask_dilated[{i}]");
            assert_eq!(binarise(&dilated), frame("prep.mask", i), "prep.mask[{i}]");
        }
    }

    fn naive_dilate(src: &Rgb8, k: usize) -> Rgb8 {
        let (w, h) = (src.width as isize, src.height as isize);
        let a = (k / 2) as isize;
        let mut out = src.clone();
        for y in 0..h {
            for x in 0..w {
                for c in 0..CHANNELS {
                    let mut m = 0;
                    for dy in -a..k as isize - a {
                        for dx in -a..k as isize - a {
                            let (sx, sy) = (x + dx, y + dy);
                            if (0..w).contains(&sx) && (0..h).contains(&sy) {
                                m = m.max(src.data[((sy * w + sx) as usize) * CHANNELS + c]);
                            }
                        }
                    }
                    out.data[((y * w + x) as usize) * CHANNELS + c] = m;
                }
            }
        }
        out
    }

    #[test]
    fn dilate_matches_a_naive_max_filter() {
        for (w, h, k) in [(13, 9, 7), (5, 3, 7), (1, 1, 7), (11, 17, 3), (8, 6, 4), (9, 7, 1)] {
            let mut src = pattern(w, h, (w * h + k) as u32);
            // Sparse masks exercise the window edges.
            src.data.iter_mut().for_each(|v| *v = if *v > 230 { *v } else { 0 });
            assert_eq!(dilate(&src, k), naive_dilate(&src, k), "{w}x{h} k={k}");
        }
    }
}
