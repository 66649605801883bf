//! What a caller asks the engine for ([`InpaintRequest`]) and what it gets back ([`Inpainted`] per
//! row, one [`RunReport`] per call). Every route (the CLI's `inpaint`, the factorizer behind
//! `factor`, `batch`, `demo` and streams, the library) builds one of these.

use super::FrameKeys;
use crate::pipeline::cancel::Cancel;
use crate::pipeline::image::Rgb8;
use crate::pipeline::preprocess::PreparedFrame;
use std::time::Duration;

/// Row order of the demo: the other frames ascending, then the target (VIDM-SPEC §1.5).
pub fn frame_order(frames: usize, target: usize) -> Vec<usize> {
    (0..frames).filter(|&f| f != target).chain(std::iter::once(target)).collect()
}

/// Where x_T and the per-step noise of a call come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Noise {
    /// Drawn from `rng::Normal` for all rows as one batch (x_T of every row, then every step's
    /// draw of every row), as the reference draws it.
    Seed(u64),
    /// One row's draws from the seed, repeated for every row, so a frame's result does not depend
    /// on its batch or its neighbours (whole clips and streams agree).
    SharedSeed(u64),
    /// Given tensors for all rows: x_T (rows, C, h, w) and noise (steps, rows, C, h, w).
    Given { x_t: Vec<f32>, noise: Vec<f32> },
}

/// One call: inpaint the last frame of each order.
#[derive(Clone, Debug)]
pub struct InpaintRequest<'a> {
    pub frames: &'a [PreparedFrame],
    /// Per row, the model's T indices into `frames`: context first, the target last.
    pub orders: Vec<Vec<usize>>,
    pub steps: usize,
    pub eta: f64,
    pub noise: Noise,
    /// The most rows sampled together; None: as many as the adapter's binding limits allow.
    pub max_batch: Option<usize>,
    /// Also read back cond, the final latent, the VQ codes and the decoded image of every row
    /// (tests, `--dump`); without it one buffer per batch comes back.
    pub keep_intermediates: bool,
    /// Polled after each DDIM step; when requested the run stops with `EngineError::Cancelled`.
    pub cancel: Option<Cancel>,
    /// The frames as frames of a sequence that later requests take again (a stream's ring): the
    /// engine keeps their latents while the sequence holds them, and encodes only new frames.
    pub keys: Option<FrameKeys>,
}

impl<'a> InpaintRequest<'a> {
    /// The paper's sampling (200 DDIM steps, eta 1, seed 0) of `orders`.
    pub fn new(frames: &'a [PreparedFrame], orders: Vec<Vec<usize>>) -> InpaintRequest<'a> {
        InpaintRequest {
            frames,
            orders,
            steps: 200,
            eta: 1.0,
            noise: Noise::Seed(0),
            max_batch: None,
            keep_intermediates: false,
            cancel: None,
            keys: None,
        }
    }

    /// Each of `targets` (indices into `frames`) with the other frames as context, in
    /// [`frame_order`], as the demo rotates a clip of exactly one sample.
    pub fn targets(frames: &'a [PreparedFrame], targets: &[usize]) -> InpaintRequest<'a> {
        InpaintRequest::new(frames, targets.iter().map(|&k| frame_order(frames.len(), k)).collect())
    }
}

/// What one row produced.
#[derive(Clone, Debug)]
pub struct Inpainted {
    /// The row's frame order (target last), as indices into the request's frames.
    pub order: Vec<usize>,
    /// floor(clip((decoded + 1) * 128)) before paste-back.
    pub generated: Rgb8,
    /// The final frame: original pixels outside the dilated target mask.
    pub result: Rgb8,
    /// With [`InpaintRequest::keep_intermediates`].
    pub kept: Option<Intermediates>,
}

/// A row's intermediate tensors, read back on request.
#[derive(Clone, Debug, PartialEq)]
pub struct Intermediates {
    /// (T, embed + 1, h, w)
    pub cond: Vec<f32>,
    /// The final DDIM latent (C, h, w).
    pub latent: Vec<f32>,
    pub codes: Vec<u32>,
    /// The decoder's output (3, S, S), nominally in [-1, 1].
    pub decoded: Vec<f32>,
}

/// Host<->device traffic of a call (weights and recorded programs excluded; the per-step scalar
/// writes are counted apart).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Transfers {
    pub uploads: usize,
    pub upload_bytes: u64,
    pub readbacks: usize,
    pub readback_bytes: u64,
    /// One small write per DDIM step (timestep, coefficients, embedding).
    pub step_writes: usize,
}

/// Wall time per stage of a call.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// The segmenter's masks of frames given without one (the factorizer's, not the engine's).
    pub segment: Duration,
    /// VQ encoder: every frame the orders use, once (none whose latent was kept, see [`RunReport::kept_latents`]).
    pub encode: Duration,
    /// The DDIM loops (cond assembly and noise upload included).
    pub sample: Duration,
    /// VQ decoder, the readback and paste-back.
    pub decode: Duration,
}

/// How a call ran.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunReport {
    pub adapter: String,
    /// Rows per batch, in order (their sum is the number of rows).
    pub batches: Vec<usize>,
    pub steps: usize,
    /// Dispatches of one recorded DDIM step (of the largest batch), replayed in one pass.
    pub dispatches_per_step: usize,
    /// Bytes of the largest batch's step: its activation pool plus x, cond, noise and the step buffer.
    pub plan_bytes: u64,
    /// Frames run through the VQ encoder.
    pub encoded_frames: usize,
    /// Frames whose latent an earlier call of their sequence kept ([`InpaintRequest::keys`]), not
    /// encoded again.
    pub kept_latents: usize,
    /// Frames the factorizer's segmenter masked.
    pub segmented_frames: usize,
    pub transfers: Transfers,
    pub times: StageTimes,
}

impl RunReport {
    pub fn rows(&self) -> usize {
        self.batches.iter().sum()
    }

    /// Adds a later call's work (the factorizer's clips, a stream's frames).
    pub fn absorb(&mut self, other: &RunReport) {
        if self.adapter.is_empty() {
            self.adapter = other.adapter.clone();
        }
        self.batches.extend(&other.batches);
        self.steps = self.steps.max(other.steps);
        self.dispatches_per_step = self.dispatches_per_step.max(other.dispatches_per_step);
        self.plan_bytes = self.plan_bytes.max(other.plan_bytes);
        self.encoded_frames += other.encoded_frames;
        self.kept_latents += other.kept_latents;
        self.segmented_frames += other.segmented_frames;
        let (t, o) = (&mut self.transfers, &other.transfers);
        t.uploads += o.uploads;
        t.upload_bytes += o.upload_bytes;
        t.readbacks += o.readbacks;
        t.readback_bytes += o.readback_bytes;
        t.step_writes += o.step_writes;
        self.times.segment += other.times.segment;
        self.times.encode += other.times.encode;
        self.times.sample += other.times.sample;
        self.times.decode += other.times.decode;
    }
}

impl std::fmt::Display for RunReport {
    /// The lines the CLI prints after a run (the engine's only when it ran, the segmenter's only
    /// when it did).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = |d: Duration| d.as_secs_f64();
        if self.segmented_frames > 0 {
            let per_frame = 1e3 * s(self.times.segment) / self.segmented_frames as f64;
            writeln!(f, "segment: {} frames in {:.2} s ({per_frame:.1} ms per frame)", self.segmented_frames, s(self.times.segment))?;
        }
        if self.adapter.is_empty() {
            return Ok(());
        }
        let split: Vec<String> = self.batches.iter().map(|b| b.to_string()).collect();
        let t = &self.transfers;
        writeln!(f, "adapter: {}", self.adapter)?;
        writeln!(
            f,
            "U-Net step: {} row(s) in batches of [{}], {} dispatches in one pass, {:.1} MB planned; {} steps",
            self.rows(),
            split.join(", "),
            self.dispatches_per_step,
            self.plan_bytes as f64 / 1e6,
            self.steps
        )?;
        writeln!(
            f,
            "transfers: {} uploads ({:.2} MB), {} readbacks ({:.2} MB), {} step writes",
            t.uploads,
            t.upload_bytes as f64 / 1e6,
            t.readbacks,
            t.readback_bytes as f64 / 1e6,
            t.step_writes
        )?;
        let kept = match self.kept_latents {
            0 => String::new(),
            n => format!(", {n} latents kept from earlier calls"),
        };
        writeln!(
            f,
            "times: encode {:.2} s ({} frames{kept}), sample {:.2} s, decode {:.2} s",
            s(self.times.encode),
            self.encoded_frames,
            s(self.times.sample),
            s(self.times.decode)
        )
    }
}
