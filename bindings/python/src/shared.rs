//! What the Python objects share: the library's factorizer (with its segmenter, if any) behind one
//! lock, so a `Factorizer` and its `Stream`s may be used from any thread, one computation at a time.

use crate::errors::BindError;
use pyo3::prelude::*;
use std::sync::{Arc, Mutex, MutexGuard};
use vidm::pipeline::cancel::Cancel;
use vidm::pipeline::factor::Factorizer;

pub struct SharedFactorizer {
    pub factorizer: Factorizer,
}

pub type Shared = Arc<Mutex<SharedFactorizer>>;

/// The engine, waited for (call with the GIL released: another thread may be computing).
pub fn lock(shared: &Shared) -> Result<MutexGuard<'_, SharedFactorizer>, BindError> {
    shared.lock().map_err(|_| {
        BindError::Engine("internal error (a bug in vidm): an earlier call panicked while computing; make a new Factorizer".into())
    })
}

impl SharedFactorizer {
    /// Runs `work` on the factorizer with Python's pending signals checked between its steps (the
    /// GIL re-attached for each check; call it with the GIL released): an exception a signal
    /// handler raises (KeyboardInterrupt for Ctrl-C) stops the run at its next step and is raised
    /// instead of the result. Without this a signal would wait for the whole call.
    pub fn interruptible<T>(&mut self, work: impl FnOnce(&mut Factorizer) -> Result<T, BindError>) -> Result<T, BindError> {
        let raised: Arc<Mutex<Option<PyErr>>> = Arc::default();
        let slot = raised.clone();
        self.factorizer.cancel = Some(Cancel::when(move || {
            let Ok(mut slot) = slot.lock() else { return true };
            if slot.is_none() {
                *slot = Python::attach(|py| py.check_signals()).err();
            }
            slot.is_some()
        }));
        let result = work(&mut self.factorizer);
        self.factorizer.cancel = None;
        let raised = raised.lock().map(|mut r| r.take()).unwrap_or_default();
        match raised {
            Some(e) => Err(BindError::Raised(e)),
            None => result,
        }
    }
}
