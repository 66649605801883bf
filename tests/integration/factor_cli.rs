//! `vidm factor`, `batch`, `eval` and `demo` end to end, on synthetic clips written as users have
//! them (VIDM with the tiny random-weight model and 2 DDIM steps; the temporal baseline).

use crate::common::*;
use std::path::{Path, PathBuf};
use vidm::pipeline::demo::synth::{SynthClip, SynthOptions};
use vidm::pipeline::image::Rgb8;
use vidm::pipeline::output::save_png;

/// The tiny fixture model (build.rs unpacks it) with 2 DDIM steps.
fn tiny() -> [&'static str; 6] {
    ["--weights", fixture_arg("model.safetensors"), "--config", "tests/fixtures/vidm-tiny/config.yaml", "--steps", "2"]
}

/// A synthetic clip as files: `dir/raw/*.png` (80x64, so it is cropped) and `dir/masks/*.png`.
fn write_clip(dir: &Path, frames: usize, seed: u64) -> (PathBuf, PathBuf) {
    let synth = SynthClip::generate(&SynthOptions { size: 80, frames, seed });
    let crop = |img: &Rgb8| Rgb8 { width: 80, height: 64, data: img.data[8 * 80 * 3..72 * 80 * 3].to_vec() };
    for (i, name) in synth.names.iter().enumerate() {
        save_png(&dir.join("raw").join(format!("{name}.png")), &crop(&synth.raw[i])).unwrap();
        save_png(&dir.join("masks").join(format!("{name}.png")), &crop(&synth.masks[i])).unwrap();
    }
    (dir.join("raw"), dir.join("masks"))
}

fn files(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    names
}

fn png_text(path: &Path, key: &str) -> String {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let reader = decoder.read_info().unwrap();
    reader.info().uncompressed_latin1_text.iter().find(|t| t.keyword == key).map(|t| t.text.clone()).unwrap_or_default()
}

#[test]
fn factor_with_vidm_writes_every_output() {
    let dir = temp_dir("vidm");
    let (frames, masks) = write_clip(&dir, 4, 1);
    let out = dir.join("out");
    let mut args = vec!["factor", "--frames", s(&frames), "--masks", s(&masks), "--out", s(&out)];
    args.extend(tiny());
    let (ok, log) = vidm(&args);
    assert!(ok, "{log}");
    assert!(log.contains("one sample") && log.contains("VIDM, 2 DDIM steps"), "{log}");
    let names: Vec<String> = (0..4).map(|i| format!("frame_{i:04}.png")).collect();
    for sub in ["env", "agent", "mask", "grid"] {
        assert_eq!(files(&out.join(sub)), names, "{sub}/");
    }
    let agent = image::open(out.join("agent/frame_0002.png")).unwrap();
    assert_eq!((agent.color(), agent.width()), (image::ColorType::Rgba8, 64));
    assert_eq!(image::open(out.join("mask/frame_0002.png")).unwrap().color(), image::ColorType::L8);
    let grid = image::open(out.join("grid/frame_0002.png")).unwrap();
    assert_eq!(grid.width(), 4 * 64);
    assert!(png_text(&out.join("env/frame_0002.png"), "Description").starts_with("VIDM"));
    let csv = std::fs::read_to_string(out.join("points.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "frame,x,y,inpainter,context");
    assert_eq!(lines.len(), 5);
    assert!(lines[1].starts_with("frame_0000,") && lines[1].ends_with(",vidm,frame_0001 frame_0002 frame_0003"), "{}", lines[1]);
    no_partial_files(&out);
}

#[test]
fn factor_with_the_baseline_labels_it_and_samples_a_video() {
    let dir = temp_dir("temporal");
    let (frames, masks) = write_clip(&dir, 9, 2);
    // As users have them: a JPEG frame, a grey mask, an RGBA mask.
    image::open(frames.join("frame_0003.png")).unwrap().save(frames.join("frame_0003.jpg")).unwrap();
    std::fs::remove_file(frames.join("frame_0003.png")).unwrap();
    image::open(masks.join("frame_0003.png")).unwrap().to_luma8().save(masks.join("frame_0003.png")).unwrap();
    image::open(masks.join("frame_0005.png")).unwrap().to_rgba8().save(masks.join("frame_0005.png")).unwrap();
    let out = dir.join("out");
    let (ok, log) = vidm(&[
        "factor",
        "--frames",
        s(&frames),
        "--masks",
        s(&masks),
        "--out",
        s(&out),
        "--inpainter",
        "temporal",
        "--size",
        "64",
        "--fps",
        "4",
        "--dot-radius",
        "2",
        "--dot-colour",
        "255,0,0",
    ]);
    assert!(ok, "{log}");
    assert!(log.contains("9 frames at 4 fps: context frames 3 apart") && log.contains("temporal baseline (not VIDM)"), "{log}");
    let csv = std::fs::read_to_string(out.join("points.csv")).unwrap();
    assert!(csv.lines().skip(1).all(|l| l.contains(",temporal,")), "{csv}");
    let frame_8 = csv.lines().find(|l| l.starts_with("frame_0008,")).unwrap();
    assert!(frame_8.ends_with(",frame_0000 frame_0002 frame_0005"), "frame 8's context: 0 (standing in for 8 - 9), 2, 5: {frame_8}");
    assert!(png_text(&out.join("grid/frame_0004.png"), "Description").contains("temporal baseline (not VIDM)"));
    let row: Vec<&str> = csv.lines().nth(5).unwrap().split(',').collect();
    let (x, y): (u32, u32) = (row[1].parse().unwrap(), row[2].parse().unwrap());
    let dot = image::open(out.join("grid/frame_0004.png")).unwrap().to_rgb8();
    let banner = dot.height() - 64;
    assert_eq!(dot.get_pixel(3 * 64 + x, banner + y).0, [255, 0, 0], "the dot in the last column");
}

#[test]
fn factor_errors_name_the_problem() {
    let dir = temp_dir("errors");
    let (frames, masks) = write_clip(&dir, 4, 3);
    let out = dir.join("out");
    let (ok, log) = vidm(&["factor", "--frames", s(&frames), "--masks", s(&masks), "--out", s(&out)]);
    assert!(!ok && log.contains("--inpainter temporal"), "no weights and no --inpainter: {log}");
    let base = |f: &Path, m: &Path| {
        vec![
            "factor".to_string(),
            "--frames".into(),
            s(f).into(),
            "--masks".into(),
            s(m).into(),
            "--out".into(),
            s(&out).into(),
            "--inpainter".into(),
            "temporal".into(),
            "--size".into(),
            "32".into(),
        ]
    };
    let run = |args: Vec<String>| vidm(&args.iter().map(String::as_str).collect::<Vec<_>>());
    std::fs::remove_file(frames.join("frame_0000.png")).unwrap();
    std::fs::remove_file(masks.join("frame_0000.png")).unwrap();
    let (ok, log) = run(base(&frames, &masks));
    assert!(!ok && log.contains("at least 4") && log.contains("frame_0003.png"), "{log}");
    std::fs::copy(frames.join("frame_0001.png"), frames.join("frame_0000.png")).unwrap();
    std::fs::copy(masks.join("frame_0001.png"), masks.join("frame_0000.png")).unwrap();
    std::fs::rename(masks.join("frame_0003.png"), masks.join("other.png")).unwrap();
    let (ok, log) = run(base(&frames, &masks));
    assert!(!ok && log.contains("other.png") && log.contains("does not pair"), "{log}");
    std::fs::rename(masks.join("other.png"), masks.join("frame_0003.png")).unwrap();
    std::fs::write(frames.join("frame_0002.png"), b"not a png").unwrap();
    let (ok, log) = run(base(&frames, &masks));
    assert!(!ok && log.contains("frame_0002.png"), "{log}");
    let mut bad_colour = base(&frames, &masks);
    bad_colour.extend(["--dot-colour".into(), "0,300,0".into()]);
    let (ok, log) = run(bad_colour);
    assert!(!ok && log.contains("R,G,B"), "{log}");
    assert!(!out.exists(), "nothing written on failure");
}

#[test]
fn batch_shards_resume_and_report_bad_clips() {
    let dir = temp_dir("batch");
    for (i, name) in ["a", "b", "c", "d"].iter().enumerate() {
        write_clip(&dir.join(name), 5, 10 + i as u64);
    }
    std::fs::remove_dir_all(dir.join("c/masks")).unwrap();
    let manifest = dir.join("clips.txt");
    std::fs::write(&manifest, "# four clips, c has no masks\na/raw a/masks\nb/raw b/masks clip_b\n\nc/raw c/masks\nd/raw d/masks\n")
        .unwrap();
    let out = dir.join("out");
    let args = |shard: &'static str| -> Vec<String> {
        ["batch", "--manifest", s(&manifest), "--shard", shard, "--out", s(&out), "--inpainter", "temporal", "--size", "32", "--fps", "4"]
            .map(String::from)
            .to_vec()
    };
    let run = |shard| vidm(&args(shard).iter().map(String::as_str).collect::<Vec<_>>());
    // Shard 0/2 is clips 0 and 2 (a, c): a is done, c fails and the run says so.
    let (ok, log) = run("0/2");
    assert!(
        !ok && log.contains("1 done, 0 skipped (already finished), 1 failed") && log.contains("c_raw") && log.contains("clips.txt:5"),
        "{log}"
    );
    assert!(out.join("a_raw/points.csv").is_file() && !out.join("clip_b").exists() && !out.join("c_raw").exists());
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("batch-shard-0-of-2.json")).unwrap()).unwrap();
    assert_eq!(summary["failed"][0]["clip"], "c_raw");
    assert!(summary["failed"][0]["error"].as_str().unwrap().contains("masks"));
    // Run again: a is skipped.
    let before = std::fs::metadata(out.join("a_raw/env/frame_0000.png")).unwrap().modified().unwrap();
    let (ok, log) = run("0/2");
    assert!(!ok && log.contains("0 done, 1 skipped"), "{log}");
    assert_eq!(
        std::fs::metadata(out.join("a_raw/env/frame_0000.png")).unwrap().modified().unwrap(),
        before,
        "a finished clip is not redone"
    );
    // Shard 1/2 is b and d.
    let (ok, log) = run("1/2");
    assert!(ok && log.contains("2 done, 0 skipped"), "{log}");
    assert_eq!(files(&out.join("clip_b/env")).len(), 5);
    assert!(out.join("d_raw/points.csv").is_file());
    no_partial_files(&out);
    let (ok, log) = run("2/2");
    assert!(!ok && log.contains("0 <= I < N"), "{log}");
}

#[test]
fn eval_matches_hand_computed_values() {
    let dir = temp_dir("eval");
    let img = |v: &[u8]| Rgb8 { width: 2, height: 2, data: v.iter().flat_map(|&x| [x; 3]).collect() };
    save_png(&dir.join("pred/f0.png"), &img(&[50, 60, 70, 80])).unwrap();
    save_png(&dir.join("gt/f0.png"), &img(&[50, 60, 80, 80])).unwrap();
    save_png(&dir.join("masks/f0.png"), &img(&[0, 0, 255, 0])).unwrap();
    let json = dir.join("metrics.json");
    let (ok, log) =
        vidm(&["eval", "--pred", s(&dir.join("pred")), "--gt", s(&dir.join("gt")), "--masks", s(&dir.join("masks")), "--json", s(&json)]);
    assert!(ok, "{log}");
    assert!(log.contains("PSNR mask") && log.contains("28.13") && log.contains("34.15"), "{log}");
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!((m["frames"][0]["psnr_masked"].as_f64().unwrap() - 28.130803608679106).abs() < 1e-9);
    assert!((m["mean"]["psnr"].as_f64().unwrap() - 34.15140352195873).abs() < 1e-9);
    assert_eq!(m["frames"][0]["masked_pixels"], 1);
    save_png(&dir.join("gt/f0.png"), &Rgb8 { width: 3, height: 2, data: vec![0; 18] }).unwrap();
    let (ok, log) = vidm(&["eval", "--pred", s(&dir.join("pred")), "--gt", s(&dir.join("gt")), "--masks", s(&dir.join("masks"))]);
    assert!(!ok && log.contains("differ in size") && log.contains("gt/f0.png"), "{log}");
}

#[test]
fn demo_prints_metrics_that_eval_reproduces() {
    let out = temp_dir("demo");
    let (ok, log) = vidm(&["demo", "--out", s(&out), "--frames", "6", "--size", "64"]);
    assert!(ok, "{log}");
    assert!(log.contains("temporal baseline (not VIDM): inside the masks PSNR"), "{log}");
    let grid = image::open(out.join("grid.png")).unwrap();
    assert_eq!(grid.width(), 4 * 64);
    assert_eq!(files(&out.join("grid")).len(), 6);
    let metrics: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics["inpainter"], "temporal baseline (not VIDM)");
    let json = out.join("again.json");
    let (ok, log) =
        vidm(&["eval", "--pred", s(&out.join("env")), "--gt", s(&out.join("gt")), "--masks", s(&out.join("mask")), "--json", s(&json)]);
    assert!(ok, "{log}");
    let again: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in ["psnr_masked", "ssim_masked", "psnr", "ssim"] {
        assert!((again["mean"][key].as_f64().unwrap() - metrics["mean"][key].as_f64().unwrap()).abs() < 1e-9, "{key}");
    }
    no_partial_files(&out);
}

#[test]
fn demo_runs_vidm_with_weights() {
    let out = temp_dir("demo-vidm");
    let mut args = vec!["demo", "--out", s(&out), "--frames", "4"];
    args.extend(tiny());
    let (ok, log) = vidm(&args);
    assert!(ok, "{log}");
    assert!(log.contains("VIDM, 2 DDIM steps, eta 1, seed 0: inside the masks PSNR"), "{log}");
    assert_eq!(image::open(out.join("grid.png")).unwrap().width(), 4 * 64);
}
