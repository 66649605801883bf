//! The weights' pre-processing, torchvision's `SemanticSegmentation` preset (`resize_size=520`) on a
//! uint8 image tensor as `torchvision.io.read_image` gives it: the shorter side resized to `size`
//! (`F.resize`: bilinear with antialias in f32, then rounded back to uint8; an image whose shorter
//! side is already `size` is used as is), scaled to [0, 1], normalised with ImageNet's mean/std.
//! The resize reproduces torch's separable antialiased kernel (`UpSampleKernel.cpp`) operation by
//! operation, in the same float types, so the bytes match.

pub const DEFAULT_SIZE: usize = 520;
pub const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// `_compute_resized_output_size`: `(height, width)` with the shorter side at `size` and the longer
/// `int(size * long / short)`.
pub fn resized_dims(height: usize, width: usize, size: usize) -> (usize, usize) {
    let (short, long) = if width <= height { (width, height) } else { (height, width) };
    let new_long = ((size * long) as f64 / short as f64) as usize;
    if width <= height {
        (new_long, size)
    } else {
        (size, new_long)
    }
}

/// The normalised network input `[3, h, w]` (row-major) for an interleaved RGB image, and `(h, w)`.
pub fn preprocess(rgb: &[u8], width: usize, height: usize, size: usize) -> (Vec<f32>, usize, usize) {
    assert_eq!(rgb.len(), width * height * 3, "an RGB image of {width}x{height}");
    let (oh, ow) = resized_dims(height, width, size);
    let mut out = Vec::with_capacity(3 * oh * ow);
    for c in 0..3 {
        let plane: Vec<f32> = rgb.iter().skip(c).step_by(3).map(|&v| f32::from(v)).collect();
        let resized = if (oh, ow) == (height, width) {
            plane
        } else {
            let horizontal = if ow == width { plane } else { resample(&plane, height, width, ow, Axis::Horizontal) };
            let vertical = if oh == height { horizontal } else { resample(&horizontal, height, ow, oh, Axis::Vertical) };
            // `_cast_squeeze_out`: torch.round (half to even), then uint8.
            vertical.into_iter().map(|v| v.round_ties_even().clamp(0.0, 255.0)).collect()
        };
        // convert_image_dtype divides by 255, normalize subtracts and divides, all in f32.
        out.extend(resized.into_iter().map(|v| (v / 255.0 - MEAN[c]) / STD[c]));
    }
    (out, oh, ow)
}

#[derive(Clone, Copy, PartialEq)]
enum Axis {
    Horizontal,
    Vertical,
}

/// One output index's taps: the first input index and normalised weights.
struct Taps {
    start: usize,
    weights: Vec<f32>,
}

/// `_compute_indices_min_size_weights_aa` for the bilinear (triangle) filter, with its mix of f32
/// and f64 arithmetic kept.
fn antialias_taps(input: usize, output: usize) -> Vec<Taps> {
    let scale = input as f32 / output as f32;
    let support = if scale >= 1.0 { (1.0 * f64::from(scale)) as f32 } else { 1.0 };
    let invscale = if scale >= 1.0 { (1.0 / f64::from(scale)) as f32 } else { 1.0 };
    let max_size = support.ceil() as usize * 2 + 1;
    (0..output)
        .map(|i| {
            let center = (f64::from(scale) * (i as f64 + 0.5)) as f32;
            let min = (f64::from(center - support) + 0.5) as i64;
            let min = min.max(0) as usize;
            let end = ((f64::from(center + support) + 0.5) as i64).min(input as i64).max(0) as usize;
            let size = end.saturating_sub(min).min(max_size);
            let mut weights: Vec<f32> = (0..size)
                .map(|j| {
                    let x = ((f64::from((j + min) as f32 - center) + 0.5) * f64::from(invscale)) as f32;
                    let x = x.abs();
                    if x < 1.0 {
                        1.0 - x
                    } else {
                        0.0
                    }
                })
                .collect();
            let total: f32 = weights.iter().fold(0.0, |sum, &w| sum + w);
            if total != 0.0 {
                weights.iter_mut().for_each(|w| *w /= total);
            }
            Taps { start: min, weights }
        })
        .collect()
}

/// One separable pass of a `[h, w]` plane along `axis` to `output` samples, accumulating in f32
/// in tap order with fused multiply-adds, as torch's CPU kernel is compiled (checked against it:
/// separate multiplies and adds put 20 % of the unrounded values an ulp off); `fma(a, b, 0)` is
/// exactly torch's first plain product.
fn resample(plane: &[f32], h: usize, w: usize, output: usize, axis: Axis) -> Vec<f32> {
    let (input, stride) = if axis == Axis::Horizontal { (w, 1) } else { (h, w) };
    let taps = antialias_taps(input, output);
    let (oh, ow) = if axis == Axis::Horizontal { (h, output) } else { (output, w) };
    let mut out = Vec::with_capacity(oh * ow);
    for y in 0..oh {
        for x in 0..ow {
            let (t, base) = if axis == Axis::Horizontal { (&taps[x], y * w) } else { (&taps[y], x) };
            let sum = t.weights.iter().enumerate().fold(0.0f32, |sum, (j, &wt)| plane[base + (t.start + j) * stride].mul_add(wt, sum));
            out.push(sum);
        }
    }
    out
}
