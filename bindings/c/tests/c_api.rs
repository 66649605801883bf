//! The C ABI from C: a program compiled with the system C compiler against include/vidm.h and
//! libvidm_c.so factorizes the bundled example's clip; its env planes must be the bytes the
//! library's `Factorizer` (built as `vidm factor` builds it) gives for the same inputs and seed.

mod common;

use common::{compile, run, scratch};
use vidm::model::config::ModelConfig;
use vidm::pipeline::bundled::Example;
use vidm::pipeline::clip::{list_images, FRAME_EXTENSIONS};
use vidm::pipeline::factor::diffusion::{DiffusionInpainter, Sampling};
use vidm::pipeline::factor::Factorizer;
use vidm::pipeline::preprocess::{load_frame, load_mask};
use vidm::pipeline::{Engine, EngineOptions};

const STEPS: usize = 3;
const SEED: u64 = 7;

#[test]
fn c_program_matches_the_library_bit_for_bit() {
    let dir = scratch("clip");
    let example = Example::unpack().unwrap();
    let frames = list_images(&example.frames, FRAME_EXTENSIONS).unwrap();
    let masks = list_images(&example.masks, &["png"]).unwrap();
    let mut size = None;
    for (i, (f, m)) in frames.iter().zip(&masks).enumerate() {
        let (rgb, mask) = (load_frame(f).unwrap(), load_mask(m).unwrap());
        assert_eq!(*size.get_or_insert((rgb.width, rgb.height)), (rgb.width, rgb.height), "the example's frames share a size");
        std::fs::write(dir.join(format!("frame_{i}.rgb")), &rgb.data).unwrap();
        std::fs::write(dir.join(format!("mask_{i}.rgb")), &mask.data).unwrap();
    }
    let (w, h) = size.unwrap();
    std::fs::write(dir.join("size.txt"), format!("{w} {h}\n")).unwrap();

    let exe = compile("cc", "tests/c/clip.c", &["-std=c11"], &dir);
    let stdout = run(&exe, &[dir.to_str().unwrap(), &frames.len().to_string(), &STEPS.to_string(), &SEED.to_string()]);
    println!("{stdout}");
    let from_c = std::fs::read(dir.join("env.bin")).unwrap();

    let cfg = ModelConfig::from_file(&example.config).unwrap();
    let engine = Engine::from_file(&example.weights, Some(cfg), &EngineOptions::default()).unwrap();
    let sampling = Sampling { steps: STEPS, seed: SEED, ..Sampling::default() };
    let mut factorizer = Factorizer::new(Box::new(DiffusionInpainter::vidm(engine, sampling)));
    let clip = factorizer.load_clip(&example.frames, &example.masks).unwrap();
    let factored = factorizer.factorize_clip(&clip, 30.0, &mut |_, _| {}).unwrap();
    let from_rust: Vec<u8> = factored.iter().flat_map(|f| f.env.data.clone()).collect();
    assert_eq!(from_c.len(), from_rust.len());
    let differing = from_c.iter().zip(&from_rust).filter(|(a, b)| a != b).count();
    assert_eq!(differing, 0, "{differing} of {} env bytes differ between the C ABI and the library", from_c.len());
    assert!(factored.iter().any(|f| f.env != f.raw), "the example has agent pixels to inpaint");
}

#[test]
fn bad_inputs_return_named_errors() {
    let dir = scratch("errors");
    let exe = compile("cc", "tests/c/errors.c", &["-std=c11"], &dir);
    assert_eq!(run(&exe, &[]).trim(), "ok");
}

/// Issue 29: every numeric argument of every function at 0, 1, the type's extremes, NaN and the
/// infinities (tests/c/probe.h); no call returns VIDM_ERR_PANIC or aborts the host, one program
/// per family.
#[test]
fn numeric_extremes_never_panic_or_abort() {
    let dir = scratch("probes");
    for program in ["probe_options", "probe_calls"] {
        let exe = compile("cc", &format!("tests/c/{program}.c"), &["-std=c11"], &dir);
        assert!(run(&exe, &[]).starts_with("ok: "), "{program}");
    }
}

/// A corrupt schedule cache: the library's warning reaches the host's callback and never its
/// stderr; `options.schedules` tunes at build (`vidm_factorizer_build` says what it took) or is refused by name.
#[test]
fn notes_reach_the_callback_and_never_stderr() {
    let dir = scratch("notes");
    let cache = dir.join("cache");
    let device = vidm::gpu::Device::new(&vidm::gpu::AdapterRequest::from_arg_or_env(None)).unwrap();
    let table = cache.join("vidm").join(vidm::gpu::tune::AdapterKey::of(&device.info).file_name());
    std::fs::create_dir_all(table.parent().unwrap()).unwrap();
    let exe = compile("cc", "tests/c/notes.c", &["-std=c11"], &dir);
    // Mesa's compiled pipelines stay where they were (a cold compile costs tens of seconds).
    let set = |v: &str| std::env::var_os(v).filter(|s| !s.is_empty()).map(std::path::PathBuf::from);
    let mesa_cache = set("MESA_SHADER_CACHE_DIR").or_else(|| set("XDG_CACHE_HOME")).or_else(|| set("HOME").map(|h| h.join(".cache")));
    let run = |mode: &str| {
        std::fs::write(&table, "not json").unwrap();
        let out = std::process::Command::new(&exe)
            .arg(mode)
            .env("XDG_CACHE_HOME", &cache)
            .env("MESA_SHADER_CACHE_DIR", mesa_cache.clone().unwrap_or_default())
            .env_remove("VIDM_SCHEDULE")
            .env_remove("LD_LIBRARY_PATH")
            .output()
            .unwrap();
        (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let (ok, out, err) = run("silent");
    assert!(ok && out.trim() == "ok" && err.is_empty(), "{out}{err}");
    let (ok, out, err) = run("callback");
    assert!(ok && out.trim_end().ends_with("ok") && err.is_empty(), "{out}{err}");
    assert!(out.contains(&format!("note 2: ignoring the schedule cache {}: not a schedule cache", table.display())), "{out}");
    let (ok, out, err) = run("tune");
    assert!(ok && out.trim_end().ends_with("ok") && err.is_empty(), "{out}{err}");
    assert!(std::fs::read_to_string(&table).unwrap().contains("\"choices\""), "a tuned build saves the table");
    let (ok, out, err) = run("bad");
    assert!(ok && out.trim() == "ok" && err.is_empty(), "{out}{err}");
}

/// Issue 20: a segmenter size that would allocate 144 GB is an error, not an abort of the host.
#[test]
fn segmenter_size_100000_is_an_error() {
    let dir = scratch("seg-size");
    let exe = compile("cc", "tests/c/seg_size.c", &["-std=c11"], &dir);
    assert_eq!(run(&exe, &[]).trim(), "ok");
}

#[test]
fn cpp_example_compiles_and_runs() {
    let dir = scratch("cpp");
    let exe = compile("c++", "examples/cpp/factorize.cpp", &["-std=c++17"], &dir);
    let stdout = run(&exe, &[]);
    assert_eq!(stdout.lines().filter(|l| l.starts_with("frame ")).count(), 4, "{stdout}");
    assert_eq!(stdout.lines().filter(|l| l.starts_with("push ")).count(), 4, "{stdout}");
}

/// The README's C snippet is this file, and it builds and runs with the README's commands.
#[test]
fn readme_c_snippet_compiles_and_runs() {
    let snippet = std::fs::read_to_string(common::crate_dir().join("examples/c/quickstart.c")).unwrap();
    let readme = std::fs::read_to_string(common::crate_dir().join("README.md")).unwrap();
    assert!(readme.contains(&snippet), "bindings/c/README.md's quickstart is not bindings/c/examples/c/quickstart.c");
    let dir = scratch("quickstart");
    let stdout = run(&compile("cc", "examples/c/quickstart.c", &["-std=c11"], &dir), &[]);
    assert!(stdout.starts_with("env: 12288 bytes; agent top: at"), "{stdout}");
}

/// Frames alone: a C program with `options.segmenter` (the reduced ResNet-101 fixture) and NULL
/// masks gets the env and mask planes that the library's factorizer with the same segmenter (what
/// `vidm factor --segmenter` runs) gives, bit for bit.
#[test]
fn c_program_with_a_segmenter_and_no_masks_matches_the_library() {
    use vidm::pipeline::demo::synth::{SynthClip, SynthOptions};
    use vidm::pipeline::segment::Segmenter;
    const SEG_SIZE: usize = 45;
    let dir = scratch("segment");
    let synth = SynthClip::generate(&SynthOptions { size: 64, frames: 6, seed: 2 });
    for (i, rgb) in synth.raw.iter().enumerate() {
        std::fs::write(dir.join(format!("frame_{i}.rgb")), &rgb.data).unwrap();
    }
    std::fs::write(dir.join("size.txt"), format!("{} {}\n", synth.raw[0].width, synth.raw[0].height)).unwrap();
    let weights = common::crate_dir().join("../../tests/fixtures/deeplab/resnet101-reduced.pth");

    let exe = compile("cc", "tests/c/segment.c", &["-std=c11"], &dir);
    let args = [dir.to_str().unwrap(), "6", &STEPS.to_string(), &SEED.to_string(), weights.to_str().unwrap(), &SEG_SIZE.to_string()];
    println!("{}", run(&exe, &args));
    let (env_c, mask_c) = (std::fs::read(dir.join("env.bin")).unwrap(), std::fs::read(dir.join("mask.bin")).unwrap());

    let example = Example::unpack().unwrap();
    let cfg = ModelConfig::from_file(&example.config).unwrap();
    let engine = Engine::from_file(&example.weights, Some(cfg), &EngineOptions::default()).unwrap();
    let sampling = Sampling { steps: STEPS, seed: SEED, ..Sampling::default() };
    let segmenter = Segmenter::open(engine.gpu.clone(), &weights, SEG_SIZE, &[]).unwrap();
    let mut factorizer = Factorizer::new(Box::new(DiffusionInpainter::vidm(engine, sampling))).with_segmenter(segmenter);
    let clip = factorizer.clip_from_frames(synth.names.clone(), &synth.raw).unwrap();
    let factored = factorizer.factorize_clip(&clip, 30.0, &mut |_, _| {}).unwrap();
    let env: Vec<u8> = factored.iter().flat_map(|f| f.env.data.clone()).collect();
    let mask: Vec<u8> = factored.iter().flat_map(|f| f.mask.data.iter().map(|&m| if m { 255 } else { 0 })).collect();
    assert!(env_c == env, "the C ABI's env planes differ from the library's");
    assert!(mask_c == mask, "the C ABI's masks differ from the library's");
    assert!(factored.iter().any(|f| f.point.is_some()), "the segmenter finds agent pixels");
}
