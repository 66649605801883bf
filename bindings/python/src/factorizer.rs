//! `vidm.Factorizer` and `vidm.Factored`.

use crate::arrays;
use crate::errors::{self, BindError};
use crate::shared::{lock, ms, Shared, SharedFactorizer, Timings, MASKS_REQUIRED};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use vidm::gpu::AdapterRequest;
use vidm::pipeline::factor::settings::{FactorizerSettings, InpainterKind, ModelWeights, SegmenterSettings};
use vidm::pipeline::factor::{DotStyle, Factored, Factorizer};
use vidm::pipeline::image::Rgb8;
use vidm::pipeline::segment::SegmentSize;
use vidm::pipeline::{Clip, Precision};

/// A loaded model (weights uploaded, GPU programs recorded) and its settings, reused by every call.
/// Loading is slow: make one and reuse it. It may be shared between threads; calls on it (and on
/// its streams) run one at a time, each with the GIL released.
#[pyclass(name = "Factorizer", module = "vidm", frozen)]
pub struct PyFactorizer {
    pub shared: Shared,
    image_size: usize,
    frames_per_sample: usize,
    description: String,
}

/// `agent_class`: one class index or a sequence of them.
fn agent_classes(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<usize>> {
    match obj {
        None => Ok(Vec::new()),
        Some(o) => match o.extract::<usize>() {
            Ok(c) => Ok(vec![c]),
            Err(_) => o.extract::<Vec<usize>>().map_err(|_| {
                pyo3::exceptions::PyValueError::new_err("agent_class: expected a class index or a sequence of them, e.g. 1 or [1, 2]")
            }),
        },
    }
}

/// The clip of `frames` and `masks` (None: the factorizer's segmenter's) as the factorizer prepares it.
fn clip(f: &mut Factorizer, frames: Vec<Rgb8>, masks: Option<Vec<Rgb8>>, timings: &mut Timings) -> Result<Clip, BindError> {
    let started = Instant::now();
    let names = (0..frames.len()).map(|i| format!("frame {i}")).collect();
    let clip = match masks {
        Some(masks) => f.clip_from_images(names, &frames, &masks)?,
        None if f.segmenter().is_some() => f.clip_from_frames(names, &frames)?,
        None => return Err(BindError::Value(MASKS_REQUIRED.into())),
    };
    // The segmenter's share is its own stage.
    timings.take_stages(f);
    timings.preprocess += (ms(started.elapsed()) - timings.segment).max(0.0);
    Ok(clip)
}

/// The frames and masks of a call, copied in (the copies are timed as pre-processing).
fn inputs(
    frames: &Bound<'_, PyAny>,
    masks: Option<&Bound<'_, PyAny>>,
    timings: &mut Timings,
) -> Result<(Vec<Rgb8>, Option<Vec<Rgb8>>), BindError> {
    let started = Instant::now();
    let frames = arrays::frames(frames, "frames", true)?;
    let masks = masks.map(|m| arrays::masks(m, "masks", true)).transpose()?;
    timings.preprocess = ms(started.elapsed());
    Ok((frames, masks))
}

pub fn fps_checked(fps: f64) -> Result<f64, BindError> {
    vidm::limits::fps(fps).map_err(|e| BindError::Value(e.to_string()))?;
    Ok(fps)
}

#[pymethods]
impl PyFactorizer {
    #[new]
    #[pyo3(signature = (weights=None, config=None, inpainter="vidm", segmenter=None, adapter=None, precision="f32",
                        steps=None, eta=None, seed=0, agent_class=None, seg_size=520, *, batch=4, size=256, dilation=7,
                        dot_radius=5, dot_colour=[0, 255, 0], full_frame=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        weights: Option<PathBuf>,
        config: Option<PathBuf>,
        inpainter: &str,
        segmenter: Option<PathBuf>,
        adapter: Option<String>,
        precision: &str,
        steps: Option<usize>,
        eta: Option<f64>,
        seed: u64,
        agent_class: Option<&Bound<'_, PyAny>>,
        seg_size: usize,
        batch: usize,
        size: usize,
        dilation: usize,
        dot_radius: usize,
        dot_colour: [u8; 3],
        full_frame: bool,
    ) -> PyResult<PyFactorizer> {
        let value = |m: String| PyErr::from(BindError::Value(m));
        let precision = match precision {
            "f32" => Precision::F32,
            "f16" => Precision::F16,
            other => return Err(value(format!("precision {other:?}: expected \"f32\" or \"f16\""))),
        };
        let inpainter = InpainterKind::from_name(inpainter)
            .ok_or_else(|| value(format!("inpainter {inpainter:?}: expected \"vidm\", \"temporal\" or \"ldm\"")))?;
        let agent_classes = agent_classes(agent_class)?;
        let settings = FactorizerSettings {
            inpainter,
            weights: weights.map_or(ModelWeights::Bundled, ModelWeights::File),
            config,
            adapter: AdapterRequest::from_arg_or_env(adapter),
            precision,
            steps,
            eta,
            seed,
            batch,
            size,
            dilation,
            dot: DotStyle { radius: dot_radius, colour: dot_colour },
            full_frame,
            fps: None,
            segmenter: segmenter.map(|weights| SegmenterSettings {
                weights,
                size: SegmentSize { side: seg_size, setting: "seg_size" },
                agent_classes,
            }),
        };
        let shared = py.detach(|| -> Result<SharedFactorizer, BindError> {
            let factorizer =
                settings.build().map_err(|e| if e.is_argument() { BindError::Value(e.to_string()) } else { errors::engine_err(e) })?;
            Ok(SharedFactorizer { factorizer })
        })?;
        let f = &shared.factorizer;
        let (image_size, frames_per_sample) = (f.inpainter().image_size(), f.frames_per_sample());
        let description = f.inpainter().describe();
        Ok(PyFactorizer { shared: Arc::new(Mutex::new(shared)), image_size, frames_per_sample, description })
    }

    /// The model's frame side in pixels: every result plane is image_size x image_size.
    #[getter]
    fn image_size(&self) -> usize {
        self.image_size
    }

    /// Frames per sample: the context frames plus the target.
    #[getter]
    fn frames_per_sample(&self) -> usize {
        self.frames_per_sample
    }

    fn __repr__(&self) -> String {
        format!("vidm.Factorizer({})", self.description)
    }

    /// Factorizes frame `target` (negative counts from the end) of a clip. frames: uint8
    /// [T, H, W, 3] RGB; masks: uint8 [T, H, W] (> 10 = agent) or bool, or None to segment the
    /// frames (needs `segmenter`). The arrays are copied in once and the GIL is released while it
    /// computes; the result's arrays are new. Bad inputs raise ValueError, engine failures VidmError.
    #[pyo3(signature = (frames, masks=None, target=-1, *, fps=30.0))]
    fn factorize(
        &self,
        py: Python<'_>,
        frames: &Bound<'_, PyAny>,
        masks: Option<&Bound<'_, PyAny>>,
        target: i64,
        fps: f64,
    ) -> PyResult<PyFactored> {
        let mut timings = Timings::default();
        let fps = fps_checked(fps)?;
        let (frames, masks) = inputs(frames, masks, &mut timings)?;
        let count = frames.len();
        let index = if target < 0 { target + count as i64 } else { target };
        if index < 0 {
            return Err(BindError::Value(format!("target frame {target}: the clip has {count} frames")).into());
        }
        let factored = py.detach(|| -> Result<Factored, BindError> {
            lock(&self.shared)?.interruptible(|f| {
                let clip = clip(f, frames, masks, &mut timings)?;
                let factored = f.factorize(&clip, index as usize, fps)?;
                let segment = timings.segment;
                timings.take_stages(f);
                timings.segment = segment;
                Ok(factored)
            })
        })?;
        Ok(PyFactored::new(py, factored, timings))
    }

    /// Factorizes every frame of a clip, as `vidm factor` does (batched; each frame encoded once):
    /// a list of results in frame order. Arguments, copies and the GIL as `factorize`.
    #[pyo3(signature = (frames, masks=None, *, fps=30.0))]
    fn factorize_clip(
        &self,
        py: Python<'_>,
        frames: &Bound<'_, PyAny>,
        masks: Option<&Bound<'_, PyAny>>,
        fps: f64,
    ) -> PyResult<Vec<PyFactored>> {
        let mut timings = Timings::default();
        let fps = fps_checked(fps)?;
        let (frames, masks) = inputs(frames, masks, &mut timings)?;
        let factored = py.detach(|| -> Result<Vec<Factored>, BindError> {
            lock(&self.shared)?.interruptible(|f| {
                let clip = clip(f, frames, masks, &mut timings)?;
                let factored = f.factorize_clip(&clip, fps, &mut |_, _| {})?;
                let segment = timings.segment;
                timings.take_stages(f);
                timings.segment = segment;
                Ok(factored)
            })
        })?;
        Ok(factored.into_iter().map(|f| PyFactored::new(py, f, timings)).collect())
    }
}

/// One frame's factorization, at the model's size; its arrays are new, owned by this result.
#[pyclass(name = "Factored", module = "vidm", frozen)]
pub struct PyFactored {
    env: Py<PyAny>,
    agent: Py<PyAny>,
    alpha: Py<PyAny>,
    mask: Py<PyAny>,
    point: Option<(usize, usize)>,
    order: Vec<usize>,
    timings: Timings,
}

impl PyFactored {
    pub fn new(py: Python<'_>, f: Factored, timings: Timings) -> PyFactored {
        let (w, h) = (f.env.width, f.env.height);
        let mask = f.mask.data.iter().map(|&m| if m { 255 } else { 0 }).collect();
        PyFactored {
            point: f.point.map(|p| (p.x, p.y)),
            order: f.order,
            env: arrays::rgb_array(py, f.env).unbind(),
            alpha: arrays::plane_array(py, w, h, f.agent.alpha).unbind(),
            agent: arrays::rgb_array(py, f.agent.rgb).unbind(),
            mask: arrays::plane_array(py, w, h, mask).unbind(),
            timings,
        }
    }
}

#[pymethods]
impl PyFactored {
    /// I_env: the frame with the agent inpainted away, uint8 [h, w, 3].
    #[getter]
    fn env(&self, py: Python<'_>) -> Py<PyAny> {
        self.env.clone_ref(py)
    }

    /// I_agent: the agent's pixels on black, uint8 [h, w, 3] (its alpha is `alpha`).
    #[getter]
    fn agent(&self, py: Python<'_>) -> Py<PyAny> {
        self.agent.clone_ref(py)
    }

    /// I_agent's alpha, uint8 [h, w]: 255 on the agent, 0 elsewhere.
    #[getter]
    fn alpha(&self, py: Python<'_>) -> Py<PyAny> {
        self.alpha.clone_ref(py)
    }

    /// M_agent, the dilated mask that was inpainted, uint8 [h, w]: 255 = agent.
    #[getter]
    fn mask(&self, py: Python<'_>) -> Py<PyAny> {
        self.mask.clone_ref(py)
    }

    /// The agent's top-most point (x, y), or None when the mask is empty.
    #[getter]
    fn point(&self) -> Option<(usize, usize)> {
        self.point
    }

    /// This frame's index in its clip or stream.
    #[getter]
    fn frame(&self) -> usize {
        *self.order.last().expect("an order ends with its target")
    }

    /// The sample's frame indices: the context frames oldest first, then this frame.
    #[getter]
    fn order(&self) -> Vec<usize> {
        self.order.clone()
    }

    /// Per-stage wall-clock milliseconds of the call that made this result.
    #[getter]
    fn timings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = &self.timings;
        let d = PyDict::new(py);
        for (k, v) in
            [("preprocess", t.preprocess), ("segment", t.segment), ("encode", t.encode), ("sample", t.sample), ("decode", t.decode)]
        {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!("vidm.Factored(frame={}, point={:?})", self.frame(), self.point)
    }
}
