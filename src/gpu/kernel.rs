//! Kernel sources and the pipeline cache.
//!
//! A kernel is a shader family (one `.wgsl` file in `shaders/`), an entry point and a set of defines.
//! Its source is: the defines as WGSL `const`s (type defines as `alias`es: the storage element type of
//! a binding, with `enable f16;` first when one is f16), then `shaders/common.wgsl`, then the family file, with
//! `#if NAME` / `#else` / `#endif` lines resolved against boolean defines (so optional bindings vanish
//! from the pipeline layout). Each distinct kernel is validated by naga and compiled once per device.

use super::{DType, Gpu, GpuError};
use std::collections::HashMap;
use std::fmt::Write;
use std::sync::{Arc, Mutex};

/// Every shader family, by file stem.
pub const SHADER_FAMILIES: &[(&str, &str)] = &[
    ("attention", include_str!("../../shaders/attention.wgsl")),
    ("conv", include_str!("../../shaders/conv.wgsl")),
    ("concat", include_str!("../../shaders/concat.wgsl")),
    ("group_norm", include_str!("../../shaders/group_norm.wgsl")),
    ("linear", include_str!("../../shaders/linear.wgsl")),
    ("peak", include_str!("../../shaders/peak.wgsl")),
    ("quantize", include_str!("../../shaders/quantize.wgsl")),
    ("resample", include_str!("../../shaders/resample.wgsl")),
    ("sampler", include_str!("../../shaders/sampler.wgsl")),
    ("temporal", include_str!("../../shaders/temporal.wgsl")),
];

const COMMON: &str = include_str!("../../shaders/common.wgsl");

#[derive(Clone, Debug, PartialEq)]
pub enum Define {
    U32(u32),
    F32(f32),
    Bool(bool),
    /// An element type, emitted as `alias NAME = f32|f16|u32;`.
    Type(DType),
}

/// Why a kernel's WGSL could not be assembled from its family's source and defines.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum SourceError {
    #[error("no shader family '{0}'")]
    NoFamily(String),
    #[error("#if {0}: not a boolean define")]
    NotBoolean(String),
    #[error("#if {0}: define not given")]
    Undefined(String),
    #[error("#else without #if")]
    Else,
    #[error("#endif without #if")]
    Endif,
    #[error("#if without #endif")]
    Unclosed,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Kernel {
    pub family: &'static str,
    pub entry: &'static str,
    pub defines: Vec<(&'static str, Define)>,
}

impl Kernel {
    pub fn new(family: &'static str, entry: &'static str) -> Kernel {
        Kernel { family, entry, defines: Vec::new() }
    }

    pub fn u32(mut self, name: &'static str, v: u32) -> Kernel {
        self.defines.push((name, Define::U32(v)));
        self
    }

    pub fn f32(mut self, name: &'static str, v: f32) -> Kernel {
        self.defines.push((name, Define::F32(v)));
        self
    }

    pub fn flag(mut self, name: &'static str, on: bool) -> Kernel {
        self.defines.push((name, Define::Bool(on)));
        self
    }

    /// The storage element type `name` of a binding, taken from the tensor bound there.
    pub fn ty(mut self, name: &'static str, dtype: DType) -> Kernel {
        self.defines.push((name, Define::Type(dtype)));
        self
    }

    /// Whether the kernel needs the SHADER_F16 feature.
    pub fn uses_f16(&self) -> bool {
        self.defines.iter().any(|(_, d)| *d == Define::Type(DType::F16))
    }

    fn key(&self) -> String {
        format!("{}::{}{:?}", self.family, self.entry, self.defines)
    }

    fn flag_value(&self, name: &str) -> Result<bool, SourceError> {
        match self.defines.iter().find(|(n, _)| *n == name) {
            Some((_, Define::Bool(b))) => Ok(*b),
            Some(_) => Err(SourceError::NotBoolean(name.to_string())),
            None => Err(SourceError::Undefined(name.to_string())),
        }
    }

    /// The complete WGSL text of this kernel.
    pub fn source(&self) -> Result<String, GpuError> {
        let family = SHADER_FAMILIES
            .iter()
            .find(|(n, _)| *n == self.family)
            .map(|(_, s)| *s)
            .ok_or_else(|| self.source_error(SourceError::NoFamily(self.family.to_string())))?;
        let mut out = String::new();
        if self.uses_f16() {
            out.push_str("enable f16;\n");
        }
        for (name, value) in &self.defines {
            let _ = match value {
                Define::U32(v) => writeln!(out, "const {name}: u32 = {v}u;"),
                Define::F32(v) => writeln!(out, "const {name}: f32 = {v:e};"),
                Define::Bool(v) => writeln!(out, "const {name}: bool = {v};"),
                Define::Type(t) => writeln!(out, "alias {name} = {};", t.wgsl()),
            };
        }
        self.preprocess(COMMON, &mut out).map_err(|e| self.source_error(e))?;
        self.preprocess(family, &mut out).map_err(|e| self.source_error(e))?;
        Ok(out)
    }

    fn preprocess(&self, text: &str, out: &mut String) -> Result<(), SourceError> {
        // Each entry: (this branch is live, some enclosing branch is dead).
        let mut stack: Vec<(bool, bool)> = Vec::new();
        let live = |stack: &[(bool, bool)]| stack.iter().all(|(on, _)| *on);
        for line in text.lines() {
            let t = line.trim();
            if let Some(name) = t.strip_prefix("#if ") {
                let on = self.flag_value(name.trim())?;
                stack.push((on, !live(&stack)));
            } else if t == "#else" {
                let top = stack.last_mut().ok_or(SourceError::Else)?;
                top.0 = !top.0;
            } else if t == "#endif" {
                stack.pop().ok_or(SourceError::Endif)?;
            } else if live(&stack) {
                out.push_str(line);
                out.push('\n');
            }
        }
        if stack.is_empty() {
            Ok(())
        } else {
            Err(SourceError::Unclosed)
        }
    }

    fn source_error(&self, source: SourceError) -> GpuError {
        GpuError::Source { family: format!("{}::{}", self.family, self.entry), source }
    }

    /// naga's diagnostic (rendered against the source) or a missing entry point.
    fn error(&self, message: String) -> GpuError {
        GpuError::Shader { family: format!("{}::{}", self.family, self.entry), message }
    }

    /// Parses and validates the source with naga, as the device would.
    pub fn validate(&self) -> Result<(), GpuError> {
        self.module().map(|_| ())
    }

    fn module(&self) -> Result<(naga::Module, naga::valid::ModuleInfo), GpuError> {
        let src = self.source()?;
        let module = naga::front::wgsl::parse_str(&src).map_err(|e| self.error(e.emit_to_string(&src)))?;
        let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .map_err(|e| self.error(e.emit_to_string(&src)))?;
        Ok((module, info))
    }

    /// What the entry point asks of the adapter, read from the validated module.
    pub fn needs(&self) -> Result<KernelNeeds, GpuError> {
        let (module, info) = self.module()?;
        let index =
            module.entry_points.iter().position(|e| e.name == self.entry).ok_or_else(|| self.error("no such entry point".into()))?;
        let uses = info.get_entry_point(index);
        let mut needs = KernelNeeds { storage_buffers: 0, workgroup_bytes: 0, workgroup_size: module.entry_points[index].workgroup_size };
        for (_, var) in module.global_variables.iter().filter(|(h, _)| !uses[*h].is_empty()) {
            match var.space {
                naga::AddressSpace::Storage { .. } => needs.storage_buffers += 1,
                // WebGPU counts each workgroup variable rounded up to 16 bytes.
                naga::AddressSpace::WorkGroup => {
                    needs.workgroup_bytes += module.types[var.ty].inner.size(module.to_ctx()).next_multiple_of(16)
                }
                _ => {}
            }
        }
        Ok(needs)
    }
}

/// The per-pipeline resources of a kernel that adapters limit differently (SwiftShader: 10 storage
/// buffers per stage and 256 invocations per workgroup; lavapipe: 48 and 1024; WebGPU's floor: 8 and 256).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KernelNeeds {
    pub storage_buffers: u32,
    pub workgroup_bytes: u32,
    pub workgroup_size: [u32; 3],
}

impl KernelNeeds {
    /// A named Limit error for the first limit of `limits` the kernel `label` exceeds.
    pub fn check(&self, label: &str, limits: &wgpu::Limits) -> Result<(), GpuError> {
        let [x, y, z] = self.workgroup_size;
        let checks = [
            ("storage buffers per shader stage", self.storage_buffers, limits.max_storage_buffers_per_shader_stage),
            ("workgroup memory bytes", self.workgroup_bytes, limits.max_compute_workgroup_storage_size),
            ("invocations per workgroup", x * y * z, limits.max_compute_invocations_per_workgroup),
            ("workgroup size x", x, limits.max_compute_workgroup_size_x),
            ("workgroup size y", y, limits.max_compute_workgroup_size_y),
            ("workgroup size z", z, limits.max_compute_workgroup_size_z),
        ];
        match checks.into_iter().find(|(_, needed, allowed)| needed > allowed) {
            Some((what, needed, allowed)) => {
                Err(GpuError::Limit { what: format!("kernel {label}: {what}"), needed: needed as u64, allowed: allowed as u64 })
            }
            None => Ok(()),
        }
    }
}

/// Compiled pipelines, one per distinct kernel.
#[derive(Default)]
pub struct KernelCache {
    pipelines: Mutex<HashMap<String, Arc<wgpu::ComputePipeline>>>,
}

impl Gpu {
    pub fn pipeline(&self, kernel: &Kernel) -> Result<Arc<wgpu::ComputePipeline>, GpuError> {
        let key = kernel.key();
        if kernel.uses_f16() && !self.device.features.contains(wgpu::Features::SHADER_F16) {
            return Err(kernel.error(format!("needs f16 storage, which {} does not offer (SHADER_F16)", self.device.describe())));
        }
        if let Some(p) = self.kernels.pipelines.lock().unwrap().get(&key) {
            return Ok(p.clone());
        }
        // Checked here because wgpu reports these only through the device's error handler (a panic), or,
        // for workgroup memory, not at all.
        kernel.needs()?.check(&format!("{}::{}", kernel.family, kernel.entry), &self.device.limits)?;
        let source = kernel.source()?;
        // Bounds checks stay (every access stays inside its binding, whatever a kernel computes);
        // the forced loop bound does not: it adds a counter and an exit to every loop, which keeps
        // lavapipe from unrolling the register blocks (the 1x1 conv at 1.7x its rate without it).
        // Every loop in shaders/ is a counted `for` (tests/integration/shaders.rs every_loop_is_bounded).
        let mut checks = wgpu::ShaderRuntimeChecks::checked();
        checks.force_loop_bounding = false;
        // SAFETY: wgpu asks that no shader given without the loop bound loops forever; see above.
        let module = unsafe {
            self.wgpu().create_shader_module_trusted(
                wgpu::ShaderModuleDescriptor { label: Some(&key), source: wgpu::ShaderSource::Wgsl(source.into()) },
                checks,
            )
        };
        let pipeline = Arc::new(self.wgpu().create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(&key),
            layout: None,
            module: &module,
            entry_point: Some(kernel.entry),
            compilation_options: Default::default(),
            cache: None,
        }));
        self.kernels.pipelines.lock().unwrap().insert(key, pipeline.clone());
        Ok(pipeline)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::{AdapterRequest, Device};

    /// The conv kernel with emb and residual: x, w, bias, y, emb, residual, and norm when `norm`.
    fn conv(entry: &'static str, norm: bool) -> Kernel {
        let k = Kernel::new("conv", entry).u32("KSIZE", 3).u32("STRIDE", 1).flag("HAS_EMB", true).flag("HAS_RESIDUAL", true);
        let k = k
            .flag("NORM_INPUT", norm)
            .flag("SILU", norm)
            .u32("DILATION", 1)
            .u32("ACT", 0)
            .flag("SCALE_INPUT", false)
            .flag("SUBGROUP", false);
        k.ty("X_T", DType::F32).ty("W_T", DType::F32).ty("Y_T", DType::F32)
    }

    #[test]
    fn needs_are_read_from_the_module() {
        assert_eq!(
            conv("conv2d", true).needs().unwrap(),
            KernelNeeds { storage_buffers: 7, workgroup_bytes: 0, workgroup_size: [64, 1, 1] }
        );
        assert_eq!(conv("conv2d", false).needs().unwrap().storage_buffers, 6);
        // a_tile 16 x 64 / 4 and b_tile 16 x 16 vec4s.
        let tiled = conv("conv2d_tiled", false).needs().unwrap();
        assert_eq!(tiled, KernelNeeds { storage_buffers: 6, workgroup_bytes: 8192, workgroup_size: [256, 1, 1] });
        // group_norm_apply binds only what its entry point uses of the family's bindings.
        let apply = Kernel::new("group_norm", "group_norm_apply").flag("APPLY", true).flag("SILU", false);
        assert_eq!(apply.ty("X_T", DType::F32).ty("Y_T", DType::F32).needs().unwrap().storage_buffers, 3);
    }

    #[test]
    fn each_limit_is_named() {
        let needs = KernelNeeds { storage_buffers: 7, workgroup_bytes: 8192, workgroup_size: [256, 1, 1] };
        let fits = wgpu::Limits::default();
        needs.check("k", &fits).unwrap();
        let lowered = [
            (
                wgpu::Limits { max_storage_buffers_per_shader_stage: 6, ..fits.clone() },
                "storage buffers per shader stage needs 7 but the adapter allows 6",
            ),
            (
                wgpu::Limits { max_compute_workgroup_storage_size: 4096, ..fits.clone() },
                "workgroup memory bytes needs 8192 but the adapter allows 4096",
            ),
            (
                wgpu::Limits { max_compute_invocations_per_workgroup: 128, ..fits.clone() },
                "invocations per workgroup needs 256 but the adapter allows 128",
            ),
            (wgpu::Limits { max_compute_workgroup_size_x: 64, ..fits.clone() }, "workgroup size x needs 256 but the adapter allows 64"),
        ];
        for (limits, message) in lowered {
            let e = needs.check("k", &limits).unwrap_err();
            assert!(matches!(e, GpuError::Limit { .. }) && e.to_string() == format!("kernel k: {message}"), "{e}");
        }
    }

    #[test]
    fn too_many_storage_buffers_for_the_device_is_an_error_at_pipeline_creation() {
        // A device whose limits are lowered through wgpu's required_limits acts as a smaller GPU:
        // without the check, wgpu's own validation of the derived layout would panic here.
        let lowered = |l| wgpu::Limits { max_storage_buffers_per_shader_stage: 6, ..l };
        let request = AdapterRequest::from_arg_or_env(None);
        let device = Device::with_limits(&request, lowered).unwrap_or_else(|e| panic!("{e}"));
        let gpu = Gpu::on(device, &request).unwrap();
        match gpu.pipeline(&conv("conv2d", true)) {
            Err(GpuError::Limit { what, needed: 7, allowed: 6 }) => {
                assert_eq!(what, "kernel conv::conv2d: storage buffers per shader stage")
            }
            Err(e) => panic!("{e}"),
            Ok(_) => panic!("a 7-buffer pipeline on a 6-buffer device"),
        }
        gpu.pipeline(&conv("conv2d", false)).unwrap_or_else(|e| panic!("{e}"));
    }
}
