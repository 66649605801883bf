//! `Factorizer.factorize_batch` and `vidm.read_manifest`: a manifest's clips through the library's
//! batch runner (what `vidm batch` runs): the same output layout and files, written atomically, a
//! finished clip skipped, one bad clip reported and the rest run. A distributed engine (Ray Data,
//! bindings/python/examples/ray_batch.py) hands each worker its clips by manifest line.

use crate::errors::BindError;
use crate::factorizer::PyFactorizer;
use crate::shared::lock;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::path::{Path, PathBuf};
use vidm::pipeline::factor::batch::{
    read_frames_manifest, read_manifest as read_clips_manifest, read_manifest_for, run_batch, BatchSummary, ManifestEntry, Shard,
};
use vidm::pipeline::factor::pipeline::PipelineOptions;
use vidm::pipeline::video::VideoRange;
use vidm::setting::{Worded, Words};

fn manifest_err(e: impl std::fmt::Display) -> BindError {
    BindError::Value(e.to_string())
}

fn entry_dict<'py>(py: Python<'py>, e: &ManifestEntry) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("line", e.line)?;
    d.set_item("frames", e.frames.display().to_string())?;
    d.set_item("masks", e.masks.as_ref().map(|m| m.display().to_string()))?;
    d.set_item("name", &e.name)?;
    Ok(d)
}

/// The clips of a manifest as `vidm batch` reads it: a list of {line, frames, masks, name}
/// (frames_only: `FRAMES [NAME]` lines, for a factorizer with a segmenter; masks None).
#[pyfunction]
#[pyo3(signature = (manifest, *, frames_only=false))]
pub fn read_manifest(py: Python<'_>, manifest: PathBuf, frames_only: bool) -> PyResult<Bound<'_, PyList>> {
    let entries = if frames_only { read_frames_manifest(&manifest) } else { read_clips_manifest(&manifest) }.map_err(manifest_err)?;
    let rows = entries.iter().map(|e| entry_dict(py, e)).collect::<PyResult<Vec<_>>>()?;
    PyList::new(py, rows)
}

/// `entries` on `lines` (None: all), each line named once.
fn select(manifest: &Path, entries: Vec<ManifestEntry>, lines: Option<Vec<usize>>) -> Result<Vec<ManifestEntry>, BindError> {
    let Some(lines) = lines else { return Ok(entries) };
    lines
        .iter()
        .enumerate()
        .map(|(i, &line)| {
            if lines[..i].contains(&line) {
                return Err(BindError::Value(format!("lines: {line} is given twice")));
            }
            entries
                .iter()
                .find(|e| e.line == line)
                .cloned()
                .ok_or_else(|| BindError::Value(format!("lines: {}:{line} is not a clip line of the manifest", manifest.display())))
        })
        .collect()
}

fn summary_dict<'py>(py: Python<'py>, s: &BatchSummary) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("done", s.done.clone())?;
    d.set_item("skipped", s.skipped.clone())?;
    let failed = s
        .failed
        .iter()
        .map(|f| {
            let d = PyDict::new(py);
            d.set_item("clip", &f.clip)?;
            d.set_item("line", f.line)?;
            d.set_item("error", f.error.render(Words::Python))?;
            Ok(d)
        })
        .collect::<PyResult<Vec<_>>>()?;
    d.set_item("failed", failed)?;
    d.set_item("frames", s.throughput.frames)?;
    Ok(d)
}

/// [`PyFactorizer`]'s `factorize_batch` (documented there).
pub fn factorize_batch<'py>(
    factorizer: &PyFactorizer,
    py: Python<'py>,
    manifest: PathBuf,
    out: PathBuf,
    lines: Option<Vec<usize>>,
    fps: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let summary = py.detach(|| -> Result<BatchSummary, BindError> {
        lock(&factorizer.shared)?.interruptible(|f| {
            let mut run_files = factorizer.settings.model_files();
            run_files.input("manifest", &manifest);
            let opts = PipelineOptions::of(f, VideoRange::default(), fps, false, run_files)?;
            let entries = select(&manifest, read_manifest_for(f, &manifest).map_err(manifest_err)?, lines)?;
            let shard = Shard { index: 0, count: 1 };
            Ok(run_batch(f, &entries, shard, &out, &opts, &mut |_, _| {}).0)
        })
    })?;
    summary_dict(py, &summary)
}
