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
    let s = device.summary();
    let limits = PyDict::new(py);
    for (name, value) in s.planned_limits() {
        limits.set_item(name, value)?;
    }
    let d = PyDict::new(py);
    d.set_item("adapter", &s.name)?;
    d.set_item("backend", format!("{:?}", s.backend))?;
    d.set_item("device_type", format!("{:?}", s.device_type))?;
    d.set_item("driver", &s.driver)?;
    d.set_item("driver_info", &s.driver_info)?;
    d.set_item("vendor", s.vendor)?;
    d.set_item("device", s.device)?;
    d.set_item("shader_f16", s.shader_f16())?;
    d.set_item("timestamp_query", s.timestamp_query())?;
    d.set_item("limits", limits)?;
    let table = vidm::gpu::tune::default_cache_dir().map(|dir| dir.join(vidm::gpu::tune::AdapterKey::of(&device.info).file_name()));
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
