//! Hostile input and faults (issue 10): what sits at an output path, sizes and numbers far out of
//! range, concurrent writers, half a clip, damaged checkpoints, and perfect predictions.

use crate::common::*;
use std::path::{Path, PathBuf};
use vidm::pipeline::output::{write_atomically, WriteError};

fn write_text(path: &Path, text: &str) -> Result<(), WriteError> {
    write_atomically(path, |tmp| Ok(std::fs::write(tmp, text)?))
}

fn mkfifo(path: &Path) {
    assert!(std::process::Command::new("mkfifo").arg(path).status().unwrap().success(), "mkfifo {}", path.display());
}

#[cfg(unix)]
fn is_fifo(path: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    std::fs::symlink_metadata(path).unwrap().file_type().is_fifo()
}

/// Defect 1: only an absent path or a regular file is replaced; a FIFO, a directory or a device
/// node is refused by name and left as it was.
#[cfg(unix)]
#[test]
fn atomic_writes_replace_only_regular_files() {
    use std::os::unix::fs::FileTypeExt;
    let dir = temp_dir("not-regular");
    let fifo = dir.join("fifo");
    mkfifo(&fifo);
    let err = write_text(&fifo, "x").unwrap_err();
    assert!(matches!(err, WriteError::NotARegularFile { kind: "a FIFO", .. }), "{err}");
    assert!(is_fifo(&fifo), "the FIFO was replaced");

    let sub = dir.join("sub");
    std::fs::create_dir(&sub).unwrap();
    let err = write_text(&sub, "x").unwrap_err();
    assert!(matches!(err, WriteError::NotARegularFile { kind: "a directory", .. }), "{err}");
    assert!(sub.is_dir());

    let err = write_text(Path::new("/dev/null"), "x").unwrap_err();
    assert!(matches!(err, WriteError::NotARegularFile { kind: "a device node", .. }), "{err}");
    assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device());

    // Through the CLI: eval --json at a FIFO fails at once, naming it.
    let (ok, log) = vidm(&[
        "eval",
        "--pred",
        fixture_arg("inputs/raw"),
        "--gt",
        fixture_arg("inputs/gt"),
        "--masks",
        fixture_arg("inputs/masks"),
        "--json",
        s(&fifo),
    ]);
    assert!(!ok && log.contains("fifo") && log.contains("not a regular file"), "{log}");
    assert!(is_fifo(&fifo));
    assert!(std::fs::read_dir(&dir).unwrap().all(|e| !e.unwrap().file_name().to_string_lossy().ends_with(".partial")));
}

/// Defect 1: a symlink is followed (its target replaced, the link kept); one to nothing is refused.
#[cfg(unix)]
#[test]
fn atomic_writes_follow_symlinks_to_regular_files() {
    let dir = temp_dir("symlink");
    let target = dir.join("target.json");
    std::fs::write(&target, "old").unwrap();
    let link = dir.join("link.json");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    write_text(&link, "new").unwrap();
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink(), "the link was replaced by a file");
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "new");

    let dangling = dir.join("dangling.json");
    std::os::unix::fs::symlink(dir.join("missing/nothing.json"), &dangling).unwrap();
    let err = write_text(&dangling, "x").unwrap_err();
    assert!(matches!(err, WriteError::DanglingSymlink { .. }), "{err}");
    assert!(std::fs::symlink_metadata(&dangling).unwrap().file_type().is_symlink());
}

/// Defect 3: writers of one path at the same time each use their own temporary file, so none
/// fails because another renamed it away; the result is one writer's complete file.
#[test]
fn concurrent_writers_of_one_path_all_succeed() {
    let path = temp_dir("concurrent").join("same.txt");
    let writers: Vec<_> = (0..4)
        .map(|w| {
            let path = path.clone();
            std::thread::spawn(move || {
                let text = format!("writer {w} ").repeat(10_000);
                for _ in 0..25 {
                    write_atomically(&path, |tmp| {
                        std::fs::write(tmp, &text)?;
                        std::thread::sleep(std::time::Duration::from_millis(1));
                        Ok(())
                    })
                    .unwrap_or_else(|e| panic!("writer {w}: {e}"));
                }
                text
            })
        })
        .collect();
    let texts: Vec<String> = writers.into_iter().map(|t| t.join().unwrap()).collect();
    let result = std::fs::read_to_string(&path).unwrap();
    assert!(texts.contains(&result), "the file is no writer's complete output");
}

/// Defect 3: temporary files of dead processes (and the old fixed `.partial` name) are removed by
/// the next write; a live process's is kept.
#[cfg(target_os = "linux")]
#[test]
fn stale_temporaries_are_cleaned() {
    let dir = temp_dir("stale");
    let path = dir.join("out.txt");
    let old = dir.join("out.txt.partial");
    let dead = dir.join("out.txt.4294967294-0.partial");
    let live = dir.join("out.txt.1-0.partial");
    for p in [&old, &dead, &live] {
        std::fs::write(p, "stale").unwrap();
    }
    write_text(&path, "done").unwrap();
    assert!(!old.exists() && !dead.exists(), "stale temporaries left");
    assert!(live.exists(), "a live process's temporary file was removed");
}

/// Defect 2: a frame side no adapter can take is refused before any allocation, naming the flag
/// and the limit (it used to abort allocating 30 GB).
#[test]
fn frame_sizes_are_bounded_before_allocating() {
    let out = temp_dir("huge-size");
    let clip = ["--frames", fixture_arg("inputs/raw"), "--masks", fixture_arg("inputs/masks")];
    for (size, expect) in [("100000", "must be in 1..=16384"), ("16384", "the adapter's largest storage binding"), ("0", "must be in")] {
        let mut args = vec!["factor", "--inpainter", "temporal", "--size", size, "--out", s(&out)];
        args.extend(clip);
        let (ok, log) = vidm(&args);
        assert!(!ok && log.contains(&format!("--size {size}")) && log.contains(expect), "--size {size}: {log}");
    }
    let manifest = out.join("clips.txt");
    std::fs::write(&manifest, format!("{} {} clip\n", fixture_arg("inputs/raw"), fixture_arg("inputs/masks"))).unwrap();
    let (ok, log) = vidm(&["batch", "--manifest", s(&manifest), "--inpainter", "temporal", "--size", "20000", "--out", s(&out)]);
    assert!(!ok && log.contains("--size 20000"), "{log}");
}

/// Defect 2: a config whose resolution no adapter can take is refused before its weights are read.
#[test]
fn config_sizes_are_bounded_before_loading() {
    let dir = temp_dir("huge-config");
    let yaml = std::fs::read_to_string(fixture("config.yaml")).unwrap();
    // The tiny model's VQ halves twice: resolution 64 -> latent 16. 16384 -> 4096 keeps it consistent.
    let yaml = yaml.replace("image_size: 16", "image_size: 4096").replace("resolution: 64", "resolution: 16384");
    let config = dir.join("huge.yaml");
    std::fs::write(&config, yaml).unwrap();
    let (ok, log) = vidm(&[
        "inpaint",
        "--config",
        s(&config),
        "--weights",
        fixture_arg("model.safetensors"),
        "--out",
        s(&dir.join("out")),
        "--steps",
        "1",
    ]);
    assert!(!ok && log.contains("--config resolution 16384") && log.contains("largest storage binding"), "{log}");
}

/// Defect 4: every numeric flag is checked up front against its documented range; the error blames
/// the flag (never the weights).
#[test]
fn numeric_flags_are_checked_up_front() {
    let out = temp_dir("flags");
    let cases: &[(&[&str], &str)] = &[
        (&["inpaint", "--eta", "1.5"], "--eta 1.5"),
        (&["inpaint", "--eta", "5"], "--eta 5"),
        (&["inpaint", "--eta", "inf"], "--eta inf"),
        (&["inpaint", "--eta", "nan"], "--eta NaN"),
        (&["inpaint", "--eta=-1"], "--eta -1"),
        (&["inpaint", "--steps", "0"], "--steps 0"),
        (&["inpaint", "--dilation", "99999999"], "--dilation 99999999"),
        (&["demo", "--eta", "2"], "--eta 2"),
        (&["demo", "--batch", "0"], "--batch 0"),
        (&["demo", "--frames", "2"], "--frames 2"),
        (&["demo", "--dot-radius", "99999999"], "--dot-radius 99999999"),
        (&["factor", "--inpainter", "temporal", "--fps", "0"], "--fps 0"),
        (&["factor", "--inpainter", "temporal", "--fps", "nan"], "--fps NaN"),
    ];
    for (args, expect) in cases {
        let mut args = args.to_vec();
        args.extend(["--out", s(&out)]);
        if args[0] == "factor" {
            args.extend(["--frames", fixture_arg("inputs/raw"), "--masks", fixture_arg("inputs/masks")]);
        }
        let (ok, log) = vidm(&args);
        assert!(!ok && log.contains(expect) && log.contains("must be"), "{args:?}: {log}");
        assert!(!log.contains("weights") && !log.contains("adapter:"), "{args:?} did work or blamed the weights: {log}");
    }
    // The upper bound of --steps is the model's: known once the model is, still before any sampling.
    let (ok, log) = vidm(&["inpaint", "--steps", "5000", "--out", s(&out)]);
    assert!(!ok && log.contains("--steps 5000") && log.contains("1..=1000") && !log.contains("U-Net step"), "{log}");
}

/// Also found: an output that cannot be written fails before any work.
#[test]
fn unwritable_outputs_fail_before_any_work() {
    let dir = temp_dir("unwritable");
    let blocker = dir.join("a-file");
    std::fs::write(&blocker, "x").unwrap();
    let under = blocker.join("out");
    let clip = ["--frames", fixture_arg("inputs/raw"), "--masks", fixture_arg("inputs/masks")];
    for args in [
        vec!["inpaint", "--steps", "1", "--out", s(&under)],
        vec!["inpaint", "--steps", "1", "--out", s(&dir), "--dump", s(&under)],
        vec!["factor", "--inpainter", "temporal", "--out", s(&blocker), clip[0], clip[1], clip[2], clip[3]],
        vec!["convert", fixture_arg("model.ckpt"), s(&under)],
    ] {
        let (ok, log) = vidm(&args);
        assert!(!ok && log.contains("cannot write") && !log.contains("adapter:"), "{args:?}: {log}");
    }
}

/// Defect 6: half a clip is an error naming both flags, not a run on the bundled example's other half.
#[test]
fn half_a_clip_is_an_error() {
    let out = temp_dir("half-clip");
    let (ok, log) = vidm(&["inpaint", "--frames", fixture_arg("inputs/raw"), "--out", s(&out)]);
    assert!(!ok && log.contains("--frames was given without --masks"), "{log}");
    let (ok, log) = vidm(&["inpaint", "--masks", fixture_arg("inputs/masks"), "--out", s(&out)]);
    assert!(!ok && log.contains("--masks was given without --frames"), "{log}");
}

/// Defect 6: the bundled example runs from a copy of the binary elsewhere (it is embedded and
/// unpacked into the cache folder), not through paths into the build tree.
#[test]
fn bundled_example_runs_from_an_installed_binary() {
    let dir = temp_dir("installed");
    let bin = dir.join("vidm");
    std::fs::copy(env!("CARGO_BIN_EXE_vidm"), &bin).unwrap();
    let out = std::process::Command::new(&bin)
        .args(["inpaint", "--steps", "1", "--out", "result"])
        .current_dir(&dir)
        .env("XDG_CACHE_HOME", dir.join("cache"))
        .env("MESA_SHADER_CACHE_DIR", driver_cache().unwrap_or_default())
        .env_remove("VIDM_SCHEDULE")
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{log}");
    assert!(dir.join("result/grid.png").is_file() && dir.join("result/frame_0003.png").is_file(), "{log}");
    let build_tree = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    assert!(log.contains(s(&dir.join("cache"))) && !log.contains(s(&build_tree)), "{log}");
}

/// The fixture checkpoint with byte `at` of entry `entry_suffix`'s data flipped; returns the copy
/// and the entry's full name.
fn damaged_checkpoint(name: &str, entry_suffix: &str, at: usize) -> (PathBuf, String) {
    let original = std::fs::read(fixture("model.ckpt")).unwrap();
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(&original)).unwrap();
    let entry_name = zip.file_names().filter_map(Result::ok).find(|n| n.ends_with(entry_suffix)).unwrap().to_string();
    let entry = zip.by_index_raw(zip.index_for_name(&entry_name).unwrap()).unwrap();
    let offset = entry.data_start().unwrap() as usize + at.min(entry.compressed_size() as usize - 1);
    drop(entry);
    let mut bytes = original.clone();
    bytes[offset] ^= 0x10;
    let path = temp_dir(name).join("damaged.ckpt");
    std::fs::write(&path, bytes).unwrap();
    (path, entry_name)
}

/// Defect 7: a bit flipped in a storage is found by the entry's CRC-32 when its tensor is read
/// (the error names the entry), not loaded as different weights; one in data.pkl at open.
#[test]
fn checkpoint_crcs_are_verified() {
    use vidm::checkpoint::{Checkpoint, CheckpointError};
    let (path, entry) = damaged_checkpoint("crc-storage", "/data/3", 100);
    let ckpt = Checkpoint::open(&path).unwrap();
    let failures: Vec<CheckpointError> = ckpt.names().iter().filter_map(|n| ckpt.read_f32(n).err()).collect();
    assert!(!failures.is_empty(), "a damaged storage read without error");
    for e in &failures {
        assert!(matches!(e, CheckpointError::Crc { entry: named, .. } if *named == entry), "{e}");
        assert!(e.to_string().contains(&entry) && e.to_string().contains("damaged"), "{e}");
    }
    let intact = Checkpoint::open(&fixture("model.ckpt")).unwrap();
    assert!(intact.names().iter().all(|n| intact.read_f32(n).is_ok()));

    let (path, entry) = damaged_checkpoint("crc-pickle", "data.pkl", 500);
    let err = Checkpoint::open(&path).unwrap_err();
    assert!(matches!(&err, CheckpointError::Crc { entry: named, .. } if *named == entry), "{err}");

    // Through the CLI: convert names the entry and writes nothing.
    let (path, entry) = damaged_checkpoint("crc-cli", "/data/3", 100);
    let out = path.with_file_name("out.safetensors");
    let (ok, log) = vidm(&["convert", s(&path), s(&out), "--config", fixture_arg("config.yaml")]);
    assert!(!ok && log.contains(&entry) && log.contains("CRC-32"), "{log}");
    assert!(!out.exists());
}

/// Defect 8: in `eval --json` an infinite PSNR (identical pixels) is `"inf"`, distinct from `null`
/// (nothing to measure), and the mean PSNR is over the finite frames with the perfect ones counted.
#[test]
fn eval_json_tells_perfect_frames_from_empty_masks() {
    use vidm::pipeline::image::Rgb8;
    use vidm::pipeline::output::save_png;
    let dir = temp_dir("eval-inf");
    let img = |v: &[u8]| Rgb8 { width: 2, height: 2, data: v.iter().flat_map(|&x| [x; 3]).collect() };
    // f0: one pixel off by 10 inside the mask (PSNR 28.13 there, 34.15 whole); f1: identical, masked;
    // f2: identical, empty mask.
    for (name, pred, gt, mask) in [
        ("f0", [50, 60, 70, 80], [50, 60, 80, 80], [0, 0, 255, 0]),
        ("f1", [1, 2, 3, 4], [1, 2, 3, 4], [255, 0, 0, 0]),
        ("f2", [9, 9, 9, 9], [9, 9, 9, 9], [0, 0, 0, 0]),
    ] {
        save_png(&dir.join("pred").join(format!("{name}.png")), &img(&pred)).unwrap();
        save_png(&dir.join("gt").join(format!("{name}.png")), &img(&gt)).unwrap();
        save_png(&dir.join("masks").join(format!("{name}.png")), &img(&mask)).unwrap();
    }
    let json = dir.join("metrics.json");
    let (ok, log) =
        vidm(&["eval", "--pred", s(&dir.join("pred")), "--gt", s(&dir.join("gt")), "--masks", s(&dir.join("masks")), "--json", s(&json)]);
    assert!(ok, "{log}");
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let f = &m["frames"];
    assert_eq!((&f[1]["psnr_masked"], &f[1]["psnr"]), (&serde_json::json!("inf"), &serde_json::json!("inf")));
    assert_eq!((&f[2]["psnr_masked"], &f[2]["psnr"]), (&serde_json::Value::Null, &serde_json::json!("inf")));
    assert!((m["mean"]["psnr_masked"].as_f64().unwrap() - 28.130803608679106).abs() < 1e-9, "{}", m["mean"]);
    assert!((m["mean"]["psnr"].as_f64().unwrap() - 34.15140352195873).abs() < 1e-9, "{}", m["mean"]);
    assert_eq!((m["mean"]["perfect_masked_frames"].as_u64(), m["mean"]["perfect_frames"].as_u64()), (Some(1), Some(2)));

    // Every frame perfect: the means are "inf", not null.
    let json = dir.join("perfect.json");
    let (ok, log) =
        vidm(&["eval", "--pred", s(&dir.join("gt")), "--gt", s(&dir.join("gt")), "--masks", s(&dir.join("masks")), "--json", s(&json)]);
    assert!(ok, "{log}");
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!((&m["mean"]["psnr_masked"], &m["mean"]["psnr"]), (&serde_json::json!("inf"), &serde_json::json!("inf")));
}

/// Also found: a random-bytes .ckpt is reported as a bad checkpoint (not "safetensors"), and a
/// directory given as --weights as a directory.
#[test]
fn bad_weights_files_are_named_for_what_they_are() {
    let dir = temp_dir("bad-weights");
    let random = dir.join("model.ckpt");
    std::fs::write(&random, (0..4096u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect::<Vec<u8>>()).unwrap();
    let (ok, log) = vidm(&["inpaint", "--weights", s(&random), "--steps", "1", "--out", s(&dir.join("out"))]);
    assert!(!ok && log.contains("model.ckpt") && log.contains("not a PyTorch checkpoint") && !log.contains("safetensors"), "{log}");
    let (ok, log) = vidm(&["inpaint", "--weights", s(&dir), "--steps", "1", "--out", s(&dir.join("out"))]);
    assert!(!ok && log.contains("is a directory") && !log.contains("No such device"), "{log}");
}

/// Also found: `vidm convert` writes the same bytes every run (the metadata's keys sorted).
#[test]
fn convert_output_is_byte_reproducible() {
    use vidm::model::weights::{SafetensorsFile, TensorSource};
    let dir = temp_dir("reproducible");
    let outputs: Vec<Vec<u8>> = (0..8)
        .map(|i| {
            let out = dir.join(format!("run{i}.safetensors"));
            let (ok, log) = vidm(&["convert", fixture_arg("model.ckpt"), s(&out), "--config", fixture_arg("config.yaml")]);
            assert!(ok, "{log}");
            std::fs::read(&out).unwrap()
        })
        .collect();
    assert!(outputs.iter().all(|o| *o == outputs[0]), "conversions of one file differ");
    let file = SafetensorsFile::open(&dir.join("run0.safetensors")).unwrap();
    assert!(file.embedded_config().is_some_and(|c| c.contains("multi_concat")));
}

/// Defect 3 as reported: two `vidm` processes writing one output at once both succeed, and the
/// output is one complete conversion.
#[test]
fn concurrent_processes_writing_one_output_both_succeed() {
    let dir = temp_dir("two-processes");
    let out = dir.join("same.safetensors");
    let reference = dir.join("reference.safetensors");
    let (ok, log) = vidm(&["convert", fixture_arg("model.ckpt"), s(&reference), "--config", fixture_arg("config.yaml")]);
    assert!(ok, "{log}");
    for round in 0..4 {
        let spawn = || {
            crate::common::vidm_command()
                .args(["convert", fixture_arg("model.ckpt"), s(&out), "--config", fixture_arg("config.yaml")])
                .output()
                .unwrap()
        };
        let (a, b) = std::thread::scope(|scope| {
            let a = scope.spawn(spawn);
            let b = scope.spawn(spawn);
            (a.join().unwrap(), b.join().unwrap())
        });
        for o in [a, b] {
            assert!(o.status.success(), "round {round}: {}", String::from_utf8_lossy(&o.stderr));
        }
        assert!(std::fs::read(&out).unwrap() == std::fs::read(&reference).unwrap(), "round {round}: not one complete conversion");
    }
}

// --- issue 20, class 1: no output on an input ---

/// Every file under `paths` (files or folders, symlinks followed) with its bytes.
fn contents(paths: &[&Path]) -> Vec<(PathBuf, Vec<u8>)> {
    let mut all = Vec::new();
    for &path in paths {
        if path.is_dir() {
            let mut entries: Vec<PathBuf> = std::fs::read_dir(path).unwrap().map(|e| e.unwrap().path()).collect();
            entries.sort();
            all.extend(contents(&entries.iter().map(PathBuf::as_path).collect::<Vec<_>>()));
        } else {
            all.push((path.to_path_buf(), std::fs::read(path).unwrap()));
        }
    }
    all
}

/// `args` must fail with an error naming each of `named`, every file under `inputs` as it was and
/// none added there.
fn refused_untouched(args: &[&str], named: &[&Path], inputs: &[&Path]) {
    let before = contents(inputs);
    let (ok, log) = vidm(args);
    assert!(!ok, "{args:?} succeeded: {log}");
    for n in named {
        assert!(log.contains(s(n)), "{args:?}: the error does not name {}: {log}", n.display());
    }
    assert!(contents(inputs) == before, "{args:?} changed its inputs: {log}");
}

/// A copy of the fixture clip: (dir, dir/raw, dir/masks).
fn clip_in(name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = temp_dir(name);
    for sub in ["raw", "masks"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
        for entry in std::fs::read_dir(fixture(&format!("inputs/{sub}"))).unwrap() {
            let from = entry.unwrap().path();
            std::fs::copy(&from, dir.join(sub).join(from.file_name().unwrap())).unwrap();
        }
    }
    (dir.clone(), dir.join("raw"), dir.join("masks"))
}

/// A small DeepLabV3 (5 classes) of tests/fixtures/deeplab.
fn deeplab_weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/deeplab/mobilenet-reduced.pth")
}

/// Issue 20, class 1: an output folder that is the input folder (`segment`, `inpaint`), a mask
/// folder under `factor --out`, and an output file that is an input file (`segment --dump` on the
/// weights, `eval --json` on a frame, `convert` onto its input, through a symlink too) are refused
/// before any work, naming both files, and every input stays byte-identical.
#[test]
fn no_output_lands_on_an_input() {
    let (dir, raw, masks) = clip_in("output-on-input");
    let frame = raw.join("frame_0000.png");
    let weights = dir.join("deeplab.pth");
    std::fs::copy(deeplab_weights(), &weights).unwrap();
    let segment = ["segment", "--weights", s(&weights), "--frames", s(&raw), "--size", "31", "--agent-class", "1"];
    refused_untouched(&[&segment[..], &["--out", s(&raw)]].concat(), &[&frame], &[&dir]);
    let seg_out = dir.join("seg");
    let dump = [&segment[..], &["--out", s(&seg_out), "--dump", s(&weights)]].concat();
    refused_untouched(&dump, &[&weights], &[&dir]);

    refused_untouched(&["inpaint", "--steps", "1", "--frames", s(&raw), "--masks", s(&masks), "--out", s(&raw)], &[&frame], &[&dir]);

    // `factor --out C` writes C/mask/: the masks given from there would be replaced by the dilated ones.
    let mask_dir = dir.join("mask");
    std::fs::rename(&masks, &mask_dir).unwrap();
    let mask = mask_dir.join("frame_0000.png");
    let factor = ["factor", "--inpainter", "temporal", "--size", "32", "--frames", s(&raw), "--masks", s(&mask_dir)];
    refused_untouched(&[&factor[..], &["--out", s(&dir)]].concat(), &[&mask], &[&dir]);

    let eval = ["eval", "--pred", s(&raw), "--gt", s(&raw), "--masks", s(&mask_dir)];
    refused_untouched(&[&eval[..], &["--json", s(&frame)]].concat(), &[&frame], &[&dir]);
    let link = dir.join("metrics.json");
    std::os::unix::fs::symlink(&frame, &link).unwrap();
    refused_untouched(&[&eval[..], &["--json", s(&link)]].concat(), &[&link, &frame], &[&dir]);

    let ckpt = dir.join("model.ckpt");
    std::fs::copy(fixture("model.ckpt"), &ckpt).unwrap();
    refused_untouched(&["convert", s(&ckpt), s(&ckpt), "--config", fixture_arg("config.yaml")], &[&ckpt], &[&dir]);
}

/// Issue 20, class 1: two frames with one stem (`a.png`, `a.jpg`) would share every output
/// (`segment` wrote 3 masks for 4 frames): the folder's listing refuses them, naming both.
#[test]
fn frames_sharing_a_stem_are_refused() {
    let (dir, raw, masks) = clip_in("same-stem");
    let (png, jpg) = (raw.join("frame_0001.png"), raw.join("frame_0001.jpg"));
    image::open(&png).unwrap().save(&jpg).unwrap();
    let weights = deeplab_weights();
    let out = dir.join("out");
    let segment = ["segment", "--weights", s(&weights), "--frames", s(&raw), "--out", s(&out), "--size", "31", "--agent-class", "1"];
    refused_untouched(&segment, &[&jpg, &png], &[&raw]);
    let factor = ["factor", "--inpainter", "temporal", "--size", "32", "--frames", s(&raw), "--masks", s(&masks), "--out", s(&out)];
    refused_untouched(&factor, &[&jpg, &png], &[&raw]);
    assert!(!out.exists(), "nothing written");
}

/// Issue 20, class 1 and the last of class 6 in `vidm batch`: a clip whose masks are its own output
/// folder's fails alone (the other clips run), and a clip named like the batch's summary file is
/// refused when the manifest is read, naming the line.
#[test]
fn batch_clips_spare_their_inputs_and_the_summary() {
    let (dir, raw, masks) = clip_in("batch-overlap");
    let out = dir.join("out");
    std::fs::create_dir_all(out.join("own")).unwrap();
    std::fs::rename(&masks, out.join("own/mask")).unwrap();
    let manifest = dir.join("clips.txt");
    std::fs::write(&manifest, format!("{0} {1}/own/mask own\n{0} {1}/own/mask other\n", s(&raw), s(&out))).unwrap();
    let batch = ["batch", "--inpainter", "temporal", "--size", "32", "--manifest", s(&manifest), "--out", s(&out)];
    let before = contents(&[&raw, &out.join("own/mask")]);
    let (ok, log) = vidm(&batch);
    let mask = out.join("own/mask/frame_0000.png");
    assert!(!ok && log.contains("failed: own") && log.contains(s(&mask)) && log.contains("1 done"), "{log}");
    assert!(contents(&[&raw, &out.join("own/mask")]) == before, "{log}");
    assert!(out.join("other/points.csv").is_file(), "{log}");

    std::fs::write(&manifest, format!("{0} {1}/own/mask fine\n{0} {1}/own/mask batch-shard-0-of-1.json\n", s(&raw), s(&out))).unwrap();
    let (ok, log) = vidm(&batch);
    assert!(!ok && log.contains(&format!("{}:2", s(&manifest))) && log.contains("batch summary file"), "{log}");
    assert!(!out.join("fine").exists() && out.join("batch-shard-0-of-1.json").is_file(), "{log}");
}

// --- issue 20, class 6: errors that name the problem ---

/// A directory given as a segmenter's weights (`segment --weights`, `factor --segmenter`) is named
/// as a directory, not reported as the mapping's "No such device (os error 19)".
#[test]
fn a_directory_as_segmenter_weights_is_named_as_one() {
    let dir = temp_dir("segmenter-weights-dir");
    let weights = dir.join("deeplab.pth");
    std::fs::create_dir_all(&weights).unwrap();
    let frames = fixture_arg("clip/raw");
    for args in [
        vec!["segment", "--weights", s(&weights), "--frames", frames, "--out", s(&dir.join("masks"))],
        vec!["factor", "--segmenter", s(&weights), "--frames", frames, "--out", s(&dir.join("out")), "--inpainter", "temporal"],
    ] {
        let (ok, log) = vidm(&args);
        assert!(!ok && log.contains(&format!("{}: is a directory", weights.display())) && !log.contains("os error 19"), "{log}");
    }
}

/// LDM: an image whose sides are not multiples of the model's 16 is named by its file; under
/// `factor --inpainter ldm --size 50` the size setting is to blame, not "an image".
#[test]
fn ldm_side_errors_name_the_file_or_the_size() {
    use vidm::pipeline::image::Rgb8;
    use vidm::pipeline::output::save_png;
    let dir = temp_dir("ldm-sides");
    let still = |w: usize, h: usize| Rgb8 { width: w, height: h, data: (0..w * h * 3).map(|i| if i % 7 == 0 { 255 } else { 0 }).collect() };
    save_png(&dir.join("images/x.png"), &still(50, 40)).unwrap();
    save_png(&dir.join("masks/x.png"), &still(50, 40)).unwrap();
    let (config, weights) = (ldm_fixture("config.yaml"), ldm_fixture("model.safetensors"));
    let model = ["--config", s(&config), "--weights", s(&weights)];
    let (images, masks, out, factor_out) = (dir.join("images"), dir.join("masks"), dir.join("out"), dir.join("f"));
    let mut args = vec!["inpaint", "--frames", s(&images), "--masks", s(&masks), "--out", s(&out), "--steps", "1"];
    args.extend(model);
    let (ok, log) = vidm(&args);
    let file = images.join("x.png");
    assert!(!ok && log.contains(&format!("{} is 50x40; the LDM model takes sides that are multiples of 16", file.display())), "{log}");
    let mut args = vec!["factor", "--inpainter", "ldm", "--frames", s(&images), "--masks", s(&masks), "--out", s(&factor_out)];
    args.extend(model);
    args.extend(["--size", "50", "--steps", "1"]);
    let (ok, log) = vidm(&args);
    assert!(!ok && log.contains("--size 50: the LDM model takes frame sides that are multiples of 16 (e.g. 48 or 64)"), "{log}");
    assert!(!log.contains("an image"), "{log}");
}

/// A damaged checkpoint's CRC error names the file once (it was "F: F: entry … is damaged").
#[test]
fn checkpoint_crc_errors_name_the_file_once() {
    let (path, entry) = damaged_checkpoint("crc-once", "/data/3", 100);
    let out = path.with_file_name("out.safetensors");
    let (ok, log) = vidm(&["convert", s(&path), s(&out), "--config", fixture_arg("config.yaml")]);
    let line = log.lines().find(|l| l.contains("CRC-32")).unwrap_or_default();
    assert!(!ok && line.contains(&entry), "{log}");
    assert_eq!(line.matches(s(&path)).count(), 1, "the file named once: {line}");
}

/// Issue 29: an fps of 0, negative, NaN, infinite, 1e10 or f64::MAX is a named error at every entry
/// point that takes one, checked before anything it sizes is allocated (a C host was aborted by a
/// 1.7 TB ring).
#[test]
fn extreme_fps_are_errors_at_every_entry_point() {
    use vidm::pipeline::demo::synth::{SynthClip, SynthOptions};
    use vidm::pipeline::factor::stream::{Stream, StreamRing};
    use vidm::pipeline::factor::window::Window;
    use vidm::pipeline::factor::Factorizer;
    let temporal = vidm::pipeline::factor::temporal::TemporalInpainter::new(&vidm::gpu::AdapterRequest::from_arg_or_env(None), 32).unwrap();
    let mut f = Factorizer::new(Box::new(temporal));
    let synth = SynthClip::generate(&SynthOptions { size: 32, frames: 4, seed: 3 });
    let clip = f.clip_from_images(synth.names.clone(), &synth.raw, &synth.masks).unwrap();
    for fps in [0.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e10, f64::MAX] {
        let named = |what: &str, e: String| assert!(e.contains("must be a finite number in (0, 10000]"), "{what} fps {fps}: {e}");
        named("StreamRing::new", StreamRing::new(&f, fps).err().expect("refused").to_string());
        named("Window::new", Window::new(4, fps).err().expect("refused").to_string());
        named("factorize_clip", f.factorize_clip(&clip, fps, &mut |_, _| {}).expect_err("refused").to_string());
        named("factorize", f.factorize(&clip, 3, fps).expect_err("refused").to_string());
        named("Stream::new", Stream::new(&mut f, fps).err().expect("refused").to_string());
    }
}

/// Issue 29: "masks or a segmenter" is the library's check: a Rust caller and a stream push without
/// masks get the same error (in the Rust API's words), the CLI its own words before any model is loaded.
#[test]
fn frames_without_masks_or_a_segmenter_are_one_error_everywhere() {
    use vidm::pipeline::demo::synth::{SynthClip, SynthOptions};
    use vidm::pipeline::factor::stream::Stream;
    use vidm::pipeline::factor::{FactorError, Factorizer};
    use vidm::pipeline::output::save_png;
    let temporal = vidm::pipeline::factor::temporal::TemporalInpainter::new(&vidm::gpu::AdapterRequest::from_arg_or_env(None), 32).unwrap();
    let mut f = Factorizer::new(Box::new(temporal));
    let synth = SynthClip::generate(&SynthOptions { size: 32, frames: 4, seed: 3 });
    let words = "no masks and no segmenter: give each frame's mask, or set FactorizerSettings::segmenter to segment the frames";
    let Err(refused) = f.clip_from_frames(synth.names.clone(), &synth.raw) else { panic!("no segmenter, yet a clip") };
    assert!(matches!(refused, FactorError::NoSegmenter) && refused.to_string() == words, "{refused}");
    let mut stream = Stream::new(&mut f, 30.0).unwrap();
    let refused = stream.push_frame(&synth.raw[0]).expect_err("no segmenter");
    assert!(refused.to_string().contains(words), "{refused}");

    let dir = temp_dir("masks-or-segmenter");
    std::fs::create_dir_all(dir.join("raw")).unwrap();
    for (name, frame) in synth.names.iter().zip(&synth.raw) {
        save_png(&dir.join("raw").join(format!("{name}.png")), frame).unwrap();
    }
    // The VIDM inpainter with weights that do not exist: the masks are refused first.
    let (raw, out) = (dir.join("raw"), dir.join("out"));
    let (ok, log) = vidm(&["factor", "--frames", s(&raw), "--out", s(&out), "--weights", "/no/such.ckpt"]);
    assert!(
        !ok && log
            .contains(&format!("{}: no masks and no segmenter: give a mask folder or masks video, or set --segmenter", raw.display())),
        "{log}"
    );
    assert!(!out.exists(), "nothing written");
}

/// `vidm tune --frame-size` names its own flag when a side is out of range (it once read `--size`),
/// before a frame of that size is allocated.
#[test]
fn tune_frame_sizes_out_of_range_name_the_flag() {
    let pth = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/deeplab/resnet101-reduced.pth");
    for size in ["0x5", "5x100000"] {
        let (ok, log) = vidm(&["tune", "--segmenter", s(&pth), "--frame-size", size, "--tune-budget", "0"]);
        let side = if size == "0x5" { "0" } else { "100000" };
        assert!(
            !ok && log.contains(&format!("--frame-size {side}: must be in 1..=16384 (a frame's width or height in pixels)")),
            "{size}: {log}"
        );
    }
    // Warm-up frames without a segmenter: the library's check, in the CLI's words.
    let (ok, log) = vidm(&["tune", "--frame-size", "32x32", "--tune-budget", "0"]);
    assert!(!ok && log.contains("--frame-size is the segmenter's: give --segmenter too"), "{log}");
}

/// Issue 29: every error that names a setting carries it as data and is worded by whoever renders
/// it: the Rust API's field (`Display`), the CLI's flag, C's `options.<field>` or argument, Python's
/// keyword; numbers as people write them.
#[test]
fn every_setting_error_is_worded_by_each_front_end() {
    use vidm::limits;
    use vidm::pipeline::engine::EngineError;
    use vidm::pipeline::factor::batch::{BatchSummary, ClipFailure};
    use vidm::pipeline::factor::settings::{FactorizerSettings, InpainterKind, ModelWeights, SettingsError};
    use vidm::pipeline::factor::FactorError;
    use vidm::pipeline::pixels::PixelError;
    use vidm::pipeline::run_files::RunFiles;
    use vidm::pipeline::segment::SegmentError;
    use vidm::pipeline::video::VideoError;
    use vidm::pipeline::Precision;
    use vidm::setting::{Setting, Worded, Words};
    let weights = temp_dir("worded").join("w.ckpt");
    std::fs::write(&weights, "x").unwrap();
    let temporal_with_weights =
        FactorizerSettings { inpainter: InpainterKind::Temporal, weights: ModelWeights::File(weights.clone()), ..Default::default() };
    let in_a_frame = |e: FactorError| FactorError::Frame { name: "a.png".into(), source: Box::new(e) };
    let table: Vec<(Box<dyn Worded>, [&str; 4])> = vec![
        (Box::new(limits::steps(0).unwrap_err()), ["FactorizerSettings::steps = 0", "--steps 0", "options.steps = 0", "steps=0"]),
        (Box::new(limits::fps(1e300).unwrap_err()), ["fps 1e300", "--fps 1e300", "fps 1e300", "fps=1e300"]),
        (
            Box::new(FactorizerSettings { fps: Some(-1.0), ..Default::default() }.check().unwrap_err()),
            ["FactorizerSettings::fps = -1", "--fps -1", "options.fps = -1", "fps=-1"],
        ),
        (Box::new(limits::eta(f64::NAN).unwrap_err()), ["FactorizerSettings::eta = NaN", "--eta NaN", "options.eta = NaN", "eta=NaN"]),
        (
            Box::new(FactorizerSettings { batch: 0, ..Default::default() }.check().unwrap_err()),
            ["FactorizerSettings::batch = 0", "--batch 0", "options.batch = 0", "batch=0"],
        ),
        (
            Box::new(Precision::parse("f64").unwrap_err()),
            ["FactorizerSettings::precision \"f64\"", "--precision \"f64\"", "options.precision \"f64\"", "precision \"f64\""],
        ),
        (
            Box::new(temporal_with_weights.check().unwrap_err()),
            ["FactorizerSettings::inpainter = temporal", "--inpainter temporal", "options.inpainter = temporal", "inpainter=temporal"],
        ),
        (
            Box::new(SettingsError::Engine(EngineError::NoShaderF16 { adapter: "llvmpipe".into() })),
            ["FactorizerSettings::precision = f16", "--precision f16", "options.precision = f16", "precision=f16"],
        ),
        (
            Box::new(SegmentError::AgentClassOutOfRange { path: weights.clone(), class: 9, classes: 5 }),
            ["SegmenterSettings::agent_classes = 9", "--agent-class 9", "options.agent_classes = 9", "agent_class=9"],
        ),
        (Box::new(VideoError::End { start: 1.0, end: 0.5 }), ["VideoRange::end = 0.5", "--end 0.5", "end 0.5", "end=0.5"]),
        (
            Box::new(PixelError::Stride { what: "frame", index: 2, stride: 10, width: 4, encoding: "RGB8", row: 12 }),
            ["frame 2: stride 10", "frame 2: row stride 10", "frame 2: stride_bytes 10", "frame 2: row stride 10"],
        ),
        (
            Box::new(vidm::gpu::SchedulePolicy::parse("fast").unwrap_err()),
            ["AdapterRequest::schedules 'fast'", "--schedules 'fast'", "options.schedules 'fast'", "schedules 'fast'"],
        ),
        (
            Box::new(FactorError::NoSegmenter),
            ["set FactorizerSettings::segmenter", "set --segmenter", "set options.segmenter", "set segmenter"],
        ),
        (
            Box::new(in_a_frame(FactorError::Limit(limits::pixels(Setting::Dilation, 1 << 20).unwrap_err()))),
            [
                "a.png: FactorizerSettings::dilation = 1048576",
                "a.png: --dilation 1048576",
                "a.png: options.dilation = 1048576",
                "a.png: dilation=1048576",
            ],
        ),
        (
            Box::new(RunFiles::new().input(Setting::Weights, &weights).output("env PNG", &weights).check().unwrap_err()),
            ["(FactorizerSettings::weights, an input)", "(--weights, an input)", "(options.weights, an input)", "(weights, an input)"],
        ),
    ];
    for (error, expected) in &table {
        for (words, expect) in [Words::Rust, Words::Cli, Words::C, Words::Python].into_iter().zip(expected) {
            let message = error.render(words);
            assert!(message.contains(expect), "{words:?}: {message:?} does not say {expect:?}");
        }
        assert_eq!(error.to_string(), error.render(Words::Rust), "Display is the Rust API's words");
    }
    // A batch summary keeps its failures as errors, worded when the summary is written.
    let failure = ClipFailure { clip: "c".into(), line: 1, error: std::sync::Arc::new(FactorError::Limit(limits::steps(0).unwrap_err())) };
    let summary = BatchSummary { failed: vec![failure], ..Default::default() };
    let json = temp_dir("worded").join("summary.json");
    summary.write_json(&json, Words::Python).unwrap();
    let text = std::fs::read_to_string(&json).unwrap();
    assert!(text.contains("\"error\": \"steps=0: must be at least 1"), "{text}");
}
