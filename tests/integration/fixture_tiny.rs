//! Stage-by-stage comparison with the authors' code on the tiny fixture (random weights, EMA U-Net).
//!
//! Tolerances (relative to the stage's largest reference magnitude). The fixture README measures
//! re-running the reference itself with another thread count at 2.4e-7 (cond) to 4.1e-7 (samples,
//! relative), and shows a 1e-6 perturbation of x_T growing to 7.6e-7 relative in the final latent.
//! An f32 GPU engine reorders every reduction, so per stage we allow 1e-5 relative for single
//! network evaluations (cond, one U-Net eps, decode) and 1e-4 for the 20-step chain, which amplifies
//! differences by 1/sqrt(a_t) (63x at the first step). Codes must be identical; pixels within ±1
//! (the x128 truncation turns any last-bit difference at a level boundary into one level).
//! The VQ encoder gets 5e-5: there the reference's own f32 rounding dominates (on
//! encoder.down.0.block.0 the engine is within 5e-7 of an f64 CPU evaluation of the block while
//! the reference is 4.6e-6 away from it), and it compounds over the encoder's 11 blocks.

use crate::common::*;
use vidm::pipeline::frame_order;
use vidm::pipeline::{EngineError, InpaintRequest, Noise};
use vidm::sampler::{NoiseInput, StepScalars};

const S: usize = 64;

#[test]
fn vq_encoder_and_conditioning() {
    let e = engine();
    let frames = frames(S);
    let encoded: Vec<Vec<f32>> = frames.iter().map(|f| e.encode(&f.hand_image()).unwrap()).collect();
    // Module outputs for the last encoded frame (frame 3): the encode above left them in the taps.
    for name in ["encoder.conv_in", "encoder.down.0.block.1", "encoder.down.1.downsample", "encoder.mid.block_2", "encoder", "quant_conv"] {
        let got = e.encoder().tap(name).unwrap().read_f32(&e.gpu).unwrap();
        assert_rel(&got, &r(&format!("cond.vq.{name}")), 5e-5, name);
    }
    assert_rel(&encoded.concat(), &r("cond.encoded"), 5e-5, "cond.encoded");
    let cond = e.conditioning(&encoded, &frames, &frame_order(4, 3));
    assert_rel(&cond, &r("cond"), 5e-5, "cond");
}

#[test]
fn one_unet_evaluation() {
    let mut e = engine();
    let t = r("unet1.t")[0];
    let temb_dim = e.cfg.unet.model_channels;
    let gpu = e.gpu.clone();
    let sampler = e.sampler(1, 1).unwrap();
    let x = r("unet1.x_noisy");
    let noise = vec![0.0; x.len()];
    sampler.prepare(&r("unet1.cond"), NoiseInput::Given { x_t: x, noise }).unwrap();
    let scalars = StepScalars { t, sqrt_one_minus_a: 0.0, sqrt_a: 1.0, sqrt_a_prev: 1.0, dir: 0.0, sigma: 0.0, index: 0 };
    sampler.step(&scalars);
    let tap = |name: &str| sampler.tap(name).unwrap_or_else(|| panic!("no tap {name}")).read_f32(&gpu).unwrap();
    let temb = vidm::model::unet::timestep_embedding(t, temb_dim);
    assert_rel(&temb, &r("unet1.t_emb"), 1e-6, "t_emb");
    assert_rel(&tap("time_embed"), &r("unet1.time_embed"), 1e-5, "time_embed");
    for k in 0..12 {
        let name = format!("input_blocks.{k}");
        assert_rel(&tap(&name), &r(&format!("unet1.{name}")), 1e-5, &name);
    }
    assert_rel(&tap("middle_block"), &r("unet1.middle_block"), 1e-5, "middle_block");
    for k in 0..12 {
        let name = format!("output_blocks.{k}");
        assert_rel(&tap(&name), &r(&format!("unet1.{name}")), 1e-5, &name);
    }
    assert_rel(&tap("out.1"), &r("unet1.out.1"), 1e-5, "out.1");
    assert_rel(&tap("out.2"), &r("unet1.out.2"), 1e-5, "out.2");
    assert_rel(&tap("out.4"), &r("unet1.eps"), 1e-5, "eps");
}

#[test]
fn decode_quantizes_and_reconstructs() {
    let e = engine();
    let (codes, image) = e.decode(&r("decode.quantize_in")).unwrap();
    let want: Vec<u32> = r("decode.indices").iter().map(|&v| v as u32).collect();
    assert_eq!(codes, want, "VQ codes");
    for name in ["z_q", "post_quant_conv", "decoder.conv_in", "decoder.up.2.block.2", "decoder.up.1.upsample", "decoder.up.0.block.2"] {
        let got = e.decoder().tap(name).unwrap().read_f32(&e.gpu).unwrap();
        let key = if name == "z_q" { "decode.z_q".to_string() } else { format!("decode.vq.{name}") };
        assert_rel(&got, &r(&key), 1e-5, name);
    }
    assert_rel(&image, &r("decode.image"), 1e-5, "decode.image");
}

fn pixels(name: &str) -> Vec<u8> {
    r(name).iter().map(|&v| v as u8).collect()
}

fn assert_pixels(got: &[u8], want: &[u8], what: &str) {
    let off = got.iter().zip(want).filter(|(a, b)| a != b).count();
    let worst = got.iter().zip(want).map(|(&a, &b)| (a as i32 - b as i32).abs()).max().unwrap_or(0);
    println!("{what}: {off} of {} pixel values differ, by at most {worst}", got.len());
    assert!(worst <= 1, "{what}: a pixel differs by {worst}");
}

/// The 20-step DDIM chain with the reference's recorded noise, then decode and paste-back.
fn replay(prefix: &str, targets: &[usize]) {
    let mut e = engine();
    let frames = frames(S);
    let noise = Noise::Given { x_t: r(&format!("{prefix}.x_T")), noise: r(&format!("{prefix}.noise")) };
    let out = inpaint(&mut e, &frames, targets, 20, noise).unwrap();
    let rows = |key: &str| -> Vec<f32> {
        out.iter()
            .flat_map(|o| match key {
                "cond" => o.cond.clone(),
                "latent" => o.latent.clone(),
                _ => o.decoded.clone(),
            })
            .collect()
    };
    let cond_key = if prefix == "ddim" { "cond".to_string() } else { format!("{prefix}.cond") };
    assert_rel(&rows("cond"), &r(&cond_key), 5e-5, &format!("{prefix} cond"));
    assert_rel(&rows("latent"), &r(&format!("{prefix}.samples")), 1e-4, &format!("{prefix} samples"));
    let decode_prefix = if prefix == "ddim" { "decode".to_string() } else { format!("{prefix}.decode") };
    let codes: Vec<u32> = out.iter().flat_map(|o| o.codes.clone()).collect();
    let want: Vec<u32> = r(&format!("{decode_prefix}.indices")).iter().map(|&v| v as u32).collect();
    assert_eq!(codes, want, "{prefix}: VQ codes");
    assert_rel(&rows("image"), &r(&format!("{decode_prefix}.image")), 1e-4, &format!("{prefix} decode.image"));
    let out_prefix = if prefix == "ddim" { "out".to_string() } else { format!("{prefix}.out") };
    let generated: Vec<u8> = out.iter().flat_map(|o| o.generated.data.clone()).collect();
    assert_pixels(&generated, &pixels(&format!("{out_prefix}.rgb_u8")), &format!("{prefix} rgb_u8"));
    let pasted: Vec<u8> = out.iter().flat_map(|o| o.result.data.clone()).collect();
    assert_pixels(&pasted, &pixels(&format!("{out_prefix}.rgb_paste")), &format!("{prefix} rgb_paste"));
}

#[test]
fn ddim_20_steps_single_target() {
    replay("ddim", &[3]);
}

#[test]
fn ddim_20_steps_all_four_rotations() {
    replay("rot4", &[0, 1, 2, 3]);
}

#[test]
fn schedule_scalars_match_the_reference() {
    let e = engine();
    let s = e.schedule(20, 1.0).unwrap();
    for i in 0..20 {
        let st = s.step(i);
        assert_eq!(st.t, r("ddim.step_t")[i], "t at {i}");
        assert_eq!(st.sigma, r("ddim.step_sigma_t")[i], "sigma at {i}");
        assert_eq!(st.sqrt_one_minus_a, r("ddim.step_sqrt_one_minus_at")[i], "sqrt(1-a) at {i}");
        assert_eq!(st.sqrt_a_prev, r("ddim.step_a_prev")[i].sqrt(), "sqrt(a_prev) at {i}");
        assert_eq!(st.sqrt_a, r("ddim.step_a_t")[i].sqrt(), "sqrt(a) at {i}");
    }
}

/// The demo's 200 steps (about a minute on lavapipe, so not in the default suite).
#[test]
#[ignore]
fn ddim_200_steps() {
    let mut e = engine();
    let noise = Noise::Given { x_t: r("ddim200.x_T"), noise: r("ddim200.noise") };
    let out = inpaint(&mut e, &frames(S), &[3], 200, noise).unwrap();
    assert_rel(&out[0].latent, &r("ddim200.samples"), 1e-4, "ddim200 samples");
    assert_pixels(&out[0].result.data, &pixels("ddim200.out.rgb_paste"), "ddim200 rgb_paste");
}

/// The device-side cond assembly (buffer copies from the encoded-frame store) equals the host
/// reference bit for bit, and without intermediates the results are the same while one buffer
/// comes back per batch.
#[test]
fn device_chain_matches_the_host_assembly() {
    let mut e = engine();
    let frames = frames(S);
    let encoded: Vec<Vec<f32>> = frames.iter().map(|f| e.encode(&f.hand_image()).unwrap()).collect();
    let kept = InpaintRequest { steps: 2, keep_intermediates: true, ..InpaintRequest::targets(&frames, &[0, 3]) };
    let (rows, _) = e.run(&kept, &mut |_, _| {}).unwrap();
    for row in &rows {
        assert_eq!(row.kept.as_ref().unwrap().cond, e.conditioning(&encoded, &frames, &row.order), "cond of {:?}", row.order);
    }
    let plain = InpaintRequest { keep_intermediates: false, ..kept.clone() };
    let (plain_rows, report) = e.run(&plain, &mut |_, _| {}).unwrap();
    for (a, b) in rows.iter().zip(&plain_rows) {
        assert!(b.kept.is_none());
        assert_eq!(a.result, b.result, "keeping intermediates does not change the result");
    }
    println!("{report}");
    assert_eq!(report.transfers.readbacks, report.batches.len(), "one readback per batch");
    assert_eq!(report.transfers.uploads, 1 + report.encoded_frames + 2 * report.batches.len(), "masks, frames, x_T + noise per batch");
}

/// Requests that do not fit the model are named errors, not panics.
#[test]
fn misfit_requests_are_named_errors() {
    let mut e = engine();
    let frames = frames(S);
    let small = vidm::pipeline::preprocess::prepare_frame(&frames[0].rgb, &frames[0].mask, 32, 7);
    let mixed = [frames[0].clone(), frames[1].clone(), frames[2].clone(), small];
    let err = e.run(&InpaintRequest::targets(&mixed, &[3]), &mut |_, _| {}).unwrap_err();
    assert!(matches!(err, EngineError::FrameSize { frame: 3, .. }), "{err}");
    let err = e.run(&InpaintRequest::new(&frames, vec![vec![0, 1, 9, 3]]), &mut |_, _| {}).unwrap_err();
    assert!(matches!(err, EngineError::Order { row: 0, .. }), "{err}");
    let short =
        InpaintRequest { steps: 2, noise: Noise::Given { x_t: vec![0.0; 5], noise: vec![] }, ..InpaintRequest::targets(&frames, &[3]) };
    let err = e.run(&short, &mut |_, _| {}).unwrap_err();
    assert!(matches!(err, EngineError::NoiseShape { x_t: 5, .. }), "{err}");
    let zero = InpaintRequest { steps: 2, max_batch: Some(0), ..InpaintRequest::targets(&frames, &[3]) };
    assert!(matches!(e.run(&zero, &mut |_, _| {}).unwrap_err(), EngineError::ZeroBatch));
}
