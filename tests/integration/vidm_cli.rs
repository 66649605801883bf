//! The `vidm` binary end to end: the fixture run through the CLI, and bad input as users make it.

use crate::common::*;
use std::path::{Path, PathBuf};

/// A copy of the fixture clip that a test may damage.
fn clip_copy(name: &str) -> (PathBuf, PathBuf) {
    let d = temp_dir(name);
    for sub in ["raw", "masks"] {
        std::fs::create_dir_all(d.join(sub)).unwrap();
        for i in 0..4 {
            let f = format!("frame_{i:04}.png");
            std::fs::copy(fixture("inputs").join(sub).join(&f), d.join(sub).join(&f)).unwrap();
        }
    }
    (d.join("raw"), d.join("masks"))
}

fn inpaint_args<'a>(frames: &'a Path, masks: &'a Path, out: &'a Path) -> Vec<&'a str> {
    vec![
        "inpaint",
        "--config",
        "tests/fixtures/vidm-tiny/config.yaml",
        "--weights",
        fixture_arg("model.safetensors"),
        "--frames",
        s(frames),
        "--masks",
        s(masks),
        "--out",
        s(out),
        "--steps",
        "1",
    ]
}

#[test]
fn inpaint_replays_the_reference_run() {
    let out = temp_dir("replay");
    let (ok, log) = vidm(&[
        "inpaint",
        "--steps",
        "20",
        "--noise",
        fixture_arg("reference.safetensors"),
        "--out",
        s(&out),
        "--dump",
        s(&out.join("dump.safetensors")),
    ]);
    assert!(ok, "{log}");
    let got = image::open(out.join("frame_0003.png")).unwrap().to_rgb8().into_raw();
    let want: Vec<u8> = r("out.rgb_paste").iter().map(|&v| v as u8).collect();
    let worst = got.iter().zip(&want).map(|(&a, &b)| (a as i32 - b as i32).abs()).max().unwrap();
    assert!(worst <= 1, "pixel off by {worst}");
    let grid = image::open(out.join("grid.png")).unwrap();
    assert_eq!((grid.width(), grid.height()), (192, 64));
    let dump = vidm::model::weights::SafetensorsFile::open(&out.join("dump.safetensors")).unwrap();
    use vidm::model::weights::TensorSource;
    assert_eq!(dump.shape("samples"), Some(vec![1, 3, 16, 16]));
    assert!(std::fs::read_dir(&out).unwrap().all(|e| !e.unwrap().path().to_string_lossy().ends_with(".partial")));
}

/// `--precision f16` reaches the engine: the replayed latent is within the f16 path's tolerance of
/// the reference (tests/fixture_f16.rs) but not bit-equal to the f32 run's.
#[test]
fn inpaint_in_f16() {
    let out = temp_dir("f16");
    let dump = out.join("dump.safetensors");
    let (ok, log) = vidm(&[
        "inpaint",
        "--steps",
        "20",
        "--precision",
        "f16",
        "--noise",
        fixture_arg("reference.safetensors"),
        "--out",
        s(&out),
        "--dump",
        s(&dump),
    ]);
    if log.contains("SHADER_F16") {
        println!("skipped: {log}");
        return;
    }
    assert!(ok, "{log}");
    use vidm::model::weights::TensorSource;
    let samples = vidm::model::weights::SafetensorsFile::open(&dump).unwrap().read_f32("samples").unwrap();
    let want = r("ddim.samples");
    let (d, m) = max_err(&samples, &want);
    assert!(d > 0.0 && d <= 5e-3 * m, "f16 samples: max abs err {d:e} of {m:e}");
}

#[test]
fn missing_and_mismatched_inputs_are_named() {
    let out = temp_dir("bad-out");
    let (frames, masks) = clip_copy("count");
    std::fs::remove_file(masks.join("frame_0002.png")).unwrap();
    let (ok, log) = vidm(&inpaint_args(&frames, &masks, &out));
    assert!(!ok && log.contains("3 masks for 4 frames"), "{log}");

    let (frames, masks) = clip_copy("names");
    std::fs::rename(masks.join("frame_0002.png"), masks.join("other.png")).unwrap();
    let (ok, log) = vidm(&inpaint_args(&frames, &masks, &out));
    assert!(!ok && log.contains("does not pair with frame"), "{log}");

    let (frames, masks) = clip_copy("size");
    image::RgbImage::new(10, 10).save(masks.join("frame_0001.png")).unwrap();
    let (ok, log) = vidm(&inpaint_args(&frames, &masks, &out));
    assert!(!ok && log.contains("frame_0001.png") && log.contains("differ in size"), "{log}");

    let (frames, masks) = clip_copy("three");
    for d in [&frames, &masks] {
        std::fs::remove_file(d.join("frame_0000.png")).unwrap();
    }
    let (ok, log) = vidm(&inpaint_args(&frames, &masks, &out));
    assert!(!ok && log.contains("takes exactly 4"), "{log}");

    let (frames, masks) = clip_copy("corrupt");
    std::fs::write(frames.join("frame_0001.png"), b"not a png").unwrap();
    let (ok, log) = vidm(&inpaint_args(&frames, &masks, &out));
    assert!(!ok && log.contains("frame_0001.png"), "{log}");

    let (ok, log) = vidm(&inpaint_args(Path::new("/nonexistent/frames"), &masks, &out));
    assert!(!ok && log.contains("/nonexistent/frames"), "{log}");
    assert!(std::fs::read_dir(&out).unwrap().next().is_none(), "nothing written on failure");
}

#[test]
fn a_truncated_jpeg_context_frame_is_an_error_naming_it() {
    let (frames, masks) = clip_copy("jpeg");
    let (png, jpeg) = (frames.join("frame_0001.png"), frames.join("frame_0001.jpg"));
    image::open(&png).unwrap().save(&jpeg).unwrap();
    std::fs::remove_file(&png).unwrap();
    let (ok, log) = vidm(&inpaint_args(&frames, &masks, &temp_dir("jpeg-intact")));
    assert!(ok, "the intact JPEG runs: {log}");

    let bytes = std::fs::read(&jpeg).unwrap();
    std::fs::write(&jpeg, &bytes[..bytes.len() / 2]).unwrap();
    let out = temp_dir("jpeg-cut");
    let (ok, log) = vidm(&inpaint_args(&frames, &masks, &out));
    assert!(!ok && log.contains(s(&jpeg)) && log.contains("truncated or corrupt"), "{log}");
    assert!(std::fs::read_dir(&out).unwrap().next().is_none(), "nothing written on failure");
}

#[test]
fn bad_weights_are_named() {
    let out = temp_dir("weights");
    let (frames, masks) = clip_copy("weights-clip");
    let garbage = out.join("garbage.safetensors");
    std::fs::write(&garbage, vec![7u8; 100]).unwrap();
    let mut args = inpaint_args(&frames, &masks, &out);
    args[4] = s(&garbage);
    let (ok, log) = vidm(&args);
    assert!(!ok && log.contains("garbage.safetensors") && log.contains("not a valid safetensors"), "{log}");
    // A file of another model: the full-size config against the tiny weights.
    let (ok, log) =
        vidm(&["inpaint", "--weights", fixture_arg("model.safetensors"), "--frames", s(&frames), "--masks", s(&masks), "--out", s(&out)]);
    assert!(!ok && log.contains("does not fit the model config") && log.contains("mis-shaped"), "{log}");
}

#[test]
fn empty_target_mask_copies_the_frame() {
    let out = temp_dir("empty-out");
    let (frames, masks) = clip_copy("empty");
    image::RgbImage::new(96, 80).save(masks.join("frame_0003.png")).unwrap();
    let (ok, log) = vidm(&inpaint_args(&frames, &masks, &out));
    assert!(ok && log.contains("nothing to inpaint"), "{log}");
    let got = image::open(out.join("frame_0003.png")).unwrap().to_rgb8().into_raw();
    let want: Vec<u8> = r("prep.rgb")[3 * 64 * 64 * 3..].iter().map(|&v| v as u8).collect();
    assert_eq!(got, want);
}

#[test]
fn no_adapter_says_how_to_install_one() {
    let out = crate::common::vidm_command()
        .arg("info")
        .env("WGPU_BACKEND", "vulkan")
        .env("VK_ICD_FILENAMES", "/nonexistent.json")
        .env("VK_DRIVER_FILES", "/nonexistent.json")
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && log.contains("mesa-vulkan-drivers"), "{log}");
}

#[test]
fn info_prints_each_parts_memory_plan_on_one_screen() {
    let (ok, out) = vidm(&["info", "--plan", "--config", "tiny"]);
    assert!(ok, "{out}");
    for part in ["encoder", "decoder", "DDIM step"] {
        let line = out.lines().find(|l| l.trim_start().starts_with(part)).unwrap_or_else(|| panic!("no {part} line: {out}"));
        assert!(line.contains("dispatches") && line.contains("MB planned") && line.contains("MB peak live"), "{line}");
    }
    assert!(out.lines().count() <= 24, "one screen: {out}");
    let (ok, out) = vidm(&["info", "--plan", "--config", "nope"]);
    assert!(!ok && out.contains("unknown preset 'nope'"), "{out}");
}

/// Schedules through the CLI: planning commands time and write nothing; `vidm tune` writes the
/// table that `vidm info` then lists; a corrupt table is ignored with a warning and left as it is;
/// a bad `VIDM_SCHEDULE` is an error naming the spec or the candidates.
#[test]
fn tune_writes_the_table_that_info_lists_and_planning_writes_nothing() {
    let cache = temp_dir("schedules");
    let run = |args: &[&str], schedule: &str| {
        let out = crate::common::vidm_command().args(args).env("XDG_CACHE_HOME", &cache).env("VIDM_SCHEDULE", schedule).output().unwrap();
        (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let (ok, out, err) = run(&["info"], "");
    assert!(ok && out.contains("schedules: the cached table, else each family's default") && out.contains("none tuned"), "{out}{err}");
    assert!(out.contains("\nschedule table: defaults\n"), "{out}");
    let file = out.lines().find_map(|l| l.strip_prefix("schedule cache: ")).expect("the cache file is named").to_string();
    assert!(file.starts_with(&*cache.join("vidm").to_string_lossy()) && file.ends_with(".json"), "{file}");
    let (ok, out, err) = run(&["bench", "--list", "--first-push", "--config", "tiny"], "");
    assert!(ok && out.contains("\"name\": \"first push: vidm tiny\""), "{out}{err}");
    for planning in [&["info", "--plan", "--config", "tiny"][..], &["bench", "--list", "--short"]] {
        let (ok, out, err) = run(planning, "");
        assert!(ok && err.is_empty(), "{planning:?}: {out}{err}");
        assert!(!cache.join("vidm").exists(), "{planning:?} wrote into the cache");
    }
    let (ok, out, err) = run(&["tune", "--tune-budget", "4"], "");
    assert!(ok && err.contains("tuned ") && out.trim_end().ends_with(&file), "{out}{err}");
    assert!(err.starts_with("vidm tune: timing kernels for at most 4 s"), "the bound, before anything: {err}");
    let (ok, out, err) = run(&["info"], "");
    assert!(ok && err.is_empty(), "{out}{err}");
    assert!(out.lines().filter(|l| l.trim_start().starts_with("conv ")).count() > 0, "{out}");
    let id = out.lines().find_map(|l| l.strip_prefix("schedule table: ")).unwrap_or_default();
    assert!(id.len() == 8 && id.chars().all(|c| c.is_ascii_hexdigit()), "the tuned table's id: {out}");
    std::fs::write(&file, "not json").unwrap();
    let (ok, out, err) = run(&["info", "--plan", "--config", "tiny"], "");
    assert!(ok, "{out}{err}");
    assert!(err.contains(&format!("vidm: ignoring the schedule cache {file}: not a schedule cache")), "{err}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "not json", "a request leaves the table as it is");
    let (ok, out, err) = run(&["info"], "conv=tiled");
    assert!(ok && out.contains("schedules: forced: conv=tiled (others from the table)"), "{out}{err}");
    let (ok, _, err) = run(&["info"], "fast");
    assert!(!ok && err.contains("VIDM_SCHEDULE 'fast': expected cached, default, tune, tune:SECONDS"), "{err}");
    let (ok, _, err) = run(&["info", "--plan", "--config", "tiny"], "conv=sideways");
    assert!(!ok && err.contains("schedule 'sideways' for conv at ") && err.contains("the candidates are "), "{err}");
    assert!(err.contains("register") && err.contains("tiled"), "{err}");
}

/// With lavapipe and SwiftShader both visible (SwiftShader added through the loader, as .ci/run and
/// the README do), the default is lavapipe, and `--adapter swiftshader` picks SwiftShader.
#[test]
fn with_both_software_drivers_the_default_is_lavapipe() {
    let icd = std::env::var("VIDM_SWIFTSHADER_ICD").unwrap_or_else(|_| "/usr/lib/chromium/vk_swiftshader_icd.json".into());
    if !Path::new(&icd).exists() {
        return println!("skipped: no SwiftShader ICD at {icd} (apt-get install chromium-common, or set VIDM_SWIFTSHADER_ICD)");
    }
    let info = |args: &[&str]| {
        let out = crate::common::vidm_command()
            .arg("info")
            .args(args)
            .env("WGPU_BACKEND", "vulkan")
            .env("VK_ADD_DRIVER_FILES", &icd)
            .env_remove("VK_ICD_FILENAMES")
            .env_remove("VK_DRIVER_FILES")
            .env_remove("VIDM_ADAPTER")
            .output()
            .unwrap();
        let log = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{log}");
        log
    };
    let all = info(&["--all"]);
    assert!(all.contains("adapter: SwiftShader Device") && all.contains("adapter: llvmpipe"), "{all}");
    let chosen = all.split("\n[").find(|entry| entry.contains("] (*)\n")).unwrap_or_else(|| panic!("no adapter marked: {all}"));
    // A hardware GPU, where the machine has one, outranks both.
    if chosen.contains("device type: Cpu") {
        assert!(chosen.contains("adapter: llvmpipe"), "{all}");
        assert!(info(&[]).starts_with("adapter: llvmpipe"));
    }
    assert!(info(&["--adapter", "swiftshader"]).starts_with("adapter: SwiftShader Device"));
}
