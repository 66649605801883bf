//! Adapter choice and device creation.
//!
//! Order of preference: an adapter named by `--adapter` / `VIDM_ADAPTER` (case-insensitive substring),
//! else a hardware GPU, else Mesa lavapipe, else any other software adapter (SwiftShader: about 10x
//! slower than lavapipe here). `WGPU_BACKEND` limits the backends searched. The device gets the
//! adapter's real limits, not WebGPU's defaults.

use super::GpuError;

/// Which adapter to use; `name` is a case-insensitive substring of the adapter's name.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AdapterRequest {
    pub name: Option<String>,
    /// How kernel schedules are picked; None: `VIDM_SCHEDULE`, else the cached table.
    pub schedules: Option<super::SchedulePolicy>,
}

impl AdapterRequest {
    /// `--adapter` when given, else the `VIDM_ADAPTER` environment variable.
    pub fn from_arg_or_env(arg: Option<String>) -> Self {
        let name = arg.or_else(|| std::env::var("VIDM_ADAPTER").ok()).filter(|s| !s.is_empty());
        AdapterRequest { name, schedules: None }
    }
}

/// What the choice ranks and `vidm info --all` lists of one adapter.
#[derive(Clone, Debug)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: wgpu::Backend,
    pub device_type: wgpu::DeviceType,
    pub driver: String,
    pub driver_info: String,
    pub vendor: u32,
    pub device: u32,
    pub features: wgpu::Features,
    pub limits: wgpu::Limits,
}

impl AdapterSummary {
    fn of(adapter: &wgpu::Adapter) -> AdapterSummary {
        let i = adapter.get_info();
        AdapterSummary {
            name: i.name,
            backend: i.backend,
            device_type: i.device_type,
            driver: i.driver,
            driver_info: i.driver_info,
            vendor: i.vendor,
            device: i.device,
            features: adapter.features(),
            limits: adapter.limits(),
        }
    }

    /// Mesa's lavapipe: its Vulkan device is named after the llvmpipe rasterizer it runs on.
    fn is_lavapipe(&self) -> bool {
        self.name.to_lowercase().contains("llvmpipe") || self.driver.eq_ignore_ascii_case("llvmpipe")
    }

    /// Sort key of the default choice, lowest first.
    fn preference(&self) -> (u32, u32) {
        let class = match self.device_type {
            wgpu::DeviceType::DiscreteGpu => 0,
            wgpu::DeviceType::IntegratedGpu => 1,
            wgpu::DeviceType::VirtualGpu => 2,
            wgpu::DeviceType::Other => 3,
            wgpu::DeviceType::Cpu if self.is_lavapipe() => 4,
            wgpu::DeviceType::Cpu => 5,
        };
        let backend = match self.backend {
            wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
            _ => 1,
        };
        (class, backend)
    }

    /// One line naming the adapter, for logs.
    pub fn describe(&self) -> String {
        // SwiftShader leaves driver_info empty; its driver name says what it is.
        let driver = if self.driver_info.is_empty() { &self.driver } else { &self.driver_info };
        format!("{} ({:?}, {:?}, {driver})", self.name, self.backend, self.device_type)
    }

    /// The limits the engine plans against, by their wgpu names.
    pub fn planned_limits(&self) -> [(&'static str, u64); 7] {
        let l = &self.limits;
        [
            ("max_buffer_size", l.max_buffer_size),
            ("max_storage_buffer_binding_size", l.max_storage_buffer_binding_size),
            ("max_uniform_buffer_binding_size", l.max_uniform_buffer_binding_size),
            ("max_storage_buffers_per_shader_stage", u64::from(l.max_storage_buffers_per_shader_stage)),
            ("max_compute_workgroup_storage_size", u64::from(l.max_compute_workgroup_storage_size)),
            ("max_compute_invocations_per_workgroup", u64::from(l.max_compute_invocations_per_workgroup)),
            ("max_compute_workgroups_per_dimension", u64::from(l.max_compute_workgroups_per_dimension)),
        ]
    }

    /// The optional features the engine uses: f16 storage, timestamp queries.
    pub fn shader_f16(&self) -> bool {
        self.features.contains(wgpu::Features::SHADER_F16)
    }

    pub fn timestamp_query(&self) -> bool {
        self.features.contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// The adapter's entry in `vidm info`: identity, the features the engine uses, the limits it plans against.
    pub fn report(&self) -> String {
        use std::fmt::Write;
        let yes = |b| if b { "yes" } else { "no" };
        let mut text = format!(
            "adapter: {}\nbackend: {:?}\ndevice type: {:?}\ndriver: {} {}\nvendor/device: {:#x}/{:#x}\n\
             f16 storage (SHADER_F16): {}\ntimestamp queries: {}\nlimits:\n",
            self.name,
            self.backend,
            self.device_type,
            self.driver,
            self.driver_info,
            self.vendor,
            self.device,
            yes(self.shader_f16()),
            yes(self.timestamp_query()),
        );
        self.planned_limits().iter().for_each(|(name, value)| _ = writeln!(text, "  {name}: {value}"));
        text
    }
}

/// The index of the adapter to use: the best-ranked one whose name contains the requested name,
/// or the best-ranked of all without a request.
pub fn choose(adapters: &[AdapterSummary], request: &AdapterRequest) -> Result<usize, GpuError> {
    if adapters.is_empty() {
        return Err(GpuError::NoAdapters);
    }
    let wanted = request.name.as_ref().map(|n| n.to_lowercase());
    let matches = |a: &AdapterSummary| wanted.as_ref().is_none_or(|w| a.name.to_lowercase().contains(w));
    (0..adapters.len()).filter(|&i| matches(&adapters[i])).min_by_key(|&i| adapters[i].preference()).ok_or_else(|| {
        let names: Vec<String> = adapters.iter().map(AdapterSummary::describe).collect();
        GpuError::NoMatch { wanted: request.name.clone().unwrap_or_default(), available: names }
    })
}

/// Every adapter of the backends `WGPU_BACKEND` allows, as wgpu enumerates them.
fn enumerate() -> Vec<wgpu::Adapter> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
}

/// `vidm info --all`: every adapter found, the one `request` (or the default order) picks marked.
pub fn adapters_report(request: &AdapterRequest) -> Result<String, GpuError> {
    let adapters: Vec<AdapterSummary> = enumerate().iter().map(AdapterSummary::of).collect();
    let chosen = choose(&adapters, request)?;
    let how = match &request.name {
        Some(name) => format!("the first match of '{name}' in that order"),
        None => "a hardware GPU, then lavapipe, then other software adapters; --adapter NAME or VIDM_ADAPTER picks by name".into(),
    };
    let mut out = format!("{} adapter(s); the engine uses the one marked (*): {how}\n", adapters.len());
    for (i, a) in adapters.iter().enumerate() {
        let mark = if i == chosen { " (*)" } else { "" };
        out.push_str(&format!("\n[{i}]{mark}\n{}", a.report()));
    }
    Ok(out)
}

/// A device and its queue, with the facts about the adapter that the engine plans against.
pub struct Device {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    pub features: wgpu::Features,
}

impl Device {
    pub fn new(request: &AdapterRequest) -> Result<Device, GpuError> {
        Device::with_limits(request, |limits| limits)
    }

    /// A device whose limits are `adjust` of the adapter's (tests lower them to act as a smaller GPU).
    pub fn with_limits(request: &AdapterRequest, adjust: impl FnOnce(wgpu::Limits) -> wgpu::Limits) -> Result<Device, GpuError> {
        let mut adapters = enumerate();
        let summaries: Vec<AdapterSummary> = adapters.iter().map(AdapterSummary::of).collect();
        let adapter = adapters.swap_remove(choose(&summaries, request)?);
        let info = adapter.get_info();
        let limits = adjust(adapter.limits());
        let wanted = wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::SHADER_F16 | wgpu::Features::SUBGROUP;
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

    /// What `vidm info` reports of it, as data (every front end renders this one struct).
    pub fn summary(&self) -> AdapterSummary {
        let i = &self.info;
        AdapterSummary {
            name: i.name.clone(),
            backend: i.backend,
            device_type: i.device_type,
            driver: i.driver.clone(),
            driver_info: i.driver_info.clone(),
            vendor: i.vendor,
            device: i.device,
            features: self.features,
            limits: self.limits.clone(),
        }
    }

    /// One line naming the adapter, for logs.
    pub fn describe(&self) -> String {
        self.summary().describe()
    }

    /// Whether kernels may use subgroup operations (the third optional feature the engine uses) on
    /// subgroups of at least `lanes` invocations.
    pub fn has_subgroups(&self, lanes: u32) -> bool {
        self.features.contains(wgpu::Features::SUBGROUP) && self.info.subgroup_min_size >= lanes
    }

    /// The whole report of `vidm info`.
    pub fn report(&self) -> String {
        self.summary().report()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wgpu::{Backend, DeviceType};

    fn adapter(name: &str, driver: &str, device_type: DeviceType, backend: Backend) -> AdapterSummary {
        AdapterSummary {
            name: name.into(),
            backend,
            device_type,
            driver: driver.into(),
            driver_info: String::new(),
            vendor: 0,
            device: 0,
            features: wgpu::Features::empty(),
            limits: wgpu::Limits::default(),
        }
    }

    fn swiftshader() -> AdapterSummary {
        adapter("SwiftShader Device (Subzero)", "SwiftShader driver", DeviceType::Cpu, Backend::Vulkan)
    }

    fn lavapipe() -> AdapterSummary {
        adapter("llvmpipe (LLVM 15.0.6, 256 bits)", "llvmpipe", DeviceType::Cpu, Backend::Vulkan)
    }

    fn pick(adapters: &[AdapterSummary], name: Option<&str>) -> Result<String, GpuError> {
        choose(adapters, &AdapterRequest { name: name.map(String::from), schedules: None }).map(|i| adapters[i].name.clone())
    }

    #[test]
    fn default_prefers_hardware_then_lavapipe_then_other_software() {
        let gpu = adapter("NVIDIA GeForce RTX 4090", "NVIDIA", DeviceType::DiscreteGpu, Backend::Vulkan);
        let igpu = adapter("Intel(R) UHD Graphics 770", "Intel open-source Mesa driver", DeviceType::IntegratedGpu, Backend::Vulkan);
        // Either enumeration order: the loader lists ICDs in no fixed order.
        assert_eq!(pick(&[swiftshader(), lavapipe()], None).unwrap(), lavapipe().name);
        assert_eq!(pick(&[lavapipe(), swiftshader()], None).unwrap(), lavapipe().name);
        assert_eq!(pick(&[swiftshader()], None).unwrap(), swiftshader().name);
        assert_eq!(pick(&[swiftshader(), lavapipe(), igpu.clone()], None).unwrap(), igpu.name);
        assert_eq!(pick(&[igpu, lavapipe(), gpu.clone(), swiftshader()], None).unwrap(), gpu.name);
        // lavapipe through GL ranks below lavapipe through Vulkan.
        let gl = adapter("llvmpipe (LLVM 15.0.6, 256 bits)", "", DeviceType::Cpu, Backend::Gl);
        assert_eq!(choose(&[gl, lavapipe()], &AdapterRequest::default()).unwrap(), 1);
    }

    #[test]
    fn a_requested_name_is_a_case_insensitive_substring() {
        let both = [lavapipe(), swiftshader()];
        assert_eq!(pick(&both, Some("swiftshader")).unwrap(), swiftshader().name);
        assert_eq!(pick(&both, Some("LLVMpipe")).unwrap(), lavapipe().name);
        let e = pick(&both, Some("radeon")).unwrap_err().to_string();
        assert!(e.contains("no adapter matches 'radeon'") && e.contains("SwiftShader Device") && e.contains("llvmpipe"), "{e}");
        assert!(pick(&[], None).unwrap_err().to_string().contains("mesa-vulkan-drivers"));
    }
}
