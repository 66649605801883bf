//! The `vidm` command line: parses arguments, calls the library, prints what it reports.

mod cli;

use clap::Parser;
use cli::args::{Failure, InpaintArgs, InpainterArgs, SegmenterArgs};
use cli::check_outputs;
use cli::commands::{Cli, Command};
use cli::factor::{batch, demo, factor, factor_video};
use cli::progress::Progress;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use vidm::gpu::AdapterRequest;
use vidm::model::ModelConfig;
use vidm::pipeline::factor::FactorError;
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

fn convert(input: &Path, output: &Path, config: Option<PathBuf>, half: bool) -> Result<(), Failure> {
    check_outputs(None, &[Some(output)])?;
    let mut files = RunFiles::new();
    files.input("input", input).output("output", output);
    config.iter().for_each(|c| _ = files.input("--config", c));
    files.check()?;
    let cfg = match config {
        Some(c) => ModelConfig::from_file(&c)?,
        None => ModelConfig::of_weights(vidm::model::weights::open_weights(input)?.as_ref())?,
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
    let mut segmenter = Segmenter::open(
        gpu.clone(),
        weights,
        SegmentSize { side: size, setting: vidm::setting::Setting::SegmentCommandSize },
        agent_class,
    )?;
    check_outputs(Some(out), &[dump])?;
    let files = vidm::pipeline::clip::list_images(frames, vidm::pipeline::clip::FRAME_EXTENSIONS)?;
    vidm::pipeline::segment::run_files(&files, out, dump).input(vidm::setting::Setting::Weights, weights).check()?;
    eprintln!("adapter: {}", gpu.device.describe());
    let model = segmenter.model();
    eprintln!("{}: {} classes, agent class(es) {:?}", model.architecture(), model.classes(), segmenter.agent_classes());
    let started = std::time::Instant::now();
    let folder = segment_folder(&mut segmenter, frames)?;
    let (n, seconds) = (folder.names.len(), started.elapsed().as_secs_f64());
    cli::progress::print_frame_rate(n, seconds);
    folder.write(out, segmenter.model().classes(), dump)?;
    println!("{}", out.display());
    Ok(())
}

fn tune(segmenter: &SegmenterArgs, inpainter: &InpainterArgs, budget_s: f64, keep: bool, frames: &[[usize; 2]]) -> Result<(), Failure> {
    let settings = inpainter.tune_settings(segmenter.settings())?;
    // The bound first: on a slow adapter the full model's phase takes minutes.
    let budget_s = vidm::limits::tune_budget(budget_s)?;
    eprintln!("vidm tune: timing kernels for at most {budget_s} s (shapes past it keep their default), then saving the table");
    let factorizer = settings.tune(budget_s, !keep, frames)?;
    let built = factorizer.built().expect("built by the settings");
    eprintln!("{built}");
    if let (Some(gpu), Some(outcome)) = (factorizer.inpainter_gpu(), &built.tune) {
        outcome.report.failures.iter().for_each(|f| eprintln!("{f}"));
        print!("schedules on {}:\n{}", gpu.device.describe(), vidm::gpu::tune::choices_report(&gpu.tuner.choices()));
        if let Some(file) = &outcome.saved {
            println!("{}", file.display());
        }
    }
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
        Command::Tune { segmenter, inpainter, tune_budget, keep, frame_size } => {
            tune(&segmenter, &inpainter, tune_budget, keep, &frame_size)
        }
        Command::Bench(args) => Ok(vidm::bench::main(&args.into())?),
        Command::Info { weights: Some(weights), .. } => {
            println!("{}", vidm::model::parts::identify(vidm::model::weights::open_weights(&weights)?.as_ref()));
            Ok(())
        }
        Command::Info { adapter, all, plan: false, .. } => {
            let request = AdapterRequest::from_arg_or_env(adapter);
            let report = if all { vidm::gpu::adapters_report(&request)? } else { vidm::gpu::Gpu::new(&request)?.report() };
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
    // The library's notes (`log`) on stderr as `vidm: ...`: warnings by default, RUST_LOG for more.
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn"))
        .format(|out, record| {
            use std::io::Write;
            writeln!(out, "vidm: {}", record.args())
        })
        .init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
