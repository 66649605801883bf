//! Stage-by-stage comparison with CompVis's own modules on the ldm-tiny fixture (random weights,
//! an EMA U-Net that differs from the raw one, glued as `scripts/inpaint.py`; see
//! tests/fixtures/ldm-tiny/README.md), on a 64x64 and a 64x96 image.
//!
//! Tolerances (relative to the stage's largest reference magnitude), as tests/integration/fixture_tiny.rs
//! argues them for VIDM: an f32 GPU engine reorders every reduction, so single network
//! evaluations get 1e-5 (one U-Net eps) and the VQ encoder, whose reference f32 rounding
//! compounds over its 11 blocks, 5e-5 (cond). The 10-step deterministic (eta 0) chain amplifies
//! eps differences by sqrt(1 - a)/sqrt(a) (57x at t = 901), so the latent and the decoded image
//! get 1e-4. Codes must be identical; final pixels within ±1 (truncation turns any last-bit
//! difference at a level boundary into one level).

use crate::common::assert_rel;
use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard, OnceLock};
use vidm::model::config::ModelKind;
use vidm::model::weights::{SafetensorsFile, TensorSource};
use vidm::model::ModelConfig;
use vidm::pipeline::preprocess::{load_frame, load_mask, prepare_still, PreparedFrame};
use vidm::pipeline::{Engine, EngineError, EngineOptions, InpaintRequest, Noise};
use vidm::sampler::NoiseInput;

/// The images: (name, height, width).
const IMAGES: [(&str, usize, usize); 2] = [("img_a", 64, 64), ("img_b", 64, 96)];
const STEPS: usize = 10;

fn fixture(name: &str) -> PathBuf {
    crate::common::ldm_fixture(name)
}

fn reference() -> &'static SafetensorsFile {
    static R: OnceLock<SafetensorsFile> = OnceLock::new();
    R.get_or_init(|| SafetensorsFile::open(&fixture("reference.safetensors")).unwrap())
}

fn r(name: &str) -> Vec<f32> {
    reference().read_f32(name).unwrap_or_else(|e| panic!("{e}"))
}

fn engine() -> MutexGuard<'static, Engine> {
    static E: OnceLock<Mutex<Engine>> = OnceLock::new();
    E.get_or_init(|| {
        let cfg = ModelConfig::from_file(&fixture("config.yaml")).unwrap();
        Mutex::new(Engine::from_file(&fixture("model.safetensors"), Some(cfg), &EngineOptions::default()).unwrap_or_else(|e| panic!("{e}")))
    })
    .lock()
    .unwrap_or_else(|p| p.into_inner())
}

fn still(name: &str) -> PreparedFrame {
    let file = format!("{name}.png");
    let rgb = load_frame(fixture("inputs/images").join(&file)).unwrap();
    let mask = load_mask(fixture("inputs/masks").join(&file)).unwrap();
    prepare_still(&rgb, &mask)
}

#[test]
fn the_config_and_weights_are_the_ldm_models() {
    let e = engine();
    assert_eq!((e.cfg.kind, e.cfg.unet.dims, e.cfg.unet.frames), (ModelKind::Ldm, 2, 1));
    assert!(e.uses_ema(), "the script samples with the EMA copy");
}

#[test]
fn first_eps_of_each_image() {
    let mut e = engine();
    for (name, h, w) in IMAGES {
        e.record_for(h, w).unwrap();
        let schedule = e.schedule(STEPS, 0.0).unwrap();
        let first = schedule.step(0);
        assert_eq!(first.t, 901.0);
        let gpu = e.gpu.clone();
        let sampler = e.sampler(1, STEPS).unwrap();
        let x_t = r(&format!("{name}.x_T"));
        sampler.prepare(&r(&format!("{name}.c")), NoiseInput::Given { noise: vec![0.0; STEPS * x_t.len()], x_t }).unwrap();
        sampler.step(&first);
        let eps = sampler.tap("out.2").expect("the 2-D head's last conv").read_f32(&gpu).unwrap();
        assert_rel(&eps, &r(&format!("{name}.eps0")), 1e-5, &format!("{name} eps0"));
    }
}

fn pixels_within_one(got: &[u8], want: &[u8], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: sizes");
    let off = got.iter().zip(want).filter(|(a, b)| a != b).count();
    let worst = got.iter().zip(want).map(|(&a, &b)| (a as i32 - b as i32).abs()).max().unwrap_or(0);
    println!("{what}: {off} of {} pixel values differ, by at most {worst}", got.len());
    assert!(worst <= 1, "{what}: a pixel differs by {worst}");
}

/// The whole script on each image with the recorded noise: cond, the 10-step latent, codes,
/// decoded image, final pixels.
#[test]
fn ten_steps_decode_and_composite() {
    let mut e = engine();
    for (name, h, w) in IMAGES {
        let frames = [still(name)];
        assert_eq!((frames[0].rgb.height, frames[0].rgb.width), (h, w));
        let noise = Noise::Given { x_t: r(&format!("{name}.x_T")), noise: r(&format!("{name}.noise")) };
        let request =
            InpaintRequest { steps: STEPS, eta: 0.0, noise, keep_intermediates: true, ..InpaintRequest::new(&frames, vec![vec![0]]) };
        let (rows, _) = e.run(&request, &mut |_, _| {}).unwrap();
        let row = &rows[0];
        let kept = row.kept.as_ref().unwrap();
        assert_rel(&kept.cond, &r(&format!("{name}.c")), 5e-5, &format!("{name} c"));
        assert_rel(&kept.latent, &r(&format!("{name}.samples")), 1e-4, &format!("{name} samples"));
        let want: Vec<u32> = r(&format!("{name}.indices")).iter().map(|&v| v as u32).collect();
        let differing = kept.codes.iter().zip(&want).filter(|(a, b)| a != b).count();
        println!("{name} indices: {differing} of {} differ", want.len());
        assert_eq!(kept.codes, want, "{name}: VQ codes");
        assert_rel(&kept.decoded, &r(&format!("{name}.x_samples")), 1e-4, &format!("{name} x_samples"));
        let inpainted = reference().read_f32(&format!("{name}.inpainted")).unwrap();
        let inpainted: Vec<u8> = inpainted.iter().map(|&v| v as u8).collect();
        pixels_within_one(&row.result.data, &inpainted, &format!("{name} inpainted"));
        // Outside the mask the script's float32 round trip of the image decides the pixels alone.
        let mask = &frames[0].mask.data;
        let kept_px: Vec<(u8, u8)> =
            row.result.data.iter().zip(&inpainted).zip(mask).filter(|(_, &m)| m == 0).map(|(p, _)| (*p.0, *p.1)).collect();
        assert!(kept_px.iter().all(|(a, b)| a == b), "{name}: pixels outside the mask are the script's exactly");
    }
}

#[test]
fn bad_sizes_are_named_errors() {
    let mut e = engine();
    let mut frame = still("img_a");
    // 64 x 40: 40 is not a multiple of the tiny config's 16 (4 for VQ-f4 times 4 for the U-Net's two downsamplings).
    let crop = |img: &vidm::pipeline::image::Rgb8| vidm::pipeline::image::Rgb8 {
        width: 40,
        height: 64,
        data: img.data.chunks_exact(64 * 3).flat_map(|row| row[..40 * 3].to_vec()).collect(),
    };
    frame = PreparedFrame { rgb: crop(&frame.rgb), mask: crop(&frame.mask) };
    let frames = [frame.clone()];
    let request = InpaintRequest { steps: STEPS, eta: 0.0, ..InpaintRequest::new(&frames, vec![vec![0]]) };
    let Err(err) = e.run(&request, &mut |_, _| {}) else { panic!("64x40 must fail") };
    assert!(matches!(err, EngineError::SideMultiple { width: 40, height: 64, multiple: 16, .. }), "{err}");
    assert!(err.to_string().contains("multiples of 16"), "{err}");
    let frames = [still("img_a"), still("img_b")];
    let request = InpaintRequest { steps: STEPS, eta: 0.0, ..InpaintRequest::new(&frames, vec![vec![0], vec![1]]) };
    let Err(err) = e.run(&request, &mut |_, _| {}) else { panic!("two sizes must fail") };
    assert!(matches!(err, EngineError::MixedSizes { frame: 1, .. }), "{err}");
    let frames = [PreparedFrame { rgb: still("img_a").rgb, mask: frame.mask }];
    let request = InpaintRequest { steps: STEPS, eta: 0.0, ..InpaintRequest::new(&frames, vec![vec![0]]) };
    let Err(err) = e.run(&request, &mut |_, _| {}) else { panic!("a mask of another size must fail") };
    assert!(matches!(err, EngineError::MaskSize { frame: 0, width: 64, mask_width: 40, .. }), "{err}");
}

#[test]
fn vidm_config_with_ldm_weights_is_a_named_error() {
    let cfg = ModelConfig::preset("tiny").unwrap();
    let err = Engine::from_file(&fixture("model.safetensors"), Some(cfg), &EngineOptions::default()).err().expect("must fail");
    let text = err.to_string();
    assert!(text.contains("model.safetensors: does not fit the model config"), "{text}");
    assert!(text.contains("mis-shaped") || text.contains("missing"), "{text}");
}
