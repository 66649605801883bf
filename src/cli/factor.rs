//! The factorization commands (`factor`, `factor --video`, `batch`, `demo`): each converts its flags
//! into the library's settings, builds the factorizer through them and prints what it reports.

use super::args::{Failure, InpainterArgs, SegmenterArgs, VideoArgs};
use super::check_outputs;
use super::progress::{print_frame_rate, Progress};
use std::path::{Path, PathBuf};
use vidm::pipeline::demo::synth::SynthOptions;
use vidm::pipeline::factor::batch::{check_whole_frames, read_frames_manifest, read_manifest, run_batch, ClipOutcome, Shard};
use vidm::pipeline::factor::pipeline::{run_pipeline, ClipJob};
use vidm::pipeline::factor::settings::FactorizerSettings;
use vidm::pipeline::factor::{context_gap, Factorizer};
use vidm::setting::{Worded, Words};

/// The settings `args` ask for (with the segmenter, if given), checked; nothing is opened yet.
fn settings(
    args: &InpainterArgs,
    baseline_by_default: bool,
    fps: Option<f64>,
    segmenter: &SegmenterArgs,
) -> Result<FactorizerSettings, Failure> {
    let settings = args.settings(baseline_by_default, fps, segmenter.settings())?;
    settings.check()?;
    Ok(settings)
}

/// The factorizer `settings` describe, its adapter and inpainter printed.
fn factorizer(settings: &FactorizerSettings) -> Result<Factorizer, Failure> {
    let factorizer = settings.build()?;
    if let Some(adapter) = factorizer.inpainter().adapter() {
        eprintln!("adapter: {adapter}");
    }
    eprintln!("inpainter: {}", factorizer.inpainter().describe());
    if let Some(segmenter) = factorizer.segmenter() {
        eprintln!("segmenter: {}, agent class(es) {:?}", segmenter.model().architecture(), segmenter.agent_classes());
    }
    if let Some(built) = factorizer.built() {
        eprintln!("{built}");
    }
    Ok(factorizer)
}

/// The engine's report of what the factorizer ran since the last call (VIDM only).
fn print_report(factorizer: &mut Factorizer) {
    if let Some(report) = factorizer.take_report() {
        eprint!("{report}");
    }
}

pub fn factor(
    frames: &Path,
    masks: Option<PathBuf>,
    segmenter: &SegmenterArgs,
    out: &Path,
    fps: f64,
    args: &InpainterArgs,
) -> Result<(), Failure> {
    let settings = settings(args, false, Some(fps), segmenter)?;
    let input = segmenter.clip_input(frames, masks)?;
    check_outputs(Some(out), &[])?;
    let masks = input.masks.clone();
    let job = ClipJob { name: String::new(), input, out: out.to_path_buf() };
    job.files(false)?.extend(&settings.model_files()).check()?;
    let mut factorizer = factorizer(&settings)?;
    let clip = match masks {
        Some(masks) => factorizer.load_clip(frames, &masks)?,
        None => factorizer.load_frames(frames)?,
    };
    let n = clip.len();
    if factorizer.frames_per_sample() == 1 {
        eprintln!("{n} frames, each inpainted on its own (no context)");
    } else if n == factorizer.frames_per_sample() {
        eprintln!("{n} frames: one sample, each frame inpainted with the other {} as context", n - 1);
    } else {
        eprintln!("{n} frames at {fps} fps: context frames {} apart, frame 0 standing in before the start", context_gap(fps));
    }
    let mut bar = Progress::new("factorizing", "work units", 10);
    let started = std::time::Instant::now();
    let factored = factorizer.factorize_clip(&clip, fps, &mut |d, t| bar.set(d, t))?;
    bar.finish();
    let seconds = started.elapsed().as_secs_f64();
    print_frame_rate(n, seconds);
    print_report(&mut factorizer);
    for f in factored.iter().filter_map(|f| f.notice().map(|n| (f.target(), n))) {
        eprintln!("{}: {}", clip.names[f.0], f.1);
    }
    let inpainter = factorizer.inpainter();
    vidm::pipeline::factor::export::write_factored(out, &clip, &factored, inpainter.name(), &inpainter.describe())?;
    println!("{}", out.display());
    Ok(())
}

/// `vidm factor --video`: the video streamed through the pipeline (decoding, inpainting and writing
/// overlapping), never held whole.
pub fn factor_video(
    file: &Path,
    masks: Option<PathBuf>,
    segmenter: &SegmenterArgs,
    out: &Path,
    video: &VideoArgs,
    args: &InpainterArgs,
) -> Result<(), Failure> {
    video.check()?;
    let settings = settings(args, false, video.fps, segmenter)?;
    let input = segmenter.clip_input(file, masks)?;
    check_outputs(Some(out), &[])?;
    let mut factorizer = factorizer(&settings)?;
    let opts = video.pipeline(&factorizer, settings.model_files())?;
    let name = file.file_name().map_or_else(|| file.display().to_string(), |n| n.to_string_lossy().into_owned());
    let job = ClipJob { name, input, out: out.to_path_buf() };
    let mut bar = Progress::new("factorizing", "frames", 50);
    let mut outcome = None;
    let throughput = run_pipeline(&mut factorizer, &[job], &opts, &mut |frames| bar.set(frames, frames), &mut |_, o| {
        outcome = Some(o.map_err(|e| e.render(Words::Cli)))
    });
    bar.finish();
    let done = outcome.ok_or("the pipeline reported nothing")??;
    eprintln!("{}: {} frames at {:.3} fps, context frames {} apart", file.display(), done.frames, done.fps, context_gap(done.fps));
    print_report(&mut factorizer);
    eprint!("{throughput}");
    done.notices.iter().for_each(|n| eprintln!("{n}"));
    println!("{}", out.display());
    done.videos.iter().for_each(|v| println!("{}", v.display()));
    Ok(())
}

pub fn batch(
    manifest: &Path,
    shard: Shard,
    out: &Path,
    video: &VideoArgs,
    segmenter: &SegmenterArgs,
    args: &InpainterArgs,
) -> Result<(), Failure> {
    video.check()?;
    let settings = settings(args, false, video.fps, segmenter)?;
    check_outputs(Some(out), &[])?;
    let summary_path = shard.summary_path(out);
    let mut run_files = settings.model_files();
    run_files.input("--manifest", manifest).output("batch summary", &summary_path).check()?;
    // With a segmenter the lines name frames alone.
    let entries = if segmenter.segmenter.is_some() { read_frames_manifest(manifest)? } else { read_manifest(manifest)? };
    let mine = shard.select(&entries);
    if args.full_frame() {
        check_whole_frames(manifest, &mine, &video.range(), video.out_video)?;
    }
    eprintln!("shard {shard}: {} of the manifest's {} clips", mine.len(), entries.len());
    let mut factorizer = factorizer(&settings)?;
    let mut bar = Progress::new("batch", "clips", 1);
    let (mut done, total) = (0, mine.len());
    let opts = video.pipeline(&factorizer, run_files)?;
    let (summary, throughput) = run_batch(&mut factorizer, &mine, shard, out, &opts, &mut |entry, outcome| {
        match outcome {
            ClipOutcome::Failed(e) => {
                bar.println(&format!("failed: {} ({}:{}): {}", entry.name, manifest.display(), entry.line, e.render(Words::Cli)))
            }
            ClipOutcome::Done { notices, .. } => notices.iter().for_each(|n| bar.println(&format!("{}: {n}", entry.name))),
            ClipOutcome::Skipped => {}
        }
        bar.message(&entry.name);
        done += 1;
        bar.set(done, total);
    });
    bar.finish();
    print_report(&mut factorizer);
    eprint!("{throughput}");
    summary.write_json(&summary_path, Words::Cli)?;
    let (d, s, f) = (summary.done.len(), summary.skipped.len(), summary.failed.len());
    eprintln!("shard {shard}: {d} done, {s} skipped (already finished), {f} failed; summary {}", summary_path.display());
    for f in &summary.failed {
        eprintln!("  failed: {} ({}:{}): {}", f.clip, manifest.display(), f.line, f.error.render(Words::Cli));
    }
    match f {
        0 => Ok(()),
        _ => Err(format!("{f} of the shard's {} clips failed (listed above)", mine.len()).into()),
    }
}

pub fn demo(out: &Path, frames: usize, scene_seed: u64, segmenter: &SegmenterArgs, args: &InpainterArgs) -> Result<(), Failure> {
    vidm::limits::Flags { demo_frames: Some(frames), ..Default::default() }.check()?;
    // The synthetic clip's ground-truth masks unless a segmenter makes them.
    let settings = settings(args, true, None, segmenter)?;
    let mut files = settings.model_files();
    vidm::pipeline::demo::outputs(&mut files, out, frames);
    check_outputs(Some(out), &[])?;
    files.check()?;
    let mut factorizer = factorizer(&settings)?;
    let opts = SynthOptions { size: factorizer.inpainter().image_size().max(SynthOptions::default().size), frames, seed: scene_seed };
    let width = vidm::pipeline::demo::frame_width(factorizer.full_frame, opts.size);
    eprintln!("synthetic clip: {frames} frames of {width}x{}, scene seed {scene_seed}", opts.size);
    let mut bar = Progress::new("factorizing", "work units", 10);
    let report = vidm::pipeline::demo::run_demo(&mut factorizer, &opts, out, &mut |d, t| bar.set(d, t))?;
    bar.finish();
    print_frame_rate(frames, report.seconds);
    print_report(&mut factorizer);
    print!("{}", report.eval);
    let m = &report.eval.mean;
    let show = |v: Option<f64>, digits: usize| v.map_or("-".to_string(), |v| format!("{v:.digits$}"));
    let (pm, sm) = (show(m.psnr_masked, 2), show(m.ssim_masked, 4));
    let name = factorizer.inpainter().describe();
    println!("{name}: inside the masks PSNR {pm} dB, SSIM {sm}; whole frames PSNR {:.2} dB, SSIM {:.4}", m.psnr, m.ssim);
    println!("{}", report.overview.display());
    println!("{}", report.metrics.display());
    Ok(())
}
