//! The temporal baseline inpainter's kernels (shaders/temporal.wgsl): copy what the context frames
//! show into the target's hole (nearest in time first), then fill what no frame shows smoothly from
//! its border: a harmonic fill, solved coarse to fine (pull the known pixels down a pyramid, then at
//! each level from the coarsest up, start the unknown pixels from the coarser solution and relax
//! them with red-black Gauss-Seidel sweeps).

use super::{dims5, u32_of};
use crate::gpu::{grid_1d, Cost, FamilyLayout, GpuError, Kernel, KernelParams, Recorder, Tensor};

crate::kernel_params! {
    /// shaders/temporal.wgsl `Params`: one pyramid level (h x w) and the next coarser one (hc x wc).
    pub struct TemporalParams mirrors "temporal"::Params {
        rows: u32,
        frames: u32,
        h: u32,
        w: u32,
        hc: u32,
        wc: u32,
        /// The red-black half a relax sweep updates.
        parity: u32,
    }
}

pub mod binding {
    crate::kernel_bindings! {
        FRAMES = 1 => frames,
        MASKS = 2 => masks,
        VALUE = 3 => value,
        KNOWN = 4 => known,
        COARSE_VALUE = 5 => coarse_value,
        COARSE_KNOWN = 6 => coarse_known,
    }
}

pub const LAYOUT: FamilyLayout = FamilyLayout { family: "temporal", structs: &[TemporalParams::LAYOUT], bindings: binding::ALL };

/// What a pyramid level holds where no frame of the row shows anything.
pub const UNSEEN: f32 = 127.5;

/// (h, w) of every pyramid level, from the full size down to 1x1 (each half the last, rounded up).
pub fn pyramid(h: usize, w: usize) -> Vec<(usize, usize)> {
    let mut levels = vec![(h, w)];
    let (mut h, mut w) = (h, w);
    while h > 1 || w > 1 {
        (h, w) = (h.div_ceil(2), w.div_ceil(2));
        levels.push((h, w));
    }
    levels
}

fn params(rows: usize, frames: usize, (h, w): (usize, usize), (hc, wc): (usize, usize), parity: usize) -> TemporalParams {
    TemporalParams {
        rows: u32_of(rows),
        frames: u32_of(frames),
        h: u32_of(h),
        w: u32_of(w),
        hc: u32_of(hc),
        wc: u32_of(wc),
        parity: u32_of(parity),
    }
}

/// Records the fill of each row's target: `frames` (rows, T, 3, H, W) in any value range and
/// `masks` (rows, T, H, W), 1 = agent, context slots oldest first, target last. Returns
/// (rows, 3, H, W): the target where it is unmasked, else the nearest context frame's visible
/// pixel, else the smooth fill (`sweeps` red-black sweeps per pyramid level).
pub fn temporal_fill(rec: &mut Recorder, frames: &Tensor, masks: &Tensor, sweeps: usize, label: &str) -> Result<Tensor, GpuError> {
    let [rows, t, c, h, w] = dims5(&frames.shape);
    assert_eq!(c, 3, "{label}: frames must have 3 channels");
    assert_eq!(masks.shape, [rows, t, h, w], "{label}: masks");
    let kernel = |entry| Kernel::new("temporal", entry);
    let levels = pyramid(h, w);
    let mut values = Vec::with_capacity(levels.len());
    let mut knowns = Vec::with_capacity(levels.len());
    for (l, &(lh, lw)) in levels.iter().enumerate() {
        values.push(rec.alloc(&[rows, 3, lh, lw], &format!("{label}.value{l}"))?);
        knowns.push(rec.alloc(&[rows, lh, lw], &format!("{label}.known{l}"))?);
    }
    let p = params(rows, t, (h, w), (h, w), 0);
    use binding::{COARSE_KNOWN, COARSE_VALUE, FRAMES, KNOWN, MASKS, VALUE};
    let bindings = [(FRAMES, frames), (MASKS, masks), (VALUE, &values[0]), (KNOWN, &knowns[0])];
    rec.dispatch(
        &kernel("copy_visible"),
        format!("{label}.copy"),
        &p,
        &bindings,
        grid_1d(rows * h * w, 64),
        Cost::of(0.0, h * w, &[frames, masks], &[&values[0], &knowns[0]]),
    )?;
    for l in 0..levels.len() - 1 {
        let (fine, coarse) = (levels[l], levels[l + 1]);
        let bindings = [(VALUE, &values[l]), (KNOWN, &knowns[l]), (COARSE_VALUE, &values[l + 1]), (COARSE_KNOWN, &knowns[l + 1])];
        let p = params(rows, t, fine, coarse, 0);
        rec.dispatch(
            &kernel("pull"),
            format!("{label}.pull{l}"),
            &p,
            &bindings,
            grid_1d(rows * coarse.0 * coarse.1, 64),
            Cost::of(0.0, coarse.0 * coarse.1, &[&values[l], &knowns[l]], &[&values[l + 1], &knowns[l + 1]]),
        )?;
    }
    for l in (0..levels.len()).rev() {
        let size = levels[l];
        let threads = grid_1d(rows * size.0 * size.1, 64);
        if l + 1 < levels.len() {
            let bindings = [(VALUE, &values[l]), (KNOWN, &knowns[l]), (COARSE_VALUE, &values[l + 1])];
            let p = params(rows, t, size, levels[l + 1], 0);
            rec.dispatch(
                &kernel("push"),
                format!("{label}.push{l}"),
                &p,
                &bindings,
                threads,
                Cost::of(0.0, size.0 * size.1, &[&values[l + 1], &knowns[l]], &[&values[l]]),
            )?;
        }
        for sweep in 0..2 * sweeps {
            let p = params(rows, t, size, size, sweep % 2);
            rec.dispatch(
                &kernel("relax"),
                format!("{label}.relax{l}"),
                &p,
                &[(VALUE, &values[l]), (KNOWN, &knowns[l])],
                threads,
                Cost::of(0.0, size.0 * size.1, &[&values[l], &knowns[l]], &[&values[l]]),
            )?;
        }
    }
    Ok(values.swap_remove(0))
}

/// One pyramid level of one row: 3 value planes and the known plane.
struct Level {
    h: usize,
    w: usize,
    value: Vec<f32>,
    known: Vec<f32>,
}

/// CPU reference of [`temporal_fill`], the same arithmetic in the same order.
pub fn temporal_fill_ref(frames: &[f32], masks: &[f32], [rows, t, h, w]: [usize; 4], sweeps: usize) -> Vec<f32> {
    let plane = h * w;
    let levels = pyramid(h, w);
    let mut out = Vec::with_capacity(rows * 3 * plane);
    for row in 0..rows {
        let mut fine = Level { h, w, value: vec![0.0; 3 * plane], known: vec![0.0; plane] };
        for s in 0..plane {
            let slot = (0..t).rev().find(|&f| masks[(row * t + f) * plane + s] < 0.5);
            if let Some(f) = slot {
                for c in 0..3 {
                    fine.value[c * plane + s] = frames[((row * t + f) * 3 + c) * plane + s];
                }
                fine.known[s] = 1.0;
            }
        }
        let mut pyr = vec![fine];
        for &(hc, wc) in &levels[1..] {
            pyr.push(pull_ref(pyr.last().expect("level"), hc, wc));
        }
        for l in (0..pyr.len()).rev() {
            if l + 1 < pyr.len() {
                let (fine, coarse) = pyr.split_at_mut(l + 1);
                push_ref(&mut fine[l], &coarse[0]);
            }
            for sweep in 0..2 * sweeps {
                relax_ref(&mut pyr[l], sweep % 2);
            }
        }
        out.extend_from_slice(&pyr[0].value);
    }
    out
}

fn pull_ref(f: &Level, hc: usize, wc: usize) -> Level {
    let (plane, cplane) = (f.h * f.w, hc * wc);
    let mut c = Level { h: hc, w: wc, value: vec![0.0; 3 * cplane], known: vec![0.0; cplane] };
    for y in 0..hc {
        for x in 0..wc {
            let mut weight = 0.0f32;
            let mut sum = [0.0f32; 3];
            for (fy, fx) in [(2 * y, 2 * x), (2 * y, 2 * x + 1), (2 * y + 1, 2 * x), (2 * y + 1, 2 * x + 1)] {
                if fy < f.h && fx < f.w {
                    let s = fy * f.w + fx;
                    let k = f.known[s];
                    weight += k;
                    for (ch, acc) in sum.iter_mut().enumerate() {
                        *acc += k * f.value[ch * plane + s];
                    }
                }
            }
            let cs = y * wc + x;
            for (ch, acc) in sum.iter().enumerate() {
                c.value[ch * cplane + cs] = if weight > 0.0 { acc / weight } else { UNSEEN };
            }
            c.known[cs] = if weight > 0.0 { 1.0 } else { 0.0 };
        }
    }
    c
}

fn push_ref(f: &mut Level, c: &Level) {
    let (plane, cplane) = (f.h * f.w, c.h * c.w);
    for y in 0..f.h {
        for x in 0..f.w {
            if f.known[y * f.w + x] > 0.5 {
                continue;
            }
            let sx = ((x as f32 - 0.5) * 0.5).clamp(0.0, (c.w - 1) as f32);
            let sy = ((y as f32 - 0.5) * 0.5).clamp(0.0, (c.h - 1) as f32);
            let (x0, y0) = (sx as usize, sy as usize);
            let (x1, y1) = ((x0 + 1).min(c.w - 1), (y0 + 1).min(c.h - 1));
            let (fx, fy) = (sx - x0 as f32, sy - y0 as f32);
            for ch in 0..3 {
                let at = |yy: usize, xx: usize| c.value[ch * cplane + yy * c.w + xx];
                let top = at(y0, x0) * (1.0 - fx) + at(y0, x1) * fx;
                let bottom = at(y1, x0) * (1.0 - fx) + at(y1, x1) * fx;
                f.value[ch * plane + y * f.w + x] = top * (1.0 - fy) + bottom * fy;
            }
        }
    }
}

fn relax_ref(l: &mut Level, parity: usize) {
    let plane = l.h * l.w;
    for y in 0..l.h {
        for x in 0..l.w {
            if (x + y) % 2 != parity || l.known[y * l.w + x] > 0.5 {
                continue;
            }
            for ch in 0..3 {
                let s = ch * plane + y * l.w + x;
                let neighbours = [(y > 0, s.wrapping_sub(l.w)), (y + 1 < l.h, s + l.w), (x > 0, s.wrapping_sub(1)), (x + 1 < l.w, s + 1)];
                let (mut sum, mut n) = (0.0f32, 0.0f32);
                for (inside, at) in neighbours {
                    if inside {
                        sum += l.value[at];
                        n += 1.0;
                    }
                }
                if n > 0.0 {
                    l.value[s] = sum / n;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testing::{assert_close, gpu, random};

    /// Frames in 0..255 and masks of a blob per slot that moves, so context slots differ.
    fn scene(rows: usize, t: usize, h: usize, w: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
        let frames = random(rows * t * 3 * h * w, seed).iter().map(|v| (v * 40.0 + 128.0).clamp(0.0, 255.0)).collect();
        let masks = (0..rows * t * h * w)
            .map(|i| {
                let (x, y, slot) = (i % w, (i / w) % h, i / (h * w));
                let cx = (slot * 3) % w;
                u8::from(x.abs_diff(cx) <= w / 3 && y >= h / 4) as f32
            })
            .collect();
        (frames, masks)
    }

    #[test]
    fn gpu_matches_reference_on_odd_sizes() {
        let gpu = gpu();
        for (rows, t, h, w) in [(2, 4, 13, 10), (1, 3, 7, 17), (3, 1, 1, 5)] {
            let (frames, masks) = scene(rows, t, h, w, 91);
            let mut rec = Recorder::new(&gpu);
            let ft = Tensor::from_f32(&gpu, &frames, &[rows, t, 3, h, w], "frames").unwrap();
            let mt = Tensor::from_f32(&gpu, &masks, &[rows, t, h, w], "masks").unwrap();
            let y = temporal_fill(&mut rec, &ft, &mt, 3, "fill").unwrap();
            rec.finish().unwrap().0.run(&gpu).unwrap();
            let want = temporal_fill_ref(&frames, &masks, [rows, t, h, w], 3);
            assert_close(&y.read_f32(&gpu).unwrap(), &want, 1e-3, 1e-5, &format!("temporal fill {rows}x{t}x{h}x{w}"));
        }
    }

    #[test]
    fn visible_pixels_come_from_the_nearest_context_frame() {
        let (h, w) = (3, 4);
        // Slot s has value 10 * (s + 1); slot 3 (target) is masked at pixel 0, slot 2 too, slot 1 not.
        let frames: Vec<f32> = (0..4).flat_map(|s| vec![10.0 * (s + 1) as f32; 3 * h * w]).collect();
        let mut masks = vec![0.0; 4 * h * w];
        masks[3 * h * w] = 1.0;
        masks[2 * h * w] = 1.0;
        let out = temporal_fill_ref(&frames, &masks, [1, 4, h, w], 2);
        for (i, &v) in out.iter().enumerate() {
            let want = if i % (h * w) == 0 { 20.0 } else { 40.0 };
            assert_eq!(v, want, "value {i}: pixel 0 from slot 1, the nearest that shows it; the rest the target's");
        }
    }

    #[test]
    fn unseen_holes_are_filled_within_their_border() {
        let (h, w) = (9, 11);
        // Left half 50, right half 200; a hole in the middle that no slot shows.
        let frames: Vec<f32> = (0..3).flat_map(|_| (0..3 * h * w).map(|i| if i % w < w / 2 { 50.0 } else { 200.0 })).collect();
        let hole = |i: usize| (2..7).contains(&(i / w)) && (3..8).contains(&(i % w));
        let masks: Vec<f32> = (0..3 * h * w).map(|i| f32::from(u8::from(hole(i % (h * w))))).collect();
        let out = temporal_fill_ref(&frames, &masks, [1, 3, h, w], 16);
        let filled: Vec<f32> = (0..h * w).filter(|&i| hole(i)).map(|i| out[i]).collect();
        assert!(filled.iter().all(|&v| (50.0..=200.0).contains(&v)), "{filled:?}");
        let centre_row: Vec<f32> = (3..8).map(|x| out[4 * w + x]).collect();
        assert!(centre_row.windows(2).all(|p| p[0] <= p[1] + 1e-3), "rises from the dark side to the bright side: {centre_row:?}");
        let flat = temporal_fill_ref(&vec![90.0; 3 * 3 * h * w], &masks, [1, 3, h, w], 16);
        assert!(flat.iter().all(|&v| (v - 90.0).abs() < 1e-3), "a constant border gives a constant fill");
        let nothing_seen = temporal_fill_ref(&vec![90.0; 3 * 3 * h * w], &vec![1.0; 3 * h * w], [1, 3, h, w], 2);
        assert!(nothing_seen.iter().all(|&v| v == UNSEEN));
    }

    #[test]
    fn pyramid_halves_down_to_one_pixel() {
        assert_eq!(pyramid(5, 3), vec![(5, 3), (3, 2), (2, 1), (1, 1)]);
        assert_eq!(pyramid(1, 1), vec![(1, 1)]);
    }
}
