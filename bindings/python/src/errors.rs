//! Errors as Python sees them, by the library's kind: bad arguments and inputs are `ValueError`,
//! failures of the engine (files, adapter, GPU) `vidm.VidmError`; settings named in Python's words.

use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;
use vidm::limits::LimitError;
use vidm::pipeline::factor::settings::SettingsError;
use vidm::pipeline::factor::{ErrorKind, FactorError};
use vidm::setting::{Worded, Words};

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

impl BindError {
    /// `e`'s message in Python's words (`steps=0`), as the exception its kind raises.
    fn of_kind(kind: ErrorKind, e: &dyn Worded) -> BindError {
        let message = e.render(Words::Python);
        match kind {
            ErrorKind::Argument | ErrorKind::Image => BindError::Value(message),
            ErrorKind::Engine => BindError::Engine(message),
        }
    }
}

impl From<FactorError> for BindError {
    fn from(e: FactorError) -> BindError {
        BindError::of_kind(e.kind(), &e)
    }
}

impl From<SettingsError> for BindError {
    fn from(e: SettingsError) -> BindError {
        BindError::of_kind(e.kind(), &e)
    }
}

impl From<LimitError> for BindError {
    /// A bound a call's argument exceeds.
    fn from(e: LimitError) -> BindError {
        BindError::of_kind(ErrorKind::Argument, &e)
    }
}

/// An engine failure with its message.
pub fn engine_err(e: impl Worded) -> BindError {
    BindError::Engine(e.render(Words::Python))
}
