//! Video through ffmpeg-next (Debian's libav*): probe, sequential decode to RGB, seek to a frame.

use super::error::{FormatError, Result};
use ffmpeg_next as ff;
use std::path::{Path, PathBuf};
use std::sync::Once;

/// What a video file says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoInfo {
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    /// Frame count from the container, or estimated from the duration when it has none.
    pub frames: usize,
    /// Display rotation in degrees (from the display-matrix side data or the `rotate` tag).
    pub rotation: i32,
    pub codec: String,
    /// Container start time in seconds.
    pub start_time: f64,
    /// Wall-clock recording start (Unix seconds) from the `creation_time` tag, when the file has one:
    /// the paper bounds the sync search with it.
    pub creation_time: Option<f64>,
}

/// Unix seconds of an ISO 8601 UTC time as FFmpeg writes `creation_time` (`2026-12-13T12:00:00.000000Z`).
pub fn parse_iso8601(s: &str) -> Option<f64> {
    let s = s.trim().trim_end_matches('Z');
    let (date, time) = s.split_once(['T', ' '])?;
    let mut d = date.split('-').map(|x| x.parse::<i64>());
    let (y, m, day) = (d.next()?.ok()?, d.next()?.ok()?, d.next()?.ok()?);
    let mut t = time.split(':');
    let (hh, mm) = (t.next()?.parse::<i64>().ok()?, t.next()?.parse::<i64>().ok()?);
    let ss: f64 = t.next().unwrap_or("0").parse().ok()?;
    if !(1..=12).contains(&m) || !(1..=31).contains(&day) {
        return None;
    }
    // days from the civil date (H. Hinnant's days_from_civil)
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some((days * 86_400 + hh * 3600 + mm * 60) as f64 + ss)
}

/// One decoded frame, packed RGB8.
#[derive(Debug, Clone)]
pub struct RgbFrame {
    pub index: usize,
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

/// Initialises FFmpeg once per process (and quiets its logging).
pub fn init_ffmpeg() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = ff::init();
        ff::util::log::set_level(ff::util::log::Level::Fatal);
    });
}

fn ff_err(path: &Path, what: &str, e: ff::Error) -> FormatError {
    FormatError::new(path, format!("{what}: {e} (expected a readable video file)"))
}

pub fn probe(path: &Path) -> Result<VideoInfo> {
    let r = VideoReader::open(path, None)?;
    Ok(r.info.clone())
}

/// Decodes frames in order; can seek. Frames are numbered from the stream's first timestamp.
pub struct VideoReader {
    path: PathBuf,
    input: ff::format::context::Input,
    stream: usize,
    decoder: ff::decoder::Video,
    scaler: Option<ff::software::scaling::Context>,
    out_size: (u32, u32),
    time_base: f64,
    start_pts: i64,
    pub info: VideoInfo,
    eof_sent: bool,
}

impl VideoReader {
    /// Opens a video; `out_size` scales frames (e.g. to display or proxy resolution).
    pub fn open(path: &Path, out_size: Option<(u32, u32)>) -> Result<Self> {
        init_ffmpeg();
        let input = ff::format::input(path).map_err(|e| ff_err(path, "cannot open", e))?;
        let st =
            input.streams().best(ff::media::Type::Video).ok_or_else(|| FormatError::new(path, "no video stream"))?;
        let stream = st.index();
        let mut ctx = ff::codec::context::Context::from_parameters(st.parameters())
            .map_err(|e| ff_err(path, "bad codec parameters", e))?;
        // frame threading on all cores; without it H.264 decodes on one thread
        ctx.set_threading(ff::codec::threading::Config {
            kind: ff::codec::threading::Type::Frame,
            count: 0,
            ..Default::default()
        });
        let decoder = ctx.decoder().video().map_err(|e| ff_err(path, "no decoder", e))?;
        let tb = st.time_base();
        let time_base = tb.numerator() as f64 / tb.denominator().max(1) as f64;
        // the average rate (frames / duration) is a little off when the last frame's duration is
        // not counted: take the nominal rate when they agree within 1 %
        let as_f64 = |r: ff::Rational| {
            (r.numerator() > 0 && r.denominator() > 0).then(|| r.numerator() as f64 / r.denominator() as f64)
        };
        // (frames over duration plus one frame, when the container counts its frames)
        let counted =
            (st.frames() > 0 && st.duration() > 0).then(|| st.frames() as f64 / (st.duration() as f64 * time_base));
        let fps = match (as_f64(st.avg_frame_rate()), as_f64(st.rate())) {
            (Some(avg), Some(nominal))
                if (avg - nominal).abs() <= 0.01 * nominal
                    || counted.is_some_and(|c| {
                        let n = st.frames() as f64;
                        (n / (n / c + 1.0 / nominal) - nominal).abs() <= 0.01 * nominal
                    }) =>
            {
                nominal
            }
            (Some(avg), _) => avg,
            (None, Some(nominal)) => nominal,
            (None, None) => return Err(FormatError::new(path, "the video stream has no frame rate")),
        };
        let start_pts = if st.start_time() == ff::ffi::AV_NOPTS_VALUE { 0 } else { st.start_time() };
        let frames = if st.frames() > 0 {
            st.frames() as usize
        } else if st.duration() > 0 {
            (st.duration() as f64 * time_base * fps).round() as usize
        } else {
            (input.duration().max(0) as f64 / ff::ffi::AV_TIME_BASE as f64 * fps).round() as usize
        };
        let rotation = display_rotation(&st);
        let codec = decoder.codec().map(|c| c.name().to_string()).unwrap_or_default();
        let (width, height) = (decoder.width(), decoder.height());
        if width == 0 || height == 0 {
            return Err(FormatError::new(path, "the video stream has no frame size"));
        }
        let creation_time = st
            .metadata()
            .get("creation_time")
            .and_then(parse_iso8601)
            .or_else(|| input.metadata().get("creation_time").and_then(parse_iso8601));
        let info = VideoInfo {
            width,
            height,
            fps,
            frames,
            rotation,
            codec,
            start_time: start_pts as f64 * time_base,
            creation_time,
        };
        Ok(VideoReader {
            path: path.to_path_buf(),
            input,
            stream,
            decoder,
            scaler: None,
            out_size: out_size.unwrap_or((width, height)),
            time_base,
            start_pts,
            info,
            eof_sent: false,
        })
    }

    fn frame_index(&self, pts: i64) -> usize {
        (((pts - self.start_pts) as f64 * self.time_base) * self.info.fps).round().max(0.0) as usize
    }

    /// The next frame in decode order (presentation order for the decoder's output), or `None` at the end.
    pub fn next_frame(&mut self) -> Result<Option<RgbFrame>> {
        self.next_from(0)
    }

    /// The next frame whose index is at least `n` (frames before it decoded, not converted), or
    /// `None` at the end.
    pub fn next_from(&mut self, n: usize) -> Result<Option<RgbFrame>> {
        let mut decoded = ff::frame::Video::empty();
        loop {
            if self.decoder.receive_frame(&mut decoded).is_ok() {
                let idx = decoded.timestamp().or(decoded.pts()).map(|p| self.frame_index(p)).unwrap_or(0);
                if idx < n {
                    continue; // (a frame before the one wanted: its pixels are not needed)
                }
                return self.convert_rgb(&decoded, idx).map(Some);
            }
            if self.eof_sent {
                return Ok(None);
            }
            // feed the next packet of our stream
            let mut fed = false;
            for (s, packet) in self.input.packets() {
                if s.index() == self.stream {
                    self.decoder.send_packet(&packet).map_err(|e| ff_err(&self.path, "corrupt packet", e))?;
                    fed = true;
                    break;
                }
            }
            if !fed {
                let _ = self.decoder.send_eof();
                self.eof_sent = true;
            }
        }
    }

    /// Seeks to a frame and decodes it (decoding the frames before it from the key frame on).
    pub fn seek_frame(&mut self, n: usize) -> Result<Option<RgbFrame>> {
        // container-level timestamps are in AV_TIME_BASE when the stream index is -1
        let ts = ((n as f64 / self.info.fps + self.info.start_time) * ff::ffi::AV_TIME_BASE as f64) as i64;
        self.input.seek(ts, ..ts).map_err(|e| ff_err(&self.path, &format!("cannot seek to frame {n}"), e))?;
        self.decoder.flush();
        self.eof_sent = false;
        self.next_from(n)
    }

    fn convert_rgb(&mut self, f: &ff::frame::Video, index: usize) -> Result<RgbFrame> {
        let (w, h) = self.out_size;
        if self.scaler.is_none() {
            let s = ff::software::scaling::Context::get(
                f.format(),
                f.width(),
                f.height(),
                ff::format::Pixel::RGB24,
                w,
                h,
                ff::software::scaling::Flags::BILINEAR,
            )
            .map_err(|e| ff_err(&self.path, "cannot convert to RGB", e))?;
            self.scaler = Some(s);
        }
        let mut rgb = ff::frame::Video::empty();
        self.scaler
            .as_mut()
            .expect("scaler was just created")
            .run(f, &mut rgb)
            .map_err(|e| ff_err(&self.path, "cannot convert to RGB", e))?;
        let stride = rgb.stride(0);
        let row = w as usize * 3;
        let src = rgb.data(0);
        let mut data = Vec::with_capacity(row * h as usize);
        for y in 0..h as usize {
            data.extend_from_slice(&src[y * stride..y * stride + row]);
        }
        Ok(RgbFrame { index, width: w, height: h, data })
    }
}

/// Rotation from the stream's display matrix (16.16 fixed point; as `av_display_rotation_get`) or
/// its `rotate` metadata tag.
fn display_rotation(st: &ff::format::stream::Stream) -> i32 {
    for sd in st.side_data() {
        if sd.kind() == ff::codec::packet::side_data::Type::DisplayMatrix && sd.data().len() >= 36 {
            let m: Vec<f64> = sd
                .data()
                .chunks(4)
                .take(9)
                .map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64 / 65536.0)
                .collect();
            let deg = -m[1].atan2(m[0]).to_degrees();
            return (deg.round() as i32).rem_euclid(360);
        }
    }
    st.metadata().get("rotate").and_then(|r| r.parse().ok()).unwrap_or(0)
}

/// Decodes frame `n` of a video.
pub fn decode_frame(path: &Path, n: usize) -> Result<RgbFrame> {
    let mut r = VideoReader::open(path, None)?;
    r.seek_frame(n)?
        .ok_or_else(|| FormatError::new(path, format!("no frame {n} (the video has {} frames)", r.info.frames)))
}

#[cfg(test)]
mod tests {
    #[test]
    fn iso_times() {
        assert_eq!(super::parse_iso8601("1970-01-01T00:00:00Z"), Some(0.0));
        assert_eq!(super::parse_iso8601("2000-03-01T00:00:01.500000Z"), Some(951_868_801.5));
        assert_eq!(super::parse_iso8601("2026-13-01T00:00:00Z"), None);
    }
}
