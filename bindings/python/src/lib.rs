//! The `vidm` Python package's native module (`vidm._vidm`): the library's `Factorizer` and
//! `StreamRing` behind PyO3, with NumPy arrays in and out. Python's own files (python/vidm) re-export
//! it with type stubs.

mod arrays;
mod batch;
mod errors;
mod factorizer;
mod shared;
mod stream;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use vidm::gpu::{AdapterRequest, Device};
use vidm::pipeline::bundled::Example;

/// What `vidm info` prints about the adapter the engine would use (`adapter`: a name substring,
/// None: $VIDM_ADAPTER, else the best adapter).
#[pyfunction]
#[pyo3(signature = (adapter=None))]
fn adapter_info(py: Python<'_>, adapter: Option<String>) -> PyResult<Bound<'_, PyDict>> {
    let request = AdapterRequest::from_arg_or_env(adapter);
    let device = py.detach(|| Device::new(&request)).map_err(errors::engine_err)?;
    let (i, l, f) = (&device.info, &device.limits, device.features);
    let limits = PyDict::new(py);
    for (k, v) in [
        ("max_buffer_size", l.max_buffer_size),
        ("max_storage_buffer_binding_size", l.max_storage_buffer_binding_size),
        ("max_uniform_buffer_binding_size", l.max_uniform_buffer_binding_size),
        ("max_storage_buffers_per_shader_stage", u64::from(l.max_storage_buffers_per_shader_stage)),
        ("max_compute_workgroup_storage_size", u64::from(l.max_compute_workgroup_storage_size)),
        ("max_compute_invocations_per_workgroup", u64::from(l.max_compute_invocations_per_workgroup)),
        ("max_compute_workgroups_per_dimension", u64::from(l.max_compute_workgroups_per_dimension)),
    ] {
        limits.set_item(k, v)?;
    }
    let d = PyDict::new(py);
    d.set_item("adapter", &i.name)?;
    d.set_item("backend", format!("{:?}", i.backend))?;
    d.set_item("device_type", format!("{:?}", i.device_type))?;
    d.set_item("driver", &i.driver)?;
    d.set_item("driver_info", &i.driver_info)?;
    d.set_item("vendor", i.vendor)?;
    d.set_item("device", i.device)?;
    d.set_item("shader_f16", f.contains(wgpu::Features::SHADER_F16))?;
    d.set_item("timestamp_query", f.contains(wgpu::Features::TIMESTAMP_QUERY))?;
    d.set_item("limits", limits)?;
    let table = vidm::gpu::tune::default_cache_dir().map(|dir| dir.join(vidm::gpu::tune::AdapterKey::of(i).file_name()));
    d.set_item("schedule_cache", table.map(|f| f.display().to_string()))?;
    Ok(d)
}

/// The bundled tiny example's files (unpacked into the cache folder on first use): weights, config,
/// and the frames and masks folders of its 4-frame clip, as strings.
#[pyfunction]
fn bundled_example(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let example = py.detach(Example::unpack).map_err(errors::engine_err)?;
    let d = PyDict::new(py);
    for (k, v) in [("weights", &example.weights), ("config", &example.config), ("frames", &example.frames), ("masks", &example.masks)] {
        d.set_item(k, v.display().to_string())?;
    }
    Ok(d)
}

#[pymodule]
fn _vidm(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // The library's notes (`log`) go to Python's `logging`, under the logger "vidm".
    pyo3_log::init();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("VidmError", m.py().get_type::<errors::VidmError>())?;
    m.add_class::<factorizer::PyFactorizer>()?;
    m.add_class::<factorizer::PyFactored>()?;
    m.add_class::<stream::PyStream>()?;
    m.add_function(wrap_pyfunction!(adapter_info, m)?)?;
    m.add_function(wrap_pyfunction!(bundled_example, m)?)?;
    m.add_function(wrap_pyfunction!(factorizer::default_settings, m)?)?;
    m.add_function(wrap_pyfunction!(batch::read_manifest, m)?)?;
    Ok(())
}
