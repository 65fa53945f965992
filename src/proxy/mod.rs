//! Proxies: a low-resolution, intra-frame copy of each camera's footage (as video editors make),
//! so that many cameras play and scrub smoothly. `<out>/proxies/<camera>.jpgs` holds one JPEG per
//! frame back to back; `<camera>.json` holds the byte offsets and what the proxy was made from (a
//! changed source makes it stale). Every frame is a key frame: random access costs one small decode.

mod source;

pub use source::DisplaySource;

use crate::io::error::{FormatError, Result};
use crate::io::video::{RgbFrame, VideoReader};
use crate::job::{Cancelled, Job};
use crate::scene::MediaSource;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The longest side of a proxy frame: a 6-camera grid on a 1600 px wide window shows cells of
/// about 530 px, so 640 px is sharp there and cheap to decode.
pub const PROXY_LONG_SIDE: u32 = 640;
const QUALITY: u8 = 80;
const VERSION: u32 = 1;

/// `<camera>.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProxyIndex {
    pub version: u32,
    pub source: PathBuf,
    pub source_bytes: u64,
    pub source_mtime: u64,
    pub width: u32,
    pub height: u32,
    /// Frame k is bytes `offsets[k]..offsets[k + 1]` of the `.jpgs` file.
    pub offsets: Vec<u64>,
}

impl ProxyIndex {
    pub fn frames(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
}

pub fn proxy_dir(out: &Path) -> PathBuf {
    out.join("proxies")
}

/// The proxy frame size for footage of `w`×`h` (aspect kept, even sizes, never upscaled).
pub fn proxy_size(w: u32, h: u32) -> (u32, u32) {
    let s = (PROXY_LONG_SIDE as f64 / w.max(h).max(1) as f64).min(1.0);
    let even = |x: f64| ((x.round() as u32) & !1).max(2);
    (even(w as f64 * s), even(h as f64 * s))
}

/// The first file of a source (the video, or the first image) and its size and mtime: what makes
/// a proxy stale when it changes.
fn source_stamp(src: &MediaSource) -> Option<(PathBuf, u64, u64)> {
    let path = match src {
        MediaSource::Video(p) => p.clone(),
        MediaSource::Images(v) => v.first()?.clone(),
    };
    let m = std::fs::metadata(&path).ok()?;
    let mtime = m.modified().ok()?.duration_since(std::time::UNIX_EPOCH).ok()?.as_secs();
    let bytes = match src {
        MediaSource::Video(_) => m.len(),
        MediaSource::Images(v) => v.len() as u64,
    };
    Some((path, bytes, mtime))
}

/// The up-to-date proxy of a camera, if there is one.
pub fn open_proxy(out: &Path, camera: &str, src: &MediaSource) -> Option<ProxyReader> {
    let dir = proxy_dir(out);
    let index: ProxyIndex = serde_json::from_slice(&std::fs::read(dir.join(format!("{camera}.json"))).ok()?).ok()?;
    let (path, bytes, mtime) = source_stamp(src)?;
    if index.version != VERSION || index.source != path || index.source_bytes != bytes || index.source_mtime != mtime {
        return None;
    }
    let data = dir.join(format!("{camera}.jpgs"));
    let len = std::fs::metadata(&data).ok()?.len();
    if index.offsets.last().copied() != Some(len) {
        return None;
    }
    Some(ProxyReader { file: File::open(&data).ok()?, path: data, index })
}

/// Makes a camera's proxy (unless an up-to-date one exists). The data file is written to a temp name
/// and renamed, then the index: a crash or a cancel leaves no proxy that looks finished.
pub fn build_proxy(
    out: &Path,
    camera: &str,
    src: &MediaSource,
    job: &Job,
) -> std::result::Result<Result<ProxyIndex>, Cancelled> {
    if let Some(p) = open_proxy(out, camera, src) {
        return Ok(Ok(p.index));
    }
    let dir = proxy_dir(out);
    let fail = |e: std::io::Error| FormatError::io(&dir, e);
    if let Err(e) = std::fs::create_dir_all(&dir) {
        return Ok(Err(fail(e)));
    }
    let Some((path, bytes, mtime)) = source_stamp(src) else {
        return Ok(Err(FormatError::new(&dir, format!("the footage of {camera} cannot be read"))));
    };
    remove_abandoned(&dir, camera);
    let tmp = dir.join(format!(".{camera}.jpgs.tmp-{}", std::process::id()));
    let result = write_frames(src, &tmp, job);
    let (width, height, offsets) = match result {
        Ok(Ok(x)) => x,
        Ok(Err(e)) => {
            let _ = std::fs::remove_file(&tmp);
            return Ok(Err(e));
        }
        Err(c) => {
            let _ = std::fs::remove_file(&tmp);
            return Err(c);
        }
    };
    let index =
        ProxyIndex { version: VERSION, source: path, source_bytes: bytes, source_mtime: mtime, width, height, offsets };
    let done = std::fs::rename(&tmp, dir.join(format!("{camera}.jpgs"))).and_then(|_| {
        crate::store::write_atomic(
            &dir.join(format!("{camera}.json")),
            serde_json::to_string(&index).expect("index serialises").as_bytes(),
        )
    });
    Ok(done.map(|_| index).map_err(fail))
}

/// Temp files of proxies whose process is gone (killed mid-build) are removed.
fn remove_abandoned(dir: &Path, camera: &str) {
    let prefix = format!(".{camera}.jpgs.tmp-");
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let Some(pid) = name.strip_prefix(&prefix).and_then(|p| p.parse::<u32>().ok()) else { continue };
        let alive = pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists();
        if !alive && Path::new("/proc/self").exists() {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

type Frames = (u32, u32, Vec<u64>);

fn write_frames(src: &MediaSource, tmp: &Path, job: &Job) -> std::result::Result<Result<Frames>, Cancelled> {
    let io = |e: std::io::Error| FormatError::io(tmp, e);
    let mut file = match File::create(tmp) {
        Ok(f) => std::io::BufWriter::new(f),
        Err(e) => return Ok(Err(io(e))),
    };
    let mut offsets = vec![0u64];
    let mut jpeg = Vec::new();
    let mut put = |f: &RgbFrame, offsets: &mut Vec<u64>| -> Result<()> {
        jpeg.clear();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, QUALITY)
            .encode(&f.data, f.width, f.height, image::ExtendedColorType::Rgb8)
            .map_err(|e| FormatError::new(tmp, format!("cannot encode a proxy frame: {e}")))?;
        file.write_all(&jpeg).map_err(io)?;
        offsets.push(offsets.last().unwrap() + jpeg.len() as u64);
        Ok(())
    };
    let size;
    match src {
        MediaSource::Video(p) => {
            let probe = match crate::io::video::probe(p) {
                Ok(i) => i,
                Err(e) => return Ok(Err(e)),
            };
            size = proxy_size(probe.width, probe.height);
            let mut reader = match VideoReader::open(p, Some(size)) {
                Ok(r) => r,
                Err(e) => return Ok(Err(e)),
            };
            let total = reader.info.frames.max(1);
            loop {
                job.check()?;
                let frame = match reader.next_frame() {
                    Ok(Some(f)) => f,
                    Ok(None) => break,
                    Err(e) => return Ok(Err(e)),
                };
                // a gap in the time stamps repeats the frame before it, so that index k is frame k
                let n = offsets.len() - 1;
                let copies = if frame.index >= n { frame.index - n + 1 } else { 0 };
                for _ in 0..copies.min(10_000) {
                    if let Err(e) = put(&frame, &mut offsets) {
                        return Ok(Err(e));
                    }
                }
                if n % 25 == 0 {
                    job.progress((n as f64 / total as f64).min(1.0), "proxy");
                }
            }
        }
        MediaSource::Images(files) => {
            let Some(first) = files.first() else { return Ok(Err(FormatError::new(tmp, "no images"))) };
            let (w, h) = match crate::io::images::image_size(first) {
                Ok(s) => s,
                Err(e) => return Ok(Err(e)),
            };
            size = proxy_size(w, h);
            for (k, path) in files.iter().enumerate() {
                job.check()?;
                let f = match crate::io::images::read_image(path, k) {
                    Ok(f) => source::scaled(f, size),
                    Err(e) => return Ok(Err(e)),
                };
                if let Err(e) = put(&f, &mut offsets) {
                    return Ok(Err(e));
                }
                job.progress(k as f64 / files.len() as f64, "proxy");
            }
        }
    }
    let synced = file.into_inner().map_err(|e| e.into_error()).and_then(|f| f.sync_all());
    Ok(synced.map(|_| (size.0, size.1, offsets)).map_err(io))
}

/// Random access to a proxy's frames.
pub struct ProxyReader {
    file: File,
    path: PathBuf,
    pub index: ProxyIndex,
}

impl ProxyReader {
    /// Frame `k` (the last frame for k past the end).
    pub fn frame(&mut self, k: usize) -> Result<RgbFrame> {
        let n = self.index.frames();
        if n == 0 {
            return Err(FormatError::new(&self.path, "the proxy has no frames"));
        }
        let k = k.min(n - 1);
        let (a, b) = (self.index.offsets[k], self.index.offsets[k + 1]);
        let mut buf = vec![0u8; (b - a) as usize];
        self.file
            .seek(SeekFrom::Start(a))
            .and_then(|_| self.file.read_exact(&mut buf))
            .map_err(|e| FormatError::io(&self.path, e))?;
        let img = image::load_from_memory_with_format(&buf, image::ImageFormat::Jpeg)
            .map_err(|e| FormatError::at(&self.path, format!("frame {k}"), format!("not a JPEG: {e}")))?
            .to_rgb8();
        Ok(RgbFrame { index: k, width: img.width(), height: img.height(), data: img.into_raw() })
    }
}

#[cfg(test)]
mod tests;
