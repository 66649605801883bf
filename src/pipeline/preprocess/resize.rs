//! The OpenCV-exact square crop and `INTER_AREA` resize (spec §1.2), bit-exact with
//! `utils/cv2.maximal_crop_to_shape` as the authors' demo runs it.

use crate::pipeline::image::{Rgb8, CHANNELS};

/// `utils/cv2.maximal_crop_to_shape(img, (size, size))`: the largest centred square crop
/// (spec §1.2), resized to `size` x `size` with [`resize_inter_area`].
///
/// # Panics
/// If `img` is empty or its data length does not match its size.
pub fn maximal_crop_to_shape(img: &Rgb8, size: usize) -> Rgb8 {
    img.assert_consistent();
    let side = img.width.min(img.height);
    // Python: x0 = W/2 - w/2 as a float, then slice int(x0):int(x0 + w).
    let offset = |full: usize| ((full as f64 / 2.0 - side as f64 / 2.0) as usize, side);
    let (x0, w) = offset(img.width);
    let (y0, h) = offset(img.height);
    let mut crop = Rgb8::zeroed(w, h);
    for y in 0..h {
        let src = &img.row(y0 + y)[x0 * CHANNELS..(x0 + w) * CHANNELS];
        crop.data[y * w * CHANNELS..(y + 1) * w * CHANNELS].copy_from_slice(src);
    }
    resize_inter_area(&crop, size, size)
}

/// `cv2.resize(src, (dst_width, dst_height), interpolation=cv2.INTER_AREA)` for 8-bit
/// 3-channel images, following OpenCV 4.x `resize.cpp` step for step:
/// same size: copy; integer down-scale: `resizeAreaFast_`; other down-scale: `resizeArea_`;
/// any up-scale: the `INTER_LINEAR` code run in its `area_mode`.
///
/// # Panics
/// If `src` is empty while the destination is not, or its data length does not match its size.
pub fn resize_inter_area(src: &Rgb8, dst_width: usize, dst_height: usize) -> Rgb8 {
    src.assert_consistent();
    if (dst_width, dst_height) == (src.width, src.height) {
        return src.clone();
    }
    if dst_width == 0 || dst_height == 0 {
        return Rgb8::zeroed(dst_width, dst_height);
    }
    assert!(src.width > 0 && src.height > 0, "cannot resize an empty image");
    let inv_scale_x = dst_width as f64 / src.width as f64;
    let inv_scale_y = dst_height as f64 / src.height as f64;
    let scale_x = 1.0 / inv_scale_x;
    let scale_y = 1.0 / inv_scale_y;
    if scale_x >= 1.0 && scale_y >= 1.0 {
        // saturate_cast<int>(double) rounds half to even.
        let iscale_x = scale_x.round_ties_even();
        let iscale_y = scale_y.round_ties_even();
        let is_area_fast = (scale_x - iscale_x).abs() < f64::EPSILON && (scale_y - iscale_y).abs() < f64::EPSILON;
        if is_area_fast {
            resize_area_fast(src, dst_width, dst_height, iscale_x as usize, iscale_y as usize)
        } else {
            resize_area(src, dst_width, dst_height, scale_x, scale_y)
        }
    } else {
        resize_linear_area_mode(src, dst_width, dst_height, [scale_x, scale_y], [inv_scale_x, inv_scale_y])
    }
}

/// `cvRound` then `saturate_cast<uchar>`: round half to even, clamp to 0..=255.
fn saturate_u8(v: f32) -> u8 {
    v.round_ties_even().clamp(0.0, 255.0) as u8
}

/// `resizeAreaFast_`: box mean over `kx` x `ky` blocks (here the source is exactly `k` times
/// the destination). The 2x2 case goes through `ResizeAreaFastVec`, which rounds with
/// `(sum + 2) >> 2`; the others through the scalar `saturate_cast<uchar>(sum * (1.f/area))`.
fn resize_area_fast(src: &Rgb8, dw: usize, dh: usize, kx: usize, ky: usize) -> Rgb8 {
    let mut dst = Rgb8::zeroed(dw, dh);
    let scale = 1.0f32 / (kx * ky) as f32;
    for dy in 0..dh {
        for dx in 0..dw {
            for c in 0..CHANNELS {
                let mut sum = 0u32;
                for sy in dy * ky..(dy + 1) * ky {
                    let row = src.row(sy);
                    for sx in dx * kx..(dx + 1) * kx {
                        sum += u32::from(row[sx * CHANNELS + c]);
                    }
                }
                dst.data[(dy * dw + dx) * CHANNELS + c] =
                    if kx == 2 && ky == 2 { ((sum + 2) >> 2) as u8 } else { saturate_u8(sum as f32 * scale) };
            }
        }
    }
    dst
}

/// One entry of OpenCV's `DecimateAlpha` table: source pixel `src` contributes `alpha` to
/// destination pixel `dst` (indices in pixels along one axis).
struct AreaTap {
    src: usize,
    dst: usize,
    alpha: f32,
}

/// `computeResizeAreaTab`: the partial-coverage weights of every destination cell, normalised
/// by the cell width, in the order `resizeArea_` accumulates them.
fn area_taps(ssize: usize, dsize: usize, scale: f64) -> Vec<AreaTap> {
    let mut taps = Vec::with_capacity(ssize * 2);
    for dx in 0..dsize {
        let fsx1 = dx as f64 * scale;
        let fsx2 = fsx1 + scale;
        let cell_width = scale.min(ssize as f64 - fsx1);
        let sx2 = (fsx2.floor() as usize).min(ssize - 1);
        let sx1 = (fsx1.ceil() as usize).min(sx2);
        if sx1 as f64 - fsx1 > 1e-3 {
            taps.push(AreaTap { src: sx1 - 1, dst: dx, alpha: ((sx1 as f64 - fsx1) / cell_width) as f32 });
        }
        for sx in sx1..sx2 {
            taps.push(AreaTap { src: sx, dst: dx, alpha: (1.0 / cell_width) as f32 });
        }
        if fsx2 - sx2 as f64 > 1e-3 {
            let covered = (fsx2 - sx2 as f64).min(1.0).min(cell_width);
            taps.push(AreaTap { src: sx2, dst: dx, alpha: (covered / cell_width) as f32 });
        }
    }
    taps
}

/// `ResizeArea_Invoker<uchar, float>`: each source row is spread over a float row buffer in
/// x-table order, the buffers are summed with the row weight `beta`, and a destination row is
/// rounded when the y table moves on to the next one.
fn resize_area(src: &Rgb8, dw: usize, dh: usize, scale_x: f64, scale_y: f64) -> Rgb8 {
    let xtab = area_taps(src.width, dw, scale_x);
    let ytab = area_taps(src.height, dh, scale_y);
    let row_len = dw * CHANNELS;
    let mut dst = Rgb8::zeroed(dw, dh);
    let mut buf = vec![0f32; row_len];
    let mut sum = vec![0f32; row_len];
    let flush = |dst: &mut Rgb8, dy: usize, sum: &[f32]| {
        for (d, &s) in dst.data[dy * row_len..(dy + 1) * row_len].iter_mut().zip(sum) {
            *d = saturate_u8(s);
        }
    };
    let mut prev_dy = ytab[0].dst;
    for ytap in &ytab {
        let row = src.row(ytap.src);
        buf.fill(0.0);
        for xtap in &xtab {
            for c in 0..CHANNELS {
                buf[xtap.dst * CHANNELS + c] += f32::from(row[xtap.src * CHANNELS + c]) * xtap.alpha;
            }
        }
        let beta = ytap.alpha;
        if ytap.dst != prev_dy {
            flush(&mut dst, prev_dy, &sum);
            for (s, &b) in sum.iter_mut().zip(&buf) {
                *s = beta * b;
            }
            prev_dy = ytap.dst;
        } else {
            for (s, &b) in sum.iter_mut().zip(&buf) {
                *s += beta * b;
            }
        }
    }
    flush(&mut dst, prev_dy, &sum);
    dst
}

/// `INTER_RESIZE_COEF_BITS`: linear weights are fixed point with this many fraction bits.
const RESIZE_COEF_BITS: u32 = 11;
const RESIZE_COEF_ONE: i32 = 1 << RESIZE_COEF_BITS;

/// `area_mode` coordinate of OpenCV's linear set-up: source index and fractional weight of
/// destination index `d`.
fn area_mode_coordinate(d: usize, scale: f64, inv_scale: f64) -> (usize, f32) {
    let s = (d as f64 * scale).floor();
    let f = ((d + 1) as f64 - (s + 1.0) * inv_scale) as f32;
    let f = if f <= 0.0 { 0.0 } else { f - f.floor() };
    (s as usize, f)
}

/// Fixed-point weight pair `saturate_cast<short>((1-f, f) * 2048)`.
fn fixed_point_weights(f: f32) -> [i32; 2] {
    let w = |v: f32| (v * RESIZE_COEF_ONE as f32).round_ties_even() as i32;
    [w(1.0 - f), w(f)]
}

/// OpenCV's up-scaling branch of `INTER_AREA`: `resizeGeneric_` with `HResizeLinear` /
/// `VResizeLinear` on 11-bit fixed-point weights, the coordinates computed in `area_mode`
/// (not the half-pixel centres of plain `INTER_LINEAR`). The vertical pass is OpenCV's 16-bit
/// SIMD kernel, which drops 4 bits of each horizontal sum before its `mul_hi`; OpenCV 4.10 and
/// 5.1 produce that rounding in every column.
fn resize_linear_area_mode(src: &Rgb8, dw: usize, dh: usize, scale: [f64; 2], inv_scale: [f64; 2]) -> Rgb8 {
    let (sw, sh) = (src.width, src.height);
    // A column whose right neighbour is outside the image takes the edge pixel at full weight.
    let xtaps: Vec<(usize, [i32; 2])> = (0..dw)
        .map(|dx| match area_mode_coordinate(dx, scale[0], inv_scale[0]) {
            (sx, fx) if sx + 1 < sw => (sx, fixed_point_weights(fx)),
            _ => (sw - 1, fixed_point_weights(0.0)),
        })
        .collect();
    let hresize = |row: &[u8]| -> Vec<i32> {
        let mut out = Vec::with_capacity(dw * CHANNELS);
        for &(sx, [a0, a1]) in &xtaps {
            let right = (sx + 1).min(sw - 1);
            for c in 0..CHANNELS {
                out.push(i32::from(row[sx * CHANNELS + c]) * a0 + i32::from(row[right * CHANNELS + c]) * a1);
            }
        }
        out
    };

    let width = dw * CHANNELS;
    let mut dst = Rgb8::zeroed(dw, dh);
    for dy in 0..dh {
        let (sy, fy) = area_mode_coordinate(dy, scale[1], inv_scale[1]);
        let [b0, b1] = fixed_point_weights(fy);
        let r0 = hresize(src.row(sy.min(sh - 1)));
        let r1 = hresize(src.row((sy + 1).min(sh - 1)));
        let out = &mut dst.data[dy * width..(dy + 1) * width];
        let mul_hi = |s: i32, b: i32| ((s >> 4) * b) >> 16;
        for (x, d) in out.iter_mut().enumerate() {
            *d = ((mul_hi(r0[x], b0) + mul_hi(r1[x], b1) + 2) >> 2).clamp(0, 255) as u8;
        }
    }
    dst
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::preprocess::fixture::*;

    #[test]
    fn fixture_crop_and_inter_area_resize_are_bit_exact() {
        for i in 0..FRAMES {
            let rgb = maximal_crop_to_shape(&frame("input.raw_rgb", i), SIZE);
            assert_eq!(rgb, frame("prep.rgb", i), "prep.rgb[{i}]");
            let mask = maximal_crop_to_shape(&frame("input.raw_mask", i), SIZE);
            assert_eq!(mask, frame("prep.mask_resized", i), "prep.mask_resized[{i}]");
            let gt = maximal_crop_to_shape(&frame("input.gt_rgb", i), SIZE);
            assert_eq!(gt, frame("prep.gt_rgb", i), "prep.gt_rgb[{i}]");
        }
    }

    fn naive_box_mean(src: &Rgb8, k: usize, round: impl Fn(u32) -> u8) -> Rgb8 {
        let (w, h) = (src.width / k, src.height / k);
        let mut data = Vec::new();
        for y in 0..h {
            for x in 0..w {
                for c in 0..CHANNELS {
                    let sum = (0..k * k).map(|i| u32::from(src.data[((y * k + i / k) * src.width + x * k + i % k) * CHANNELS + c])).sum();
                    data.push(round(sum));
                }
            }
        }
        Rgb8 { width: w, height: h, data }
    }

    #[test]
    fn resize_by_2_rounds_half_up_like_the_naive_box_mean() {
        let src = pattern(34, 22, 1);
        let want = naive_box_mean(&src, 2, |s| ((s + 2) / 4) as u8);
        assert_eq!(resize_inter_area(&src, 17, 11), want);
    }

    #[test]
    fn resize_by_3_matches_the_naive_box_mean() {
        let src = pattern(27, 39, 2);
        let want = naive_box_mean(&src, 3, |s| (s as f64 / 9.0).round() as u8);
        assert_eq!(resize_inter_area(&src, 9, 13), want);
    }

    #[test]
    fn resize_by_4_rounds_half_to_even_as_opencv_does() {
        // 4x4 block sums 8, 24, 40, 56 are means 0.5, 1.5, 2.5, 3.5; cv2 gives 0, 2, 2, 4.
        let mut src = Rgb8::zeroed(8, 4);
        src.data[0] = 8;
        src.data[4 * CHANNELS] = 24;
        src.data[1] = 40;
        src.data[4 * CHANNELS + 1] = 56;
        assert_eq!(resize_inter_area(&src, 2, 1).data, [0, 2, 0, 2, 4, 0]);
    }

    #[test]
    fn resize_non_integer_factor_matches_opencv() {
        // cv2.resize(src 7x5, (3, 2), interpolation=cv2.INTER_AREA), OpenCV 4.10 and 5.1.
        let src = Rgb8 {
            width: 7,
            height: 5,
            data: vec![
                63, 96, 236, 131, 118, 4, 87, 161, 124, 71, 42, 73, 237, 16, 194, 250, 10, 103, 206, 13, 143, 2, 38, 71, 133, 118, 36, 98,
                196, 35, 57, 146, 50, 179, 145, 104, 206, 53, 141, 33, 181, 39, 151, 11, 180, 138, 66, 0, 165, 98, 123, 12, 144, 184, 24,
                38, 129, 1, 202, 255, 85, 54, 228, 48, 127, 169, 1, 167, 109, 247, 16, 192, 78, 220, 8, 60, 189, 181, 64, 72, 8, 185, 88,
                111, 191, 138, 99, 67, 48, 68, 100, 249, 67, 40, 127, 45, 33, 51, 206, 229, 217, 85, 53, 204, 120,
            ],
        };
        let want = [96, 93, 88, 102, 112, 103, 151, 76, 135, 102, 107, 110, 82, 137, 113, 104, 136, 123];
        assert_eq!(resize_inter_area(&src, 3, 2).data, want);
    }

    #[test]
    fn resize_upscale_matches_opencv() {
        // cv2.resize(src 3x2, (7, 5), interpolation=cv2.INTER_AREA), OpenCV 4.10 and 5.1.
        let src =
            Rgb8 { width: 3, height: 2, data: vec![168, 229, 184, 171, 238, 171, 20, 206, 245, 153, 204, 5, 37, 53, 213, 206, 192, 173] };
        let want = [
            168, 229, 184, 168, 229, 184, 170, 235, 175, 171, 238, 171, 121, 227, 196, 20, 206, 245, 20, 206, 245, 168, 229, 184, 168, 229,
            184, 170, 235, 175, 171, 238, 171, 121, 227, 196, 20, 206, 245, 20, 206, 245, 161, 217, 95, 161, 217, 95, 123, 169, 159, 104,
            146, 192, 107, 163, 198, 113, 199, 209, 113, 199, 209, 153, 204, 5, 153, 204, 5, 76, 103, 144, 37, 53, 213, 93, 99, 200, 206,
            192, 173, 206, 192, 173, 153, 204, 5, 153, 204, 5, 76, 103, 144, 37, 53, 213, 93, 99, 200, 206, 192, 173, 206, 192, 173,
        ];
        assert_eq!(resize_inter_area(&src, 7, 5).data, want);
    }

    #[test]
    fn resize_to_the_same_size_copies() {
        let src = pattern(5, 5, 3);
        assert_eq!(resize_inter_area(&src, 5, 5), src);
    }

    #[test]
    fn crop_of_1920x1080_takes_columns_420_to_1499() {
        let (w, h) = (1920, 1080);
        let mut img = Rgb8::zeroed(w, h);
        for y in 0..h {
            for x in 0..w {
                let p = &mut img.data[(y * w + x) * CHANNELS..][..CHANNELS];
                p.copy_from_slice(&[(x % 256) as u8, (x / 256) as u8, (y % 256) as u8]);
            }
        }
        let crop = maximal_crop_to_shape(&img, h);
        assert_eq!((crop.width, crop.height), (h, h));
        let column = |x: usize| usize::from(crop.data[x * CHANNELS]) + 256 * usize::from(crop.data[x * CHANNELS + 1]);
        assert_eq!(column(0), 420);
        assert_eq!(column(h - 1), 1499);
        assert_eq!(crop.data[(5 * h) * CHANNELS + 2], 5, "all rows are kept");
    }

    #[test]
    fn crop_of_a_portrait_frame_takes_the_centred_rows() {
        // H = 9, W = 4: y0 = 4.5 - 2 = 2.5 -> rows 2..6.
        let mut img = Rgb8::zeroed(4, 9);
        for y in 0..9 {
            img.data[y * 4 * CHANNELS] = y as u8;
        }
        let crop = maximal_crop_to_shape(&img, 4);
        let rows: Vec<u8> = (0..4).map(|y| crop.data[y * 4 * CHANNELS]).collect();
        assert_eq!(rows, [2, 3, 4, 5]);
    }
}
