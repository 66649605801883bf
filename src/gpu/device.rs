//! Adapter choice and device creation.
//!
//! Order of preference: an adapter named by `--adapter` / `VIDM_ADAPTER` (case-insensitive substring),
//! else the best hardware GPU, else the software adapter (Mesa lavapipe). `WGPU_BACKEND` limits the
//! backends searched. The device gets the adapter's real limits, not WebGPU's defaults.

use super::GpuError;

/// Which adapter to use; `name` is a case-insensitive substring of the adapter's name.
#[derive(Clone, Debug, Default)]
pub struct AdapterRequest {
    pub name: Option<String>,
}

impl AdapterRequest {
    /// `--adapter` when given, else the `VIDM_ADAPTER` environment variable.
    pub fn from_arg_or_env(arg: Option<String>) -> Self {
        let name = arg.or_else(|| std::env::var("VIDM_ADAPTER").ok()).filter(|s| !s.is_empty());
        AdapterRequest { name }
    }
}

/// A device and its queue, with the facts about the adapter that the engine plans against.
pub struct Device {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    pub features: wgpu::Features,
}

fn type_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

fn backend_rank(b: wgpu::Backend) -> u32 {
    match b {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        _ => 1,
    }
}

const INSTALL_HINT: &str = "no GPU adapter found. Install a Vulkan driver; for the software adapter on \
Debian/Ubuntu run `apt-get install mesa-vulkan-drivers libvulkan1` (lavapipe)";

impl Device {
    pub fn new(request: &AdapterRequest) -> Result<Device, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        if adapters.is_empty() {
            return Err(GpuError::NoAdapter(INSTALL_HINT.into()));
        }
        let adapter = match &request.name {
            Some(name) => {
                let wanted = name.to_lowercase();
                let names: Vec<String> = adapters.iter().map(|a| describe(&a.get_info())).collect();
                adapters
                    .into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&wanted))
                    .ok_or_else(|| GpuError::NoAdapter(format!("no adapter matches '{name}'; available: {}", names.join("; "))))?
            }
            None => adapters
                .into_iter()
                .min_by_key(|a| {
                    let i = a.get_info();
                    (type_rank(i.device_type), backend_rank(i.backend))
                })
                .expect("non-empty"),
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        let wanted = wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::SHADER_F16;
        let features = adapter.features() & wanted;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("vidm"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| GpuError::Device(format!("{}: {e}", info.name)))?;
        Ok(Device { device, queue, info, limits, features })
    }

    /// One line naming the adapter, for logs.
    pub fn describe(&self) -> String {
        describe(&self.info)
    }

    /// The whole report of `vidm info`.
    pub fn report(&self) -> String {
        let l = &self.limits;
        let i = &self.info;
        format!(
            "adapter: {}\nbackend: {:?}\ndevice type: {:?}\ndriver: {} {}\nvendor/device: {:#x}/{:#x}\nfeatures: {:?}\n\
             limits:\n  max_buffer_size: {}\n  max_storage_buffer_binding_size: {}\n  max_uniform_buffer_binding_size: {}\n  \
             max_storage_buffers_per_shader_stage: {}\n  max_compute_workgroup_storage_size: {}\n  \
             max_compute_invocations_per_workgroup: {}\n  max_compute_workgroups_per_dimension: {}\n",
            i.name,
            i.backend,
            i.device_type,
            i.driver,
            i.driver_info,
            i.vendor,
            i.device,
            self.features,
            l.max_buffer_size,
            l.max_storage_buffer_binding_size,
            l.max_uniform_buffer_binding_size,
            l.max_storage_buffers_per_shader_stage,
            l.max_compute_workgroup_storage_size,
            l.max_compute_invocations_per_workgroup,
            l.max_compute_workgroups_per_dimension,
        )
    }
}

fn describe(i: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?}, {})", i.name, i.backend, i.device_type, i.driver_info)
}
