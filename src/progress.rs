//! Progress and cancellation for long library work (loading, preprocessing), independent of any
//! display: the CLI drives an indicatif bar from it, the viewer its own panel. Work is a
//! sequence of stages, each with a total in its own units (voxel slabs, solver iterations,
//! bytes); a long loop calls [`Progress::advance`] as it goes and returns [`Cancelled`] soon
//! after [`Progress::cancelled`] turns true.

/// Receives progress from the library; called from worker threads, so it must be `Sync`.
pub trait Progress: Sync {
    /// A new stage begins: `name` for display, `total` units of work (0: unknown).
    fn stage(&self, name: &str, total: u64);
    /// `n` more units of the current stage are done.
    fn advance(&self, n: u64);
    /// Asked between units of work; true stops the work with [`Cancelled`].
    fn cancelled(&self) -> bool {
        false
    }
    /// Something the user should know that does not stop the work (said once per cause), e.g.
    /// Zarr chunks that are not stored and read as the fill value. By default a line on stderr
    /// (`note: …`).
    fn warn(&self, message: &str) {
        eprintln!("note: {message}");
    }
}

/// Reports nowhere (warnings still go to stderr) and never cancels.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn stage(&self, _: &str, _: u64) {}
    fn advance(&self, _: u64) {}
}

/// The work was cancelled through [`Progress::cancelled`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cancelled")]
pub struct Cancelled;

/// `Err(Cancelled)` when the receiver asks to stop.
#[inline]
pub fn check(p: &dyn Progress) -> Result<(), Cancelled> {
    if p.cancelled() {
        Err(Cancelled)
    } else {
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod testing {
    //! A recording receiver for the tests of the long loops.
    use super::Progress;
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::Mutex;

    /// Records stages and their advances; cancels once `cancel_after` units were reported.
    pub struct Recorder {
        pub stages: Mutex<Vec<(String, u64, u64)>>,
        pub done: AtomicU64,
        pub cancel_after: Option<u64>,
    }

    impl Recorder {
        pub fn new(cancel_after: Option<u64>) -> Recorder {
            Recorder {
                stages: Mutex::new(Vec::new()),
                done: AtomicU64::new(0),
                cancel_after,
            }
        }
        /// (name, total, advanced) per stage.
        pub fn stages(&self) -> Vec<(String, u64, u64)> {
            self.stages.lock().unwrap().clone()
        }
    }

    impl Progress for Recorder {
        fn stage(&self, name: &str, total: u64) {
            self.stages
                .lock()
                .unwrap()
                .push((name.to_string(), total, 0));
        }
        fn advance(&self, n: u64) {
            self.done.fetch_add(n, Ordering::Relaxed);
            if let Some(last) = self.stages.lock().unwrap().last_mut() {
                last.2 += n;
            }
        }
        fn cancelled(&self) -> bool {
            self.cancel_after
                .is_some_and(|c| self.done.load(Ordering::Relaxed) >= c)
        }
    }
}
