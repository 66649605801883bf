//! Video in and out through FFmpeg: a synthetic clip (the demo's generator) encoded to H.264 by the
//! writer, decoded back, factorized as a stream (the temporal baseline, small frames) and checked
//! against the whole-clip path; `--out-video` decoded back; truncated, audio-only and foreign files.
//!
//! Needs the `ffmpeg` program (Debian: `apt-get install ffmpeg`). Without it the tests say so and
//! pass, unless VIDM_REQUIRE_FFMPEG is set (as `.ci/run` sets it), where they fail.

use crate::common::*;
use std::path::{Path, PathBuf};
use vidm::gpu::AdapterRequest;
use vidm::pipeline::demo::synth::{SynthClip, SynthOptions};
use vidm::pipeline::factor::pipeline::{run_pipeline, ClipDone, ClipJob, PipelineOptions};
use vidm::pipeline::factor::source::{ClipInput, ReadOptions};
use vidm::pipeline::factor::temporal::TemporalInpainter;
use vidm::pipeline::factor::Factorizer;
use vidm::pipeline::image::Rgb8;
use vidm::pipeline::preprocess::load_frame;
use vidm::pipeline::video::{VideoError, VideoRange, VideoReader, VideoWriter};

const SIZE: usize = 48;
const FRAMES: usize = 10;

fn have_ffmpeg() -> bool {
    let found = std::process::Command::new("ffmpeg").arg("-version").output().is_ok_and(|o| o.status.success());
    if !found {
        assert!(std::env::var_os("VIDM_REQUIRE_FFMPEG").is_none(), "VIDM_REQUIRE_FFMPEG is set but `ffmpeg` does not run");
        eprintln!("note: no `ffmpeg` program: the video tests are skipped (apt-get install ffmpeg)");
    }
    found
}

/// The synthetic clip (80x64 frames, so the crop matters) as `raw.mp4` and `masks.mp4` at its 5 fps.
fn write_clip(dir: &Path, seed: u64) -> (PathBuf, PathBuf, SynthClip) {
    let synth = SynthClip::generate(&SynthOptions { size: 80, frames: FRAMES, seed });
    let crop = |img: &Rgb8| Rgb8 { width: 80, height: 64, data: img.data[8 * 80 * 3..72 * 80 * 3].to_vec() };
    let (raw, masks) = (dir.join("raw.mp4"), dir.join("masks.mp4"));
    for (path, images) in [(&raw, &synth.raw), (&masks, &synth.masks)] {
        let mut writer = VideoWriter::create(path, 80, 64, synth.fps).unwrap();
        images.iter().for_each(|img| writer.write(&crop(img)).unwrap());
        writer.finish().unwrap();
    }
    (raw, masks, synth)
}

fn read_all(path: &Path, range: &VideoRange, grey: bool) -> Result<(f64, Vec<(usize, Rgb8)>), VideoError> {
    let mut reader = VideoReader::open(path, range, grey)?;
    let fps = reader.info().fps;
    let mut frames = Vec::new();
    while let Some(f) = reader.next_frame()? {
        frames.push(f);
    }
    Ok((fps, frames))
}

fn psnr(a: &Rgb8, b: &Rgb8) -> f64 {
    let mse = a.data.iter().zip(&b.data).map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2)).sum::<f64>() / a.data.len() as f64;
    10.0 * (255.0 * 255.0 / mse.max(1e-12)).log10()
}

fn factorizer() -> Factorizer {
    Factorizer::new(Box::new(TemporalInpainter::new(&AdapterRequest::from_arg_or_env(None), SIZE).unwrap()))
}

fn options(factorizer: &Factorizer, range: VideoRange, out_video: bool) -> PipelineOptions {
    let read = ReadOptions { range, fps: None, folder_fps: 30.0, size: SIZE, dilation: factorizer.dilation };
    PipelineOptions { read, out_video, run_files: Default::default() }
}

/// Runs one clip through the pipeline; its outcome.
fn run_one(factorizer: &mut Factorizer, input: ClipInput, out: &Path, opts: &PipelineOptions) -> Result<ClipDone, String> {
    let job = ClipJob { name: "clip".into(), input, out: out.to_path_buf() };
    let mut outcome = None;
    run_pipeline(factorizer, &[job], opts, &mut |_| {}, &mut |_, o| outcome = Some(o.map_err(|e| e.to_string())));
    outcome.expect("one outcome per clip")
}

#[test]
fn a_video_decodes_factorizes_and_writes_videos() {
    if !have_ffmpeg() {
        return;
    }
    let dir = temp_dir("video");
    let (raw, masks, synth) = write_clip(&dir, 3);
    // The writer's H.264 decodes back to the clip's frames, rate and count.
    let (fps, decoded) = read_all(&raw, &VideoRange::default(), false).unwrap();
    assert_eq!((fps, decoded.len()), (synth.fps, FRAMES));
    let source = |i: usize| Rgb8 { width: 80, height: 64, data: synth.raw[i].data[8 * 80 * 3..72 * 80 * 3].to_vec() };
    for (i, frame) in &decoded {
        assert_eq!((frame.width, frame.height), (80, 64));
        // H.264 at CRF 18 with 4:2:0 chroma on this texture: about 29 dB, and it is this frame, not the one before.
        let own = psnr(frame, &source(*i));
        assert!(own > 25.0 && (*i == 0 || own > psnr(frame, &source(i - 1)) + 3.0), "frame {i}: PSNR {own:.1} dB");
    }
    let (_, decoded_masks) = read_all(&masks, &VideoRange::default(), true).unwrap();

    // Streamed through the pipeline, with both videos written.
    let mut factorizer = factorizer();
    let out = dir.join("out");
    let opts = options(&factorizer, VideoRange::default(), true);
    let done = run_one(&mut factorizer, ClipInput { frames: raw.clone(), masks: Some(masks.clone()) }, &out, &opts).unwrap();
    assert_eq!((done.frames, done.fps), (FRAMES, synth.fps));
    assert_eq!(done.videos, vec![out.join("env.mp4"), out.join("grid.mp4")]);
    let points = std::fs::read_to_string(out.join("points.csv")).unwrap();
    assert_eq!(points.lines().count(), FRAMES + 1);
    // 5 fps: context frames round(0.72 * 5) = 4 apart, frame 0 standing in before the start.
    assert!(points.contains("frame_000009,") && points.contains("frame_000001 frame_000005"), "{points}");

    // The same as the whole clip at once (decoded frames in memory, `factorize_clip`).
    let names: Vec<String> = (0..FRAMES).map(|i| format!("frame_{i:06}")).collect();
    let frames: Vec<Rgb8> = decoded.into_iter().map(|(_, f)| f).collect();
    let mask_images: Vec<Rgb8> = decoded_masks.into_iter().map(|(_, m)| m).collect();
    let clip = factorizer.clip_from_images(names.clone(), &frames, &mask_images).unwrap();
    let whole = factorizer.factorize_clip(&clip, synth.fps, &mut |_, _| {}).unwrap();
    for (name, f) in names.iter().zip(&whole) {
        assert_eq!(load_frame(out.join("env").join(format!("{name}.png"))).unwrap(), f.env, "{name}");
    }

    // env.mp4 and grid.mp4 decode back: every frame, the clip's rate, env close to the PNGs.
    let (fps, env) = read_all(&out.join("env.mp4"), &VideoRange::default(), false).unwrap();
    assert_eq!((fps, env.len(), env[0].1.width, env[0].1.height), (synth.fps, FRAMES, SIZE, SIZE));
    for ((_, got), want) in env.iter().zip(&whole) {
        assert!(psnr(got, &want.env) > 25.0, "env.mp4 PSNR {:.1} dB", psnr(got, &want.env));
    }
    let (_, grid) = read_all(&out.join("grid.mp4"), &VideoRange::default(), false).unwrap();
    let grid_png = load_frame(out.join("grid").join("frame_000000.png")).unwrap();
    assert_eq!((grid.len(), grid[0].1.width, grid[0].1.height), (FRAMES, grid_png.width, grid_png.height + grid_png.height % 2));
    no_partial_files(&out);

    // --start/--end/--every: 0.3 s to 1.5 s at 5 fps are frames 2..=7 (6 of them), every 2nd kept.
    let range = VideoRange { start: 0.3, end: Some(1.5), every: 2 };
    let (_, part) = read_all(&raw, &range, false).unwrap();
    assert_eq!(part.iter().map(|(i, _)| *i).collect::<Vec<_>>(), vec![0, 2, 4]);
    assert!(psnr(&part[1].1, &frames[4]) > 40.0, "the range's frame 2 is the video's frame 4");
    let out_part = dir.join("part");
    let opts = options(&factorizer, range, false);
    let e = run_one(&mut factorizer, ClipInput { frames: raw.clone(), masks: Some(masks.clone()) }, &out_part, &opts).unwrap_err();
    assert!(e.contains("raw.mp4: 3 frame(s)") && e.contains("needs at least 4"), "{e}");
    let opts = options(&factorizer, VideoRange { start: 0.3, end: Some(1.5), every: 1 }, false);
    let done = run_one(&mut factorizer, ClipInput { frames: raw, masks: Some(masks) }, &out_part, &opts).unwrap();
    assert_eq!((done.frames, done.fps), (6, synth.fps));
}

#[test]
fn broken_videos_are_named_errors() {
    if !have_ffmpeg() {
        return;
    }
    let dir = temp_dir("video-errors");
    let (raw, masks, _) = write_clip(&dir, 4);
    let bytes = std::fs::read(&raw).unwrap();
    let truncated = dir.join("truncated.mp4");
    std::fs::write(&truncated, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let text = dir.join("notes.mp4");
    std::fs::write(&text, "not a video\n").unwrap();
    let audio = dir.join("tone.mp4");
    let made = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-y", "-f", "lavfi", "-i", "sine=frequency=440:duration=1", s(&audio)])
        .status()
        .unwrap();
    assert!(made.success());

    let all = VideoRange::default();
    let e = read_all(&truncated, &all, false).unwrap_err();
    assert!(matches!(e, VideoError::Corrupt { .. }) && e.to_string().contains("truncated.mp4"), "{e}");
    let e = read_all(&text, &all, false).unwrap_err();
    assert!(matches!(e, VideoError::Unreadable { .. }) && e.to_string().contains("notes.mp4"), "{e}");
    let e = read_all(&audio, &all, false).unwrap_err();
    assert!(e.to_string().contains("tone.mp4: no video stream") && e.to_string().contains("audio"), "{e}");
    let e = read_all(&dir.join("missing.mp4"), &all, false).unwrap_err();
    assert!(e.to_string().contains("missing.mp4: cannot read"), "{e}");
    let e = read_all(&raw, &VideoRange { start: 5.0, end: None, every: 1 }, false).unwrap_err();
    assert!(matches!(e, VideoError::NoFrames { .. }), "{e}");
    assert!(read_all(&raw, &VideoRange { start: 1.0, end: Some(0.5), every: 1 }, false)
        .unwrap_err()
        .to_string()
        .contains("VideoRange::end = 0.5"));

    // In the pipeline: the clip fails by name, leaving no points.csv and no video.
    let mut factorizer = factorizer();
    let opts = options(&factorizer, all.clone(), true);
    for (video, name) in [(&truncated, "truncated.mp4"), (&text, "notes.mp4"), (&audio, "tone.mp4")] {
        let out = dir.join(format!("out-{name}"));
        let e = run_one(&mut factorizer, ClipInput { frames: video.clone(), masks: Some(masks.clone()) }, &out, &opts).unwrap_err();
        assert!(e.contains(name), "{e}");
        assert!(!out.join("points.csv").exists() && !out.join("env.mp4").exists(), "{e}");
    }
    // A masks video shorter than the video.
    let short = dir.join("short-masks.mp4");
    let (_, masks_frames) = read_all(&masks, &all, true).unwrap();
    let mut writer = VideoWriter::create(&short, 80, 64, 5.0).unwrap();
    masks_frames.iter().take(6).for_each(|(_, m)| writer.write(m).unwrap());
    writer.finish().unwrap();
    let out = dir.join("out-short");
    let e = run_one(&mut factorizer, ClipInput { frames: raw.clone(), masks: Some(short) }, &out, &opts).unwrap_err();
    assert!(e.contains("short-masks.mp4") && e.contains("end before frame 6"), "{e}");
    no_partial_files(&dir);
}

#[test]
fn cli_factor_video_and_batch_of_videos_and_folders() {
    if !have_ffmpeg() {
        return;
    }
    let dir = temp_dir("video-cli");
    let (raw, masks, synth) = write_clip(&dir, 5);
    let out = dir.join("out");
    let base = ["--inpainter", "temporal", "--size", "32"];
    let mut args = vec!["factor", "--video", s(&raw), "--masks", s(&masks), "--out", s(&out), "--every", "2", "--out-video"];
    args.extend(base);
    let (ok, log) = vidm(&args);
    assert!(ok, "{log}");
    assert!(log.contains("5 frames at 2.500 fps") && log.contains("frames/h") && log.contains("decode/prepare"), "{log}");
    assert!(out.join("env.mp4").is_file() && out.join("grid.mp4").is_file());
    let (ok, log) = vidm(&["factor", "--frames", s(&dir), "--masks", s(&dir), "--out", s(&out), "--every", "2"]);
    assert!(!ok && log.contains("take --video"), "{log}");

    // A manifest of a video with its masks video, one with a mask folder, and a text file.
    let mask_dir = dir.join("mask-pngs");
    for (i, (_, m)) in read_all(&masks, &VideoRange::default(), true).unwrap().1.iter().enumerate() {
        vidm::pipeline::output::save_png(&mask_dir.join(format!("{i:04}.png")), m).unwrap();
    }
    std::fs::write(dir.join("bad.mp4"), "text").unwrap();
    let manifest = dir.join("clips.txt");
    std::fs::write(&manifest, "raw.mp4 masks.mp4 a\nraw.mp4 mask-pngs b\nbad.mp4 masks.mp4 c\nraw.mp4 missing-masks.mp4 d\n").unwrap();
    let batch_out = dir.join("batch");
    let mut args = vec!["batch", "--manifest", s(&manifest), "--out", s(&batch_out)];
    args.extend(base);
    let (ok, log) = vidm(&args);
    assert!(!ok && log.contains("2 done, 0 skipped (already finished), 2 failed"), "{log}");
    assert!(log.contains("bad.mp4") && log.contains("missing-masks.mp4"), "{log}");
    assert!(log.contains("2 clips, 20 frames") && log.contains("clips/h"), "{log}");
    for clip in ["a", "b"] {
        assert_eq!(std::fs::read_dir(batch_out.join(clip).join("env")).unwrap().count(), synth.raw.len());
    }
    assert_eq!(std::fs::read(batch_out.join("a/points.csv")).unwrap(), std::fs::read(batch_out.join("b/points.csv")).unwrap());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(batch_out.join("batch-shard-0-of-1.json")).unwrap()).unwrap();
    assert_eq!((summary["throughput"]["clips"].as_u64(), summary["throughput"]["frames"].as_u64()), (Some(2), Some(20)));
}

// --- issue 20 ---

/// Runs the `vidm` binary in `dir` (so paths may be given relative, as a user types them).
fn vidm_in(dir: &Path, args: &[&str]) -> (bool, String) {
    let out = crate::common::vidm_command().current_dir(dir).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout))
}

/// `frames` as a video at `path`.
fn write_video(path: &Path, frames: &[(usize, Rgb8)], fps: f64) {
    let mut writer = VideoWriter::create(path, frames[0].1.width, frames[0].1.height, fps).unwrap();
    frames.iter().for_each(|(_, f)| writer.write(f).unwrap());
    writer.finish().unwrap();
}

/// A local TCP port that counts the connections made to it (each closed at once).
fn counting_listener() -> (u16, std::sync::Arc<std::sync::atomic::AtomicUsize>) {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let accepted = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let count = accepted.clone();
    std::thread::spawn(move || {
        for stream in listener.incoming() {
            count.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            drop(stream);
        }
    });
    (port, accepted)
}

#[test]
fn paths_reach_ffmpeg_as_local_files_only() {
    if !have_ffmpeg() {
        return;
    }
    let dir = temp_dir("video-paths");
    let (raw, masks, synth) = write_clip(&dir, 6);
    let base = ["--inpainter", "temporal", "--size", "32"];
    let factor = |video: &str, masks: &str, out: &str, extra: &[&str]| {
        vidm_in(&dir, &[&["factor", "--video", video, "--masks", masks, "--out", out], extra, &base[..]].concat())
    };

    // `concat:raw.mp4` is a local file of 6 frames (with its 6 masks), not the protocol reading raw.mp4's 10.
    let all = VideoRange::default();
    let (_, frames) = read_all(&raw, &all, false).unwrap();
    let (_, mask_frames) = read_all(&masks, &all, true).unwrap();
    write_video(&dir.join("concat:raw.mp4"), &frames[..6], synth.fps);
    write_video(&dir.join("concat:masks.mp4"), &mask_frames[..6], synth.fps);
    let (ok, log) = factor("concat:raw.mp4", "concat:masks.mp4", "out-concat", &[]);
    assert!(ok && log.contains("concat:raw.mp4: 6 frames at"), "{log}");
    let (ok, log) = factor("concat:gone.mp4", "masks.mp4", "out-gone", &[]);
    assert!(!ok && log.contains("concat:gone.mp4: cannot read: No such file"), "{log}");

    // A colon in a real file's name, and a file named like an option.
    std::fs::copy(&raw, dir.join("a:b.mp4")).unwrap();
    std::fs::copy(&raw, dir.join("-y.mp4")).unwrap();
    let (ok, log) = factor("a:b.mp4", "masks.mp4", "out-colon", &[]);
    assert!(ok && log.contains("a:b.mp4: 10 frames at"), "{log}");
    // An output folder named like an option: the videos are written there, not read as flags.
    let (ok, log) =
        vidm_in(&dir, &[&["factor", "--video=-y.mp4", "--masks", "masks.mp4", "--out=-v20", "--out-video"], &base[..]].concat());
    assert!(ok && log.contains("-y.mp4: 10 frames at"), "{log}");
    for video in ["env.mp4", "grid.mp4"] {
        let (_, decoded) = read_all(&dir.join("-v20").join(video), &all, false).unwrap();
        assert_eq!(decoded.len(), FRAMES, "{video}");
    }

    // `http://127.0.0.1:<port>/x.mp4` where a folder `http:` holds that path: the local file, and
    // no connection to the port, from the command line or a manifest line.
    let (port, accepted) = counting_listener();
    let url = format!("http://127.0.0.1:{port}/x.mp4");
    std::fs::create_dir_all(dir.join(format!("http:/127.0.0.1:{port}"))).unwrap();
    std::fs::copy(&raw, dir.join(format!("http:/127.0.0.1:{port}/x.mp4"))).unwrap();
    let (ok, log) = factor(&url, "masks.mp4", "out-http", &[]);
    assert!(ok && log.contains("x.mp4: 10 frames at"), "{log}");
    let gone = format!("http://127.0.0.1:{port}/gone.mp4");
    let (ok, log) = factor(&gone, "masks.mp4", "out-http-gone", &[]);
    assert!(!ok && log.contains(&format!("{gone}: cannot read: No such file")), "{log}");
    std::fs::write(dir.join("clips.txt"), format!("{url} masks.mp4 web\n{gone} masks.mp4 gone\n")).unwrap();
    let (ok, log) = vidm_in(&dir, &[&["batch", "--manifest", "clips.txt", "--out", "batch"], &base[..]].concat());
    assert!(!ok && log.contains("1 done, 0 skipped (already finished), 1 failed") && log.contains("gone.mp4: cannot read"), "{log}");
    assert_eq!(accepted.load(std::sync::atomic::Ordering::SeqCst), 0, "ffmpeg connected to the port");
}

#[test]
fn flags_the_run_would_ignore_are_refused_before_any_work() {
    if !have_ffmpeg() {
        return;
    }
    let dir = temp_dir("video-ignored-flags");
    let (raw, masks, _) = write_clip(&dir, 7);
    let all = VideoRange::default();
    for (video, sub, grey) in [(&raw, "raw", false), (&masks, "masks", true)] {
        for (i, frame) in read_all(video, &all, grey).unwrap().1 {
            vidm::pipeline::output::save_png(&dir.join("pngs").join(sub).join(format!("{i:04}.png")), &frame).unwrap();
        }
    }
    let base = ["--inpainter", "temporal", "--size", "32"];
    let run = |args: &[&str]| vidm_in(&dir, &[args, &base[..]].concat());

    // --out-video of a frame folder: refused, nothing written.
    let (ok, log) = run(&["factor", "--frames", "pngs/raw", "--masks", "pngs/masks", "--out", "out-frames", "--out-video"]);
    assert!(!ok && log.contains("--out-video") && log.contains("take --video"), "{log}");
    assert!(!dir.join("out-frames").exists(), "{log}");

    // --full-frame of a video: refused naming both flags and what to do, nothing written.
    let (ok, log) = run(&["factor", "--video", "raw.mp4", "--masks", "masks.mp4", "--out", "out-full", "--full-frame"]);
    assert!(!ok && log.contains("--full-frame") && log.contains("--video") && log.contains("extract"), "{log}");
    assert!(!dir.join("out-full").exists(), "{log}");

    // batch --full-frame: a video line, or a video-only flag, refused before the first clip.
    std::fs::write(dir.join("clips.txt"), "pngs/raw pngs/masks folder\nraw.mp4 masks.mp4 video\n").unwrap();
    let (ok, log) = run(&["batch", "--manifest", "clips.txt", "--out", "batch", "--full-frame"]);
    assert!(!ok && log.contains("clips.txt:2") && log.contains("--full-frame") && log.contains("extract"), "{log}");
    assert!(!dir.join("batch").join("folder").exists(), "{log}");
    std::fs::write(dir.join("folders.txt"), "pngs/raw pngs/masks folder\n").unwrap();
    let (ok, log) = run(&["batch", "--manifest", "folders.txt", "--out", "batch", "--full-frame", "--out-video"]);
    assert!(!ok && log.contains("--out-video") && log.contains("--full-frame"), "{log}");
    assert!(!dir.join("batch").join("folder").exists(), "{log}");
    let (ok, log) = run(&["batch", "--manifest", "folders.txt", "--out", "batch", "--full-frame"]);
    assert!(ok && log.contains("1 done"), "{log}");

    // The library's pipeline streams cropped frames: a whole-frame factorizer is refused by name.
    let mut factorizer = factorizer();
    factorizer.full_frame = true;
    let opts = options(&factorizer, all, false);
    let e = run_one(&mut factorizer, ClipInput { frames: raw, masks: Some(masks) }, &dir.join("out-lib"), &opts).unwrap_err();
    assert!(e.contains("FactorizerSettings::full_frame") && e.contains("raw.mp4"), "{e}");
    assert!(!dir.join("out-lib").join("points.csv").exists());
}
