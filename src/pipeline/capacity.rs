//! What a run may allocate on its device and host: the adapter's largest storage binding (every
//! tensor is bound whole) and the machine's available memory, checked before anything large is
//! allocated, naming the setting that asked for it.

use crate::gpu::Gpu;
use crate::limits::{available_memory, frame_host_bytes, frame_side, within_memory, LimitError};
use crate::model::ModelConfig;
use crate::setting::Setting;

/// What a run may allocate: the adapter's largest storage binding (every tensor is bound whole) and
/// the machine's available memory (None where it cannot be read).
#[derive(Clone, Copy, Debug)]
pub struct Capacity {
    pub binding: u64,
    pub memory: Option<u64>,
}

impl Capacity {
    pub fn of(gpu: &Gpu) -> Capacity {
        let l = &gpu.device.limits;
        Capacity { binding: l.max_storage_buffer_binding_size.min(l.max_buffer_size), memory: available_memory() }
    }

    /// `value` of `setting` needs one device buffer of `device` bytes and `host` bytes of memory.
    pub fn check(&self, setting: Setting, value: usize, what: &'static str, device: u64, host: u64) -> Result<(), LimitError> {
        if device > self.binding {
            let limit = "the adapter's largest storage binding";
            return Err(LimitError::TooLarge { setting, value, what, needed: device, limit, allowed: self.binding, hint: String::new() });
        }
        within_memory(self.memory, setting, value, what, host)
    }

    /// The temporal baseline at `side` (`--size`), `rows` targets per submit: its largest buffer
    /// is the (rows, 4, 3, side, side) f32 frame batch. Returns how many rows fit (at most `rows`).
    pub fn temporal(&self, side: usize, rows: usize) -> Result<usize, LimitError> {
        frame_side(side)?;
        let per_row = 4 * 3 * 4 * (side as u64).pow(2);
        let fit = ((self.binding / per_row) as usize).min(rows).max(1);
        let host = per_row * fit as u64 + frame_host_bytes(side) * 4;
        self.check(Setting::Size, side, "one frame batch of the temporal baseline", per_row * fit as u64, host).map_err(|e| {
            with_hint(e, format!("; the largest side that fits is {}", ((self.binding / (4 * 3 * 4)) as f64).sqrt().floor() as u64))
        })?;
        Ok(fit)
    }

    /// A model config's largest activation at batch 1 (the VQ autoencoder's full-resolution
    /// feature map, or the U-Net's first level over all its frames), checked before its weights
    /// are read.
    pub fn model(&self, cfg: &ModelConfig) -> Result<(), LimitError> {
        let (u, v) = (&cfg.unet, &cfg.vq);
        let vq = (v.ch * v.ch_mult[0]) as u64 * (v.resolution as u64).pow(2) * 4;
        let unet = (u.frames * u.model_channels * u.channel_mult[0]) as u64 * (u.image_size as u64).pow(2) * 4;
        self.check(
            Setting::ConfigResolution,
            v.resolution,
            "the model's largest activation",
            vq.max(unet),
            frame_host_bytes(v.resolution) * 4,
        )
    }

    /// One frame's segmentation at `side` (of `setting`): each of `buffers` (what, f32 elements)
    /// is one device buffer, and the host holds them all twice over (the resize's planes, the
    /// read-back logits).
    pub fn segmentation(&self, setting: Setting, side: usize, buffers: &[(&'static str, u64)]) -> Result<(), LimitError> {
        let bytes = |elements: u64| elements.saturating_mul(4);
        buffers.iter().try_for_each(|&(what, n)| self.check(setting, side, what, bytes(n), 0))?;
        let host = buffers.iter().fold(0u64, |sum, &(_, n)| sum.saturating_add(bytes(n).saturating_mul(2)));
        self.check(setting, side, "the network input and logits on the host", 0, host)
    }
}

fn with_hint(e: LimitError, text: String) -> LimitError {
    match e {
        LimitError::TooLarge { setting, value, what, needed, limit, allowed, .. } => {
            LimitError::TooLarge { setting, value, what, needed, limit, allowed, hint: text }
        }
        other => other,
    }
}
