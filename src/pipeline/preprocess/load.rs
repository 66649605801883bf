//! CPU pre-processing of frames and masks (spec §1) and post-processing of decoded images
//! (spec §6.2), bit-exact with the authors' Python path: `utils/cv2.maximal_crop_to_shape`
//! (OpenCV `INTER_AREA`), `cv2.dilate`, the `> 10` threshold and the demo's float32 tensor
//! arithmetic.

use std::path::{Path, PathBuf};

use image::DynamicImage;

/// Channels per pixel of every [`Rgb8`].
pub const CHANNELS: usize = 3;
/// The demo's `--dilation` default: side of the square dilation kernel.
pub const DEFAULT_DILATION: usize = 7;
/// A dilated mask value above this marks a pixel to inpaint (`mask = dilated > 10`).
pub const MASK_THRESHOLD: u8 = 10;

/// An 8-bit image with 3 interleaved channels, stored row-major as `[height][width][3]` (HWC).
///
/// Frames hold RGB. Masks hold three channels that every step processes independently, as
/// the demo does with its 3-channel masks.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rgb8 {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Rgb8 {
    fn zeroed(width: usize, height: usize) -> Self {
        Rgb8 { width, height, data: vec![0; width * height * CHANNELS] }
    }

    fn row(&self, y: usize) -> &[u8] {
        let len = self.width * CHANNELS;
        &self.data[y * len..(y + 1) * len]
    }

    fn assert_consistent(&self) {
        assert_eq!(
            self.data.len(),
            self.width * self.height * CHANNELS,
            "Rgb8 data length does not match {}x{}x{}",
            self.width,
            self.height,
            CHANNELS
        );
    }
}

/// Why a frame or mask file could not be loaded; every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum PreprocessError {
    #[error("cannot read image file {}: {cause}", path.display())]
    Read { path: PathBuf, cause: std::io::Error },
    #[error("{} is not a decodable PNG or JPEG image: {cause}", path.display())]
    Decode { path: PathBuf, cause: image::ImageError },
    #[error(
        "mask {} has pixel format {color:?}; expected 8-bit grey, grey+alpha, RGB or RGBA",
        path.display()
    )]
    UnsupportedMaskFormat { path: PathBuf, color: image::ColorType },
}

fn decode(path: &Path) -> Result<DynamicImage, PreprocessError> {
    let read_error = |cause| PreprocessError::Read { path: path.to_path_buf(), cause };
    image::ImageReader::open(path)
        .map_err(read_error)?
        .with_guessed_format()
        .map_err(read_error)?
        .decode()
        .map_err(|cause| PreprocessError::Decode { path: path.to_path_buf(), cause })
}

/// Loads a PNG or JPEG frame of any size as RGB8 (grey is replicated, alpha dropped, 16-bit
/// samples scaled to 8 bits).
///
/// PNGs decode exactly as imageio does; JPEG decoders may differ from Pillow's by a few levels.
pub fn load_frame(path: impl AsRef<Path>) -> Result<Rgb8, PreprocessError> {
    let img = decode(path.as_ref())?.into_rgb8();
    let (width, height) = (img.width() as usize, img.height() as usize);
    Ok(Rgb8 { width, height, data: img.into_raw() })
}

/// Loads an 8-bit mask with 1, 2, 3 or 4 channels. Grey is replicated to 3 channels and alpha
/// is dropped, without any colour conversion: the values stay as stored.
pub fn load_mask(path: impl AsRef<Path>) -> Result<Rgb8, PreprocessError> {
    let path = path.as_ref();
    let img = decode(path)?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    let data = match img {
        DynamicImage::ImageRgb8(rgb) => rgb.into_raw(),
        DynamicImage::ImageRgba8(rgba) => rgba.into_raw().chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
        DynamicImage::ImageLuma8(grey) => grey.into_raw().into_iter().flat_map(|v| [v; 3]).collect(),
        DynamicImage::ImageLumaA8(grey_alpha) => grey_alpha.into_raw().chunks_exact(2).flat_map(|p| [p[0]; 3]).collect(),
        other => return Err(PreprocessError::UnsupportedMaskFormat { path: path.to_path_buf(), color: other.color() }),
    };
    Ok(Rgb8 { width, height, data })
}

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

/// A frame and its mask after spec §1.2-1.4, ready for the engine.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PreparedFrame {
    /// The cropped and resized frame, `size` x `size` RGB.
    pub rgb: Rgb8,
    /// The resized, dilated and binarised mask: 0/1 per channel, 1 = hand (to inpaint).
    pub mask: Rgb8,
}

/// Crops and resizes the frame and its mask to `size` x `size` (each on its own, as the demo
/// does), dilates the mask with a `dilation` x `dilation` kernel and binarises it.
///
/// # Panics
/// If either image is empty or its data length does not match its size.
pub fn prepare_frame(rgb: &Rgb8, mask: &Rgb8, size: usize, dilation: usize) -> PreparedFrame {
    PreparedFrame { rgb: maximal_crop_to_shape(rgb, size), mask: binarise(&dilate(&maximal_crop_to_shape(mask, size), dilation)) }
}

impl PreparedFrame {
    pub fn size(&self) -> usize {
        self.rgb.width
    }

    /// Spec §1.6, float32 CHW `[3][size][size]`: `rgb*(1-m)/127.5 - 1` per channel, so masked
    /// pixels are exactly -1.
    pub fn hand_image(&self) -> Vec<f32> {
        let plane = self.size() * self.size();
        let mut chw = vec![0f32; CHANNELS * plane];
        for (p, (rgb, m)) in self.rgb.data.chunks_exact(CHANNELS).zip(self.mask.data.chunks_exact(CHANNELS)).enumerate() {
            for c in 0..CHANNELS {
                chw[c * plane + p] = f32::from(rgb[c]) * (1.0 - f32::from(m[c])) / 127.5 - 1.0;
            }
        }
        chw
    }

    /// Spec §1.7, float32 `[size][size]`: `m[..., 0]*2 - 1`, +1 = hand (to inpaint), -1 = keep.
    pub fn mask_channel(&self) -> Vec<f32> {
        self.mask.data.chunks_exact(CHANNELS).map(|m| f32::from(m[0]) * 2.0 - 1.0).collect()
    }

    /// Spec §1.8: [`Self::mask_channel`] sampled at `[::factor, ::factor]` (top-left of every
    /// cell, as torch's `nearest` interpolation to `size/factor` does), row-major
    /// `[ceil(size/factor)]^2`.
    pub fn mask_down(&self, factor: usize) -> Vec<f32> {
        let size = self.size();
        let full = self.mask_channel();
        (0..size).step_by(factor).flat_map(|y| (0..size).step_by(factor).map(move |x| y * size + x)).map(|i| full[i]).collect()
    }
}

/// Spec §6.2: decoded float32 CHW `[3][height][width]` to RGB8 HWC as
/// `np.clip((x + 1) * 128, 0, 255).astype(np.uint8)` (factor 128, truncation; NaN gives 0).
///
/// # Panics
/// If `decoded.len() != 3 * width * height`.
pub fn to_pixels(decoded: &[f32], width: usize, height: usize) -> Rgb8 {
    let plane = width * height;
    assert_eq!(decoded.len(), CHANNELS * plane, "decoded image is not 3x{height}x{width}");
    let mut out = Rgb8::zeroed(width, height);
    for p in 0..plane {
        for c in 0..CHANNELS {
            out.data[p * CHANNELS + c] = ((decoded[c * plane + p] + 1.0) * 128.0).clamp(0.0, 255.0) as u8;
        }
    }
    out
}

/// Spec §6.2 paste-back: per channel, `generated` where `mask` is set, `raw` elsewhere
/// (`raw` being the cropped and resized target frame).
///
/// # Panics
/// If the three images differ in size.
pub fn paste_back(raw: &Rgb8, generated: &Rgb8, mask: &Rgb8) -> Rgb8 {
    let dims = |i: &Rgb8| (i.width, i.height, i.data.len());
    assert!(dims(raw) == dims(generated) && dims(raw) == dims(mask), "paste_back: raw, generated and mask differ in size");
    Rgb8 {
        width: raw.width,
        height: raw.height,
        data: raw.data.iter().zip(&generated.data).zip(&mask.data).map(|((&r, &g), &m)| if m != 0 { g } else { r }).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use safetensors::{Dtype, SafeTensors};
    use std::sync::OnceLock;

    const FRAMES: usize = 4;
    const SIZE: usize = 64;

    fn reference_bytes() -> &'static [u8] {
        static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
        BYTES.get_or_init(|| {
            std::fs::read(crate::pipeline::bundled::bundled_file("reference.safetensors")).expect("read reference.safetensors")
        })
    }

    fn tensor(name: &str, dtype: Dtype) -> (Vec<usize>, Vec<u8>) {
        let st = SafeTensors::deserialize(reference_bytes()).expect("parse reference.safetensors");
        let t = st.tensor(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(t.dtype(), dtype, "{name}");
        (t.shape().to_vec(), t.data().to_vec())
    }

    fn u8_tensor(name: &str) -> (Vec<usize>, Vec<u8>) {
        tensor(name, Dtype::U8)
    }

    fn f32_tensor(name: &str) -> (Vec<usize>, Vec<f32>) {
        let (shape, bytes) = tensor(name, Dtype::F32);
        (shape, bytes.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect())
    }

    /// Frame `i` of a `[N, H, W, 3]` u8 tensor.
    fn frame(name: &str, i: usize) -> Rgb8 {
        let (shape, data) = u8_tensor(name);
        let (height, width) = (shape[1], shape[2]);
        let len = height * width * CHANNELS;
        Rgb8 { width, height, data: data[i * len..(i + 1) * len].to_vec() }
    }

    fn input_path(dir: &str, i: usize) -> std::path::PathBuf {
        crate::pipeline::bundled::bundled_file(&format!("inputs/{dir}/frame_{i:04}.png"))
    }

    fn prepared(i: usize) -> PreparedFrame {
        let rgb = load_frame(input_path("raw", i)).unwrap();
        let mask = load_mask(input_path("masks", i)).unwrap();
        prepare_frame(&rgb, &mask, SIZE, DEFAULT_DILATION)
    }

    fn assert_bits_eq(got: &[f32], want: &[f32], what: &str) {
        assert_eq!(got.len(), want.len(), "{what}: length");
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert_eq!(g.to_bits(), w.to_bits(), "{what}[{i}]: {g} != {w}");
        }
    }

    fn pattern(width: usize, height: usize, seed: u32) -> Rgb8 {
        let mut state = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        let data = (0..width * height * CHANNELS)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                (state >> 24) as u8
            })
            .collect();
        Rgb8 { width, height, data }
    }

    fn temp_path(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("vidm-preprocess-{}-{name}", std::process::id()))
    }

    #[test]
    fn fixture_loaders_match_the_demos_imageio_reads() {
        for i in 0..FRAMES {
            assert_eq!(load_frame(input_path("raw", i)).unwrap(), frame("input.raw_rgb", i), "frame {i}");
            assert_eq!(load_mask(input_path("masks", i)).unwrap(), frame("input.raw_mask", i), "mask {i}");
        }
    }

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

    #[test]
    fn fixture_dilation_and_threshold_are_bit_exact() {
        for i in 0..FRAMES {
            let dilated = dilate(&frame("prep.mask_resized", i), DEFAULT_DILATION);
            assert_eq!(dilated, frame("prep.mask_dilated", i), "prep.mask_dilated[{i}]");
            assert_eq!(binarise(&dilated), frame("prep.mask", i), "prep.mask[{i}]");
        }
    }

    #[test]
    fn fixture_prepare_frame_from_files_is_bit_exact() {
        for i in 0..FRAMES {
            let p = prepared(i);
            assert_eq!(p.rgb, frame("prep.rgb", i), "rgb {i}");
            assert_eq!(p.mask, frame("prep.mask", i), "mask {i}");
        }
    }

    #[test]
    fn fixture_hand_images_and_mask_channel_are_bit_exact() {
        let (shape, hand) = f32_tensor("cond_in.hand_images");
        assert_eq!(shape, [1, FRAMES, SIZE, SIZE, CHANNELS]);
        let (shape, mask) = f32_tensor("cond_in.mask");
        assert_eq!(shape, [1, FRAMES, SIZE, SIZE]);
        let plane = SIZE * SIZE;
        for t in 0..FRAMES {
            let p = prepared(t);
            let chw = p.hand_image();
            // The reference is HWC; compare against it transposed.
            let want: Vec<f32> = (0..CHANNELS)
                .flat_map(|c| (0..plane).map(move |px| (c, px)))
                .map(|(c, px)| hand[(t * plane + px) * CHANNELS + c])
                .collect();
            assert_bits_eq(&chw, &want, &format!("hand_images frame {t}"));
            assert_bits_eq(&p.mask_channel(), &mask[t * plane..(t + 1) * plane], &format!("mask frame {t}"));
        }
    }

    #[test]
    fn fixture_mask_down_is_bit_exact() {
        let (shape, want) = f32_tensor("cond.mask_down");
        let h = SIZE / 4;
        assert_eq!(shape, [1, FRAMES, h, h]);
        for t in 0..FRAMES {
            assert_bits_eq(&prepared(t).mask_down(4), &want[t * h * h..(t + 1) * h * h], &format!("mask_down frame {t}"));
        }
    }

    #[test]
    fn fixture_post_processing_is_bit_exact() {
        let (shape, decoded) = f32_tensor("decode.image");
        assert_eq!(shape, [1, CHANNELS, SIZE, SIZE]);
        let rgb = to_pixels(&decoded, SIZE, SIZE);
        assert_eq!(rgb, frame("out.rgb_u8", 0), "out.rgb_u8");
        // The target is the last slot of the batch row [0, 1, 2, 3], i.e. frame 3.
        let target = prepared(3);
        assert_eq!(paste_back(&target.rgb, &rgb, &target.mask), frame("out.rgb_paste", 0), "out.rgb_paste");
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

    #[test]
    fn hand_image_blanks_masked_channels_only() {
        let frame = PreparedFrame {
            rgb: Rgb8 { width: 1, height: 1, data: vec![255, 0, 51] },
            mask: Rgb8 { width: 1, height: 1, data: vec![0, 0, 1] },
        };
        assert_eq!(frame.hand_image(), [1.0, -1.0, -1.0]);
        assert_eq!(frame.mask_channel(), [-1.0]);
    }

    #[test]
    fn to_pixels_clips_then_truncates() {
        // (x+1)*128: -2 -> -128 -> 0; 0.99 -> 254.72 -> 254; 1 -> 256 -> 255; -0.999 -> 0.128 -> 0.
        let decoded = [-2.0, 0.99, 1.0, -0.999, f32::NAN, 0.0];
        let rgb = to_pixels(&decoded, 2, 1);
        assert_eq!(rgb.data, [0, 255, 0, 254, 0, 128]);
    }

    #[test]
    fn missing_file_error_names_the_file() {
        let path = temp_path("does-not-exist.png");
        let err = load_frame(&path).unwrap_err();
        assert!(matches!(err, PreprocessError::Read { .. }), "{err:?}");
        assert!(err.to_string().contains(&path.display().to_string()), "{err}");
        assert!(load_mask(&path).is_err());
    }

    #[test]
    fn non_image_error_names_the_file() {
        let path = temp_path("not-an-image.png");
        std::fs::write(&path, b"this is not a PNG").unwrap();
        let frame_err = load_frame(&path).unwrap_err();
        let mask_err = load_mask(&path).unwrap_err();
        std::fs::remove_file(&path).unwrap();
        for err in [frame_err, mask_err] {
            assert!(matches!(err, PreprocessError::Decode { .. }), "{err:?}");
            assert!(err.to_string().contains(&path.display().to_string()), "{err}");
        }
    }

    #[test]
    fn masks_with_1_2_or_4_channels_become_3_channels() {
        let grey = image::GrayImage::from_raw(2, 1, vec![0, 255]).unwrap();
        let grey_alpha = image::GrayAlphaImage::from_raw(2, 1, vec![0, 7, 255, 0]).unwrap();
        let rgba = image::RgbaImage::from_raw(2, 1, vec![1, 2, 3, 0, 4, 5, 6, 9]).unwrap();
        let cases: [(&str, DynamicImage, [u8; 6]); 3] = [
            ("grey.png", grey.into(), [0, 0, 0, 255, 255, 255]),
            ("grey-alpha.png", grey_alpha.into(), [0, 0, 0, 255, 255, 255]),
            ("rgba.png", rgba.into(), [1, 2, 3, 4, 5, 6]),
        ];
        for (name, img, want) in cases {
            let path = temp_path(name);
            img.save(&path).unwrap();
            let mask = load_mask(&path);
            std::fs::remove_file(&path).unwrap();
            let mask = mask.unwrap();
            assert_eq!((mask.width, mask.height, mask.data.as_slice()), (2, 1, want.as_slice()), "{name}");
        }
    }

    #[test]
    fn sixteen_bit_mask_is_rejected_naming_the_file() {
        let path = temp_path("mask16.png");
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(1, 1, vec![4000u16]).unwrap().save(&path).unwrap();
        let err = load_mask(&path).unwrap_err();
        std::fs::remove_file(&path).unwrap();
        assert!(matches!(err, PreprocessError::UnsupportedMaskFormat { .. }), "{err:?}");
        assert!(err.to_string().contains(&path.display().to_string()), "{err}");
    }
}
