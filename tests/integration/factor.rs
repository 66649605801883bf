//! The factorization API on synthetic clips: `Factorizer` with VIDM (the tiny random-weight model,
//! 2 DDIM steps) and with the temporal baseline, `Stream`, and the metrics against hand-computed values.

use crate::common::{fixture, tiny_config};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use vidm::gpu::AdapterRequest;
use vidm::ops::temporal::temporal_fill_ref;
use vidm::pipeline::cancel::Cancel;
use vidm::pipeline::demo::synth::{SynthClip, SynthOptions};
use vidm::pipeline::eval::{evaluate_frame, psnr, ssim};
use vidm::pipeline::factor::diffusion::{DiffusionInpainter, Sampling};
use vidm::pipeline::factor::inpainter::{InpaintError, Inpainter};
use vidm::pipeline::factor::stream::Stream;
use vidm::pipeline::factor::temporal::TemporalInpainter;
use vidm::pipeline::factor::{Factored, Factorizer};
use vidm::pipeline::image::{Mask, Rgb8};
use vidm::pipeline::preprocess::PreparedFrame;
use vidm::pipeline::{Clip, Engine, EngineOptions, Precision};

/// One VIDM factorizer for the binary (loading and recording is the slow part).
fn vidm() -> MutexGuard<'static, Factorizer> {
    static F: OnceLock<Mutex<Factorizer>> = OnceLock::new();
    F.get_or_init(|| {
        let engine = Engine::from_file(&fixture("model.safetensors"), Some(tiny_config()), &EngineOptions::default())
            .unwrap_or_else(|e| panic!("{e}"));
        Mutex::new(Factorizer::new(Box::new(DiffusionInpainter::vidm(engine, Sampling { steps: 2, ..Sampling::default() }))))
    })
    .lock()
    .unwrap_or_else(|p| p.into_inner())
}

fn temporal(size: usize) -> Factorizer {
    Factorizer::new(crate::common::temporal_inpainter(size))
}

fn synth_clip(f: &Factorizer, size: usize, frames: usize) -> (SynthClip, Clip) {
    let synth = SynthClip::generate(&SynthOptions { size, frames, seed: 7 });
    let clip = f.clip_from_images(synth.names.clone(), &synth.raw, &synth.masks).unwrap();
    (synth, clip)
}

fn max_diff(a: &Rgb8, b: &Rgb8) -> u8 {
    a.data.iter().zip(&b.data).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0)
}

/// The four outputs agree with each other and with the frame.
fn check_consistent(f: &Factored, frame: &PreparedFrame, dot: [u8; 3]) {
    assert_eq!(f.raw, frame.rgb);
    assert_eq!(f.mask, Mask::from_image(&frame.mask));
    for (p, &m) in f.mask.data.iter().enumerate() {
        let px = |img: &Rgb8| img.data[p * 3..p * 3 + 3].to_vec();
        if !m {
            assert_eq!(px(&f.env), px(&f.raw), "env is the frame outside the mask (pixel {p})");
            assert_eq!((px(&f.agent.rgb), f.agent.alpha[p]), (vec![0; 3], 0));
        } else {
            assert_eq!((px(&f.agent.rgb), f.agent.alpha[p]), (px(&f.raw), 255));
        }
    }
    let top = f.mask.top_point().expect("the synthetic hand is in every frame");
    assert_eq!(f.point, Some(top));
    assert!(f.mask.data[..top.y * f.mask.width].iter().all(|&m| !m), "no mask pixel above the point");
    let at = (top.y * f.env.width + top.x) * 3;
    assert_eq!(f.abstraction.data[at..at + 3], dot);
}

#[test]
fn vidm_factorizes_every_frame_of_a_one_sample_clip() {
    let mut f = vidm();
    let (_, clip) = synth_clip(&f, 64, 4);
    let all = f.factorize_clip(&clip, 30.0, &mut |_, _| {}).unwrap();
    assert_eq!(
        all.iter().map(|r| r.order.clone()).collect::<Vec<_>>(),
        [[1, 2, 3, 0], [0, 2, 3, 1], [0, 1, 3, 2], [0, 1, 2, 3]],
        "the demo's rotations"
    );
    for (r, frame) in all.iter().zip(&clip.frames) {
        check_consistent(r, frame, f.dot.colour);
        assert_eq!(r.notice(), None);
    }
    // Alone, in a batch of one, frame 2 gets the same noise and so the same result.
    let alone = f.factorize(&clip, 2, 30.0).unwrap();
    assert!(alone.env == all[2].env, "batch of 1 vs 4 differ by {}", max_diff(&alone.env, &all[2].env));
}

/// Whatever the schedules (each family's default, others forced, or a table tuned now), a clip
/// gives the same bytes, in f32 and f16.
#[test]
fn tuned_default_and_forced_schedules_give_the_same_bytes() {
    use vidm::gpu::{Device, Gpu, KernelCache, SchedulePolicy, Tuner};
    let source = vidm::model::weights::open_weights(&fixture("model.safetensors")).unwrap();
    let envs = |gpu: Arc<Gpu>, precision: Precision, tune: bool| {
        let make = || {
            let opts = EngineOptions { precision, ..EngineOptions::default() };
            let engine = Engine::on(gpu.clone(), source.clone(), tiny_config(), &opts, &mut |_, _| {}).unwrap();
            let mut f = Factorizer::new(Box::new(DiffusionInpainter::vidm(engine, Sampling { steps: 2, batch: 2, ..Sampling::default() })));
            f.warm_up().unwrap();
            f
        };
        let mut f = if tune {
            let (f, report) = gpu.tuner.tuning(5.0, true, make);
            assert!(report.measured > 0, "{report:?}");
            f
        } else {
            make()
        };
        let (_, clip) = synth_clip(&f, 64, 4);
        f.factorize_clip(&clip, 30.0, &mut |_, _| {}).unwrap().into_iter().map(|r| r.env).collect::<Vec<_>>()
    };
    let policy = |spec: &str| {
        let request = AdapterRequest::from_arg_or_env(None);
        let device = Device::new(&request).unwrap();
        // A cache folder of its own: nothing tuned elsewhere reaches it, and nothing is written.
        let dir = std::env::temp_dir().join(format!("vidm-factor-schedules-{}-{spec}", std::process::id()));
        let tuner = Tuner::new(&device.info, SchedulePolicy::parse(spec).unwrap(), Some(&dir));
        Arc::new(Gpu { device, kernels: KernelCache::default(), tuner })
    };
    // f16 with the schedules whose roundings differ most from the defaults (a norm on load rounds
    // to f16 as the apply pass stores); f32 with the other schedules and a tuned table.
    let f32_cases = [("conv=tiled,attention=per_query", false), ("cached", true)];
    let f16_cases = [("conv=register/on_load,attention=query_tile4", false)];
    let f16 = policy("default").device.features.contains(wgpu::Features::SHADER_F16);
    for (precision, cases) in [(Precision::F32, &f32_cases[..]), (Precision::F16, &f16_cases[..])] {
        if precision == Precision::F16 && !f16 {
            continue;
        }
        let want = envs(policy("default"), precision, false);
        for &(spec, tune) in cases {
            let got = envs(policy(spec), precision, tune);
            for (t, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!(g == w, "{precision:?} {spec} (tuned: {tune}) frame {t}: differs by {}", max_diff(g, w));
            }
        }
    }
}

#[test]
fn vidm_stream_matches_the_whole_clip_call() {
    let mut f = vidm();
    let (synth, clip) = synth_clip(&f, 64, 5);
    // 2.8 fps: context frames round(0.72 * 2.8) = 2 apart.
    let whole = f.factorize_clip(&clip, 2.8, &mut |_, _| {}).unwrap();
    let mut stream = Stream::new(&mut f, 2.8).unwrap();
    for (t, want) in whole.iter().enumerate() {
        let got = stream.push(&synth.raw[t], &synth.masks[t]).unwrap();
        assert_eq!(got.order, want.order);
        assert!(got.env == want.env, "frame {t}: a push and the clip call differ by {}", max_diff(&got.env, &want.env));
    }
    assert_eq!(whole[4].order, [0, 0, 2, 4]);
}

#[test]
fn a_stream_push_encodes_its_own_frame_and_a_failed_push_keeps_no_latent() {
    // Batches of one, so the clip call's rows and the stream's pushes are the same runs, bit for bit.
    let engine = Engine::from_file(&fixture("model.safetensors"), Some(tiny_config()), &EngineOptions::default()).unwrap();
    let sampling = Sampling { steps: 1, batch: 1, ..Sampling::default() };
    let mut f = Factorizer::new(Box::new(DiffusionInpainter::vidm(engine, sampling)));
    let (synth, clip) = synth_clip(&f, 64, 5);
    let whole = f.factorize_clip(&clip, 2.8, &mut |_, _| {}).unwrap();
    assert_eq!(f.take_report().unwrap().encoded_frames, 5, "a clip call encodes each frame once");
    let other = SynthClip::generate(&SynthOptions { size: 64, frames: 4, seed: 8 });
    let mut stream = Stream::new(&mut f, 2.8).unwrap();
    for (t, want) in whole.iter().enumerate() {
        if t == 3 {
            // Another frame pushed as frame 3 is encoded, then the run is cancelled: the stream and
            // its kept latents stay as they were, so the real frame 3 is encoded afresh below.
            stream.factorizer().cancel = Some(Cancel::when(|| true));
            let e = stream.push(&other.raw[3], &other.masks[3]).expect_err("cancelled").to_string();
            assert!(e.contains("cancelled by the caller (1 of 1 frame encodings done)"), "{e}");
            stream.factorizer().cancel = None;
            assert_eq!(stream.frames_seen(), 3);
        }
        let got = stream.push(&synth.raw[t], &synth.masks[t]).unwrap();
        let report = stream.factorizer().take_report().unwrap();
        let distinct = std::collections::BTreeSet::from_iter(&got.order).len();
        assert_eq!((report.encoded_frames, report.kept_latents), (1, distinct - 1), "push {t}, order {:?}", got.order);
        assert_eq!((&got.order, &got.env), (&want.order, &want.env), "frame {t}: the stream's result is the clip call's");
    }
    assert_eq!((&whole[3].order, &whole[4].order), (&vec![0, 0, 1, 3], &vec![0, 0, 2, 4]));
}

/// Records what it is asked to inpaint; fills with grey.
struct Recording {
    calls: std::sync::Arc<Mutex<Vec<Vec<usize>>>>,
}

impl Inpainter for Recording {
    fn name(&self) -> &'static str {
        "recording"
    }
    fn describe(&self) -> String {
        "test double".into()
    }
    fn image_size(&self) -> usize {
        8
    }
    fn frames_per_sample(&self) -> usize {
        4
    }
    fn inpaint(
        &mut self,
        frames: &[PreparedFrame],
        orders: &[Vec<usize>],
        _: &mut dyn FnMut(usize, usize),
        _: Option<&vidm::pipeline::cancel::Cancel>,
    ) -> Result<Vec<Rgb8>, InpaintError> {
        self.calls.lock().unwrap().extend(orders.iter().cloned());
        Ok(orders.iter().map(|o| Rgb8 { width: 8, height: 8, data: frames[o[3]].rgb.data.iter().map(|_| 128).collect() }).collect())
    }
}

fn flat(size: usize, v: u8) -> Rgb8 {
    Rgb8 { width: size, height: size, data: vec![v; size * size * 3] }
}

#[test]
fn empty_masks_skip_the_inpainter_and_full_masks_say_so() {
    let calls = std::sync::Arc::new(Mutex::new(Vec::new()));
    let mut f = Factorizer::new(Box::new(Recording { calls: calls.clone() }));
    let mut hand = flat(8, 0);
    hand.data[(2 * 8 + 3) * 3..(2 * 8 + 5) * 3].fill(255);
    let masks = [hand.clone(), flat(8, 0), hand, flat(8, 255)];
    let frames: Vec<Rgb8> = (0..4).map(|i| flat(8, 40 * i as u8 + 10)).collect();
    let clip = f.clip_from_images((0..4).map(|i| format!("f{i}")).collect(), &frames, &masks).unwrap();
    let all = f.factorize_clip(&clip, 30.0, &mut |_, _| {}).unwrap();
    assert_eq!(
        *calls.lock().unwrap(),
        [vec![1, 2, 3, 0], vec![0, 1, 3, 2], vec![0, 1, 2, 3]],
        "frame 1 (empty mask) never reaches the inpainter"
    );
    assert_eq!(all[1].env, clip.frames[1].rgb);
    assert_eq!((all[1].point, all[1].abstraction.clone()), (None, clip.frames[1].rgb.clone()));
    assert!(all[1].notice().unwrap().contains("empty"));
    assert!(all[3].notice().unwrap().contains("whole frame"), "a full mask is allowed and says so");
    assert!(all[3].env.data.iter().all(|&v| v == 128));
}

#[test]
fn short_clips_and_mismatched_inputs_are_errors_naming_the_files() {
    let f = temporal(16);
    let dir = std::env::temp_dir().join(format!("vidm-factor-short-{}", std::process::id()));
    for sub in ["raw", "masks"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
        for i in 0..3 {
            image::RgbImage::new(20, 16).save(dir.join(sub).join(format!("frame_{i}.png"))).unwrap();
        }
    }
    let e = f.load_clip(&dir.join("raw"), &dir.join("masks")).err().expect("3 frames are too few").to_string();
    assert!(e.contains("at least 4") && e.contains("frame_0.png") && e.contains("frame_2.png"), "{e}");
    let e = f.clip_from_images(vec!["a".into()], &[flat(8, 0)], &[flat(9, 0)]).err().unwrap().to_string();
    assert!(e.contains("a: the frame is 8x8 and its mask 9x9"), "{e}");
    let torn = Rgb8 { width: 8, height: 8, data: vec![0; 10] };
    let e = f.clip_from_images(vec!["b".into()], &[torn], &[flat(8, 0)]).err().expect("a torn image is an error, not a panic").to_string();
    assert!(e.contains("b: the frame: a 8x8 image holds 10 bytes"), "{e}");
}

#[test]
fn stream_starts_from_frame_0_and_matches_the_clip_call() {
    let mut f = temporal(16);
    let (synth, clip) = synth_clip(&f, 16, 30);
    let whole = f.factorize_clip(&clip, 10.0, &mut |_, _| {}).unwrap();
    let mut stream = Stream::new(&mut f, 10.0).unwrap();
    assert_eq!((stream.gap(), stream.capacity()), (7, 22));
    let pushed: Vec<Factored> = (0..30).map(|t| stream.push(&synth.raw[t], &synth.masks[t]).unwrap()).collect();
    assert_eq!(pushed[0].order, [0, 0, 0, 0], "the first frame is its own context");
    assert_eq!(pushed[8].order, [0, 0, 1, 8]);
    assert_eq!(pushed[29].order, [8, 15, 22, 29]);
    for (t, (got, want)) in pushed.iter().zip(&whole).enumerate() {
        assert_eq!((&got.order, &got.env), (&want.order, &want.env), "frame {t}");
    }
    let e = stream.push(&flat(8, 0), &flat(9, 0)).err().unwrap().to_string();
    assert!(e.contains("stream frame 30") && e.contains("8x8 and its mask 9x9"), "{e}");
    assert_eq!(stream.frames_seen(), 30, "a bad frame is not taken");
}

#[test]
fn stream_memory_is_bounded_however_long_it_runs() {
    let mut f = temporal(16);
    let synth = SynthClip::generate(&SynthOptions { size: 12, frames: 6, seed: 2 });
    let mut stream = Stream::new(&mut f, 50.0).unwrap();
    assert_eq!(stream.capacity(), 3 * 36 + 1);
    for t in 0..600 {
        let got = stream.push(&synth.raw[t % 6], &synth.masks[t % 6]).unwrap();
        assert_eq!(got.target(), t);
        assert!(stream.buffered() <= stream.capacity());
    }
    assert_eq!(stream.buffered(), stream.capacity());
}

#[test]
fn temporal_inpainter_matches_its_cpu_reference_across_batches() {
    let mut baseline = TemporalInpainter::new(&AdapterRequest::from_arg_or_env(None), 16).unwrap();
    baseline.batch = 3;
    let f = temporal(16);
    let (_, clip) = synth_clip(&f, 16, 9);
    let orders: Vec<Vec<usize>> = (0..7).map(|t| vec![t, t + 1, t + 2, (t * 5) % 9]).collect();
    let got = baseline.inpaint(&clip.frames, &orders, &mut |_, _| {}, None).unwrap();
    for (o, img) in orders.iter().zip(&got) {
        let slots: Vec<&PreparedFrame> = o.iter().map(|&i| &clip.frames[i]).collect();
        let chw: Vec<f32> =
            slots.iter().flat_map(|f| (0..3).flat_map(move |c| f.rgb.data.chunks_exact(3).map(move |p| f32::from(p[c])))).collect();
        let masks: Vec<f32> =
            slots.iter().flat_map(|f| Mask::from_image(&f.mask).data.into_iter().map(|m| f32::from(u8::from(m)))).collect();
        let want = temporal_fill_ref(&chw, &masks, [1, 4, 16, 16], baseline.sweeps);
        for (p, px) in img.data.chunks_exact(3).enumerate() {
            for c in 0..3 {
                assert!((f32::from(px[c]) - want[c * 256 + p].round().clamp(0.0, 255.0)).abs() <= 1.0, "order {o:?} pixel {p}");
            }
        }
    }
}

#[test]
fn temporal_baseline_recovers_what_the_context_shows() {
    let mut f = temporal(64);
    let (synth, clip) = synth_clip(&f, 64, 12);
    let all = f.factorize_clip(&clip, synth.fps, &mut |_, _| {}).unwrap();
    let mut masked = Vec::new();
    for (r, frame) in all.iter().zip(&clip.frames) {
        check_consistent(r, frame, f.dot.colour);
        let gt = vidm::pipeline::preprocess::maximal_crop_to_shape(&synth.gt[r.target()], 64);
        masked.push(psnr(&r.env, &gt, Some(&r.mask)).unwrap());
        let black = Rgb8 {
            data: r.env.data.iter().zip(&r.mask.to_image().data).map(|(&v, &m)| if m == 0 { v } else { 0 }).collect(),
            ..r.env.clone()
        };
        assert!(masked.last().unwrap() > &psnr(&black, &gt, Some(&r.mask)).unwrap(), "better than leaving the hole black");
    }
    let mean = masked.iter().sum::<f64>() / masked.len() as f64;
    assert!(mean > 15.0, "masked PSNR {mean:.2} dB");
}

fn rgb(w: usize, h: usize, pixels: &[u8]) -> Rgb8 {
    Rgb8 { width: w, height: h, data: pixels.iter().flat_map(|&v| [v; 3]).collect() }
}

#[test]
fn metrics_match_hand_computed_values() {
    let c1 = (0.01f64 * 255.0).powi(2);
    // Constant images: the window sees no variance, so SSIM = (2ab + C1) / (a² + b² + C1).
    let (a, b) = (rgb(5, 4, &[100; 20]), rgb(5, 4, &[110; 20]));
    let want = (2.0 * 100.0 * 110.0 + c1) / (100.0f64.powi(2) + 110.0f64.powi(2) + c1);
    assert!((ssim(&a, &b, None).unwrap() - want).abs() < 1e-12);
    assert!((psnr(&a, &b, None).unwrap() - 28.130803608679106).abs() < 1e-9, "MSE 100");
    // 2x2, one pixel off by 10: MSE 100 inside a mask on it, 25 over the frame.
    let (p, g) = (rgb(2, 2, &[50, 60, 70, 80]), rgb(2, 2, &[50, 60, 80, 80]));
    let on = Mask { width: 2, height: 2, data: vec![false, false, true, false] };
    let m = evaluate_frame("x", &p, &g, &on).unwrap();
    assert!((m.psnr_masked.unwrap() - 28.130803608679106).abs() < 1e-9);
    assert!((m.psnr - 34.15140352195873).abs() < 1e-9);
    let off = Mask { width: 2, height: 2, data: vec![true, false, false, false] };
    assert_eq!(psnr(&p, &g, Some(&off)), Some(f64::INFINITY));
    // 1x2: the cut window at pixel 0 weighs it 1 and its neighbour e = exp(-1 / (2 * 1.5²)),
    // normalised; SSIM by hand (python) 0.6409736 at pixel 0, 0.6339414 at pixel 1.
    let (p, g) = (rgb(2, 1, &[10, 200]), rgb(2, 1, &[10, 100]));
    let map = vidm::pipeline::eval::ssim_map(&p, &g);
    assert!((map[0] - 0.6409736136551778).abs() < 1e-9 && (map[1] - 0.6339414388798531).abs() < 1e-9, "{map:?}");
    let right = Mask { width: 2, height: 1, data: vec![false, true] };
    assert!((ssim(&p, &g, Some(&right)).unwrap() - 0.6339414388798531).abs() < 1e-9, "averaged over the masked pixels only");
    assert!((ssim(&p, &p, None).unwrap() - 1.0).abs() < 1e-12);
    assert!(evaluate_frame("y", &p, &a, &right).unwrap_err().to_string().contains("differ in size"));
}
