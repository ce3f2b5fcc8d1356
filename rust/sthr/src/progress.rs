//! Progress reporting and cancellation shared between a solve and its caller.
//!
//! The solver only writes atomics; callers (the CLI's progress bar, the Python `Job`, Blender's
//! modal operator) poll them from their own thread. Cancelling sets a flag that the solver checks
//! between units of work, so a cancelled solve returns [`crate::Error::Cancelled`] promptly.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;

/// Progress counters and the cancel flag of one solve.
#[derive(Debug, Default)]
pub struct Progress {
    done: AtomicU64,
    total: AtomicU64,
    cancelled: AtomicBool,
    phase: Mutex<String>,
}

impl Progress {
    /// Fresh counters.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Fraction of the work done, in [0, 1].
    #[must_use]
    pub fn fraction(&self) -> f64 {
        let total = self.total.load(Ordering::Relaxed);
        if total == 0 {
            0.0
        } else {
            (self.done.load(Ordering::Relaxed) as f64 / total as f64).clamp(0.0, 1.0)
        }
    }

    /// A short description of the current phase ("refine, iteration 3", ...).
    #[must_use]
    pub fn message(&self) -> String {
        self.phase.lock().map(|p| p.clone()).unwrap_or_default()
    }

    /// Ask the solve to stop.
    pub fn cancel(&self) {
        self.cancelled.store(true, Ordering::Relaxed);
    }

    /// Whether cancel was requested.
    #[must_use]
    pub fn is_cancelled(&self) -> bool {
        self.cancelled.load(Ordering::Relaxed)
    }

    /// Set the work counters (solver side).
    pub fn set(&self, done: u64, total: u64) {
        self.total.store(total, Ordering::Relaxed);
        self.done.store(done.min(total), Ordering::Relaxed);
    }

    /// Set the phase text (solver side).
    pub fn set_phase(&self, text: impl Into<String>) {
        if let Ok(mut p) = self.phase.lock() {
            *p = text.into();
        }
    }

    /// `Err(Cancelled)` if cancel was requested.
    ///
    /// # Errors
    /// [`crate::Error::Cancelled`].
    pub fn check(&self) -> crate::Result<()> {
        if self.is_cancelled() {
            Err(crate::Error::Cancelled)
        } else {
            Ok(())
        }
    }
}
