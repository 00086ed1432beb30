//! Long library work on a worker thread while the calling thread reports progress, watches
//! Ctrl-C and the cancel event, and waits with the GIL released.

use crate::errors::*;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tricast::progress::Progress;
use tricast::scene::SceneError;

/// How often the waiting thread looks at Ctrl-C, the cancel event and the progress.
pub(crate) const POLL: Duration = Duration::from_millis(50);

/// What the worker thread reports and the waiting thread reads.
#[derive(Default)]
pub(crate) struct Shared {
    stage: Mutex<(String, u64)>,
    stage_number: AtomicU64,
    done: AtomicU64,
    cancel: AtomicBool,
    /// Warnings not yet given to Python's `warnings`.
    warnings: Mutex<Vec<String>>,
}

impl Shared {
    /// Give the warnings said so far to Python's `warnings.warn` (a `UserWarning` each).
    pub(crate) fn flush_warnings(&self, py: Python<'_>) -> PyResult<()> {
        let said = self
            .warnings
            .lock()
            .map(|mut w| std::mem::take(&mut *w))
            .unwrap_or_default();
        for message in said {
            let text = std::ffi::CString::new(message.replace('\0', " "))
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
            let category = py.get_type::<pyo3::exceptions::PyUserWarning>();
            PyErr::warn(py, category.as_any(), &text, 1)?;
        }
        Ok(())
    }
}

impl Progress for Shared {
    fn stage(&self, name: &str, total: u64) {
        if let Ok(mut s) = self.stage.lock() {
            *s = (name.to_string(), total);
        }
        self.done.store(0, Ordering::Relaxed);
        self.stage_number.fetch_add(1, Ordering::Relaxed);
    }
    fn advance(&self, n: u64) {
        self.done.fetch_add(n, Ordering::Relaxed);
    }
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
    fn warn(&self, message: &str) {
        if let Ok(mut w) = self.warnings.lock() {
            w.push(message.to_string());
        }
    }
}

pub(crate) fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// Run `work` on a worker thread; meanwhile call `progress(stage, done, total)` as it changes,
/// and stop the work when Ctrl-C arrives, `cancel.is_set()` turns true or `progress` raises.
pub(crate) fn run_cancellable<T: Send + 'static>(
    py: Python<'_>,
    progress: Option<&Bound<'_, PyAny>>,
    cancel: Option<&Bound<'_, PyAny>>,
    work: impl FnOnce(&Shared) -> Result<T, SceneError> + Send + 'static,
) -> PyResult<T> {
    let shared = Arc::new(Shared::default());
    let (tx, rx) = mpsc::channel();
    let rx = Mutex::new(rx); // detach needs a Sync closure
    let worker = shared.clone();
    std::thread::Builder::new()
        .name("tricast-preprocess".into())
        .spawn(move || {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(&worker)));
            let _ = tx.send(r);
        })
        .map_err(|e| PyRuntimeError::new_err(format!("cannot start a thread: {e}")))?;
    let mut reported = (u64::MAX, u64::MAX);
    let mut pending: Option<PyErr> = None;
    loop {
        let got = py.detach(|| match rx.lock() {
            Ok(rx) => rx.recv_timeout(POLL),
            Err(_) => Err(RecvTimeoutError::Disconnected),
        });
        match got {
            Ok(Ok(result)) => {
                if let Err(e) = shared.flush_warnings(py) {
                    pending.get_or_insert(e);
                }
                return match (pending, result) {
                    (Some(e), _) => Err(e),
                    (None, r) => r.map_err(scene_error),
                };
            }
            Ok(Err(panic)) => {
                return Err(PyRuntimeError::new_err(format!(
                    "internal error in tricast (please report): {}",
                    panic_message(&*panic)
                )))
            }
            Err(RecvTimeoutError::Disconnected) => {
                return Err(PyRuntimeError::new_err(
                    "internal error in tricast: the worker thread stopped",
                ))
            }
            Err(RecvTimeoutError::Timeout) => {}
        }
        if pending.is_some() {
            continue; // cancelled: wait for the worker to notice
        }
        let stop = |e: PyErr, pending: &mut Option<PyErr>| {
            shared.cancel.store(true, Ordering::Relaxed);
            *pending = Some(e);
        };
        if let Err(e) = py.check_signals() {
            stop(e, &mut pending);
            continue;
        }
        if let Some(c) = cancel {
            match c.call_method0("is_set").and_then(|v| v.is_truthy()) {
                Ok(true) => {
                    stop(
                        CancelledError::new_err("the preprocessing was cancelled"),
                        &mut pending,
                    );
                    continue;
                }
                Ok(false) => {}
                Err(e) => {
                    stop(e, &mut pending);
                    continue;
                }
            }
        }
        if let Some(cb) = progress {
            let now = (
                shared.stage_number.load(Ordering::Relaxed),
                shared.done.load(Ordering::Relaxed),
            );
            if now != reported && now.0 > 0 {
                reported = now;
                let (name, total) = shared.stage.lock().map(|s| s.clone()).unwrap_or_default();
                if let Err(e) = cb.call1((name, now.1, total)) {
                    stop(e, &mut pending);
                }
            }
        }
    }
}
