//! Errors as Python sees them: bad arguments and inputs are `ValueError` with the library's words,
//! failures of the engine (files, adapter, GPU) are `vidm.VidmError`.

use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;
use vidm::pipeline::factor::FactorError;

pyo3::create_exception!(vidm, VidmError, PyException, "A failure of the engine: weights or config unreadable, no adapter, a GPU error.");

#[derive(Debug)]
pub enum BindError {
    Value(String),
    Engine(String),
    /// An exception Python raised during the call (a signal handler's KeyboardInterrupt), re-raised as it is.
    Raised(PyErr),
}

impl From<BindError> for PyErr {
    fn from(e: BindError) -> PyErr {
        match e {
            BindError::Value(m) => PyValueError::new_err(m),
            BindError::Engine(m) => VidmError::new_err(m),
            BindError::Raised(e) => e,
        }
    }
}

/// Whether `e` is the caller's input or arguments (rather than the engine's failure).
fn is_input(e: &FactorError) -> bool {
    match e {
        FactorError::Frame { source, .. } | FactorError::StreamFrame { source, .. } => is_input(source),
        FactorError::Image { .. }
        | FactorError::SizeMismatch { .. }
        | FactorError::Pairing { .. }
        | FactorError::TooFewFrames { .. }
        | FactorError::Target { .. }
        | FactorError::Fps(_)
        | FactorError::FrameSize { .. }
        | FactorError::Order { .. }
        | FactorError::MasksAndSegmenter
        | FactorError::NoSegmenter => true,
        _ => false,
    }
}

impl From<FactorError> for BindError {
    fn from(e: FactorError) -> BindError {
        if is_input(&e) {
            BindError::Value(e.to_string())
        } else {
            BindError::Engine(e.to_string())
        }
    }
}

/// An engine failure with its message.
pub fn engine_err(e: impl std::fmt::Display) -> BindError {
    BindError::Engine(e.to_string())
}
