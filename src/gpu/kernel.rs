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

    fn flag_value(&self, name: &str) -> Result<bool, String> {
        match self.defines.iter().find(|(n, _)| *n == name) {
            Some((_, Define::Bool(b))) => Ok(*b),
            Some(_) => Err(format!("#if {name}: not a boolean define")),
            None => Err(format!("#if {name}: define not given")),
        }
    }

    /// The complete WGSL text of this kernel.
    pub fn source(&self) -> Result<String, GpuError> {
        let family = SHADER_FAMILIES
            .iter()
            .find(|(n, _)| *n == self.family)
            .map(|(_, s)| *s)
            .ok_or_else(|| self.error(format!("no shader family '{}'", self.family)))?;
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
        self.preprocess(COMMON, &mut out).map_err(|m| self.error(m))?;
        self.preprocess(family, &mut out).map_err(|m| self.error(m))?;
        Ok(out)
    }

    fn preprocess(&self, text: &str, out: &mut String) -> Result<(), String> {
        // Each entry: (this branch is live, some enclosing branch is dead).
        let mut stack: Vec<(bool, bool)> = Vec::new();
        let live = |stack: &[(bool, bool)]| stack.iter().all(|(on, _)| *on);
        for line in text.lines() {
            let t = line.trim();
            if let Some(name) = t.strip_prefix("#if ") {
                let on = self.flag_value(name.trim())?;
                stack.push((on, !live(&stack)));
            } else if t == "#else" {
                let top = stack.last_mut().ok_or("#else without #if")?;
                top.0 = !top.0;
            } else if t == "#endif" {
                stack.pop().ok_or("#endif without #if")?;
            } else if live(&stack) {
                out.push_str(line);
                out.push('\n');
            }
        }
        if stack.is_empty() {
            Ok(())
        } else {
            Err("#if without #endif".into())
        }
    }

    fn error(&self, message: String) -> GpuError {
        GpuError::Shader { family: format!("{}::{}", self.family, self.entry), message }
    }

    /// Parses and validates the source with naga, as the device would.
    pub fn validate(&self) -> Result<(), GpuError> {
        let src = self.source()?;
        let module = naga::front::wgsl::parse_str(&src).map_err(|e| self.error(e.emit_to_string(&src)))?;
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .map_err(|e| self.error(e.emit_to_string(&src)))?;
        Ok(())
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
        kernel.validate()?;
        let source = kernel.source()?;
        let module = self
            .wgpu()
            .create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(&key), source: wgpu::ShaderSource::Wgsl(source.into()) });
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
