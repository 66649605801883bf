//! `vidm inpaint` and `vidm factor --inpainter ldm` with the single-frame LDM model of the
//! ldm-tiny fixture (tests/fixtures/ldm-tiny/README.md), and their named errors.

use crate::common::*;
use std::path::{Path, PathBuf};
use vidm::model::weights::{SafetensorsFile, TensorSource};
use vidm::pipeline::image::Rgb8;
use vidm::pipeline::output::save_png;

fn arg(p: PathBuf) -> &'static str {
    Box::leak(p.to_str().expect("a UTF-8 path").to_owned().into_boxed_str())
}

fn model() -> [&'static str; 4] {
    ["--config", arg(ldm_fixture("config.yaml")), "--weights", arg(ldm_fixture("model.safetensors"))]
}

fn rgb(path: &Path) -> Vec<u8> {
    image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).into_rgb8().into_raw()
}

#[test]
fn inpaint_with_the_recorded_noise_writes_the_scripts_images() {
    let out = temp_dir("ldm-inpaint");
    let dump = out.join("dump.safetensors");
    let mut args = vec!["inpaint", "--frames", arg(ldm_fixture("inputs/images")), "--masks", arg(ldm_fixture("inputs/masks"))];
    args.extend(model());
    args.extend(["--out", s(&out), "--steps", "10", "--noise", arg(ldm_fixture("reference.safetensors")), "--dump", s(&dump)]);
    let (ok, log) = vidm(&args);
    assert!(ok, "{log}");
    assert!(log.contains("LDM single-frame") && log.contains("EMA U-Net"), "{log}");
    let reference = SafetensorsFile::open(&ldm_fixture("reference.safetensors")).unwrap();
    for name in ["img_a", "img_b"] {
        let got = rgb(&out.join(format!("{name}.png")));
        let want: Vec<u8> = reference.read_f32(&format!("{name}.inpainted")).unwrap().iter().map(|&v| v as u8).collect();
        let worst = got.iter().zip(&want).map(|(&a, &b)| (a as i32 - b as i32).abs()).max().unwrap();
        assert_eq!(got.len(), want.len(), "{name}");
        assert!(worst <= 1, "{name}: a pixel differs by {worst}");
    }
    // One grid per image size; the dump names each image's stages as the fixture does.
    assert!(out.join("grid-64x64.png").is_file() && out.join("grid-96x64.png").is_file());
    let dumped = SafetensorsFile::open(&dump).unwrap();
    assert_eq!(dumped.shape("img_b.samples"), Some(vec![1, 3, 16, 24]));
    assert_eq!(dumped.shape("img_b.c"), Some(vec![1, 4, 16, 24]));
}

#[test]
fn factor_with_ldm_writes_every_output() {
    let out = temp_dir("ldm-factor");
    let mut args = vec!["factor", "--inpainter", "ldm", "--frames", arg(ldm_fixture("inputs/images"))];
    args.extend(["--masks", arg(ldm_fixture("inputs/masks")), "--out", s(&out), "--size", "64", "--steps", "2"]);
    args.extend(model());
    let (ok, log) = vidm(&args);
    assert!(ok, "{log}");
    assert!(
        log.contains("each inpainted on its own") && log.contains("LDM single-frame baseline (no context), 2 DDIM steps, eta 0"),
        "{log}"
    );
    for sub in ["env", "agent", "mask", "grid"] {
        for name in ["img_a.png", "img_b.png"] {
            assert!(out.join(sub).join(name).is_file(), "{sub}/{name}");
        }
    }
    let csv = std::fs::read_to_string(out.join("points.csv")).unwrap();
    assert!(csv.lines().nth(1).unwrap().starts_with("img_a,") && csv.contains(",ldm,"), "{csv}");
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(out.join("env/img_b.png")).unwrap()));
    let info = decoder.read_info().unwrap();
    let text = info.info().uncompressed_latin1_text.iter().find(|t| t.keyword == "Description").map(|t| t.text.clone());
    assert!(text.unwrap_or_default().starts_with("LDM single-frame baseline"));
}

/// A folder pair with one `width` x `height` image and a mask of `mask_width` x `height`.
fn one_image(dir: &Path, width: usize, height: usize, mask_width: usize) -> (PathBuf, PathBuf) {
    let image = Rgb8 { width, height, data: (0..width * height * 3).map(|i| (i % 251) as u8).collect() };
    let mask = Rgb8 { width: mask_width, height, data: (0..mask_width * height * 3).map(|i| if i % 7 == 0 { 255 } else { 0 }).collect() };
    save_png(&dir.join("images/x.png"), &image).unwrap();
    save_png(&dir.join("masks/x.png"), &mask).unwrap();
    (dir.join("images"), dir.join("masks"))
}

#[test]
fn bad_inputs_are_named_errors() {
    let run = |dir: &Path, frames: &Path, masks: &Path, model: [&str; 4]| {
        let out = dir.join("out");
        let mut args = vec!["inpaint", "--frames", s(frames), "--masks", s(masks), "--out", s(&out), "--steps", "2"];
        args.extend(model);
        let (ok, log) = vidm(&args);
        assert!(!ok, "{log}");
        assert!(!log.contains("panicked"), "{log}");
        assert!(!dir.join("out/x.png").exists(), "nothing written on failure");
        log
    };
    let dir = temp_dir("ldm-odd-size");
    let (frames, masks) = one_image(&dir, 40, 64, 40);
    let log = run(&dir, &frames, &masks, model());
    assert!(log.contains("40x64") && log.contains("multiples of 16"), "{log}");

    let dir = temp_dir("ldm-mask-size");
    let (frames, masks) = one_image(&dir, 64, 64, 48);
    let log = run(&dir, &frames, &masks, model());
    assert!(log.contains("differ in size") && log.contains("x.png"), "{log}");

    let dir = temp_dir("ldm-vidm-config");
    let (frames, masks) = one_image(&dir, 64, 64, 64);
    let vidm_config = ["--config", "tests/fixtures/vidm-tiny/config.yaml", "--weights", arg(ldm_fixture("model.safetensors"))];
    let log = run(&dir, &frames, &masks, vidm_config);
    assert!(log.contains("model.safetensors: does not fit the model config"), "{log}");

    let ldm_config_vidm_weights = ["--config", arg(ldm_fixture("config.yaml")), "--weights", fixture_arg("model.safetensors")];
    let log = run(&dir, &frames, &masks, ldm_config_vidm_weights);
    assert!(log.contains("does not fit the model config"), "{log}");

    let factor_out = dir.join("f");
    let mut args = vec!["factor", "--inpainter", "ldm", "--frames", s(&frames), "--masks", s(&masks), "--out", s(&factor_out)];
    args.extend(["--config", "tests/fixtures/vidm-tiny/config.yaml", "--weights", fixture_arg("model.safetensors")]);
    let (ok, log) = vidm(&args);
    assert!(!ok && log.contains("needs an LDM config"), "{log}");
    let mut args = vec!["factor", "--inpainter", "ldm", "--frames", s(&frames), "--masks", s(&masks), "--out", s(&factor_out)];
    args.extend(model());
    args.extend(["--size", "72"]);
    let (ok, log) = vidm(&args);
    assert!(!ok && log.contains("multiples of 16"), "{log}");
    let mut args = vec!["factor", "--inpainter", "vidm", "--frames", s(&frames), "--masks", s(&masks), "--out", s(&factor_out)];
    args.extend(model());
    let (ok, log) = vidm(&args);
    assert!(!ok && log.contains("use --inpainter ldm"), "{log}");
}

/// Issue 21: the library's one builder refuses LDM weights (alone, or with their config) under the
/// VIDM inpainter before loading them, so no front end can run the LDM model and label it VIDM; and
/// it resolves the LDM's own sampling (50 steps, eta 0) when none is given.
#[test]
fn the_settings_check_the_model_against_the_inpainter() {
    use vidm::model::config::ModelKind;
    use vidm::pipeline::factor::settings::{FactorizerSettings, InpainterKind, ModelWeights, SettingsError};
    let weights = ModelWeights::File(ldm_fixture("model.safetensors"));
    let alone = FactorizerSettings { weights: weights.clone(), ..FactorizerSettings::default() };
    let with_config = FactorizerSettings { config: Some(ldm_fixture("config.yaml")), ..alone.clone() };
    for settings in [alone, with_config.clone()] {
        let err = settings.build().err().expect("LDM weights under the VIDM inpainter");
        assert!(matches!(err, SettingsError::WrongModel { found: ModelKind::Ldm, wanted: ModelKind::Vidm, .. }), "{err}");
        assert!(
            err.kind() == vidm::pipeline::factor::ErrorKind::Argument
                && err.to_string().contains("use FactorizerSettings::inpainter = ldm"),
            "{err}"
        );
    }
    let ldm = FactorizerSettings { inpainter: InpainterKind::Ldm, size: 64, ..with_config };
    let factorizer = ldm.build().unwrap();
    assert!(factorizer.inpainter().describe().contains("50 DDIM steps, eta 0,"), "{}", factorizer.inpainter().describe());
}
