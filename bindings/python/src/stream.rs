//! `vidm.Stream`: a live video on a factorizer it shares (the library's `StreamRing`).

use crate::arrays;
use crate::errors::BindError;
use crate::factorizer::{fps_checked, PyFactored, PyFactorizer};
use crate::shared::{lock, ms, Shared, Timings, MASKS_REQUIRED};
use pyo3::prelude::*;
use std::sync::Mutex;
use std::time::Instant;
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
    #[pyo3(signature = (factorizer, fps=30.0))]
    fn new(py: Python<'_>, factorizer: &PyFactorizer, fps: f64) -> PyResult<PyStream> {
        let fps = fps_checked(fps)?;
        let shared = factorizer.shared.clone();
        let ring = py.detach(|| -> Result<StreamRing, BindError> { Ok(StreamRing::new(&lock(&shared)?.factorizer, fps)?) })?;
        Ok(PyStream { shared, ring: Mutex::new(ring) })
    }

    /// Adds the next frame (uint8 [H, W, 3] RGB) and its mask (uint8 or bool [H, W], or None to
    /// segment it) and factorizes it with context from the ring buffer. Copied in once; the GIL is
    /// released while it computes; the result's arrays are new and its timings this push's.
    #[pyo3(signature = (frame, mask=None))]
    fn push(&self, py: Python<'_>, frame: &Bound<'_, PyAny>, mask: Option<&Bound<'_, PyAny>>) -> PyResult<PyFactored> {
        let started = Instant::now();
        let frames = arrays::frames(frame, "frame", false)?;
        let masks = mask.map(|m| arrays::masks(m, "mask", false)).transpose()?;
        let mut timings = Timings { preprocess: ms(started.elapsed()), ..Timings::default() };
        let factored = py.detach(|| -> Result<Factored, BindError> {
            let mut ring =
                self.ring.lock().map_err(|_| crate::errors::engine_err("internal error (a bug in vidm): an earlier push panicked"))?;
            lock(&self.shared)?.interruptible(|f| {
                let started = Instant::now();
                let factored = match &masks {
                    Some(masks) => ring.push(f, &frames[0], &masks[0])?,
                    None if f.segmenter().is_some() => ring.push_frame(f, &frames[0])?,
                    None => return Err(BindError::Value(MASKS_REQUIRED.into())),
                };
                let pushed = ms(started.elapsed());
                timings.take_stages(f);
                // The push's own pre-processing: what its stages leave of it.
                timings.preprocess += (pushed - timings.segment - timings.encode - timings.sample - timings.decode).max(0.0);
                Ok(factored)
            })
        })?;
        Ok(PyFactored::new(py, factored, timings))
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
