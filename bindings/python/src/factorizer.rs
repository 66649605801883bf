//! `vidm.Factorizer` and `vidm.Factored`.

use crate::arrays;
use crate::errors::BindError;
use crate::shared::{lock, Shared, SharedFactorizer};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use vidm::gpu::AdapterRequest;
use vidm::gpu::SchedulePolicy;
use vidm::pipeline::factor::inputs::{millis, CallTimes, Timed};
use vidm::pipeline::factor::settings::{BuildReport, FactorizerSettings, InpainterKind, ModelWeights, SegmenterSettings};
use vidm::pipeline::factor::{DotStyle, Factored};
use vidm::pipeline::segment::SegmentSize;
use vidm::pipeline::Precision;
use vidm::setting::{Setting, Worded, Words};

/// A loaded model (weights uploaded, GPU programs recorded) and its settings, reused by every call.
/// Loading is slow: make one and reuse it. It may be shared between threads; calls on it (and on
/// its streams) run one at a time, each with the GIL released.
#[pyclass(name = "Factorizer", module = "vidm", frozen)]
pub struct PyFactorizer {
    pub shared: Shared,
    pub settings: FactorizerSettings,
    image_size: usize,
    frames_per_sample: usize,
    description: String,
    built: Option<BuildReport>,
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

/// `s` as a dict: each setting by its Python name, steps and eta as the inpainter's model resolves them.
pub fn settings_dict<'py>(py: Python<'py>, s: &FactorizerSettings) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let sampling = s.inpainter.model().map(|m| s.sampling(m));
    let path = |p: &std::path::Path| p.display().to_string();
    d.set_item("inpainter", s.inpainter.name())?;
    d.set_item(
        "weights",
        match &s.weights {
            ModelWeights::Bundled => None,
            ModelWeights::File(w) => Some(path(w)),
        },
    )?;
    d.set_item("config", s.config.as_deref().map(path))?;
    d.set_item("adapter", s.adapter.name.clone())?;
    d.set_item("precision", s.precision.name())?;
    d.set_item("steps", sampling.as_ref().map(|x| x.steps))?;
    d.set_item("eta", sampling.as_ref().map(|x| x.eta))?;
    d.set_item("seed", s.seed)?;
    d.set_item("batch", s.batch)?;
    d.set_item("size", s.size)?;
    d.set_item("dilation", s.dilation)?;
    d.set_item("dot_radius", s.dot.radius)?;
    d.set_item("dot_colour", s.dot.colour.to_vec())?;
    d.set_item("full_frame", s.full_frame)?;
    d.set_item("fps", s.clip_fps())?;
    let segmenter = s.segmenter.as_ref().map(|seg| -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("weights", path(&seg.weights))?;
        d.set_item("seg_size", seg.size.side)?;
        d.set_item("agent_class", seg.agent_classes.clone())?;
        Ok(d)
    });
    d.set_item("segmenter", segmenter.transpose()?)?;
    Ok(d)
}

/// The library's default settings (what `vidm factor`, `vidm_options_default()` and
/// `vidm.Factorizer()` start from), as `Factorizer.settings` gives them.
#[pyfunction]
pub fn default_settings(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    settings_dict(py, &FactorizerSettings::default())
}

#[pymethods]
impl PyFactorizer {
    #[new]
    /// Every keyword's None is the library's default (`vidm.default_settings()`).
    #[pyo3(signature = (weights=None, config=None, inpainter=None, segmenter=None, adapter=None, precision=None,
                        steps=None, eta=None, seed=None, agent_class=None, seg_size=None, *, batch=None, size=None,
                        dilation=None, dot_radius=None, dot_colour=None, full_frame=None, schedules=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        weights: Option<PathBuf>,
        config: Option<PathBuf>,
        inpainter: Option<&str>,
        segmenter: Option<PathBuf>,
        adapter: Option<String>,
        precision: Option<&str>,
        steps: Option<usize>,
        eta: Option<f64>,
        seed: Option<u64>,
        agent_class: Option<&Bound<'_, PyAny>>,
        seg_size: Option<usize>,
        batch: Option<usize>,
        size: Option<usize>,
        dilation: Option<usize>,
        dot_radius: Option<usize>,
        dot_colour: Option<[u8; 3]>,
        full_frame: Option<bool>,
        schedules: Option<&str>,
    ) -> PyResult<PyFactorizer> {
        let d = FactorizerSettings::default();
        let schedules = schedules.map(SchedulePolicy::parse).transpose().map_err(|e| BindError::Value(e.render(Words::Python)))?;
        let precision = precision.map(Precision::parse).transpose().map_err(BindError::from)?.unwrap_or(d.precision);
        let inpainter = inpainter.map(InpainterKind::parse).transpose().map_err(BindError::from)?.unwrap_or(d.inpainter);
        let agent_classes = agent_classes(agent_class)?;
        let settings = FactorizerSettings {
            inpainter,
            weights: weights.map_or(d.weights, ModelWeights::File),
            config,
            adapter: AdapterRequest { schedules, ..AdapterRequest::from_arg_or_env(adapter) },
            precision,
            steps,
            eta,
            seed: seed.unwrap_or(d.seed),
            batch: batch.unwrap_or(d.batch),
            size: size.unwrap_or(d.size),
            dilation: dilation.unwrap_or(d.dilation),
            dot: DotStyle { radius: dot_radius.unwrap_or(d.dot.radius), colour: dot_colour.unwrap_or(d.dot.colour) },
            full_frame: full_frame.unwrap_or(d.full_frame),
            fps: None,
            segmenter: segmenter.map(|weights| {
                let defaults = SegmenterSettings::new(weights);
                let size = seg_size.map_or(defaults.size, |side| SegmentSize { side, setting: Setting::SegmenterSize });
                SegmenterSettings { size, agent_classes, ..defaults }
            }),
        };
        let shared = py.detach(|| -> Result<SharedFactorizer, BindError> { Ok(SharedFactorizer { factorizer: settings.build()? }) })?;
        let f = &shared.factorizer;
        let (image_size, frames_per_sample) = (f.inpainter().image_size(), f.frames_per_sample());
        let (description, built) = (f.inpainter().describe(), f.built().cloned());
        let shared = Arc::new(Mutex::new(shared));
        Ok(PyFactorizer { shared, settings, image_size, frames_per_sample, description, built })
    }

    /// What building it took: total_ms (to a factorizer ready for its first call), warm_up_ms (the
    /// part that recorded and compiled the calls' programs, so the first call is as fast as the
    /// later ones), tuned (None, or what a `schedules="tune"` build timed: measured, known,
    /// skipped shapes, spent_s, and saved, the table's file or None), and schedule_table (the id of
    /// the schedules its programs were recorded with, as `vidm info` prints it).
    #[getter]
    fn built<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let b = self.built.clone().unwrap_or_default();
        d.set_item("total_ms", millis(b.total))?;
        d.set_item("warm_up_ms", millis(b.warm_up))?;
        let tuned = b.tune.map(|t| -> PyResult<Bound<'py, PyDict>> {
            let d = PyDict::new(py);
            d.set_item("measured", t.report.measured)?;
            d.set_item("known", t.report.known)?;
            d.set_item("skipped", t.report.skipped)?;
            d.set_item("spent_s", t.report.spent_s)?;
            d.set_item("saved", t.saved.map(|p| p.display().to_string()))?;
            Ok(d)
        });
        d.set_item("tuned", tuned.transpose()?)?;
        d.set_item("schedule_table", b.schedules.to_string())?;
        Ok(d)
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

    /// The library's settings this factorizer was built from, steps and eta resolved (see
    /// `vidm.default_settings`).
    #[getter]
    fn settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        settings_dict(py, &self.settings)
    }

    /// Factorizes frame `target` (negative counts from the end) of a clip. frames: uint8
    /// [T, H, W, 3] RGB (or BGR, or [T, H, W, 4] RGBA, as `encoding` says); masks: uint8 [T, H, W]
    /// (> 10 = agent) or bool, or None to segment the frames (needs `segmenter`). The arrays are
    /// copied in once and the GIL is released while it computes; the result's arrays are new. Bad
    /// inputs raise ValueError, engine failures VidmError.
    #[pyo3(signature = (frames, masks=None, target=-1, *, fps=None, encoding="rgb8"))]
    fn factorize(
        &self,
        py: Python<'_>,
        frames: &Bound<'_, PyAny>,
        masks: Option<&Bound<'_, PyAny>>,
        target: i64,
        fps: Option<f64>,
        encoding: &str,
    ) -> PyResult<PyFactored> {
        let fps = fps.unwrap_or(self.settings.clip_fps());
        let inputs = arrays::inputs(frames, masks, true, encoding)?;
        let count = inputs.len();
        let index = if target < 0 { target + count as i64 } else { target };
        if index < 0 {
            return Err(BindError::Value(format!("target frame {target}: the clip has {count} frames")).into());
        }
        let Timed { value, times } =
            py.detach(|| lock(&self.shared)?.interruptible(|f| Ok(f.factorize_inputs(inputs, index as usize, fps)?)))?;
        Ok(PyFactored::new(py, value, times))
    }

    /// Factorizes the clips of `manifest` on `lines` (None: every clip) into `out/<name>/`, as
    /// `vidm batch` does: the same files (env/, agent/, mask/, grid/, points.csv), each written
    /// atomically; a clip whose points.csv exists is skipped; a clip that fails is reported and the
    /// others run. fps: in place of each clip's own (a frame folder's is 30). Returns {done,
    /// skipped, failed: [{clip, line, error}], frames}; the GIL is released while it runs.
    #[pyo3(signature = (manifest, out, *, lines=None, fps=None))]
    fn factorize_batch<'py>(
        &self,
        py: Python<'py>,
        manifest: PathBuf,
        out: PathBuf,
        lines: Option<Vec<usize>>,
        fps: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        crate::batch::factorize_batch(self, py, manifest, out, lines, fps)
    }

    /// Factorizes every frame of a clip, as `vidm factor` does (batched; each frame encoded once):
    /// a list of results in frame order. Arguments, copies and the GIL as `factorize`.
    #[pyo3(signature = (frames, masks=None, *, fps=None, encoding="rgb8"))]
    fn factorize_clip(
        &self,
        py: Python<'_>,
        frames: &Bound<'_, PyAny>,
        masks: Option<&Bound<'_, PyAny>>,
        fps: Option<f64>,
        encoding: &str,
    ) -> PyResult<Vec<PyFactored>> {
        let fps = fps.unwrap_or(self.settings.clip_fps());
        let inputs = arrays::inputs(frames, masks, true, encoding)?;
        let Timed { value, times } = py.detach(|| lock(&self.shared)?.interruptible(|f| Ok(f.factorize_clip_inputs(inputs, fps)?)))?;
        Ok(value.into_iter().map(|f| PyFactored::new(py, f, times)).collect())
    }
}

/// One frame's factorization, at the model's size; its arrays are new, owned by this result.
#[pyclass(name = "Factored", module = "vidm", frozen)]
pub struct PyFactored {
    raw: Py<PyAny>,
    env: Py<PyAny>,
    agent: Py<PyAny>,
    alpha: Py<PyAny>,
    mask: Py<PyAny>,
    abstraction: Py<PyAny>,
    point: Option<(usize, usize)>,
    order: Vec<usize>,
    times: CallTimes,
}

impl PyFactored {
    pub fn new(py: Python<'_>, f: Factored, times: CallTimes) -> PyFactored {
        let (w, h) = (f.env.width, f.env.height);
        let mask = f.mask.to_plane();
        PyFactored {
            point: f.point.map(|p| (p.x, p.y)),
            order: f.order,
            raw: arrays::rgb_array(py, f.raw).unbind(),
            env: arrays::rgb_array(py, f.env).unbind(),
            alpha: arrays::plane_array(py, w, h, f.agent.alpha).unbind(),
            agent: arrays::rgb_array(py, f.agent.rgb).unbind(),
            mask: arrays::plane_array(py, w, h, mask).unbind(),
            abstraction: arrays::rgb_array(py, f.abstraction).unbind(),
            times,
        }
    }
}

#[pymethods]
impl PyFactored {
    /// The frame as the inpainter saw it (centre-cropped and resized, or whole with full_frame),
    /// uint8 [h, w, 3] RGB.
    #[getter]
    fn raw(&self, py: Python<'_>) -> Py<PyAny> {
        self.raw.clone_ref(py)
    }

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

    /// The agent-agnostic abstraction: env with a dot at the agent's top-most point, uint8 [h, w, 3].
    #[getter]
    fn abstraction(&self, py: Python<'_>) -> Py<PyAny> {
        self.abstraction.clone_ref(py)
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
        let d = PyDict::new(py);
        for (stage, ms) in self.times.stages_ms() {
            d.set_item(stage, ms)?;
        }
        Ok(d)
    }

    /// The schedule table the call's programs were recorded with: "defaults", else the id
    /// `vidm info` prints.
    #[getter]
    fn schedule_table(&self) -> String {
        self.times.schedules.to_string()
    }

    /// Frames the VQ encoder ran on in the call that made this result.
    #[getter]
    fn encoded_frames(&self) -> usize {
        self.times.encoded_frames
    }

    fn __repr__(&self) -> String {
        format!("vidm.Factored(frame={}, point={:?})", self.frame(), self.point)
    }
}
