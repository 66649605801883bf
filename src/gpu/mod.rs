//! The GPU layer: device choice, tensors and their pool, the kernel (pipeline) cache, and the
//! recorder that turns a model evaluation into one replayable compute pass.

mod device;
mod kernel;
mod params;
mod plan;
mod program;
mod tensor;
pub mod tune;

pub use device::{adapters_report, choose, AdapterRequest, AdapterSummary, Device};
pub use kernel::{Define, Kernel, KernelCache, KernelNeeds, SourceError, SHADER_FAMILIES};
pub use params::{FamilyLayout, Field, KernelParams, StructLayout, WgslScalar};
pub use plan::{Lifetime, MemoryPlan};
pub use program::{grid_1d, Cost, Op, Program, Recorder, Recording};
pub use tensor::{DType, Tensor};
pub use tune::{SchedulePolicy, TuneReport, Tuner};

use std::sync::Arc;

#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error(
        "no GPU adapter found. Install a Vulkan driver; for the software adapter on Debian/Ubuntu run \
             `apt-get install mesa-vulkan-drivers libvulkan1` (lavapipe)"
    )]
    NoAdapters,
    #[error("no adapter matches '{wanted}'; available: {}", available.join("; "))]
    NoMatch { wanted: String, available: Vec<String> },
    #[error("could not create a device on {0}")]
    Device(String),
    #[error("shader {family} does not compile: {message}")]
    Shader { family: String, message: String },
    #[error("shader {family}: {source}")]
    Source { family: String, source: SourceError },
    /// Boxed: every error that wraps a `GpuError` would otherwise carry its size.
    #[error(transparent)]
    KernelSchedule(Box<tune::KernelScheduleError>),
    #[error("{what} needs {needed} but the adapter allows {allowed}")]
    Limit { what: String, needed: u64, allowed: u64 },
    #[error("reading back a buffer failed: {0}")]
    Poll(#[from] wgpu::PollError),
    #[error("reading back a buffer failed: {0}")]
    Map(#[from] wgpu::BufferAsyncError),
    #[error("reading back a buffer failed: the device dropped the mapping's callback")]
    MapLost,
    #[error("reading back a buffer failed: {0}")]
    MapRange(#[from] wgpu::MapRangeError),
    /// The memory planner's invariant failed (a planner bug, caught before any buffer exists).
    #[error("memory plan: {first} and {second} share pool buffer {buffer} while both are live")]
    Aliased { first: String, second: String, buffer: usize },
    #[error("memory plan: {tensor} ({bytes} B) is in pool buffer {buffer} of {size} B")]
    Undersized { tensor: String, bytes: u64, buffer: usize, size: u64 },
}

/// Names no setting.
impl crate::setting::Worded for GpuError {}

impl From<tune::KernelScheduleError> for GpuError {
    fn from(e: tune::KernelScheduleError) -> GpuError {
        GpuError::KernelSchedule(Box::new(e))
    }
}

/// The device plus the per-device caches every op draws on.
pub struct Gpu {
    pub device: Device,
    pub kernels: KernelCache,
    /// Which schedule each tuned family records at a shape.
    pub tuner: Tuner,
}

impl Gpu {
    pub fn new(request: &AdapterRequest) -> Result<Arc<Gpu>, GpuError> {
        Ok(Arc::new(Gpu::on(Device::new(request)?, request)?))
    }

    /// The caches around an opened device; its schedules per `request.schedules` (else `VIDM_SCHEDULE`).
    pub fn on(device: Device, request: &AdapterRequest) -> Result<Gpu, GpuError> {
        let policy = match &request.schedules {
            Some(policy) => policy.clone(),
            None => SchedulePolicy::from_env()?,
        };
        let tuner = Tuner::new(&device.info, policy, tune::default_cache_dir().as_deref());
        Ok(Gpu { device, kernels: KernelCache::default(), tuner })
    }

    /// The adapter's report (`Device::report`), then how it picks schedules and what it has measured.
    pub fn report(&self) -> String {
        let t = &self.tuner;
        let policy = match t.policy() {
            SchedulePolicy::Cached => "the cached table, else each family's default (nothing timed)".to_string(),
            SchedulePolicy::Defaults => "each family's default for the device type".to_string(),
            SchedulePolicy::Tune { budget_s } => format!("tuned at build for up to {budget_s} s, then the table"),
            SchedulePolicy::Forced(_) => format!("forced: {} (others from the table)", t.policy().spec()),
        };
        let mut file = t.cache_file().map_or("none (no $XDG_CACHE_HOME or $HOME)".into(), |f| f.display().to_string());
        if let Some(note) = t.cache_note() {
            file = format!("{file} ({note})");
        }
        let choices = t.choices();
        let known =
            if choices.is_empty() { "  none tuned (`vidm tune` measures them)\n".to_string() } else { tune::choices_report(&choices) };
        format!("{}schedules: {policy}\nschedule table: {}\nschedule cache: {file}\n{known}", self.device.report(), t.table_id())
    }

    pub fn wgpu(&self) -> &wgpu::Device {
        &self.device.device
    }

    pub fn queue(&self) -> &wgpu::Queue {
        &self.device.queue
    }

    /// Fails unless a buffer of `bytes` can be created and bound whole as storage.
    pub fn check_binding(&self, what: &str, bytes: u64) -> Result<(), GpuError> {
        let l = &self.device.limits;
        let allowed = l.max_storage_buffer_binding_size.min(l.max_buffer_size);
        if bytes > allowed {
            return Err(GpuError::Limit { what: what.into(), needed: bytes, allowed });
        }
        Ok(())
    }

    /// Waits until all submitted work is done.
    pub fn wait(&self) -> Result<(), GpuError> {
        self.wgpu().poll(wgpu::PollType::wait_indefinitely()).map(|_| ()).map_err(GpuError::Poll)
    }
}
