//! First push after build (issue 28): a stream on a random-weight VIDM of a preset, built as
//! `FactorizerSettings::build` builds one (the engine, then the warm-up that records and compiles
//! what pushes run), its first push timed apart from the median of the later ones. A steady first
//! frame is one within a few percent of the median.

use super::report::{FirstPush, Row};
use super::timing::{ms, row, sample};
use super::{cost, BenchError, BenchOptions, Case, Planned};
use crate::gpu::Gpu;
use crate::model::ModelConfig;
use crate::pipeline::demo::synth::{SynthClip, SynthOptions};
use crate::pipeline::factor::diffusion::{DiffusionInpainter, Sampling};
use crate::pipeline::factor::stream::Stream;
use crate::pipeline::factor::Factorizer;
use crate::pipeline::plan::PartPlans;
use crate::pipeline::{Engine, EngineOptions};
use serde::Serialize;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Frames of the synthetic clip the pushes cycle through (each push a new frame, as a camera's).
const CLIP_FRAMES: usize = 8;

#[derive(Clone, Debug, Serialize)]
pub struct FirstPushCase {
    pub config: String,
    pub steps: usize,
    pub model_yaml: String,
}

/// One row per preset: tiny (the bundled model's shapes) and medium unless `--config` names others.
pub fn rows(opts: &BenchOptions, gpu: &Arc<Gpu>) -> Result<Vec<Planned>, BenchError> {
    let presets = if opts.config.is_empty() { vec!["tiny".to_string(), "medium".to_string()] } else { opts.config.clone() };
    let steps = opts.factor_steps.max(1);
    presets
        .into_iter()
        .map(|preset| {
            let config = ModelConfig::preset(&preset)?;
            let parts = PartPlans::record(gpu, &config, 1, opts.precision)?;
            let (step, enc, dec) = (cost::total(&parts.step), cost::total(&parts.encoder), cost::total(&parts.decoder));
            // A steady push encodes its new frame only (the context's latents are kept).
            let (flops, bytes) = (step.0 * steps as f64 + enc.0 + dec.0, step.1 * steps as f64 + enc.1 + dec.1);
            Ok(Planned {
                name: format!("first push: vidm {preset}"),
                kind: "first_push".into(),
                shape: format!("stream at {0}x{0}, {steps} DDIM steps; first push vs the median of the next", config.image_size()),
                case: Case::FirstPush(FirstPushCase { config: preset, steps, model_yaml: config.to_yaml() }),
                gflop: flops / 1e9,
                gbytes: bytes / 1e9,
                probe: false,
            })
        })
        .collect()
}

/// Builds, pushes once, then pushes `opts.runs()` more (whatever `budget_s`); the row's time is their median.
pub fn measure(planned: Planned, case: &FirstPushCase, opts: &BenchOptions, log: &mut dyn FnMut(&str)) -> Result<Row, BenchError> {
    let started = Instant::now();
    let config = ModelConfig::preset(&case.config)?;
    let engine_opts = EngineOptions { adapter: opts.adapter_request(), tap_every_op: false, precision: opts.precision };
    let engine = Engine::random(config.clone(), opts.seed, &engine_opts)?;
    let sampling = Sampling { steps: case.steps, seed: opts.seed, ..Sampling::default() };
    let mut factorizer = Factorizer::new(Box::new(DiffusionInpainter::vidm(engine, sampling)));
    let warm_up = Instant::now();
    factorizer.warm_up()?;
    let (warm_up_ms, build_ms) = (ms(warm_up.elapsed()), ms(started.elapsed()));
    let clip = SynthClip::generate(&SynthOptions { size: config.image_size(), frames: CLIP_FRAMES, seed: opts.seed });
    let mut stream = Stream::new(&mut factorizer, 30.0)?;
    let first = Instant::now();
    stream.push(&clip.raw[0], &clip.masks[0])?;
    let first_ms = ms(first.elapsed());
    let mut next = 1;
    // Every one of `runs`: the median is the row's point, so no time budget cuts it short.
    let samples = sample(0, opts.runs(), Duration::MAX, |t| {
        let t0 = Instant::now();
        stream.push(&clip.raw[next % CLIP_FRAMES], &clip.masks[next % CLIP_FRAMES])?;
        t.wall.push(ms(t0.elapsed()));
        next += 1;
        Ok(())
    })?;
    let mut row = row(planned, 0, &samples, 0);
    let first_push = FirstPush { build_ms, warm_up_ms, first_ms, of_median: first_ms / row.wall_ms };
    log(&format!(
        "{}: built in {:.1} s ({:.1} s warm-up); first push {:.0} ms, median of the next {} {:.0} ms ({:.2}x)",
        row.planned.name,
        build_ms / 1e3,
        warm_up_ms / 1e3,
        first_ms,
        row.runs,
        row.wall_ms,
        first_push.of_median
    ));
    row.first_push = Some(first_push);
    Ok(row)
}
