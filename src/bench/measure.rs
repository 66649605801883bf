//! Timing the rows: warm-up and timed runs within a budget, GPU timestamps where the adapter has
//! them, the rates the rows are compared with: the adapter's arithmetic and streaming peaks, and
//! the engine's best GEMM and streaming rates.

use super::report::{num, utc, Report, Row};
use super::timing::{ms, row, sample, Samples};
use super::{plan, BenchError, BenchOptions, Case, Kernel, Planned, UnetCase, VqCase};
use crate::gpu::{Gpu, Program};
use crate::model::ModelConfig;
use crate::pipeline::{Engine, EngineError, EngineOptions};
use crate::sampler::NoiseInput;
use std::time::{Duration, Instant};

fn has_timestamps(gpu: &Gpu) -> bool {
    gpu.device.features.contains(wgpu::Features::TIMESTAMP_QUERY)
}

/// Wall time of one profiled (or plain) run and, with timestamps, its summed dispatch GPU time.
fn time_program(gpu: &Gpu, program: &Program, s: &mut Samples) -> Result<(), BenchError> {
    let t0 = Instant::now();
    let profile = program.profile(gpu)?;
    if profile.is_none() {
        program.run(gpu)?;
    }
    s.wall.push(ms(t0.elapsed()));
    s.gpu.extend(profile.map(|p| p.iter().map(|d| d.1).sum::<f64>()));
    Ok(())
}

/// A peak row's runs (`vidm bench --short`: one call): a single call of a fraction of a second
/// swings by up to 2x on lavapipe, so a peak is the best of these, each as long as this at least.
const PEAK_RUNS: usize = 5;
const PEAK_RUN_S: f64 = 1.0;

/// A peak row: after a warm-up, the best of [`PEAK_RUNS`] runs of at least [`PEAK_RUN_S`] each
/// (a run's time is its calls' mean, from timestamps where the adapter has them), and their spread.
fn measure_peak(planned: Planned, gpu: &Gpu, program: &Program, opts: &BenchOptions) -> Result<Row, BenchError> {
    let (runs, run_s) = if opts.short { (1, 0.0) } else { (PEAK_RUNS, PEAK_RUN_S) };
    time_program(gpu, program, &mut Samples::default())?;
    let mut means = Vec::with_capacity(runs);
    for _ in 0..runs {
        let mut s = Samples::default();
        let start = Instant::now();
        while s.wall.is_empty() || start.elapsed().as_secs_f64() < run_s {
            time_program(gpu, program, &mut s)?;
        }
        let calls = if s.gpu.is_empty() { &s.wall } else { &s.gpu };
        means.push(calls.iter().sum::<f64>() / calls.len() as f64);
    }
    let (fastest, slowest) = means.iter().fold((f64::INFINITY, 0f64), |(lo, hi), &m| (lo.min(m), hi.max(m)));
    let mut r = row(planned, 1, &Samples { wall: vec![fastest], ..Samples::default() }, program.len());
    r.runs = runs;
    r.spread = Some(1.0 - fastest / slowest);
    Ok(r)
}

/// The row of `kinds` with the highest `rate`.
fn best<'a>(rows: &'a [Row], kinds: &[&str], rate: impl Fn(&Row) -> f64) -> Option<&'a Row> {
    rows.iter().filter(|r| kinds.contains(&r.planned.kind.as_str()) && rate(r).is_finite()).max_by(|a, b| rate(a).total_cmp(&rate(b)))
}

/// Convs are GEMMs (M = pixels, N = cout, K = cin * k²): the best of them is the GEMM yardstick.
const GEMM_KINDS: &[&str] = &["conv1x1", "conv3x3"];

/// The yardsticks of a run: the adapter's peaks and the engine's best rates, each with its row.
pub(super) struct Yardsticks {
    pub(super) gemm: (f64, String),
    pub(super) conv3x3: (f64, String),
    pub(super) stream: (f64, String),
    pub(super) arith_peak: (f64, String),
    pub(super) stream_peak: (f64, String),
}

/// Fills the ratios once the yardsticks are known.
fn finish_rows(rows: &mut [Row]) -> Yardsticks {
    let pick = |kinds: &[&str], rate: fn(&Row) -> f64| {
        best(rows, kinds, rate).map_or((f64::NAN, String::new()), |r| (rate(r), r.planned.name.clone()))
    };
    let y = Yardsticks {
        gemm: pick(GEMM_KINDS, |r| r.gflops),
        conv3x3: pick(&["conv3x3"], |r| r.gflops),
        stream: pick(&["concat"], |r| r.gbps),
        arith_peak: pick(&["fma_peak"], |r| r.gflops),
        stream_peak: pick(&["copy_peak"], |r| r.gbps),
    };
    let (gemm, stream, arith_peak, stream_peak) = (y.gemm.0, y.stream.0, y.arith_peak.0, y.stream_peak.0);
    for r in rows.iter_mut() {
        let (flop_floor, byte_floor) = (r.planned.gflop / gemm, r.planned.gbytes / stream);
        r.of_best_gemm = r.gflops / gemm;
        r.of_best_conv3x3 = r.gflops / y.conv3x3.0;
        r.bound = if flop_floor >= byte_floor { "flops" } else { "bytes" }.into();
        r.of_floor = flop_floor.max(byte_floor) * 1e3 / r.time_ms;
        r.of_arith_peak = r.gflops / arith_peak;
        r.of_stream_peak = r.gbps / stream_peak;
        r.of_roofline = (r.planned.gflop / arith_peak).max(r.planned.gbytes / stream_peak) * 1e3 / r.time_ms;
    }
    y
}

fn measure_unet(
    planned: Planned,
    case: &UnetCase,
    opts: &BenchOptions,
    best_gemm: f64,
    log: &mut dyn FnMut(&str),
) -> Result<Row, BenchError> {
    let cfg = ModelConfig::preset(&case.config)?;
    let u = &cfg.unet;
    let cond_len = case.batch * u.frames * (u.in_channels - u.out_channels) * u.image_size * u.image_size;
    let started = Instant::now();
    let engine_opts = EngineOptions { adapter: opts.adapter_request(), tap_every_op: false, precision: opts.precision };
    let mut engine = Engine::random(cfg, opts.seed, &engine_opts)?;
    let gpu = engine.gpu.clone();
    let scalars = engine.schedule(1, 1.0)?.step(0);
    let sampler = engine.sampler(case.batch, 1)?;
    sampler.prepare(&vec![0.0; cond_len], NoiseInput::Seed(opts.seed)).map_err(EngineError::from)?;
    log(&format!(
        "{}: random-weight engine built in {:.1} s, {} dispatches per step",
        planned.name,
        started.elapsed().as_secs_f64(),
        sampler.dispatches()
    ));
    // A warm-up run (first-dispatch compiles) only where an evaluation is expected to fit the budget.
    let warmup = usize::from(planned.gflop / best_gemm <= opts.budget_s || best_gemm.is_nan());
    let s = sample(warmup, opts.runs(), Duration::from_secs_f64(opts.budget_s), |s| {
        let t0 = Instant::now();
        sampler.step(&scalars);
        s.host.push(ms(t0.elapsed()));
        gpu.wait()?;
        s.wall.push(ms(t0.elapsed()));
        s.gpu.extend(sampler.profile(&gpu)?.map(|p| p.iter().map(|d| d.1).sum::<f64>()));
        Ok(())
    })?;
    Ok(row(planned, warmup, &s, sampler.dispatches()))
}

/// The engine's recorded VQ encoder or decoder of one frame, on random weights.
fn measure_vq(planned: Planned, case: &VqCase, opts: &BenchOptions) -> Result<Row, BenchError> {
    let engine_opts = EngineOptions { adapter: opts.adapter_request(), tap_every_op: false, precision: opts.precision };
    let engine = Engine::random(ModelConfig::preset(&case.config)?, opts.seed, &engine_opts)?;
    let recorded = if case.part == "encode" { engine.encoder() } else { engine.decoder() };
    let s = sample(1, opts.runs(), Duration::from_secs_f64(opts.budget_s), |s| time_program(&engine.gpu, &recorded.program, s))?;
    Ok(row(planned, 1, &s, recorded.program.len()))
}

/// Runs the rows `opts` selects; `log` gets a line per finished row.
pub fn run(opts: &BenchOptions, log: &mut dyn FnMut(&str)) -> Result<Report, BenchError> {
    let date = utc(std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()));
    let load_before = load_average();
    let gpu = opts.gpu()?;
    if !opts.tune {
        return run_rows(opts, &gpu, date, load_before, log);
    }
    crate::limits::tune_budget(opts.tune_budget_s)?;
    let (report, _) = gpu.tuner.tuning(opts.tune_budget_s, true, || run_rows(opts, &gpu, date, load_before, log));
    gpu.tuner.save()?;
    report
}

/// `run`'s rows on `gpu`.
fn run_rows(
    opts: &BenchOptions,
    gpu: &std::sync::Arc<crate::gpu::Gpu>,
    date: String,
    load_before: Option<String>,
    log: &mut dyn FnMut(&str),
) -> Result<Report, BenchError> {
    let gpu = gpu.clone();
    let planned = plan(opts, &gpu)?;
    let budget = Duration::from_secs_f64(opts.budget_s);
    let mut rows: Vec<Row> = Vec::with_capacity(planned.len());
    for (i, p) in planned.into_iter().enumerate() {
        let r = match p.case.clone() {
            Case::Kernel(k) => {
                let program = k.program(&gpu, opts.seed + i as u64, opts.precision.activations())?;
                if matches!(k, Kernel::FmaPeak { .. } | Kernel::CopyPeak { .. }) {
                    measure_peak(p, &gpu, &program, opts)?
                } else {
                    let s = sample(1, opts.runs(), budget, |s| time_program(&gpu, &program, s))?;
                    row(p, 1, &s, program.len())
                }
            }
            Case::Unet(u) => {
                let best_gemm = best(&rows, GEMM_KINDS, |r| r.gflops).map_or(f64::NAN, |r| r.gflops);
                measure_unet(p, &u, opts, best_gemm, log)?
            }
            Case::Vq(v) => measure_vq(p, &v, opts)?,
            Case::Segmenter(c) => super::segmenter::measure_segmenter(p, &c, opts, &gpu, log)?,
            Case::Factor(c) => super::segmenter::measure_factor(p, &c, opts, log)?,
            Case::FirstPush(c) => super::first_push::measure(p, &c, opts, log)?,
        };
        log(&format!(
            "{:<46} {:>11} ms {:>8} GFLOP/s {:>8} GB/s  ({} runs)",
            r.planned.name,
            num(r.time_ms),
            num(r.gflops),
            num(r.gbps),
            r.runs
        ));
        rows.push(r);
    }
    let Yardsticks { gemm, conv3x3, stream, arith_peak, stream_peak } = finish_rows(&mut rows);
    let info = &gpu.device.info;
    let timing = if has_timestamps(&gpu) {
        "GPU timestamps (sum of per-dispatch times, Program::profile)"
    } else {
        "wall clock (submit to completion)"
    };
    Ok(Report {
        tool: format!("vidm {}", env!("CARGO_PKG_VERSION")),
        adapter: info.name.clone(),
        backend: format!("{:?}", info.backend),
        device_type: format!("{:?}", info.device_type),
        driver: format!("{} {}", info.driver, info.driver_info),
        timing: format!(
            "{timing}; median of up to {} runs after 1 warm-up, {} s per row{}",
            opts.runs(),
            opts.budget_s,
            if opts.short { String::new() } else { format!("; peaks the best of {PEAK_RUNS} runs of at least {PEAK_RUN_S} s") }
        ),
        date,
        short: opts.short,
        shapes: opts.shapes(),
        precision: format!("{:?}", opts.precision).to_lowercase(),
        cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
        load_before,
        load_after: load_average(),
        best_gemm_gflops: gemm.0,
        best_gemm_row: gemm.1,
        best_conv3x3_gflops: conv3x3.0,
        best_conv3x3_row: conv3x3.1,
        best_stream_gbps: stream.0,
        best_stream_row: stream.1,
        arith_peak_gflops: arith_peak.0,
        arith_peak_row: arith_peak.1,
        stream_peak_gbps: stream_peak.0,
        stream_peak_row: stream_peak.1,
        schedules: gpu.tuner.choices(),
        schedule_table: gpu.tuner.table_id(),
        rows,
    })
}

fn load_average() -> Option<String> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    Some(text.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_bench_rows_are_well_formed() {
        let opts = BenchOptions { short: true, shapes: Some("tiny".into()), config: vec!["tiny".into()], ..BenchOptions::default() };
        let report = run(&opts, &mut |_| {}).unwrap();
        assert!(report.best_gemm_gflops > 0.0 && report.best_stream_gbps > 0.0);
        assert!(report.arith_peak_gflops > 0.0 && report.stream_peak_gbps > 0.0);
        let kinds: std::collections::HashSet<&str> = report.rows.iter().map(|r| r.planned.kind.as_str()).collect();
        for k in [
            "conv3x3",
            "conv1x1",
            "group_norm",
            "attention",
            "quantize",
            "concat",
            "fma_peak",
            "copy_peak",
            "unet",
            "vq_encode",
            "vq_decode",
        ] {
            assert!(kinds.contains(k), "no {k} row");
        }
        for r in &report.rows {
            let what = &r.planned.name;
            assert!(r.runs == 1 && r.warmup <= 1 && r.dispatches >= 1, "{what}");
            assert!(r.time_ms > 0.0 && r.wall_ms > 0.0 && r.gflops >= 0.0 && r.gbps > 0.0, "{what}: {r:?}");
            assert!(r.of_best_gemm.is_finite() && r.of_floor > 0.0 && ["flops", "bytes"].contains(&r.bound.as_str()), "{what}: {r:?}");
            assert!(r.of_arith_peak.is_finite() && r.of_stream_peak > 0.0 && r.of_roofline > 0.0, "{what}: {r:?}");
            assert_eq!(r.host_submit_ms.is_some(), r.planned.kind == "unet", "{what}");
        }
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["rows"].as_array().unwrap().len(), report.rows.len());
        assert!(json["rows"][0]["case"]["op"].is_string() && json["adapter"].is_string() && json["timing"].is_string());
        let table = report.table();
        assert!(report.rows.iter().all(|r| table.contains(&r.planned.name)));
    }

    #[test]
    fn segmenter_rows_time_a_frame_and_a_factorized_frame() {
        let opts = BenchOptions {
            segmenter: true,
            seg_architectures: vec!["mobilenet_v3_large".into()],
            seg_size: 33,
            factor_steps: 1,
            shapes: Some("tiny".into()),
            runs: Some(1),
            ..BenchOptions::default()
        };
        let report = run(&opts, &mut |_| {}).unwrap();
        let frames: Vec<&Row> = report.rows.iter().filter(|r| ["segmenter", "factor"].contains(&r.planned.kind.as_str())).collect();
        let names: Vec<&str> = frames.iter().map(|r| r.planned.name.as_str()).collect();
        assert_eq!(names, ["segment deeplabv3_mobilenet_v3_large @33", "factor frame: deeplabv3_mobilenet_v3_large @33 + vidm tiny"]);
        for r in frames {
            assert!(r.runs == 1 && r.time_ms > 0.0 && r.planned.gflop > 0.0 && r.planned.gbytes > 0.0, "{r:?}");
            assert!(r.of_best_conv3x3 > 0.0, "{r:?}");
        }
        // The per-layer-kind rows, each against the best 3x3 conv and the streaming peak.
        let layers: Vec<&Row> = report.rows.iter().filter(|r| r.planned.name.starts_with("seg ")).collect();
        let kinds: std::collections::HashSet<&str> = layers.iter().map(|r| r.planned.kind.as_str()).collect();
        for k in ["conv3x3", "conv3x3_dilated", "conv7x7", "conv1x1", "depthwise3x3", "depthwise5x5", "avg_pool", "resize_argmax"] {
            assert!(kinds.contains(k), "no segmenter {k} row: {kinds:?}");
        }
        for r in &layers {
            assert!(r.runs == 1 && r.time_ms > 0.0 && r.planned.gbytes > 0.0 && r.dispatches >= 1, "{r:?}");
            assert!(r.of_best_conv3x3.is_finite() && r.of_stream_peak > 0.0, "{r:?}");
        }
        assert!(report.best_conv3x3_gflops > 0.0 && !report.best_conv3x3_row.is_empty());
        // The frame's breakdown by layer kind covers every dispatch.
        let segment = report.rows.iter().find(|r| r.planned.kind == "segmenter").unwrap();
        assert_eq!(segment.layers.iter().map(|l| l.ops).sum::<usize>(), segment.dispatches);
        assert!(segment.layers.iter().any(|l| l.kind == "depthwise5x5"), "{:?}", segment.layers);
        let flops: f64 = segment.layers.iter().map(|l| l.gflop).sum();
        assert!((flops - segment.planned.gflop).abs() <= 1e-9 * flops.max(1.0), "{flops} vs {}", segment.planned.gflop);
        assert!(report.table().contains("by layer kind"));
        let segment = &report.rows.iter().find(|r| r.planned.kind == "segmenter").unwrap().planned;
        assert!(segment.shape.starts_with("frame 33x44"), "{}", segment.shape);
        let json = serde_json::to_value(&report).unwrap();
        assert!(json["rows"].as_array().unwrap().iter().any(|r| r["case"]["architecture"] == "deeplabv3_mobilenet_v3_large"));
    }
}
