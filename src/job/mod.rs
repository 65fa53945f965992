//! What a long computation is given so that it can report progress and be cancelled, without
//! knowing who listens (the CLI's progress bars, the GUI's pipeline panel) or on which thread.

mod pipelined;
pub use pipelined::pipelined;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The user asked to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cancelled")]
pub struct Cancelled;

type ProgressFn = dyn Fn(f64, &str) + Send + Sync;

#[derive(Clone)]
pub struct Job {
    cancel: Arc<AtomicBool>,
    progress: Arc<ProgressFn>,
}

impl Default for Job {
    fn default() -> Self {
        Job::new(Arc::new(AtomicBool::new(false)), Arc::new(|_, _| {}))
    }
}

impl Job {
    pub fn new(cancel: Arc<AtomicBool>, progress: Arc<ProgressFn>) -> Self {
        Job { cancel, progress }
    }

    /// Reports the fraction done (0..1) and what is happening.
    pub fn progress(&self, fraction: f64, message: &str) {
        (self.progress)(fraction.clamp(0.0, 1.0), message)
    }

    /// `Err(Cancelled)` once cancellation was asked for: call it between units of work.
    pub fn check(&self) -> Result<(), Cancelled> {
        if self.cancel.load(Ordering::Relaxed) {
            Err(Cancelled)
        } else {
            Ok(())
        }
    }

    pub fn is_cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    /// A job reporting a sub-range `[lo, hi]` of this one's progress.
    pub fn part(&self, lo: f64, hi: f64) -> Job {
        let parent = self.progress.clone();
        Job { cancel: self.cancel.clone(), progress: Arc::new(move |f, m| parent(lo + (hi - lo) * f, m)) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    #[test]
    fn parts_map_progress_and_share_cancel() {
        let seen = Arc::new(Mutex::new(Vec::new()));
        let s = seen.clone();
        let flag = Arc::new(AtomicBool::new(false));
        let job = Job::new(flag.clone(), Arc::new(move |f, _| s.lock().unwrap().push(f)));
        let half = job.part(0.5, 1.0);
        half.progress(0.5, "x");
        assert_eq!(*seen.lock().unwrap(), vec![0.75]);
        assert!(half.check().is_ok());
        flag.store(true, Ordering::Relaxed);
        assert_eq!(half.check(), Err(Cancelled));
    }
}
