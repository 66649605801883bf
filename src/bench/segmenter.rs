//! The segmenter's rows: torchvision's DeepLabV3 architectures (random weights from the shapes
//! table, no file) per frame at the preset's size, and whole factorized frames (the segmenter's
//! mask, then a random-weight VIDM of a preset inpainting it) as a stream factorizes a live video.
//! A frame's time is the host's too: pre-processing, upload, the forward and the classes' readback.

use super::report::Row;
use super::timing::{ms, row, sample};
use super::{cost, BenchError, BenchOptions, Case, Planned};
use crate::gpu::Gpu;
use crate::model::deeplab::gpu::DeviceDeepLab;
use crate::model::deeplab::preset::preprocess;
use crate::model::deeplab::shapes::Architecture;
use crate::model::deeplab::DeepLabV3;
use crate::model::ModelConfig;
use crate::pipeline::factor::diffusion::{DiffusionInpainter, Sampling};
use crate::pipeline::factor::stream::Stream;
use crate::pipeline::factor::Factorizer;
use crate::pipeline::image::Rgb8;
use crate::pipeline::plan::PartPlans;
use crate::pipeline::segment::Segmenter;
use crate::pipeline::{Engine, EngineOptions};
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The COCO-with-VOC-labels class count of torchvision's published weights.
const CLASSES: usize = 21;
/// The inpainter of the factorized-frame rows.
const FACTOR_CONFIG: &str = "tiny";

/// One segmenter forward; the JSON form is what tools/torch_baseline.py builds in torchvision.
#[derive(Clone, Debug, Serialize)]
pub struct SegmenterCase {
    /// torchvision's builder, e.g. `deeplabv3_resnet50`.
    pub architecture: String,
    pub classes: usize,
    /// The frame, height x width (its shorter side is the preset's size, so it is used as is).
    pub frame: [usize; 2],
}

/// A factorized frame: the segmenter's case, then `steps` DDIM steps of `config` (`model_yaml`).
#[derive(Clone, Debug, Serialize)]
pub struct FactorCase {
    pub segmenter: SegmenterCase,
    pub config: String,
    pub steps: usize,
    pub model_yaml: String,
}

fn architectures(opts: &BenchOptions) -> Result<Vec<Architecture>, BenchError> {
    if opts.seg_architectures.is_empty() {
        return Ok(Architecture::ALL.to_vec());
    }
    opts.seg_architectures
        .iter()
        .map(|name| {
            Architecture::from_name(name)
                .ok_or_else(|| BenchError::Option(format!("--seg-arch {name:?}: expected resnet50, resnet101 or mobilenet_v3_large")))
        })
        .collect()
}

/// A 4:3 landscape frame whose shorter side is `size`, of smooth colours.
fn frame(size: usize) -> Rgb8 {
    let (width, height) = (size * 4 / 3, size);
    let data =
        (0..height * width * 3).map(|i| ((i % 3) * 80 + (i / 3 % width) * 255 / width + (i / 3 / width) * 90 / height) as u8).collect();
    Rgb8 { width, height, data }
}

impl SegmenterCase {
    fn new(architecture: Architecture, size: usize) -> SegmenterCase {
        SegmenterCase { architecture: architecture.name().into(), classes: CLASSES, frame: [size, size * 4 / 3] }
    }

    fn model(&self, seed: u64) -> DeepLabV3 {
        DeepLabV3::random(Architecture::from_name(&self.architecture).expect("planned from an Architecture"), self.classes, seed)
    }

    /// (FLOPs, bytes, dispatches) of the recorded forward, counted on `device`.
    fn cost(&self, device: &mut DeviceDeepLab, model: &DeepLabV3) -> Result<(f64, f64, usize), BenchError> {
        let [h, w] = self.frame;
        let recording = device.plan(model, h, w, (h, w))?;
        let (flops, bytes) = cost::total(&recording);
        Ok((flops, bytes, recording.ops.len()))
    }
}

/// Per architecture, a segmenter row and a factorized-frame row, counted (which builds each model
/// and uploads its weights once).
pub fn rows(opts: &BenchOptions, gpu: &Arc<Gpu>) -> Result<Vec<Planned>, BenchError> {
    let mut rows = Vec::new();
    let config = ModelConfig::preset(FACTOR_CONFIG)?;
    let parts = PartPlans::record(gpu, &config, 1, opts.precision)?;
    let steps = opts.factor_steps;
    let (step_flops, step_bytes) = cost::total(&parts.step);
    let (enc, dec) = (cost::total(&parts.encoder), cost::total(&parts.decoder));
    for architecture in architectures(opts)? {
        let case = SegmenterCase::new(architecture, opts.seg_size);
        let model = case.model(opts.seed);
        let (flops, bytes, _) = case.cost(&mut DeviceDeepLab::new(gpu.clone()), &model)?;
        let [h, w] = case.frame;
        rows.push(Planned {
            name: format!("segment {} @{}", case.architecture, opts.seg_size),
            kind: "segmenter".into(),
            shape: format!("frame {h}x{w}, {} classes", case.classes),
            case: Case::Segmenter(case.clone()),
            gflop: flops / 1e9,
            gbytes: bytes / 1e9,
            probe: false,
        });
        // The stream encodes each new frame once and decodes its result.
        let (f_flops, f_bytes) = (flops + enc.0 + dec.0 + steps as f64 * step_flops, bytes + enc.1 + dec.1 + steps as f64 * step_bytes);
        rows.push(Planned {
            name: format!("factor frame: {} @{} + vidm {FACTOR_CONFIG}", case.architecture, opts.seg_size),
            kind: "factor".into(),
            shape: format!("frame {h}x{w}; segment, then encode, {steps} DDIM steps, decode at {0}x{0}", config.image_size()),
            case: Case::Factor(FactorCase { segmenter: case, config: FACTOR_CONFIG.into(), steps, model_yaml: config.to_yaml() }),
            gflop: f_flops / 1e9,
            gbytes: f_bytes / 1e9,
            probe: false,
        });
    }
    Ok(rows)
}

/// One frame through pre-processing, the forward and the classes' readback, after a first run
/// that records the program and uploads the weights.
pub fn measure_segmenter(
    planned: Planned,
    case: &SegmenterCase,
    opts: &BenchOptions,
    gpu: &Arc<Gpu>,
    log: &mut dyn FnMut(&str),
) -> Result<Row, BenchError> {
    let started = Instant::now();
    let model = case.model(opts.seed);
    let mut device = DeviceDeepLab::new(gpu.clone());
    let image = frame(case.frame[0]);
    let once = |device: &mut DeviceDeepLab| -> Result<(), BenchError> {
        let (input, h, w) = preprocess(&image.data, image.width, image.height, case.frame[0]);
        device.forward(&model, &input, h, w, (image.height, image.width))?;
        Ok(())
    };
    once(&mut device)?;
    let (_, _, dispatches) = case.cost(&mut device, &model)?;
    log(&format!("{}: random weights, recording and a first frame in {:.1} s", planned.name, started.elapsed().as_secs_f64()));
    let s = sample(0, opts.runs(), Duration::from_secs_f64(opts.budget_s), |s| {
        let t0 = Instant::now();
        once(&mut device)?;
        s.wall.push(ms(t0.elapsed()));
        Ok(())
    })?;
    Ok(row(planned, 1, &s, dispatches))
}

/// One pushed frame of a stream on a factorizer with the segmenter (every class but background an
/// agent, so every frame is inpainted), after a first push that records and uploads everything.
pub fn measure_factor(planned: Planned, case: &FactorCase, opts: &BenchOptions, log: &mut dyn FnMut(&str)) -> Result<Row, BenchError> {
    let started = Instant::now();
    let engine_opts = EngineOptions { adapter: opts.adapter_request(), tap_every_op: false, precision: opts.precision };
    let engine = Engine::random(ModelConfig::preset(&case.config)?, opts.seed, &engine_opts)?;
    let s = &case.segmenter;
    let agents: Vec<usize> = (1..s.classes).collect();
    let segmenter = Segmenter::new(engine.gpu.clone(), s.model(opts.seed), Path::new(&s.architecture), s.frame[0], &agents)?;
    let sampling = Sampling { steps: case.steps, seed: opts.seed, ..Sampling::default() };
    let mut factorizer = Factorizer::new(Box::new(DiffusionInpainter::vidm(engine, sampling))).with_segmenter(segmenter);
    let image = frame(s.frame[0]);
    let mut stream = Stream::new(&mut factorizer, 30.0)?;
    stream.push_frame(&image)?;
    stream.factorizer().take_report();
    log(&format!("{}: random weights, recording and a first frame in {:.1} s", planned.name, started.elapsed().as_secs_f64()));
    let samples = sample(0, opts.runs(), Duration::from_secs_f64(opts.budget_s), |t| {
        let t0 = Instant::now();
        stream.push_frame(&image)?;
        t.wall.push(ms(t0.elapsed()));
        Ok(())
    })?;
    if let Some(report) = stream.factorizer().take_report() {
        let frames = samples.wall.len() as f64;
        log(&format!(
            "{}: per frame segment {:.0} ms, encode {:.0} ms ({:.1} encodes per push), sample {:.0} ms, decode {:.0} ms ({} of {} frames inpainted)",
            planned.name,
            ms(report.times.segment) / frames,
            ms(report.times.encode) / frames,
            report.encoded_frames as f64 / frames,
            ms(report.times.sample) / frames,
            ms(report.times.decode) / frames,
            report.rows(),
            samples.wall.len()
        ));
    }
    Ok(row(planned, 1, &samples, 0))
}
