//! One decoding thread per camera: the UI says which frame it wants, the thread decodes it (from
//! the proxy, or the footage while there is none) at display size and asks for a repaint. Only the
//! latest wish counts, so scrubbing never queues up stale work.

use crate::io::video::RgbFrame;
use crate::proxy::DisplaySource;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};

#[derive(Default)]
struct Slots {
    want: Option<usize>,
    /// The newest decoded frame (or why it could not be), not yet taken by the UI.
    got: Option<Result<RgbFrame, String>>,
    stop: bool,
}

struct Shared {
    slots: Mutex<Slots>,
    wake: Condvar,
    proxy_ready: AtomicBool,
    /// The source reads a proxy (not the full-resolution footage).
    from_proxy: AtomicBool,
}

pub struct Feed {
    shared: Arc<Shared>,
    asked: Option<usize>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Feed {
    /// The source is opened on the feed's thread (FFmpeg's decoder state stays there).
    pub fn spawn(open: impl FnOnce() -> DisplaySource + Send + 'static, repaint: egui::Context) -> Feed {
        let shared = Arc::new(Shared {
            slots: Mutex::new(Slots::default()),
            wake: Condvar::new(),
            proxy_ready: AtomicBool::new(false),
            from_proxy: AtomicBool::new(false),
        });
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("troupe-feed".into())
            .spawn(move || {
                let mut source = open();
                s.from_proxy.store(source.has_proxy(), Ordering::Relaxed);
                loop {
                    let k = {
                        let mut slots = s.slots.lock().expect("feed lock");
                        loop {
                            if slots.stop {
                                return;
                            }
                            if let Some(k) = slots.want.take() {
                                break k;
                            }
                            slots = s.wake.wait(slots).expect("feed lock");
                        }
                    };
                    if s.proxy_ready.swap(false, Ordering::Relaxed) {
                        source.reopen_proxy();
                        s.from_proxy.store(source.has_proxy(), Ordering::Relaxed);
                    }
                    let result = match source.frame(k) {
                        Ok(Some(f)) => Ok(f),
                        Ok(None) => Err(format!("no frame {k}")),
                        Err(e) => Err(e.to_string()),
                    };
                    s.slots.lock().expect("feed lock").got = Some(result);
                    repaint.request_repaint();
                }
            })
            .expect("a feed thread");
        Feed { shared, asked: None, thread: Some(thread) }
    }

    /// Asks for frame `k` (nothing happens if it was the last one asked for).
    pub fn request(&mut self, k: usize) {
        if self.asked == Some(k) {
            return;
        }
        self.asked = Some(k);
        self.shared.slots.lock().expect("feed lock").want = Some(k);
        self.shared.wake.notify_one();
    }

    /// Asks again for the last frame (e.g. once its proxy exists).
    pub fn refresh(&mut self) {
        if let Some(k) = self.asked.take() {
            self.request(k);
        }
    }

    /// The newest decoded frame, if one arrived since the last call.
    pub fn take(&mut self) -> Option<Result<RgbFrame, String>> {
        self.shared.slots.lock().expect("feed lock").got.take()
    }

    pub fn reads_proxy(&self) -> bool {
        self.shared.from_proxy.load(Ordering::Relaxed)
    }

    /// A proxy was built: read it from now on.
    pub fn proxy_ready(&mut self) {
        self.shared.proxy_ready.store(true, Ordering::Relaxed);
        self.refresh();
    }
}

impl Drop for Feed {
    fn drop(&mut self) {
        self.shared.slots.lock().expect("feed lock").stop = true;
        self.shared.wake.notify_one();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
