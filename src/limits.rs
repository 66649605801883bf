//! The bounds every user-given number is checked against, before any work or large allocation:
//! the numeric flags' ranges (each with the reason for it), and host memory. What the adapter can
//! take is `pipeline::capacity`'s (it needs the device).
//! Errors name the setting (in the words of the front end that renders them, see
//! [`crate::setting`]) and the limit.

use crate::setting::{number, Setting, Worded, Words};
use std::fmt;

#[derive(Debug, thiserror::Error)]
pub enum LimitError {
    #[error("{}", self.in_words(Words::Rust))]
    OutOfRange { setting: Setting, value: String, range: String, why: &'static str },
    #[error("{}", self.in_words(Words::Rust))]
    TooLarge { setting: Setting, value: usize, what: &'static str, needed: u64, limit: &'static str, allowed: u64, hint: String },
}

impl LimitError {
    /// The setting out of bounds.
    pub fn setting(&self) -> Setting {
        match self {
            LimitError::OutOfRange { setting, .. } | LimitError::TooLarge { setting, .. } => *setting,
        }
    }
}

impl Worded for LimitError {
    fn write_in(&self, words: Words, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LimitError::OutOfRange { setting, value, range, why } => write!(f, "{}: must be {range} ({why})", setting.given(words, value)),
            LimitError::TooLarge { setting, value, what, needed, limit, allowed, hint } => {
                write!(f, "{}: {what} needs {needed} bytes, more than {limit} allows ({allowed} bytes){hint}", setting.given(words, value))
            }
        }
    }
}

/// The largest frame side any flag or config may ask for: 16384² RGB frames are 805 MB each.
pub const MAX_FRAME_SIDE: usize = 16384;
/// `--batch`: the engine lowers it to what the adapter's bindings take; more rows than this never fit.
pub const MAX_BATCH: usize = 1024;
/// `--fps`: far above any camera; keeps the context gap round(0.72 s · fps) a small integer.
pub const MAX_FPS: f64 = 10_000.0;
/// `--frames` of the synthetic demo clip.
pub const MAX_DEMO_FRAMES: usize = 10_000;
/// `--full-frame`: windows per frame. A window is a square of the frame's shorter side, each
/// inpainted as its own sample, so the work grows with ceil(long side / short side): 2 windows for
/// 16:9, 3 for 21:9, 4 for a 32:9 panorama. 8 (up to 8:1) takes any camera's frame; a strip such as
/// 2000x8 would need 250 windows of 8 px squares magnified to the model's size, minutes of work on
/// nothing the model can inpaint.
pub const MAX_FULL_FRAME_WINDOWS: usize = 8;
/// Seconds a tuning phase may take (`--schedules tune:SECONDS`): a day.
pub const MAX_TUNE_BUDGET_S: f64 = 86_400.0;
/// Bytes of host memory per pixel of each frame a clip holds: the decoded RGB and mask, their
/// pre-processed (cropped, resized, dilated) copies and the outputs written from them.
pub const HOST_BYTES_PER_FRAME_PIXEL: u64 = 32;

fn out_of_range(setting: Setting, value: impl ToString, range: impl ToString, why: &'static str) -> LimitError {
    LimitError::OutOfRange { setting, value: value.to_string(), range: range.to_string(), why }
}

/// `--eta`, DDIM's noise scale. σ = eta·sqrt((1 − ᾱ_prev)/(1 − ᾱ)·(1 − ᾱ/ᾱ_prev)) must keep
/// 1 − ᾱ_prev − σ² ≥ 0 (the square root of the update's direction term), which holds at every step
/// of every schedule exactly when eta ≤ 1 (1 is DDPM's posterior variance, 0 deterministic DDIM); a
/// negative eta only flips the noise's sign, which means nothing.
pub fn eta(value: f64) -> Result<f64, LimitError> {
    if value.is_finite() && (0.0..=1.0).contains(&value) {
        return Ok(value);
    }
    Err(out_of_range(
        Setting::Eta,
        number(value),
        "a finite number in 0..=1",
        "DDIM's sigma must keep 1 - a_prev - sigma^2 >= 0 at every step, true for every schedule exactly when eta <= 1; 0 is deterministic, 1 the paper's",
    ))
}

/// `--steps`: at least one DDIM step (the upper bound, the model's timesteps, is checked by the
/// schedule once the model is known).
pub fn steps(value: usize) -> Result<usize, LimitError> {
    match value {
        0 => Err(out_of_range(Setting::Steps, value, "at least 1", "DDIM needs at least one step")),
        v => Ok(v),
    }
}

/// `--steps` against a model with `timesteps` diffusion steps.
pub fn steps_of_model(value: usize, timesteps: usize) -> Result<usize, LimitError> {
    steps(value)?;
    if value > timesteps {
        return Err(out_of_range(
            Setting::Steps,
            value,
            format!("in 1..={timesteps}"),
            "DDIM steps are a subset of the model's diffusion timesteps",
        ));
    }
    Ok(value)
}

/// `--batch`: targets sampled together.
pub fn batch(value: usize) -> Result<usize, LimitError> {
    if (1..=MAX_BATCH).contains(&value) {
        return Ok(value);
    }
    Err(out_of_range(
        Setting::Batch,
        value,
        format!("in 1..={MAX_BATCH}"),
        "targets sampled together; the engine lowers it to what the adapter takes",
    ))
}

/// A call's or stream's frame rate (its `fps` argument).
pub fn fps(value: f64) -> Result<f64, LimitError> {
    frame_rate(Setting::Fps, value)
}

/// `--fps`, `FactorizerSettings::fps`: the frame rate of clips that carry none.
pub fn clip_fps(value: f64) -> Result<f64, LimitError> {
    frame_rate(Setting::ClipFps, value)
}

fn frame_rate(setting: Setting, value: f64) -> Result<f64, LimitError> {
    if value.is_finite() && value > 0.0 && value <= MAX_FPS {
        return Ok(value);
    }
    Err(out_of_range(
        setting,
        number(value),
        format!("a finite number in (0, {MAX_FPS}]"),
        "context frames are round(0.72 s * fps) frames apart",
    ))
}

/// The seconds a tuning phase may spend timing schedules.
pub fn tune_budget(value: f64) -> Result<f64, LimitError> {
    if value.is_finite() && (0.0..=MAX_TUNE_BUDGET_S).contains(&value) {
        return Ok(value);
    }
    Err(out_of_range(
        Setting::TuneBudget,
        number(value),
        format!("a finite number of seconds in 0..={MAX_TUNE_BUDGET_S}"),
        "shapes past the budget keep their default schedule",
    ))
}

/// `--size`: the side of the square frames (the temporal baseline's; VIDM's comes from its config).
pub fn frame_side(value: usize) -> Result<usize, LimitError> {
    if (1..=MAX_FRAME_SIDE).contains(&value) {
        return Ok(value);
    }
    Err(out_of_range(Setting::Size, value, format!("in 1..={MAX_FRAME_SIDE}"), "the side of the square frames in pixels"))
}

/// A frame's width or height, as `setting` names it: bounded like `--size`.
pub fn frame_dimension(setting: Setting, value: usize) -> Result<usize, LimitError> {
    if (1..=MAX_FRAME_SIDE).contains(&value) {
        return Ok(value);
    }
    Err(out_of_range(setting, value, format!("in 1..={MAX_FRAME_SIDE}"), "a frame's width or height in pixels"))
}

/// The segmenter's resize, the shorter side of its network input, as `setting` names it (`vidm
/// segment --size`, `factor --seg-size`, a binding's field): bounded like `--size`.
pub fn segmenter_side(setting: Setting, value: usize) -> Result<usize, LimitError> {
    if (1..=MAX_FRAME_SIDE).contains(&value) {
        return Ok(value);
    }
    Err(out_of_range(setting, value, format!("in 1..={MAX_FRAME_SIDE}"), "the shorter side of the segmenter's network input in pixels"))
}

/// `--dilation` and `--dot-radius`: pixel counts; beyond the largest frame side they change nothing.
pub fn pixels(setting: Setting, value: usize) -> Result<usize, LimitError> {
    if value <= MAX_FRAME_SIDE {
        return Ok(value);
    }
    Err(out_of_range(
        setting,
        value,
        format!("in 0..={MAX_FRAME_SIDE}"),
        "a length in pixels; a larger one covers every frame the same way",
    ))
}

/// `--frames` of the synthetic demo clip: at least one sample of `per_sample` frames.
pub fn demo_frames(value: usize, per_sample: usize) -> Result<usize, LimitError> {
    if (per_sample..=MAX_DEMO_FRAMES).contains(&value) {
        return Ok(value);
    }
    Err(out_of_range(Setting::DemoFrames, value, format!("in {per_sample}..={MAX_DEMO_FRAMES}"), "the model takes samples of 4 frames"))
}

/// The windows a `width` x `height` frame needs under `--full-frame`, at most [`MAX_FULL_FRAME_WINDOWS`].
pub fn full_frame_windows(width: usize, height: usize) -> Result<usize, LimitError> {
    let windows = width.max(height).div_ceil(width.min(height).max(1));
    if windows <= MAX_FULL_FRAME_WINDOWS {
        return Ok(windows);
    }
    Err(out_of_range(
        Setting::FullFrame,
        format!("{width}x{height} ({windows} windows)"),
        format!("at most {MAX_FULL_FRAME_WINDOWS} windows per frame (the long side at most {MAX_FULL_FRAME_WINDOWS} times the short)"),
        "each window, a square of the short side, is inpainted on its own: 2 for 16:9, 4 for a 32:9 panorama",
    ))
}

/// A clip of `frames` frames pre-processed to `side`, checked against the available memory before
/// any frame is decoded.
pub fn clip(frames: usize, side: usize) -> Result<(), LimitError> {
    host_memory(Setting::Frames, frames, "the clip, pre-processed", frame_host_bytes(side).saturating_mul(frames as u64))
}

/// `bytes` of host memory that `value` of `setting` asks for (`what`), checked against the available
/// memory before they are allocated (a binding's copy of its caller's images, say).
pub fn host_memory(setting: Setting, value: usize, what: &'static str, bytes: u64) -> Result<(), LimitError> {
    within_memory(available_memory(), setting, value, what, bytes)
}

/// `bytes` of host memory against `memory` (the available memory as read once; None: unknown).
pub fn within_memory(memory: Option<u64>, setting: Setting, value: usize, what: &'static str, bytes: u64) -> Result<(), LimitError> {
    match memory {
        Some(memory) if bytes > memory => Err(LimitError::TooLarge {
            setting,
            value,
            what,
            needed: bytes,
            limit: "the machine's available memory",
            allowed: memory,
            hint: String::new(),
        }),
        _ => Ok(()),
    }
}

/// Host bytes one frame of side `side` holds through a run.
pub fn frame_host_bytes(side: usize) -> u64 {
    HOST_BYTES_PER_FRAME_PIXEL * (side as u64).pow(2)
}

/// `MemAvailable` of /proc/meminfo (Linux); None elsewhere.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// A command's numeric flags (those it has), checked together before any work.
#[derive(Clone, Debug, Default)]
pub struct Flags {
    pub steps: Option<usize>,
    pub eta: Option<f64>,
    pub batch: Option<usize>,
    pub size: Option<usize>,
    pub fps: Option<f64>,
    pub dilation: Option<usize>,
    pub dot_radius: Option<usize>,
    /// The demo's synthetic clip length.
    pub demo_frames: Option<usize>,
}

impl Flags {
    pub fn check(&self) -> Result<(), LimitError> {
        self.steps.map(steps).transpose()?;
        self.eta.map(eta).transpose()?;
        self.batch.map(batch).transpose()?;
        self.size.map(frame_side).transpose()?;
        self.fps.map(clip_fps).transpose()?;
        self.dilation.map(|v| pixels(Setting::Dilation, v)).transpose()?;
        self.dot_radius.map(|v| pixels(Setting::DotRadius, v)).transpose()?;
        self.demo_frames.map(|v| demo_frames(v, 4)).transpose()?;
        Ok(())
    }
}
