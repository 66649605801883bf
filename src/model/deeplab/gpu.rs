//! The networks on the GPU: [`GpuOps`] implements [`Ops`] by recording the kernels of
//! `ops` (conv, resample, concat, argmax), so the same block structure that the CPU reference
//! runs is recorded once per input size and replayed for every frame.

use super::layers::{Conv, Ops};
use super::DeepLabV3;
use crate::gpu::{DType, Gpu, GpuError, Program, Recorder, Recording, Tensor};
use crate::ops::concat::concat_channels;
use crate::ops::conv::{conv2d, ConvFusion, ConvGeometry, ConvWeights};
use crate::ops::quantize::argmax_channels;
use crate::ops::resample::{global_avg_pool, max_pool3x3s2, resize_bilinear};
use std::collections::HashMap;
use std::sync::Arc;

/// Records `Ops` as dispatches; maps are (frames, C, 1, H, W) f32 tensors.
struct GpuOps<'r, 'g> {
    rec: &'r mut Recorder<'g>,
    /// Uploaded conv weights by `Conv::id`, kept across recordings.
    weights: &'r mut HashMap<usize, ConvWeights>,
    ops: usize,
}

impl GpuOps<'_, '_> {
    fn label(&mut self, what: &str) -> String {
        self.ops += 1;
        format!("deeplab.{}.{what}", self.ops)
    }
}

impl Ops for GpuOps<'_, '_> {
    type Map = Tensor;
    type Error = GpuError;

    fn dims(&self, x: &Tensor) -> [usize; 3] {
        [x.shape[1], x.shape[3], x.shape[4]]
    }

    fn conv(&mut self, x: &Tensor, conv: &Conv, scale: Option<&Tensor>, residual: Option<&Tensor>) -> Result<Tensor, GpuError> {
        let label = self.label("conv");
        if !self.weights.contains_key(&conv.id) {
            let uploaded = if conv.spec.groups == 1 {
                ConvWeights::upload(self.rec, &conv.weight, &conv.bias, conv.cout, conv.cin, conv.k, DType::F32, &label)?
            } else {
                assert!(conv.spec.groups == conv.cin && conv.cin == conv.cout, "{label}: only depthwise grouped convs");
                ConvWeights::upload_depthwise(self.rec, &conv.weight, &conv.bias, conv.cout, conv.k, DType::F32, &label)?
            };
            self.weights.insert(conv.id, uploaded);
        }
        let geo = ConvGeometry::symmetric(conv.k, conv.spec.stride, conv.spec.dilation);
        let fusion = ConvFusion { scale, residual, act: conv.spec.act, ..ConvFusion::default() };
        conv2d(self.rec, x, &self.weights[&conv.id], geo, fusion, &label)
    }

    fn max_pool(&mut self, x: &Tensor) -> Result<Tensor, GpuError> {
        let label = self.label("max_pool");
        max_pool3x3s2(self.rec, x, &label)
    }

    fn global_average(&mut self, x: &Tensor) -> Result<Tensor, GpuError> {
        let label = self.label("global_average");
        global_avg_pool(self.rec, x, &label)
    }

    fn resize(&mut self, x: &Tensor, height: usize, width: usize) -> Result<Tensor, GpuError> {
        let label = self.label("resize");
        resize_bilinear(self.rec, x, height, width, &label)
    }

    fn concat(&mut self, parts: &[Tensor]) -> Result<Tensor, GpuError> {
        let mut joined = parts[0].clone();
        for part in &parts[1..] {
            let label = self.label("concat");
            joined = concat_channels(self.rec, &joined, part, &label)?;
        }
        Ok(joined)
    }
}

/// A DeepLabV3 on the device for inputs of one size: the input buffer, the recorded forward, the
/// logits and their per-pixel argmax.
pub struct DeviceDeepLab {
    gpu: Arc<Gpu>,
    weights: HashMap<usize, ConvWeights>,
    recorded: Option<Recorded>,
}

struct Recorded {
    /// Input height and width, then the height and width the classes are wanted at.
    dims: [usize; 4],
    input: Tensor,
    program: Program,
    logits: Tensor,
    classes: Tensor,
}

impl DeviceDeepLab {
    pub fn new(gpu: Arc<Gpu>) -> DeviceDeepLab {
        DeviceDeepLab { gpu, weights: HashMap::new(), recorded: None }
    }

    /// Runs `model` on one normalised `[3, h, w]` input and reads back the argmax per pixel of the
    /// logits resized bilinearly to `at` (height, width: the frame's own size); [`Self::logits`]
    /// reads that run's logits. Records the forward on the first input of each size.
    pub fn forward(
        &mut self,
        model: &DeepLabV3,
        input: &[f32],
        height: usize,
        width: usize,
        at: (usize, usize),
    ) -> Result<Vec<u32>, GpuError> {
        let dims = [height, width, at.0, at.1];
        if self.recorded.as_ref().is_none_or(|r| r.dims != dims) {
            self.recorded = None;
            let gpu = self.gpu.clone();
            let mut rec = Recorder::new(&gpu);
            let (input, logits, classes) = self.record(&mut rec, model, dims)?;
            rec.tap("logits", &logits);
            rec.tap("classes", &classes);
            let (program, _) = rec.finish()?;
            self.recorded = Some(Recorded { dims, input, program, logits, classes });
        }
        let r = self.recorded.as_ref().expect("recorded above");
        r.input.write_f32(&self.gpu, input);
        r.program.run(&self.gpu)?;
        r.classes.read_u32(&self.gpu)
    }

    /// What [`Self::forward`] records for these sizes, without its buffers (the bench counts its
    /// FLOPs and bytes); uploads the weights once, as a forward does.
    pub fn plan(&mut self, model: &DeepLabV3, height: usize, width: usize, at: (usize, usize)) -> Result<Recording, GpuError> {
        let gpu = self.gpu.clone();
        let mut rec = Recorder::new(&gpu);
        self.record(&mut rec, model, [height, width, at.0, at.1])?;
        rec.finish_plan()
    }

    /// The input, the logits and the classes at `dims` (input height and width, then the classes').
    fn record(&mut self, rec: &mut Recorder, model: &DeepLabV3, dims: [usize; 4]) -> Result<(Tensor, Tensor, Tensor), GpuError> {
        let [height, width, at_h, at_w] = dims;
        let x = Tensor::zeros(&self.gpu, &[1, 3, 1, height, width], "deeplab.input")?;
        let mut ops = GpuOps { rec, weights: &mut self.weights, ops: 0 };
        let logits = model.forward(&mut ops, &x)?;
        let classes = if (at_h, at_w) == (height, width) {
            argmax_channels(rec, &logits, "deeplab.argmax")?
        } else {
            let resized = resize_bilinear(rec, &logits, at_h, at_w, "deeplab.frame_logits")?;
            argmax_channels(rec, &resized, "deeplab.argmax")?
        };
        Ok((x, logits, classes))
    }

    /// GPU time (ms) of each dispatch of the recorded forward, in [`Self::plan`]'s op order; None
    /// before the first forward or where the adapter has no timestamps.
    pub fn profile(&self) -> Result<Option<Vec<(String, f64)>>, GpuError> {
        self.recorded.as_ref().map_or(Ok(None), |r| r.program.profile(&self.gpu))
    }

    /// The last [`Self::forward`]'s logits `[classes, h, w]` (after the model's upsample); empty
    /// before the first.
    pub fn logits(&self) -> Result<Vec<f32>, GpuError> {
        self.recorded.as_ref().map_or(Ok(Vec::new()), |r| r.logits.read_f32(&self.gpu))
    }
}
