//! `vidm.Stream`: a live video on a factorizer it shares (the library's `StreamRing`).

use crate::arrays;
use crate::errors::BindError;
use crate::factorizer::{PyFactored, PyFactorizer};
use crate::shared::{lock, Shared};
use pyo3::prelude::*;
use std::sync::Mutex;
use vidm::pipeline::factor::inputs::Timed;
use vidm::pipeline::factor::stream::StreamRing;
use vidm::pipeline::factor::Factored;

/// A live video at `fps` frames per second on a factorizer: frames are pushed one at a time, and a
/// ring buffer keeps the last (frames_per_sample - 1) * gap + 1 of them as context.
#[pyclass(name = "Stream", module = "vidm", frozen)]
pub struct PyStream {
    shared: Shared,
    ring: Mutex<StreamRing>,
}

#[pymethods]
impl PyStream {
    #[new]
    #[pyo3(signature = (factorizer, fps=None))]
    fn new(py: Python<'_>, factorizer: &PyFactorizer, fps: Option<f64>) -> PyResult<PyStream> {
        let fps = fps.unwrap_or(factorizer.settings.clip_fps());
        let shared = factorizer.shared.clone();
        let ring = py.detach(|| -> Result<StreamRing, BindError> { Ok(StreamRing::new(&lock(&shared)?.factorizer, fps)?) })?;
        Ok(PyStream { shared, ring: Mutex::new(ring) })
    }

    /// Adds the next frame (uint8 [H, W, 3] RGB, or BGR, or [H, W, 4] RGBA, as `encoding` says) and
    /// its mask (uint8 or bool [H, W], or None to segment it) and factorizes it with context from the
    /// ring buffer. Copied in once; the GIL is released while it computes; the result's arrays are
    /// new and its timings this push's.
    #[pyo3(signature = (frame, mask=None, *, encoding="rgb8"))]
    fn push(&self, py: Python<'_>, frame: &Bound<'_, PyAny>, mask: Option<&Bound<'_, PyAny>>, encoding: &str) -> PyResult<PyFactored> {
        let inputs = arrays::inputs(frame, mask, false, encoding)?;
        let Timed { value, times } = py.detach(|| -> Result<Timed<Factored>, BindError> {
            let mut ring = self
                .ring
                .lock()
                .map_err(|_| crate::errors::BindError::Engine("internal error (a bug in vidm): an earlier push panicked".into()))?;
            lock(&self.shared)?.interruptible(|f| Ok(ring.push_inputs(f, inputs)?))
        })?;
        Ok(PyFactored::new(py, value, times))
    }

    /// Frames pushed so far.
    #[getter]
    fn frames_seen(&self) -> usize {
        self.ring.lock().map(|r| r.frames_seen()).unwrap_or_default()
    }

    /// Frames between context frames: round(0.72 s * fps), at least 1.
    #[getter]
    fn gap(&self) -> usize {
        self.ring.lock().map(|r| r.gap()).unwrap_or_default()
    }

    /// The most frames the ring buffer holds.
    #[getter]
    fn capacity(&self) -> usize {
        self.ring.lock().map(|r| r.capacity()).unwrap_or_default()
    }
}
