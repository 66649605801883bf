//! The inpainting engine: weights uploaded once, the VQ encoder / decoder and the DDIM step
//! recorded once, then frames in, inpainted targets out (VIDM-SPEC §0). A call is an
//! [`InpaintRequest`] (`request.rs`) run through the device by [`Engine::run`] (`run.rs`).

mod error;
mod latents;
mod request;
mod run;

pub use error::EngineError;
pub use latents::FrameKeys;
pub use request::{frame_order, InpaintRequest, Inpainted, Intermediates, Noise, RunReport, StageTimes, Transfers};

use super::preprocess::PreparedFrame;
use crate::gpu::{AdapterRequest, DType, Gpu, GpuError, Program, Recorder, Tensor};
use crate::model::config::ModelKind;
use crate::model::parts::{UNET_EMA, UNET_RAW};
use crate::model::weights::{open_weights, DeviceWeights, Param, RandomWeights, TensorSource};
use crate::model::{ModelConfig, ModelParts};
use crate::sampler::{linear_alphas_cumprod, DdimSampler, DdimSchedule};
use latents::LatentRing;
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// How the U-Net stores its weights and activations. Kernels accumulate in f32 either way; the VQ
/// autoencoder, the latent and the DDIM update stay f32.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Precision {
    #[default]
    F32,
    /// Conv and linear weights and all activations in f16 (needs SHADER_F16).
    F16,
}

impl Precision {
    /// The names every front end takes (see `Precision::parse` and `Precision::name`).
    pub const NAMES: [(&'static str, Precision); 2] = [("f32", Precision::F32), ("f16", Precision::F16)];

    pub fn activations(self) -> DType {
        match self {
            Precision::F32 => DType::F32,
            Precision::F16 => DType::F16,
        }
    }

    /// The device type of a param: f16 applies to the U-Net's matrices (conv and linear weights);
    /// biases and norm affines stay f32.
    pub(crate) fn param_dtype(self, p: &Param) -> DType {
        let unet = p.key.starts_with(UNET_RAW) || p.key.starts_with(UNET_EMA);
        if unet && p.shape.len() >= 2 {
            self.activations()
        } else {
            DType::F32
        }
    }
}

/// Options fixed when the engine is built.
#[derive(Clone, Debug, Default)]
pub struct EngineOptions {
    pub adapter: AdapterRequest,
    /// Keep every op's output readable (bisect mode); costs memory.
    pub tap_every_op: bool,
    pub precision: Precision,
}

pub struct Engine {
    pub gpu: Arc<Gpu>,
    pub cfg: ModelConfig,
    parts: ModelParts,
    weights: DeviceWeights,
    pub alphas_cumprod: Vec<f32>,
    /// [height, width] of the frames the encoder, decoder and samplers are recorded for: the
    /// config's square for VIDM; for LDM, the size of the last request's images.
    frame: [usize; 2],
    encoder: Recorded,
    decoder: Recorded,
    samplers: HashMap<(usize, usize), DdimSampler>,
    /// Latents of the frames of the last keyed request's sequence ([`InpaintRequest::keys`]).
    latents: LatentRing,
    tap_every_op: bool,
    pub precision: Precision,
}

/// A recorded program with its input and tapped outputs.
pub struct Recorded {
    pub program: Program,
    pub input: Tensor,
    pub taps: Vec<(String, Tensor)>,
}

impl Recorded {
    pub fn tap(&self, name: &str) -> Option<&Tensor> {
        self.taps.iter().find(|(n, _)| n == name).map(|(_, t)| t)
    }
}

impl Engine {
    /// Loads a weights file (config from the file's metadata when `cfg` is None, else the built-in).
    pub fn from_file(weights: &Path, cfg: Option<ModelConfig>, opts: &EngineOptions) -> Result<Engine, EngineError> {
        let source = open_weights(weights)?;
        let cfg = match cfg {
            Some(c) => c,
            None => ModelConfig::of_weights(source.as_ref())?,
        };
        Engine::new(source, cfg, opts, &mut |_, _| {})
    }

    /// The config's model with seeded random weights (no file needed).
    pub fn random(cfg: ModelConfig, seed: u64, opts: &EngineOptions) -> Result<Engine, EngineError> {
        let plain = ModelParts::describe(&cfg, None)?;
        let source = Arc::new(RandomWeights::new(&plain.params, &[], seed));
        Engine::new(source, cfg, opts, &mut |_, _| {})
    }

    pub fn new(
        source: Arc<dyn TensorSource>,
        cfg: ModelConfig,
        opts: &EngineOptions,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Engine, EngineError> {
        Engine::on(Gpu::new(&opts.adapter)?, source, cfg, opts, progress)
    }

    /// [`Engine::new`] on a device already open (`opts.adapter` is then not used), so a
    /// factorizer's inpainter and segmenter share one.
    pub fn on(
        gpu: Arc<Gpu>,
        source: Arc<dyn TensorSource>,
        cfg: ModelConfig,
        opts: &EngineOptions,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Engine, EngineError> {
        let parts = ModelParts::describe(&cfg, Some(source.clone()))?;
        let alphas_cumprod = match source.shape("alphas_cumprod") {
            Some(s) if s == [cfg.timesteps] => source.read_f32("alphas_cumprod")?,
            Some(s) => return Err(EngineError::ScheduleBuffer { origin: source.origin(), shape: s, timesteps: cfg.timesteps }),
            None => linear_alphas_cumprod(cfg.linear_start, cfg.linear_end, cfg.timesteps),
        };
        crate::pipeline::capacity::Capacity::of(&gpu).model(&cfg)?;
        if opts.precision == Precision::F16 && !gpu.device.features.contains(wgpu::Features::SHADER_F16) {
            return Err(EngineError::NoShaderF16 { adapter: gpu.device.describe() });
        }
        let rec = Recorder::new(&gpu);
        let weights = DeviceWeights::upload(&rec, source.as_ref(), &parts.params, &|p| opts.precision.param_dtype(p), progress)?;
        let frame = [cfg.image_size(); 2];
        let encoder = Engine::record_encoder(&gpu, &cfg, &parts, &weights, frame, opts.tap_every_op)?;
        let decoder = Engine::record_decoder(&gpu, &cfg, &parts, &weights, frame, opts.tap_every_op)?;
        Ok(Engine {
            gpu,
            cfg,
            parts,
            weights,
            alphas_cumprod,
            frame,
            encoder,
            decoder,
            samplers: HashMap::new(),
            latents: LatentRing::default(),
            tap_every_op: opts.tap_every_op,
            precision: opts.precision,
        })
    }

    fn recorder<'g>(gpu: &'g Gpu, tap_every_op: bool) -> Recorder<'g> {
        let rec = Recorder::new(gpu);
        if tap_every_op {
            rec.tapping_every_op()
        } else {
            rec
        }
    }

    fn record_encoder(
        gpu: &Arc<Gpu>,
        cfg: &ModelConfig,
        parts: &ModelParts,
        w: &DeviceWeights,
        [height, width]: [usize; 2],
        tap: bool,
    ) -> Result<Recorded, GpuError> {
        let input = Tensor::zeros(gpu, &[1, cfg.vq.in_channels, 1, height, width], "frame")?;
        let mut rec = Engine::recorder(gpu, tap);
        let enc = parts.encoder.forward(&mut rec, w, &input)?;
        rec.tap("encoded", &enc);
        let (program, taps) = rec.finish()?;
        Ok(Recorded { program, input, taps })
    }

    fn record_decoder(
        gpu: &Arc<Gpu>,
        cfg: &ModelConfig,
        parts: &ModelParts,
        w: &DeviceWeights,
        frame: [usize; 2],
        tap: bool,
    ) -> Result<Recorded, GpuError> {
        let f = cfg.vq_factor();
        let input = Tensor::zeros(gpu, &[1, cfg.vq.embed_dim, 1, frame[0] / f, frame[1] / f], "latent")?;
        let mut rec = Engine::recorder(gpu, tap);
        let (codes, image) = parts.decoder.forward(&mut rec, w, &input)?;
        rec.tap("codes", &codes);
        rec.tap("image", &image);
        let (program, taps) = rec.finish()?;
        Ok(Recorded { program, input, taps })
    }

    /// [height, width] of the frames the engine is recorded for.
    pub fn frame_size(&self) -> [usize; 2] {
        self.frame
    }

    /// [height, width] of the latent of [`Self::frame_size`].
    pub fn latent_size(&self) -> [usize; 2] {
        self.frame.map(|side| side / self.cfg.vq_factor())
    }

    /// An LDM image `what` of `width` x `height` has sides that are multiples of
    /// [`ModelConfig::side_multiple`].
    pub fn check_sides(&self, what: &str, width: usize, height: usize) -> Result<(), EngineError> {
        let m = self.cfg.side_multiple();
        if height == 0 || width == 0 || !height.is_multiple_of(m) || !width.is_multiple_of(m) {
            return Err(EngineError::SideMultiple { what: what.to_string(), width, height, multiple: m });
        }
        Ok(())
    }

    /// Records the encoder, decoder and (on use) the samplers for `height` x `width` frames: any
    /// size whose sides are multiples of [`ModelConfig::side_multiple`] for LDM, the config's
    /// square for VIDM (its U-Net was trained at one size).
    pub fn record_for(&mut self, height: usize, width: usize) -> Result<(), EngineError> {
        if [height, width] == self.frame {
            return Ok(());
        }
        match self.cfg.kind {
            ModelKind::Vidm => {
                let size = self.cfg.image_size();
                return Err(EngineError::FrameSize { frame: 0, width, height, size });
            }
            ModelKind::Ldm => self.check_sides("the request's images", width, height)?,
        }
        crate::limits::clip(1, height.max(width))?;
        let frame = [height, width];
        self.encoder = Engine::record_encoder(&self.gpu, &self.cfg, &self.parts, &self.weights, frame, self.tap_every_op)?;
        self.decoder = Engine::record_decoder(&self.gpu, &self.cfg, &self.parts, &self.weights, frame, self.tap_every_op)?;
        self.samplers.clear();
        self.frame = frame;
        Ok(())
    }

    pub fn encoder(&self) -> &Recorded {
        &self.encoder
    }

    pub fn decoder(&self) -> &Recorded {
        &self.decoder
    }

    pub fn uses_ema(&self) -> bool {
        self.parts.uses_ema
    }

    pub fn weight_bytes(&self) -> u64 {
        self.weights.total_bytes()
    }

    /// encode() of one masked frame (3, H, W) of [`Self::frame_size`] in [-1, 1] -> (embed, h, w).
    pub fn encode(&self, hand_image: &[f32]) -> Result<Vec<f32>, GpuError> {
        self.encoder.input.write_f32(&self.gpu, hand_image);
        self.encoder.program.run(&self.gpu)?;
        self.encoder.tap("encoded").expect("recorded").read_f32(&self.gpu)
    }

    /// decode() of one latent (embed, h, w): (codes, image (3, H, W)).
    pub fn decode(&self, latent: &[f32]) -> Result<(Vec<u32>, Vec<f32>), GpuError> {
        self.decoder.input.write_f32(&self.gpu, latent);
        self.decoder.program.run(&self.gpu)?;
        let codes = self.decoder.tap("codes").expect("recorded").read_u32(&self.gpu)?;
        Ok((codes, self.decoder.tap("image").expect("recorded").read_f32(&self.gpu)?))
    }

    /// The largest batch up to `want` whose step fits the adapter's binding limits (the full model
    /// at B = 4 exceeds lavapipe's 128 MiB bindings, B = 1 does not), recording it.
    pub fn batch_that_fits(&mut self, want: usize, steps: usize) -> Result<usize, GpuError> {
        let mut batch = want;
        loop {
            match self.sampler(batch, steps) {
                Ok(_) => return Ok(batch),
                Err(GpuError::Limit { .. }) if batch > 1 => batch = batch.div_ceil(2),
                Err(e) => return Err(e),
            }
        }
    }

    /// The sampler recorded for (batch, steps), recorded on first use.
    pub fn sampler(&mut self, batch: usize, steps: usize) -> Result<&DdimSampler, GpuError> {
        if !self.samplers.contains_key(&(batch, steps)) {
            let s = DdimSampler::new(
                &self.gpu,
                &self.parts.unet,
                &self.weights,
                batch,
                self.latent_size(),
                steps,
                self.tap_every_op,
                self.precision.activations(),
            )?;
            self.samplers.insert((batch, steps), s);
        }
        Ok(&self.samplers[&(batch, steps)])
    }

    /// Records the samplers of `batches` (each lowered to what fits) for `steps`, and runs each
    /// recorded program once (the encoder, the decoder, one step of each sampler) on whatever its
    /// buffers hold, so the driver has compiled every pipeline before the first request: that
    /// request then takes the time of the later ones. Requests write every input they read, so
    /// nothing of this reaches a result.
    pub fn warm_up(&mut self, batches: &[usize], steps: usize, eta: f64) -> Result<(), EngineError> {
        let schedule = self.schedule(steps, eta)?;
        for &want in batches {
            let batch = self.batch_that_fits(want, steps)?;
            self.samplers[&(batch, steps)].step(&schedule.step(0));
        }
        self.encoder.program.run(&self.gpu)?;
        self.decoder.program.run(&self.gpu)?;
        Ok(self.gpu.wait()?)
    }

    pub fn schedule(&self, steps: usize, eta: f64) -> Result<DdimSchedule, EngineError> {
        Ok(DdimSchedule::new(&self.alphas_cumprod, steps, eta)?)
    }

    /// cond (T, embed + 1, h, w) of one row: [enc_f, mask_f[::4, ::4]] per frame in `order`, on
    /// the host: the reference that [`Engine::run`]'s device-side assembly is tested against.
    pub fn conditioning(&self, encoded: &[Vec<f32>], frames: &[PreparedFrame], order: &[usize]) -> Vec<f32> {
        let factor = self.cfg.vq_factor();
        order.iter().flat_map(|&f| encoded[f].iter().copied().chain(frames[f].mask_down(factor))).collect()
    }

    /// The encoder's input of a frame, as the model's own glue builds it: VIDM's hand image
    /// (spec §1.6), or LDM's `(1 - mask) * image * 2 - 1` (`scripts/inpaint.py`).
    pub fn encoder_input(&self, frame: &PreparedFrame) -> Vec<f32> {
        match self.cfg.kind {
            ModelKind::Vidm => frame.hand_image(),
            ModelKind::Ldm => frame.masked_image(),
        }
    }
}
