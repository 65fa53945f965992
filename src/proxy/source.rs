//! A camera's frames at display size: from its proxy when there is one, else decoded from the
//! footage itself (sequential reads while playing forward, a seek when jumping).

use super::{open_proxy, proxy_size, ProxyReader};
use crate::io::error::Result;
use crate::io::video::{RgbFrame, VideoReader};
use crate::scene::MediaSource;
use std::path::{Path, PathBuf};

/// Frames ahead of the last one that are cheaper to decode through than to seek to.
const READ_THROUGH: usize = 12;

pub struct DisplaySource {
    camera: String,
    src: MediaSource,
    out: PathBuf,
    proxy: Option<ProxyReader>,
    video: Option<VideoReader>,
    last: Option<usize>,
    pub size: (u32, u32),
}

impl DisplaySource {
    /// `full` = the footage's size.
    pub fn new(out: &Path, camera: &str, src: MediaSource, full: (u32, u32)) -> DisplaySource {
        let proxy = open_proxy(out, camera, &src);
        let size = proxy.as_ref().map_or(proxy_size(full.0, full.1), |p| (p.index.width, p.index.height));
        DisplaySource { camera: camera.into(), src, out: out.into(), proxy, video: None, last: None, size }
    }

    pub fn has_proxy(&self) -> bool {
        self.proxy.is_some()
    }

    /// Looks for a proxy again (after one was built in the background).
    pub fn reopen_proxy(&mut self) {
        if self.proxy.is_none() {
            self.proxy = open_proxy(&self.out, &self.camera, &self.src);
            if self.proxy.is_some() {
                self.video = None;
            }
        }
    }

    /// Frame `k` at display size.
    pub fn frame(&mut self, k: usize) -> Result<Option<RgbFrame>> {
        if let Some(p) = &mut self.proxy {
            if k >= p.index.frames() {
                return Ok(None);
            }
            return p.frame(k).map(|f| Some(scaled(f, self.size)));
        }
        match &self.src {
            MediaSource::Images(files) => match files.get(k) {
                Some(path) => Ok(Some(scaled(crate::io::images::read_image(path, k)?, self.size))),
                None => Ok(None),
            },
            MediaSource::Video(path) => {
                if self.video.is_none() {
                    self.video = Some(VideoReader::open(path, Some(self.size))?);
                    self.last = None;
                }
                let v = self.video.as_mut().expect("just opened");
                let ahead = self.last.is_some_and(|l| k > l && k <= l + READ_THROUGH);
                let f = if ahead || (self.last.is_none() && k == 0) {
                    let mut got = None;
                    while let Some(f) = v.next_frame()? {
                        if f.index >= k {
                            got = Some(f);
                            break;
                        }
                    }
                    got
                } else {
                    v.seek_frame(k)?
                };
                self.last = f.as_ref().map(|f| f.index);
                Ok(f)
            }
        }
    }
}

/// Bilinear resize to `size` (no copy when it already is).
pub fn scaled(f: RgbFrame, size: (u32, u32)) -> RgbFrame {
    if (f.width, f.height) == size {
        return f;
    }
    let (w, h) = (size.0 as usize, size.1 as usize);
    let mut data = vec![0u8; w * h * 3];
    let step = (f.width as f64 / w as f64, f.height as f64 / h as f64);
    crate::io::images::resample_rgb(&f.data, (f.width, f.height), (0.0, 0.0), step, (w, h), &mut data, w);
    RgbFrame { index: f.index, width: size.0, height: size.1, data }
}
