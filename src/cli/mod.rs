//! The binary's layer: one file per verb (and per benchmark), each parsing its arguments and
//! calling the library's stages; nothing here computes what a stage should.

pub mod bench;
mod bench_gui;
mod bench_recon3d;
mod bench_skeletons;
mod bench_sync;
pub mod cut;
pub mod demo;
pub mod detect;
pub mod run;
pub mod tsne;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The process's cancel flag, set by Ctrl-C (the handler is installed once).
pub fn cancel_flag() -> Arc<AtomicBool> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| {
        let c = Arc::new(AtomicBool::new(false));
        let h = c.clone();
        let _ = ctrlc::set_handler(move || {
            eprintln!("\ncancelling… (finished artifacts are kept)");
            h.store(true, Ordering::Relaxed);
        });
        c
    })
    .clone()
}
