//! The f16 path (`Precision::F16`: U-Net conv/linear weights and activations in f16, f32
//! accumulation, f32 latent and DDIM update) against the authors' f32 code on the tiny fixture.
//!
//! Stated tolerances (relative to the stage's largest reference magnitude, as in fixture_tiny.rs):
//! one U-Net evaluation 1e-2 (f16 keeps 11 significant bits, 4.9e-4 relative rounding per store,
//! and a value passes through about 70 stores; measured 1.9e-3 on eps); the 20-step latent 5e-3
//! (measured 3.7e-4). VQ codes may flip where two codes are nearly equidistant: at most 2 % of
//! positions (measured 1 of 256). A flipped code repaints its neighbourhood through the decoder, so
//! the generated frame is judged by pixels: at most 8 % of values off by more than one level, none
//! by more than 32 (measured 4.5 % and 16; 16 % differ at all, mostly by one level from the
//! latent's f16 noise). The measured errors are printed.

use crate::common::*;
use std::sync::Arc;
use vidm::model::weights::{SafetensorsFile, TensorSource, WeightsError};
use vidm::pipeline::{Engine, EngineOptions, Noise, Precision};
use vidm::sampler::{NoiseInput, StepScalars};

/// An f16 engine on the fixture, or None (with a note) when the adapter has no SHADER_F16.
fn f16_engine() -> Option<Engine> {
    let opts = EngineOptions { precision: Precision::F16, ..Default::default() };
    match Engine::from_file(&fixture("model.safetensors"), Some(tiny_config()), &opts) {
        Ok(e) => Some(e),
        Err(e) if e.to_string().contains("SHADER_F16") => {
            println!("skipped: {e}");
            None
        }
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn f16_unet_evaluation_within_tolerance() {
    let Some(mut e) = f16_engine() else { return };
    let t = r("unet1.t")[0];
    let gpu = e.gpu.clone();
    let sampler = e.sampler(1, 1).unwrap();
    let x = r("unet1.x_noisy");
    let noise = vec![0.0; x.len()];
    sampler.prepare(&r("unet1.cond"), NoiseInput::Given { x_t: x, noise }).unwrap();
    sampler.step(&StepScalars { t, sqrt_one_minus_a: 0.0, sqrt_a: 1.0, sqrt_a_prev: 1.0, dir: 0.0, sigma: 0.0, index: 0 });
    let tap = |name: &str| sampler.tap(name).unwrap_or_else(|| panic!("no tap {name}")).read_f32(&gpu).unwrap();
    assert_rel(&tap("time_embed"), &r("unet1.time_embed"), 1e-2, "f16 time_embed");
    for name in ["input_blocks.1", "input_blocks.11", "middle_block", "output_blocks.0", "output_blocks.11", "out.2"] {
        assert_rel(&tap(name), &r(&format!("unet1.{name}")), 1e-2, &format!("f16 {name}"));
    }
    assert_rel(&tap("out.4"), &r("unet1.eps"), 1e-2, "f16 eps");
}

fn share_differing(got: &[u32], want: &[u32]) -> f64 {
    assert_eq!(got.len(), want.len());
    got.iter().zip(want).filter(|(a, b)| a != b).count() as f64 / got.len() as f64
}

#[test]
fn f16_ddim_20_steps_within_tolerance() {
    let Some(mut e) = f16_engine() else { return };
    let frames = frames(64);
    let noise = Noise::Given { x_t: r("ddim.x_T"), noise: r("ddim.noise") };
    let out = inpaint(&mut e, &frames, &[3], 20, noise).unwrap().remove(0);
    assert_rel(&out.cond, &r("cond"), 5e-5, "f16 cond (VQ stays f32)");
    assert_rel(&out.latent, &r("ddim.samples"), 5e-3, "f16 samples");
    let want_codes: Vec<u32> = r("decode.indices").iter().map(|&v| v as u32).collect();
    let codes_off = share_differing(&out.codes, &want_codes);
    println!("f16 VQ codes: {:.2} % differ", 100.0 * codes_off);
    assert!(codes_off <= 0.02, "f16: {:.2} % of the VQ codes differ", 100.0 * codes_off);
    // A flipped code changes its 4x4 pixel patch outright, so the decoded image is judged by pixels.
    let (d, m) = max_err(&out.decoded, &r("decode.image"));
    println!("f16 decode.image: max abs err {d:.3e}, max |ref| {m:.3e}");
    let want: Vec<u8> = r("out.rgb_u8").iter().map(|&v| v as u8).collect();
    let diffs: Vec<i32> = out.generated.data.iter().zip(&want).map(|(&a, &b)| (a as i32 - b as i32).abs()).collect();
    let share_over = |level: i32| diffs.iter().filter(|&&d| d > level).count() as f64 / diffs.len() as f64;
    let worst = diffs.iter().copied().max().unwrap_or(0);
    println!(
        "f16 rgb_u8: {:.2} % of pixel values differ, {:.2} % by more than 1, {:.2} % by more than 2, at most {worst}",
        100.0 * share_over(0),
        100.0 * share_over(1),
        100.0 * share_over(2)
    );
    assert!(share_over(1) <= 0.08 && worst <= 32, "f16 rgb_u8: {:.2} % differ by more than 1, by up to {worst}", 100.0 * share_over(1));
}

/// The fixture's weights with the U-Net's input conv scaled by 1e5: its output exceeds f16's range.
struct Overflowing(SafetensorsFile);

const INPUT_CONV: &str = "model_ema.diffusion_modelinput_blocks00weight";

impl TensorSource for Overflowing {
    fn origin(&self) -> String {
        self.0.origin()
    }
    fn names(&self) -> Vec<String> {
        self.0.names()
    }
    fn shape(&self, name: &str) -> Option<Vec<usize>> {
        self.0.shape(name)
    }
    fn read_f32(&self, name: &str) -> Result<Vec<f32>, WeightsError> {
        let v = self.0.read_f32(name)?;
        Ok(if name == INPUT_CONV { v.iter().map(|x| x * 1e5).collect() } else { v })
    }
}

#[test]
fn f16_overflow_is_a_named_error() {
    let run = |precision| {
        let source = Arc::new(Overflowing(SafetensorsFile::open(&fixture("model.safetensors")).unwrap()));
        let opts = EngineOptions { precision, ..Default::default() };
        let mut e = Engine::new(source, tiny_config(), &opts, &mut |_, _| {})?;
        inpaint(&mut e, &frames(64), &[3], 2, Noise::Seed(1)).map(|_| ())
    };
    if let Err(e) = run(Precision::F16) {
        if e.to_string().contains("SHADER_F16") {
            return println!("skipped: {e}");
        }
        assert!(e.to_string().contains("non-finite") && e.to_string().contains("FactorizerSettings::precision = f32"), "{e}");
    } else {
        panic!("an f16 overflow went unnoticed");
    }
    run(Precision::F32).expect("f32 has the range");
}
