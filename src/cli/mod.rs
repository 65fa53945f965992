//! The binary's layer: one file per verb (and per benchmark), each parsing its arguments and
//! calling the library's stages; nothing here computes what a stage should.

pub mod bench;
mod bench_appearance;
mod bench_association;
mod bench_away;
mod bench_cut;
mod bench_gui;
mod bench_recon3d;
mod bench_review;
mod bench_selfcal;
mod bench_shard;
mod bench_skeletons;
mod bench_sync;
pub mod cut;
pub mod demo;
pub mod detect;
pub mod fuzz;
pub mod review;
pub mod run;
pub mod shard;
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

/// A progress bar labelled `prefix` and the job that draws on it (Ctrl-C cancels).
pub fn progress_job(prefix: &str) -> anyhow::Result<(indicatif::ProgressBar, troupe::job::Job)> {
    let style = indicatif::ProgressStyle::with_template("{prefix:>10} [{bar:30}] {percent:>3}% {msg}")?;
    let bar = indicatif::ProgressBar::new(1000).with_style(style.progress_chars("=> ")).with_prefix(prefix.to_string());
    let b = bar.clone();
    let job = troupe::job::Job::new(
        cancel_flag(),
        Arc::new(move |f, m: &str| {
            b.set_position((f * 1000.0) as u64);
            b.set_message(m.to_string());
        }),
    );
    Ok((bar, job))
}

/// Takes the output folder's lock for this command (detection and the pipeline write there), or
/// waits for its holder with `wait`; a read-only scene folder gets told to use `--out`.
pub fn lock_output(out: &std::path::Path, wait: bool) -> anyhow::Result<troupe::store::OutputLock> {
    use troupe::store::{LockError, OutputLock};
    let command = troupe::pipeline::command_line();
    let cancel = cancel_flag();
    let r = if wait {
        OutputLock::acquire_waiting(out, &command, None, &|| cancel.load(Ordering::Relaxed), &mut |h| {
            eprintln!("waiting for {h} to finish with {}", out.display())
        })
    } else {
        OutputLock::acquire(out, &command)
    };
    r.map_err(|e| match e {
        LockError::Io { source, .. } if is_read_only(&source) => anyhow::anyhow!(
            "{}: cannot write the outputs there ({source}); for a read-only scene folder, give them another place with `--out DIR`",
            out.display()
        ),
        e => e.into(),
    })
}

fn is_read_only(e: &std::io::Error) -> bool {
    matches!(e.kind(), std::io::ErrorKind::PermissionDenied | std::io::ErrorKind::ReadOnlyFilesystem)
}
