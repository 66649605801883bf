//! `--full-frame` on a synthetic 16:9 clip with ground truth, against the demo's centre crop: the
//! outputs keep the frame's size and its every pixel outside the mask, only windows holding the agent
//! are inpainted (all in one inpainter call), and the scores inside the masks are printed for both
//! modes (the temporal baseline; the tiny random-weight VIDM model once, for the engine's path).

use crate::common::*;
use std::sync::{Arc, Mutex};
use vidm::pipeline::demo::synth::{SynthClip, SynthOptions};
use vidm::pipeline::eval::{evaluate_frame, psnr, EvalReport};
use vidm::pipeline::factor::diffusion::{DiffusionInpainter, Sampling};
use vidm::pipeline::factor::inpainter::{InpaintError, Inpainter};
use vidm::pipeline::factor::{Factored, Factorizer};
use vidm::pipeline::image::{Mask, Rgb8};
use vidm::pipeline::output::save_png;
use vidm::pipeline::preprocess::{maximal_crop_to_shape, PreparedFrame};
use vidm::pipeline::{Engine, EngineOptions};

/// An inpainter that records the rows of each call and hands them on.
struct Counting {
    inner: Box<dyn Inpainter>,
    calls: Arc<Mutex<Vec<usize>>>,
}

impl Inpainter for Counting {
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
    fn image_size(&self) -> usize {
        self.inner.image_size()
    }
    fn frames_per_sample(&self) -> usize {
        self.inner.frames_per_sample()
    }
    fn inpaint(
        &mut self,
        frames: &[PreparedFrame],
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
        cancel: Option<&vidm::pipeline::cancel::Cancel>,
    ) -> Result<Vec<Rgb8>, InpaintError> {
        self.calls.lock().unwrap().push(orders.len());
        self.inner.inpaint(frames, orders, progress, cancel)
    }
}

fn counting(inner: Box<dyn Inpainter>, full_frame: bool) -> (Factorizer, Arc<Mutex<Vec<usize>>>) {
    let calls = Arc::new(Mutex::new(Vec::new()));
    let mut f = Factorizer::new(Box::new(Counting { inner, calls: calls.clone() }));
    f.full_frame = full_frame;
    (f, calls)
}

fn pixel(img: &Rgb8, p: usize) -> &[u8] {
    &img.data[p * 3..p * 3 + 3]
}

/// Every whole-frame output has the input's size, and outside M_agent (which holds every agent
/// pixel) env is the input bit for bit and the agent layer empty.
fn check_whole(f: &Factored, raw: &Rgb8, agent_mask: &Rgb8) {
    assert_eq!(&f.raw, raw, "raw is the input frame");
    for (w, h) in [(f.env.width, f.env.height), (f.mask.width, f.mask.height), (f.agent.rgb.width, f.agent.rgb.height)] {
        assert_eq!((w, h), (raw.width, raw.height));
    }
    for (p, &m) in f.mask.data.iter().enumerate() {
        if agent_mask.data[p * 3] > 10 {
            assert!(m, "agent pixel {p} is outside M_agent");
        }
        if !m {
            assert_eq!(pixel(&f.env, p), pixel(raw, p), "env pixel {p} outside the mask differs from the input");
            assert_eq!(f.agent.alpha[p], 0);
        } else {
            assert_eq!((pixel(&f.agent.rgb, p), f.agent.alpha[p]), (pixel(raw, p), 255));
        }
    }
}

/// Mean PSNR inside the masks over the frames (those with a mask).
fn masked_psnr(pairs: &[(Rgb8, Rgb8, Mask)]) -> f64 {
    let frames = pairs.iter().enumerate().map(|(i, (pred, gt, mask))| evaluate_frame(&i.to_string(), pred, gt, mask).unwrap()).collect();
    EvalReport::new(frames, None).mean.psnr_masked.expect("some frame has a mask")
}

/// Scores of both modes on `synth` with the inpainters `make` gives (size `size`): (crop inside
/// its masks, full frame inside M_agent, full frame's centre crop inside the crop's masks).
fn compare(synth: &SynthClip, make: &dyn Fn() -> Box<dyn Inpainter>, label: &str) -> (f64, f64, f64) {
    let (mut crop, _) = counting(make(), false);
    let (mut full, calls) = counting(make(), true);
    let size = crop.inpainter().image_size();
    let crop_clip = crop.clip_from_images(synth.names.clone(), &synth.raw, &synth.masks).unwrap();
    let full_clip = full.clip_from_images(synth.names.clone(), &synth.raw, &synth.masks).unwrap();
    assert!(full_clip.is_full_frame() && !crop_clip.is_full_frame());
    let cropped = crop.factorize_clip(&crop_clip, synth.fps, &mut |_, _| {}).unwrap();
    let whole = full.factorize_clip(&full_clip, synth.fps, &mut |_, _| {}).unwrap();

    let windows: usize = full_clip.full.iter().map(|f| f.agent_windows().len()).sum();
    let all_windows: usize = full_clip.full.iter().map(|f| f.plan.len()).sum();
    assert_eq!(*calls.lock().unwrap(), [windows], "one inpainter call, one row per window holding the agent");
    assert!(windows < all_windows, "{label}: some window has no agent and is not inpainted ({windows} of {all_windows})");

    let (mut crop_pairs, mut full_pairs, mut same_pixels, mut untouched) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (t, (c, f)) in cropped.iter().zip(&whole).enumerate() {
        check_whole(f, &synth.raw[t], &synth.masks[t]);
        assert!(f.mask.data.iter().enumerate().any(|(p, &m)| m && pixel(&f.env, p) != pixel(&f.raw, p)), "frame {t} was inpainted");
        let gt_crop = maximal_crop_to_shape(&synth.gt[t], size);
        if c.mask.count() > 0 {
            crop_pairs.push((c.env.clone(), gt_crop.clone(), c.mask.clone()));
            same_pixels.push((maximal_crop_to_shape(&f.env, size), gt_crop, c.mask.clone()));
        }
        full_pairs.push((f.env.clone(), synth.gt[t].clone(), f.mask.clone()));
        untouched.push((f.raw.clone(), synth.gt[t].clone(), f.mask.clone()));
    }
    let (crop_score, full_score, same) = (masked_psnr(&crop_pairs), masked_psnr(&full_pairs), masked_psnr(&same_pixels));
    let agent = |m: &Rgb8| m.data.chunks_exact(3).filter(|p| p[0] > 10).count();
    let outside: usize = synth.masks.iter().map(|m| agent(m) - agent(&maximal_crop_to_shape(m, m.height))).sum();
    let total: usize = synth.masks.iter().map(agent).sum();
    println!(
        "{label}: {} frames {}x{}, inpainter {size}; crop mode: PSNR inside its masks {crop_score:.2} dB over the {} frames whose crop shows the agent; \
         full frame: inside M_agent {full_score:.2} dB over all {} frames ({windows} of {all_windows} windows inpainted), \
         its centre crop inside the crop's masks {same:.2} dB; the hand not removed: {:.2} dB; {:.0}% of the agent's pixels lie outside the crop",
        synth.raw.len(),
        synth.raw[0].width,
        synth.raw[0].height,
        crop_pairs.len(),
        whole.len(),
        masked_psnr(&untouched),
        100.0 * outside as f64 / total as f64
    );
    (crop_score, full_score, masked_psnr(&untouched))
}

#[test]
fn full_frame_with_the_temporal_baseline_keeps_the_frame_and_fills_the_agent() {
    // 128x72 (16:9): two 72x72 windows 56 px apart, each resized to the inpainter's 64.
    let synth = SynthClip::generate_wide(&SynthOptions { size: 72, frames: 12, seed: 5 }, 128);
    let (_, full, untouched) = compare(&synth, &|| temporal_inpainter(64), "temporal baseline");
    assert!(full > untouched + 3.0, "filling the agent from the context beats leaving it: {full:.2} vs {untouched:.2} dB");
}

#[test]
fn full_frame_with_vidm_keeps_the_frame() {
    let engine = Engine::from_file(&fixture("model.safetensors"), Some(tiny_config()), &EngineOptions::default()).unwrap();
    let size = engine.cfg.image_size();
    let engine = Mutex::new(Some(engine));
    // One engine, taken by the first factorizer; the second gets its own (the tiny model loads fast).
    let make = || -> Box<dyn Inpainter> {
        let engine =
            engine.lock().unwrap().take().unwrap_or_else(|| {
                Engine::from_file(&fixture("model.safetensors"), Some(tiny_config()), &EngineOptions::default()).unwrap()
            });
        Box::new(DiffusionInpainter::vidm(engine, Sampling { steps: 2, ..Sampling::default() }))
    };
    // 4 frames (one sample), 16:9 at the model's height: two windows at the model's own scale.
    let width = (size * 16).div_ceil(9);
    let synth = SynthClip::generate_wide(&SynthOptions { size, frames: 4, seed: 2 }, width);
    compare(&synth, &make, "VIDM (tiny random weights, 2 steps)");
}

#[test]
fn a_stream_refuses_full_frame_mode_by_name() {
    let (mut f, _) = counting(temporal_inpainter(16), true);
    let err = vidm::pipeline::factor::stream::Stream::new(&mut f, 30.0).err().expect("full-frame streams are refused");
    assert!(matches!(err, vidm::pipeline::factor::FactorError::StreamFullFrame), "{err}");
}

#[test]
fn factor_full_frame_writes_outputs_at_the_frames_size() {
    let dir = temp_dir("full-frame");
    let synth = SynthClip::generate_wide(&SynthOptions { size: 36, frames: 6, seed: 3 }, 64);
    for (i, name) in synth.names.iter().enumerate() {
        save_png(&dir.join("raw").join(format!("{name}.png")), &synth.raw[i]).unwrap();
        save_png(&dir.join("masks").join(format!("{name}.png")), &synth.masks[i]).unwrap();
    }
    let (frames, masks, out) = (dir.join("raw"), dir.join("masks"), dir.join("out"));
    let args = ["factor", "--full-frame", "--inpainter", "temporal", "--size", "32", "--fps", "5"];
    let (ok, log) = vidm(&[&args[..], &["--frames", s(&frames), "--masks", s(&masks), "--out", s(&out)]].concat());
    assert!(ok, "{log}");
    for (i, name) in synth.names.iter().enumerate() {
        for sub in ["env", "agent", "mask", "grid"] {
            let img = image::open(out.join(sub).join(format!("{name}.png"))).unwrap();
            let want = if sub == "grid" { 4 * 64 } else { 64 };
            assert_eq!(img.width(), want, "{sub}/{name}");
        }
        let env = image::open(out.join("env").join(format!("{name}.png"))).unwrap().into_rgb8();
        let mask = image::open(out.join("mask").join(format!("{name}.png"))).unwrap().into_luma8();
        assert_eq!(env.height(), 36);
        for (p, (e, m)) in env.pixels().zip(mask.pixels()).enumerate() {
            if m[0] == 0 {
                assert_eq!(e.0, pixel(&synth.raw[i], p), "{name}: pixel {p} outside the mask");
            }
        }
        assert!(psnr(&Rgb8 { width: 64, height: 36, data: env.into_raw() }, &synth.gt[i], None).unwrap() > 20.0);
    }
    // vidm batch --full-frame runs the same clip to the same bytes, clip by clip.
    std::fs::write(dir.join("clips.txt"), "raw masks clip\n").unwrap();
    let batch_out = dir.join("batch");
    let batch = ["batch", "--full-frame", "--inpainter", "temporal", "--size", "32", "--fps", "5"];
    let (ok, log) = vidm(&[&batch[..], &["--manifest", s(&dir.join("clips.txt")), "--out", s(&batch_out)]].concat());
    assert!(ok && log.contains("1 done"), "{log}");
    for sub in ["env", "agent", "mask", "grid"] {
        for name in &synth.names {
            let file = format!("{sub}/{name}.png");
            assert!(std::fs::read(out.join(&file)).unwrap() == std::fs::read(batch_out.join("clip").join(&file)).unwrap(), "{file}");
        }
    }
    assert_eq!(std::fs::read(out.join("points.csv")).unwrap(), std::fs::read(batch_out.join("clip/points.csv")).unwrap());
    // Frames of different sizes cannot share windows: the odd one is named.
    save_png(&frames.join("frame_0003.png"), &Rgb8 { width: 36, height: 36, data: vec![0; 36 * 36 * 3] }).unwrap();
    save_png(&masks.join("frame_0003.png"), &Rgb8 { width: 36, height: 36, data: vec![0; 36 * 36 * 3] }).unwrap();
    let (ok, log) = vidm(&[&args[..], &["--frames", s(&frames), "--masks", s(&masks), "--out", s(&out)]].concat());
    assert!(!ok && log.contains("frame_0003.png: 36x36, but the clip's first frame is 64x36"), "{log}");
}

// --- issue 20 ---

/// `frames` of `width` x `height` with a square agent mask each, saved as `f<i>.png` in raw/ and masks/.
fn save_clip(dir: &std::path::Path, frames: usize, width: usize, height: usize) -> (Vec<Rgb8>, Vec<Rgb8>) {
    let (mut raws, mut masks) = (Vec::new(), Vec::new());
    for i in 0..frames {
        let raw = Rgb8 { width, height, data: (0..width * height * 3).map(|p| (p * 7 + i * 13) as u8).collect() };
        let side = height.min(width) / 2;
        let data = (0..width * height).flat_map(|p| [if p % width < side && p / width < side { 255 } else { 0 }; 3]).collect();
        let mask = Rgb8 { width, height, data };
        save_png(&dir.join("raw").join(format!("f{i}.png")), &raw).unwrap();
        save_png(&dir.join("masks").join(format!("f{i}.png")), &mask).unwrap();
        raws.push(raw);
        masks.push(mask);
    }
    (raws, masks)
}

#[test]
fn a_frame_needing_too_many_windows_is_refused_before_any_work() {
    let dir = temp_dir("full-frame-strip");
    let (raws, masks) = save_clip(&dir, 4, 2000, 8);
    let out = dir.join("out");
    let args = ["factor", "--full-frame", "--inpainter", "temporal", "--size", "16", "--fps", "5"];
    let (ok, log) = vidm(&[&args[..], &["--frames", s(&dir.join("raw")), "--masks", s(&dir.join("masks")), "--out", s(&out)]].concat());
    assert!(!ok && log.contains("f0.png") && log.contains("2000x8") && log.contains("250 windows") && log.contains("at most 8"), "{log}");
    assert!(!out.exists(), "{log}");

    // The library's whole-frame path: the same bound, the frame named; 8:1 is still taken.
    let (factorizer, calls) = counting(temporal_inpainter(16), true);
    let names: Vec<String> = (0..4).map(|i| format!("f{i}")).collect();
    let e = factorizer.clip_from_images(names.clone(), &raws, &masks).err().expect("a 2000x8 frame is refused").to_string();
    assert!(e.contains("f0") && e.contains("2000x8") && e.contains("at most 8"), "{e}");
    let eight = |i: usize| Rgb8 { width: 64, height: 8, data: vec![i as u8; 64 * 8 * 3] };
    let clip = factorizer.clip_from_images(names, &(0..4).map(eight).collect::<Vec<_>>(), &(0..4).map(eight).collect::<Vec<_>>());
    assert_eq!(clip.map(|c| c.full[0].plan.len()).map_err(|e| e.to_string()), Ok(8));
    assert!(calls.lock().unwrap().is_empty());
}

#[test]
fn factor_full_frame_reports_the_clips_frames() {
    let dir = temp_dir("full-frame-count");
    save_clip(&dir, 4, 48, 32);
    let args = ["factor", "--full-frame", "--inpainter", "temporal", "--size", "16", "--fps", "5"];
    let out = dir.join("out");
    let (ok, log) = vidm(&[&args[..], &["--frames", s(&dir.join("raw")), "--masks", s(&dir.join("masks")), "--out", s(&out)]].concat());
    assert!(ok && log.contains("4 frames: one sample") && log.contains("4 frames in") && !log.contains("inf ms"), "{log}");
}
