//! Stopping a long run between its work units (DDIM steps, temporal batches): a [`Cancel`] is
//! polled after each unit, and a run that finds it requested stops with `EngineError::Cancelled`
//! before the next unit, returning no partial result (nothing has been written: results reach the
//! caller only when a run completes).

use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// When a run should stop: a condition polled on the computing thread between work units.
#[derive(Clone)]
pub struct Cancel(Arc<dyn Fn() -> bool + Send + Sync>);

impl Cancel {
    /// Stops when `requested()` is true (it runs on the computing thread: a binding checks its
    /// host's pending signals there).
    pub fn when(requested: impl Fn() -> bool + Send + Sync + 'static) -> Cancel {
        Cancel(Arc::new(requested))
    }

    /// Stops once `flag` is set (by another thread or a signal handler, e.g. signal-hook's
    /// `flag::register`).
    pub fn flag(flag: Arc<AtomicBool>) -> Cancel {
        Cancel::when(move || flag.load(Ordering::Relaxed))
    }

    pub fn requested(&self) -> bool {
        (self.0)()
    }
}

impl fmt::Debug for Cancel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Cancel")
    }
}
