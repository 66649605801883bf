//! The `vidm` command line: parses arguments, calls the library, prints what it reports.

mod cli;

use clap::Parser;
use cli::args::{Failure, InpaintArgs, InpainterArgs, SegmenterArgs, VideoArgs};
use cli::commands::{Cli, Command};
use cli::progress::Progress;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use vidm::gpu::{AdapterRequest, Device};
use vidm::model::ModelConfig;
use vidm::pipeline::demo::synth::SynthOptions;
use vidm::pipeline::factor::batch::{check_whole_frames, read_frames_manifest, read_manifest, run_batch, ClipOutcome, Shard};
use vidm::pipeline::factor::pipeline::{run_pipeline, ClipJob};
use vidm::pipeline::factor::source::ClipInput;
use vidm::pipeline::factor::{context_gap, FactorError, Factorizer};
use vidm::pipeline::run_files::RunFiles;
use vidm::pipeline::segment::{segment_folder, SegmentSize, Segmenter};

fn inpaint(args: InpaintArgs) -> Result<(), Failure> {
    let (job, example_weights) = args.job()?;
    job.check()?;
    if example_weights {
        eprintln!("no --weights: running the bundled tiny example (random weights; the output is not a real inpainting)");
    }
    let mut bar = Progress::new("sampling", "steps", 10);
    let outcome = vidm::pipeline::inpaint::run(&job, &mut |d, t| bar.set(d, t))?;
    bar.finish();
    eprintln!("{}", outcome.weights);
    outcome.empty.iter().for_each(|n| eprintln!("{n}: the mask is empty, nothing to inpaint; the frame is written unchanged"));
    if let Some(report) = &outcome.report {
        eprint!("{report}");
    }
    outcome.written.iter().for_each(|p| println!("{}", p.display()));
    Ok(())
}

/// Fails before any work if an output folder or file could not be written.
fn check_outputs(dir: Option<&Path>, files: &[Option<&Path>]) -> Result<(), Failure> {
    if let Some(dir) = dir {
        vidm::pipeline::output::check_writable_dir(dir)?;
    }
    files.iter().flatten().try_for_each(|f| vidm::pipeline::output::check_writable(f))?;
    Ok(())
}

fn convert(input: &Path, output: &Path, config: Option<PathBuf>, half: bool) -> Result<(), Failure> {
    check_outputs(None, &[Some(output)])?;
    let mut files = RunFiles::new();
    files.input("input", input).output("output", output);
    config.iter().for_each(|c| _ = files.input("--config", c));
    files.check()?;
    let cfg = match config {
        Some(c) => ModelConfig::from_file(&c)?,
        None => match vidm::model::weights::open_weights(input)?.embedded_config() {
            Some(yaml) => ModelConfig::from_yaml(&yaml, &format!("{} (embedded config)", input.display()))?,
            None => ModelConfig::default_full(),
        },
    };
    let mut bar = Progress::new("converting", "tensors", 100);
    let started = std::time::Instant::now();
    let report = vidm::pipeline::convert::convert(input, output, &cfg, half, &mut |d, t| bar.set(d, t))?;
    bar.finish();
    let mb = |b: u64| b as f64 / 1e6;
    let (ema, dtype) = (if report.uses_ema { "EMA" } else { "raw" }, if half { "f16" } else { "f32" });
    eprintln!(
        "{}: {} tensors; wrote {} ({ema} U-Net, VQ, schedule buffers), {:.1} MB of {dtype} tensors, {:.1} MB file, in {:.2} s",
        input.display(),
        report.source_tensors,
        report.tensors,
        mb(report.tensor_bytes),
        mb(report.file_bytes),
        started.elapsed().as_secs_f64()
    );
    if half {
        let share = 100.0 * report.bytes_saved as f64 / (report.tensor_bytes + report.bytes_saved) as f64;
        eprintln!("--half saved {:.1} MB ({share:.0}% of the f32 size)", mb(report.bytes_saved));
    }
    if report.overflowed > 0 {
        eprintln!("warning: {} weights exceed the f16 range and became infinite", report.overflowed);
    }
    println!("{}", output.display());
    Ok(())
}

/// The factorizer of `args` (with the segmenter, if given), its adapter and inpainter printed.
fn factorizer(args: &InpainterArgs, baseline_by_default: bool, fps: Option<f64>, segmenter: &SegmenterArgs) -> Result<Factorizer, Failure> {
    let factorizer = args.factorizer(baseline_by_default, fps, segmenter.settings())?;
    if let Some(adapter) = factorizer.inpainter().adapter() {
        eprintln!("adapter: {adapter}");
    }
    eprintln!("inpainter: {}", factorizer.inpainter().describe());
    if let Some(segmenter) = factorizer.segmenter() {
        eprintln!("segmenter: {}, agent class(es) {:?}", segmenter.model().architecture(), segmenter.agent_classes());
    }
    Ok(factorizer)
}

/// The engine's report of what the factorizer ran since the last call (VIDM only).
fn print_report(factorizer: &mut Factorizer) {
    if let Some(report) = factorizer.take_report() {
        eprint!("{report}");
    }
}

fn factor(
    frames: &Path,
    masks: Option<PathBuf>,
    segmenter: &SegmenterArgs,
    out: &Path,
    fps: f64,
    args: &InpainterArgs,
) -> Result<(), Failure> {
    vidm::limits::fps(fps)?;
    let masks = segmenter.masks(masks)?;
    check_outputs(Some(out), &[])?;
    let job =
        ClipJob { name: String::new(), input: ClipInput { frames: frames.to_path_buf(), masks: masks.clone() }, out: out.to_path_buf() };
    job.files(false)?.extend(&args.model_files(segmenter)).check()?;
    let mut factorizer = factorizer(args, false, Some(fps), segmenter)?;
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
    eprintln!("{n} frames in {seconds:.2} s ({:.1} ms per frame)", 1e3 * seconds / n as f64);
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
fn factor_video(
    file: &Path,
    masks: Option<PathBuf>,
    segmenter: &SegmenterArgs,
    out: &Path,
    video: &VideoArgs,
    args: &InpainterArgs,
) -> Result<(), Failure> {
    video.check()?;
    let masks = segmenter.masks(masks)?;
    check_outputs(Some(out), &[])?;
    let mut factorizer = factorizer(args, false, video.fps, segmenter)?;
    let opts = video.pipeline(&factorizer, args.model_files(segmenter));
    let name = file.file_name().map_or_else(|| file.display().to_string(), |n| n.to_string_lossy().into_owned());
    let job = ClipJob { name, input: ClipInput { frames: file.to_path_buf(), masks }, out: out.to_path_buf() };
    let mut bar = Progress::new("factorizing", "frames", 50);
    let mut outcome = None;
    let throughput =
        run_pipeline(&mut factorizer, &[job], &opts, &mut |frames| bar.set(frames, frames), &mut |_, o| outcome = Some(o.clone()));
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

fn batch(
    manifest: &Path,
    shard: Shard,
    out: &Path,
    video: &VideoArgs,
    segmenter: &SegmenterArgs,
    args: &InpainterArgs,
) -> Result<(), Failure> {
    video.check()?;
    check_outputs(Some(out), &[])?;
    let summary_path = shard.summary_path(out);
    let mut run_files = args.model_files(segmenter);
    run_files.input("--manifest", manifest).output("batch summary", &summary_path).check()?;
    // With a segmenter the lines name frames alone.
    let entries = if segmenter.segmenter.is_some() { read_frames_manifest(manifest)? } else { read_manifest(manifest)? };
    let mine = shard.select(&entries);
    if args.full_frame() {
        check_whole_frames(manifest, &mine, &video.range(), video.out_video)?;
    }
    eprintln!("shard {shard}: {} of the manifest's {} clips", mine.len(), entries.len());
    let mut factorizer = factorizer(args, false, video.fps, segmenter)?;
    let mut bar = Progress::new("batch", "clips", 1);
    let (mut done, total) = (0, mine.len());
    let opts = video.pipeline(&factorizer, run_files);
    let (summary, throughput) = run_batch(&mut factorizer, &mine, shard, out, &opts, &mut |entry, outcome| {
        match outcome {
            ClipOutcome::Failed(e) => bar.println(&format!("failed: {} ({}:{}): {e}", entry.name, manifest.display(), entry.line)),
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
    summary.write_json(&summary_path)?;
    let (d, s, f) = (summary.done.len(), summary.skipped.len(), summary.failed.len());
    eprintln!("shard {shard}: {d} done, {s} skipped (already finished), {f} failed; summary {}", summary_path.display());
    for f in &summary.failed {
        eprintln!("  failed: {} ({}:{}): {}", f.clip, manifest.display(), f.line, f.error);
    }
    match f {
        0 => Ok(()),
        _ => Err(format!("{f} of the shard's {} clips failed (listed above)", mine.len()).into()),
    }
}

#[allow(clippy::too_many_arguments)]
fn segment(
    weights: &Path,
    frames: &Path,
    out: &Path,
    size: usize,
    agent_class: &[usize],
    dump: Option<&Path>,
    adapter: Option<String>,
) -> Result<(), Failure> {
    let gpu = vidm::gpu::Gpu::new(&AdapterRequest::from_arg_or_env(adapter))?;
    let mut segmenter = Segmenter::open(gpu.clone(), weights, SegmentSize { side: size, setting: "--size" }, agent_class)?;
    check_outputs(Some(out), &[dump])?;
    let files = vidm::pipeline::clip::list_images(frames, vidm::pipeline::clip::FRAME_EXTENSIONS)?;
    vidm::pipeline::segment::run_files(&files, out, dump).input("--weights", weights).check()?;
    eprintln!("adapter: {}", gpu.device.describe());
    let model = segmenter.model();
    eprintln!("{}: {} classes, agent class(es) {:?}", model.architecture(), model.classes(), segmenter.agent_classes());
    let started = std::time::Instant::now();
    let folder = segment_folder(&mut segmenter, frames)?;
    let (n, seconds) = (folder.names.len(), started.elapsed().as_secs_f64());
    eprintln!("{n} frames in {seconds:.2} s ({:.1} ms per frame)", 1e3 * seconds / n as f64);
    folder.write(out, segmenter.model().classes(), dump)?;
    println!("{}", out.display());
    Ok(())
}

fn eval(pred: &Path, gt: &Path, masks: &Path, json: Option<&Path>) -> Result<(), Failure> {
    check_outputs(None, &[json])?;
    if let Some(json) = json {
        use vidm::pipeline::clip::{list_images, FRAME_EXTENSIONS};
        let mut files = RunFiles::new();
        for (dir, role, extensions) in
            [(pred, "prediction", FRAME_EXTENSIONS), (gt, "ground truth", FRAME_EXTENSIONS), (masks, "mask", &["png"])]
        {
            files.inputs(role, list_images(dir, extensions)?);
        }
        files.output("--json", json).check()?;
    }
    let report = vidm::pipeline::eval::evaluate_dirs(pred, gt, masks)?;
    print!("{report}");
    if let Some(path) = json {
        report.write_json(path)?;
        println!("{}", path.display());
    }
    Ok(())
}

fn demo(out: &Path, frames: usize, scene_seed: u64, segmenter: &SegmenterArgs, args: &InpainterArgs) -> Result<(), Failure> {
    vidm::limits::Flags { demo_frames: Some(frames), ..Default::default() }.check()?;
    // The synthetic clip's ground-truth masks unless a segmenter makes them.
    let mut files = args.model_files(segmenter);
    vidm::pipeline::demo::outputs(&mut files, out, frames);
    check_outputs(Some(out), &[])?;
    files.check()?;
    let mut factorizer = factorizer(args, true, None, segmenter)?;
    let opts = SynthOptions { size: factorizer.inpainter().image_size().max(SynthOptions::default().size), frames, seed: scene_seed };
    let width = vidm::pipeline::demo::frame_width(factorizer.full_frame, opts.size);
    vidm::limits::clip(frames, width)?;
    eprintln!("synthetic clip: {frames} frames of {width}x{}, scene seed {scene_seed}", opts.size);
    let mut bar = Progress::new("factorizing", "work units", 10);
    let report = vidm::pipeline::demo::run_demo(&mut factorizer, &opts, out, &mut |d, t| bar.set(d, t))?;
    bar.finish();
    eprintln!("{frames} frames in {:.2} s ({:.1} ms per frame)", report.seconds, 1e3 * report.seconds / frames as f64);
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

fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Demo { out, frames, scene_seed, segmenter, inpainter } => demo(&out, frames, scene_seed, &segmenter, &inpainter),
        Command::Factor { frames, video_file, masks, segmenter, out, video, inpainter } => match (frames, video_file) {
            (None, Some(file)) if inpainter.full_frame() => Err(FactorError::WholeFramesFromFolders(file.display().to_string()).into()),
            (None, Some(file)) => factor_video(&file, masks, &segmenter, &out, &video, &inpainter),
            (Some(_), _) if video.video_only_flags() => Err("--start, --end, --every and --out-video take --video".into()),
            (Some(frames), _) => factor(&frames, masks, &segmenter, &out, video.folder_fps(), &inpainter),
            (None, None) => Err("give --frames DIR or --video FILE".into()),
        },
        Command::Segment { weights, frames, out, size, agent_class, dump, adapter } => {
            segment(&weights, &frames, &out, size, &agent_class, dump.as_deref(), adapter)
        }
        Command::Batch { manifest, segmenter, shard, out, video, inpainter } => {
            batch(&manifest, shard, &out, &video, &segmenter, &inpainter)
        }
        Command::Eval { pred, gt, masks, json } => eval(&pred, &gt, &masks, json.as_deref()),
        Command::Convert { input, output, config, half } => convert(&input, &output, config, half),
        Command::Bench(args) => Ok(vidm::bench::main(&args.into())?),
        Command::Info { weights: Some(weights), .. } => {
            println!("{}", vidm::model::parts::identify(vidm::model::weights::open_weights(&weights)?.as_ref()));
            Ok(())
        }
        Command::Info { adapter, all, plan: false, .. } => {
            let request = AdapterRequest::from_arg_or_env(adapter);
            let report = if all { vidm::gpu::adapters_report(&request)? } else { Device::new(&request)?.report() };
            print!("{report}");
            Ok(())
        }
        Command::Info { adapter, plan: true, config, batch, precision, .. } => {
            let cfg =
                if Path::new(&config).is_file() { ModelConfig::from_file(Path::new(&config))? } else { ModelConfig::preset(&config)? };
            let gpu = vidm::gpu::Gpu::new(&AdapterRequest::from_arg_or_env(adapter))?;
            println!("{config} on {}", gpu.device.describe());
            print!("{}", vidm::pipeline::plan::PartPlans::record(&gpu, &cfg, batch, precision)?.report());
            Ok(())
        }
        Command::Inpaint(args) => inpaint(args),
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
