//! The weight-free temporal baseline as an [`Inpainter`].

use crate::gpu::{AdapterRequest, Gpu, GpuError, Program, Recorder, Tensor};
use crate::ops::temporal::temporal_fill;
use crate::pipeline::cancel::Cancel;
use crate::pipeline::engine::EngineError;
use crate::pipeline::factor::inpainter::{InpaintError, Inpainter};
use crate::pipeline::image::{Mask, Rgb8, CHANNELS};
use crate::pipeline::preprocess::PreparedFrame;
use std::collections::HashMap;
use std::sync::Arc;

/// The temporal fill recorded for one batch size, with its input and output tensors.
struct FillProgram {
    program: Program,
    frames: Tensor,
    masks: Tensor,
    out: Tensor,
}

/// The weight-free baseline (not VIDM): each masked pixel of the target takes the value of the
/// nearest context frame that shows it (same position; no motion compensation), and what no frame
/// shows is filled smoothly from its border (a harmonic fill). WGSL kernels, `ops::temporal`.
pub struct TemporalInpainter {
    gpu: Arc<Gpu>,
    size: usize,
    frames_per_sample: usize,
    /// Red-black Gauss-Seidel sweeps per pyramid level.
    pub sweeps: usize,
    /// Targets filled per submit.
    pub batch: usize,
    programs: HashMap<usize, FillProgram>,
}

impl TemporalInpainter {
    /// Takes `size` x `size` frames, 4 per sample (as VIDM); `size` is checked against the adapter
    /// and the memory (`capacity::Capacity::temporal`), and the batch lowered to what fits.
    pub fn new(adapter: &AdapterRequest, size: usize) -> Result<TemporalInpainter, InpaintError> {
        crate::limits::frame_side(size)?;
        TemporalInpainter::with_gpu(Gpu::new(adapter)?, size)
    }

    /// [`Self::new`] on a device already open.
    pub fn with_gpu(gpu: Arc<Gpu>, size: usize) -> Result<TemporalInpainter, InpaintError> {
        crate::limits::frame_side(size)?;
        let mut baseline = TemporalInpainter::on(gpu, size);
        baseline.batch = crate::pipeline::capacity::Capacity::of(&baseline.gpu).temporal(size, baseline.batch)?;
        Ok(baseline)
    }

    pub fn on(gpu: Arc<Gpu>, size: usize) -> TemporalInpainter {
        TemporalInpainter { gpu, size, frames_per_sample: 4, sweeps: 8, batch: 8, programs: HashMap::new() }
    }

    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    fn program(&mut self, rows: usize) -> Result<&FillProgram, GpuError> {
        if !self.programs.contains_key(&rows) {
            let (t, s) = (self.frames_per_sample, self.size);
            let frames = Tensor::zeros(&self.gpu, &[rows, t, CHANNELS, s, s], "temporal.frames")?;
            let masks = Tensor::zeros(&self.gpu, &[rows, t, s, s], "temporal.masks")?;
            let mut rec = Recorder::new(&self.gpu);
            let out = temporal_fill(&mut rec, &frames, &masks, self.sweeps, "temporal")?;
            let program = rec.finish()?.0;
            self.programs.insert(rows, FillProgram { program, frames, masks, out });
        }
        Ok(&self.programs[&rows])
    }
}

impl Inpainter for TemporalInpainter {
    fn name(&self) -> &'static str {
        super::settings::InpainterKind::Temporal.name()
    }

    fn adapter(&self) -> Option<String> {
        Some(self.gpu.device.describe())
    }

    fn gpu(&self) -> Option<&Arc<Gpu>> {
        Some(&self.gpu)
    }

    fn describe(&self) -> String {
        "temporal baseline (not VIDM)".into()
    }

    fn image_size(&self) -> usize {
        self.size
    }

    fn frames_per_sample(&self) -> usize {
        self.frames_per_sample
    }

    fn inpaint(
        &mut self,
        frames: &[PreparedFrame],
        orders: &[Vec<usize>],
        progress: &mut dyn FnMut(usize, usize),
        cancel: Option<&Cancel>,
    ) -> Result<Vec<Rgb8>, InpaintError> {
        let plane = self.size * self.size;
        let chunks: Vec<&[Vec<usize>]> = orders.chunks(self.batch.max(1)).collect();
        let total = chunks.len();
        let mut out = Vec::with_capacity(orders.len());
        for (i, chunk) in chunks.into_iter().enumerate() {
            let slots = || chunk.iter().flatten().map(|&f| &frames[f]);
            let chw: Vec<f32> = slots()
                .flat_map(|f| (0..CHANNELS).flat_map(move |c| f.rgb.data.chunks_exact(CHANNELS).map(move |p| f32::from(p[c]))))
                .collect();
            let masks: Vec<f32> =
                slots().flat_map(|f| Mask::from_image(&f.mask).data.into_iter().map(|m| f32::from(u8::from(m)))).collect();
            let gpu = self.gpu.clone();
            let fill = self.program(chunk.len())?;
            fill.frames.write_f32(&gpu, &chw);
            fill.masks.write_f32(&gpu, &masks);
            fill.program.run(&gpu)?;
            let values = fill.out.read_f32(&gpu)?;
            for row in values.chunks_exact(CHANNELS * plane) {
                let data =
                    (0..plane).flat_map(|p| (0..CHANNELS).map(move |c| row[c * plane + p].round().clamp(0.0, 255.0) as u8)).collect();
                out.push(Rgb8 { width: self.size, height: self.size, data });
            }
            progress(i + 1, total);
            if cancel.is_some_and(Cancel::requested) {
                return Err(EngineError::Cancelled { done: i + 1, total, unit: "batches" }.into());
            }
        }
        Ok(out)
    }
}
