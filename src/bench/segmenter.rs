//! The segmenter's rows: torchvision's DeepLabV3 architectures (random weights from the shapes
//! table, no file) per frame at the preset's size, and whole factorized frames (the segmenter's
//! mask, then a random-weight VIDM of a preset inpainting it) as a stream factorizes a live video.
//! A frame's time is the host's too: pre-processing, upload, the forward and the classes' readback.

use super::cases::{planned, Kernel};
use super::report::{LayerShare, Row};
use super::timing::{ms, row, sample};
use super::{cost, BenchError, BenchOptions, Case, Planned};
use crate::gpu::{Gpu, Recording};
use crate::model::deeplab::deeplabv3::RATES;
use crate::model::deeplab::gpu::DeviceDeepLab;
use crate::model::deeplab::preset::preprocess;
use crate::model::deeplab::shapes::Architecture;
use crate::model::deeplab::DeepLabV3;
use crate::model::ModelConfig;
use crate::ops::conv::ConvGeometry;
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
        let recording = self.recording(device, model)?;
        let (flops, bytes) = cost::total(&recording);
        Ok((flops, bytes, recording.ops.len()))
    }

    fn recording(&self, device: &mut DeviceDeepLab, model: &DeepLabV3) -> Result<Recording, BenchError> {
        let [h, w] = self.frame;
        Ok(device.plan(model, h, w, (h, w))?)
    }
}

/// The per-layer-kind rows at the layer shapes of a `size`-px frame (4:3, as the segmenter rows):
/// torchvision's DeepLabV3 at output stride 8 for ResNet (layer3 dilated at 2, layer4 at 4; the
/// same shapes for ResNet50 and ResNet101), 16 for MobileNetV3-Large (its last stage dilated at 2),
/// ASPP at rates 12/24/36, the image pooling, and the final resize of the logits + argmax.
pub fn layer_rows(size: usize) -> Vec<Planned> {
    let (h, w) = (size, size * 4 / 3);
    let x = |c: usize, (h, w): (usize, usize)| [1, c, 1, h, w];
    let geo = ConvGeometry::symmetric;
    let out = |g: ConvGeometry, (h, w): (usize, usize)| (g.output(h), g.output(w));
    // ResNet: the 7x7/2 stem, the 3x3/2 max pool (pad 1), layer2's 3x3/2; layer3 and layer4 stay at 1/8.
    let r2 = out(geo(7, 2, 1), (h, w));
    let r4 = ((r2.0 - 1) / 2 + 1, (r2.1 - 1) / 2 + 1);
    let r8 = out(geo(3, 2, 1), r4);
    // MobileNetV3-Large: the 3x3/2 stem, then the strided depthwise convs of blocks 1 (3x3), 3 (5x5), 6 (3x3).
    let m2 = out(geo(3, 2, 1), (h, w));
    let (m4, m8) = (out(geo(3, 2, 1), m2), out(geo(5, 2, 1), out(geo(3, 2, 1), m2)));
    let m16 = out(geo(3, 2, 1), m8);
    let at = |(h, w): (usize, usize)| format!("@{h}x{w}");
    let conv = |name: String, c: usize, px, cout: usize, g: ConvGeometry| {
        planned(format!("seg {name} {}", at(px)), Kernel::conv(x(c, px), cout, g, false), false)
    };
    let dw =
        |name: String, c: usize, px, g: ConvGeometry| planned(format!("seg {name} {}", at(px)), Kernel::conv(x(c, px), c, g, true), false);
    let mut rows = vec![
        conv("resnet stem 7x7/2 3->64".into(), 3, (h, w), 64, geo(7, 2, 1)),
        conv("resnet layer1 3x3 64->64".into(), 64, r4, 64, geo(3, 1, 1)),
        conv("resnet layer2.0 3x3/2 128->128".into(), 128, r4, 128, geo(3, 2, 1)),
        conv("resnet layer3 3x3 d2 256->256".into(), 256, r8, 256, geo(3, 1, 2)),
        conv("resnet layer4 3x3 d4 512->512".into(), 512, r8, 512, geo(3, 1, 4)),
    ];
    for rate in RATES {
        rows.push(conv(format!("aspp 3x3 d{rate} 2048->256"), 2048, r8, 256, geo(3, 1, rate)));
    }
    rows.extend([
        conv("head 3x3 256->256".into(), 256, r8, 256, geo(3, 1, 1)),
        conv("resnet layer4 1x1 2048->512".into(), 2048, r8, 512, ConvGeometry::POINTWISE),
        conv("aspp project 1x1 1280->256".into(), 1280, r8, 256, ConvGeometry::POINTWISE),
        conv("mobilenet stem 3x3/2 3->16".into(), 3, (h, w), 16, geo(3, 2, 1)),
        conv("mobilenet 1x1 40->120".into(), 40, m8, 120, ConvGeometry::POINTWISE),
        dw("mobilenet dw3x3 16".into(), 16, m2, geo(3, 1, 1)),
        dw("mobilenet dw3x3/2 64".into(), 64, m2, geo(3, 2, 1)),
        dw("mobilenet dw3x3 72".into(), 72, m4, geo(3, 1, 1)),
        dw("mobilenet dw5x5/2 72".into(), 72, m4, geo(5, 2, 1)),
        dw("mobilenet dw5x5 120".into(), 120, m8, geo(5, 1, 1)),
        dw("mobilenet dw3x3 200".into(), 200, m16, geo(3, 1, 1)),
        dw("mobilenet dw5x5 d2 960".into(), 960, m16, geo(5, 1, 2)),
        planned(format!("seg aspp pool 2048 {}", at(r8)), Kernel::AvgPool { x: x(2048, r8) }, false),
        planned(format!("seg mobilenet se pool 120 {}", at(m8)), Kernel::AvgPool { x: x(120, m8) }, false),
        planned(
            format!("seg resize+argmax {CLASSES} {} -> {h}x{w}", at(r8)),
            Kernel::ResizeArgmax { x: x(CLASSES, r8), out: [h, w] },
            false,
        ),
    ]);
    rows
}

/// Per architecture, a segmenter row and (unless `factor_steps` is 0) a factorized-frame row, counted (which builds each model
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
        if steps == 0 {
            continue;
        }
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
    let recording = case.recording(&mut device, &model)?;
    log(&format!("{}: random weights, recording and a first frame in {:.1} s", planned.name, started.elapsed().as_secs_f64()));
    let s = sample(0, opts.runs(), Duration::from_secs_f64(opts.budget_s), |s| {
        let t0 = Instant::now();
        once(&mut device)?;
        s.wall.push(ms(t0.elapsed()));
        Ok(())
    })?;
    let mut r = row(planned, 1, &s, recording.ops.len());
    r.layers = layer_shares(&recording, device.profile()?.as_deref());
    Ok(r)
}

/// A frame's ops summed by layer kind (`cost::layer_kind`), largest share first: FLOPs, bytes and,
/// from one profiled run (GPU timestamps, one pass per dispatch), time.
fn layer_shares(recording: &Recording, profile: Option<&[(String, f64)]>) -> Vec<LayerShare> {
    let mut shares: Vec<LayerShare> = Vec::new();
    for (i, op) in recording.ops.iter().enumerate() {
        let kind = cost::layer_kind(op);
        let at = match shares.iter().position(|s| s.kind == kind) {
            Some(at) => at,
            None => {
                shares.push(LayerShare { kind, ops: 0, gflop: 0.0, gbytes: 0.0, time_ms: profile.map(|_| 0.0) });
                shares.len() - 1
            }
        };
        let s = &mut shares[at];
        s.ops += 1;
        s.gflop += op.cost.flops / 1e9;
        s.gbytes += op.cost.bytes() / 1e9;
        if let (Some(t), Some(p)) = (&mut s.time_ms, profile) {
            *t += p.get(i).map_or(0.0, |d| d.1);
        }
    }
    shares.sort_by(|a, b| b.time_ms.unwrap_or(b.gflop).total_cmp(&a.time_ms.unwrap_or(a.gflop)));
    shares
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The layer rows at torchvision's 520-px frame (520x693): ResNet at 1/8 (65x87), MobileNetV3 at
    /// 1/16 (33x44), and their dilations, strides and groups.
    #[test]
    fn layer_rows_have_deeplabs_shapes_at_520() {
        let rows = layer_rows(520);
        let conv = |name: &str| match rows.iter().find(|r| r.name == name).map(|r| &r.case) {
            Some(Case::Kernel(Kernel::Conv { x, cout, k, stride, dilation, pad_before, pad_after, depthwise })) => {
                (*x, *cout, *k, *stride, *dilation, *pad_before, *pad_after, *depthwise)
            }
            _ => panic!("no conv row {name}: {:?}", rows.iter().map(|r| &r.name).collect::<Vec<_>>()),
        };
        assert_eq!(conv("seg resnet stem 7x7/2 3->64 @520x693"), ([1, 3, 1, 520, 693], 64, 7, 2, 1, 3, 3, false));
        assert_eq!(conv("seg resnet layer2.0 3x3/2 128->128 @130x174"), ([1, 128, 1, 130, 174], 128, 3, 2, 1, 1, 1, false));
        assert_eq!(conv("seg resnet layer4 3x3 d4 512->512 @65x87"), ([1, 512, 1, 65, 87], 512, 3, 1, 4, 4, 4, false));
        for rate in RATES {
            let name = format!("seg aspp 3x3 d{rate} 2048->256 @65x87");
            assert_eq!(conv(&name), ([1, 2048, 1, 65, 87], 256, 3, 1, rate, rate, rate, false));
        }
        assert_eq!(conv("seg mobilenet dw5x5/2 72 @130x174"), ([1, 72, 1, 130, 174], 72, 5, 2, 1, 2, 2, true));
        assert_eq!(conv("seg mobilenet dw5x5 d2 960 @33x44"), ([1, 960, 1, 33, 44], 960, 5, 1, 2, 4, 4, true));
        assert!(rows.iter().any(|r| r.name == "seg resize+argmax 21 @65x87 -> 520x693"));
        let mut names: Vec<&str> = rows.iter().map(|r| r.name.as_str()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), rows.len(), "row names are unique");
    }
}
