//! Writing video through ffmpeg-next: RGB frames in, H.264 (libx264, where the system FFmpeg has it;
//! MPEG-4 part 2 otherwise) out, in an mp4 written to a temp file and renamed when complete.

use super::error::{FormatError, Result};
use ffmpeg_next as ff;
use std::path::{Path, PathBuf};

pub struct VideoWriter {
    path: PathBuf,
    tmp: PathBuf,
    out: ff::format::context::Output,
    encoder: ff::encoder::Video,
    stream_tb: ff::Rational,
    codec_tb: ff::Rational,
    width: u32,
    height: u32,
    next_pts: i64,
    pub codec_name: String,
}

fn rational(fps: f64) -> ff::Rational {
    // 29.97 → 30000/1001, 30 → 30/1
    let scaled = (fps * 1001.0).round();
    if (scaled / 1001.0 - fps).abs() < 1e-9 && (fps.fract() != 0.0) {
        ff::Rational::new(scaled as i32, 1001)
    } else {
        ff::Rational::new((fps * 1000.0).round() as i32, 1000).reduce()
    }
}

fn err(path: &Path, what: &str, e: ff::Error) -> FormatError {
    FormatError::new(path, format!("{what}: {e}"))
}

impl VideoWriter {
    /// `threads` = 0 lets the encoder choose; 1 gives byte-identical output for identical input.
    /// `creation_time` (Unix seconds) is written as the file's `creation_time` tag.
    pub fn create(
        path: &Path,
        width: u32,
        height: u32,
        fps: f64,
        threads: usize,
        creation_time: Option<f64>,
    ) -> Result<Self> {
        super::video::init_ffmpeg();
        if width % 2 == 1 || height % 2 == 1 {
            return Err(FormatError::new(path, format!("{width}×{height}: H.264 needs an even frame size")));
        }
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("video.mp4");
        let tmp = path.with_file_name(format!(".{name}.tmp-{}.mp4", std::process::id()));
        let mut out = ff::format::output(&tmp).map_err(|e| err(path, "cannot create", e))?;
        let codec = ff::encoder::find_by_name("libx264")
            .or_else(|| ff::encoder::find(ff::codec::Id::MPEG4))
            .ok_or_else(|| FormatError::new(path, "the system FFmpeg has neither libx264 nor an MPEG-4 encoder"))?;
        let global = out.format().flags().contains(ff::format::Flags::GLOBAL_HEADER);
        let mut ctx = ff::codec::context::Context::new_with_codec(codec);
        ctx.set_threading(ff::codec::threading::Config {
            kind: ff::codec::threading::Type::Frame,
            count: threads,
            ..Default::default()
        });
        let mut enc = ctx.encoder().video().map_err(|e| err(path, "no video encoder", e))?;
        let rate = rational(fps);
        let codec_tb = rate.invert();
        enc.set_width(width);
        enc.set_height(height);
        enc.set_format(ff::format::Pixel::YUV420P);
        enc.set_time_base(codec_tb);
        enc.set_frame_rate(Some(rate));
        enc.set_gop(30);
        if global {
            enc.set_flags(ff::codec::Flags::GLOBAL_HEADER);
        }
        let mut opts = ff::Dictionary::new();
        opts.set("preset", "veryfast");
        opts.set("crf", "20");
        // x264 with lookahead/mb-tree on gives bytes that vary from run to run (it reads state that
        // depends on the heap); without them the same frames always encode to the same file
        opts.set("x264-params", "rc-lookahead=0:mbtree=0:sync-lookahead=0");
        if threads > 0 {
            opts.set("threads", &threads.to_string());
        }
        let codec_name = codec.name().to_string();
        let encoder = enc.open_with(opts).map_err(|e| err(path, "cannot open the encoder", e))?;
        let mut st = out.add_stream(codec).map_err(|e| err(path, "cannot add a stream", e))?;
        st.set_parameters(&encoder);
        st.set_time_base(codec_tb);
        if let Some(t) = creation_time {
            let mut md = ff::Dictionary::new();
            md.set("creation_time", &iso8601(t));
            out.set_metadata(md);
        }
        out.write_header().map_err(|e| err(path, "cannot write the header", e))?;
        let stream_tb = out.stream(0).map(|s| s.time_base()).unwrap_or(codec_tb);
        Ok(VideoWriter {
            path: path.to_path_buf(),
            tmp,
            out,
            encoder,
            stream_tb,
            codec_tb,
            width,
            height,
            next_pts: 0,
            codec_name,
        })
    }

    /// Appends one packed RGB8 frame of the writer's size.
    pub fn push_rgb(&mut self, rgb: &[u8]) -> Result<()> {
        let (w, h) = (self.width as usize, self.height as usize);
        if rgb.len() != w * h * 3 {
            return Err(FormatError::new(&self.path, format!("frame of {} bytes, expected {}", rgb.len(), w * h * 3)));
        }
        let yuv = rgb_to_yuv420(rgb, self.width, self.height);
        let mut yuv = yuv;
        yuv.set_pts(Some(self.next_pts));
        self.next_pts += 1;
        self.encoder.send_frame(&yuv).map_err(|e| err(&self.path, "encoder refused a frame", e))?;
        self.drain()
    }

    fn drain(&mut self) -> Result<()> {
        let mut packet = ff::Packet::empty();
        while self.encoder.receive_packet(&mut packet).is_ok() {
            packet.set_stream(0);
            packet.rescale_ts(self.codec_tb, self.stream_tb);
            packet.write_interleaved(&mut self.out).map_err(|e| err(&self.path, "cannot write", e))?;
        }
        Ok(())
    }

    /// Flushes the encoder, writes the trailer and moves the file into place.
    pub fn finish(mut self) -> Result<()> {
        self.encoder.send_eof().map_err(|e| err(&self.path, "cannot flush the encoder", e))?;
        self.drain()?;
        self.out.write_trailer().map_err(|e| err(&self.path, "cannot write the trailer", e))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| FormatError::io(&self.path, e))
    }
}

impl Drop for VideoWriter {
    fn drop(&mut self) {
        // an unfinished file never takes the real name
        let _ = std::fs::remove_file(&self.tmp);
    }
}

/// RGB8 → YUV 4:2:0, BT.601 limited range (Y 16–235), chroma averaged over 2×2: done here rather
/// than by swscale so that the same pixels always give the same bytes.
fn rgb_to_yuv420(rgb: &[u8], width: u32, height: u32) -> ff::frame::Video {
    let (w, h) = (width as usize, height as usize);
    // allocate whole 16×16 macroblocks and fill them: x264 reads the rows past a height that is not
    // a multiple of 16 (540 → 544), and uninitialised ones there would make the output vary
    // (and 32 rows more, filled too: SIMD code reads a little past the last row)
    let h16 = height.div_ceil(16) * 16 + 32;
    let mut f = ff::frame::Video::new(ff::format::Pixel::YUV420P, width.div_ceil(16) * 16, h16);
    let px = |x: usize, y: usize| {
        let i = (y * w + x) * 3;
        (rgb[i] as f32, rgb[i + 1] as f32, rgb[i + 2] as f32)
    };
    let ys = f.stride(0);
    {
        let yp = f.data_mut(0);
        yp.fill(16);
        for y in 0..h {
            for x in 0..w {
                let (r, g, b) = px(x, y);
                yp[y * ys + x] = (16.0 + 0.2568 * r + 0.5041 * g + 0.0979 * b).round().clamp(0.0, 255.0) as u8;
            }
        }
        // the padding rows repeat the last one, as an encoder's own border extension would
        for y in h..h16 as usize {
            yp.copy_within((h - 1) * ys..h * ys, y * ys);
        }
    }
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let mut u = vec![128u8; cw * ch];
    let mut v = vec![128u8; cw * ch];
    for cy in 0..ch {
        for cx in 0..cw {
            let (mut r, mut g, mut b, mut n) = (0.0, 0.0, 0.0, 0.0);
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (x, y) = (2 * cx + dx, 2 * cy + dy);
                if x < w && y < h {
                    let p = px(x, y);
                    r += p.0;
                    g += p.1;
                    b += p.2;
                    n += 1.0;
                }
            }
            let (r, g, b) = (r / n, g / n, b / n);
            u[cy * cw + cx] = (128.0 - 0.1482 * r - 0.2910 * g + 0.4392 * b).round().clamp(0.0, 255.0) as u8;
            v[cy * cw + cx] = (128.0 + 0.4392 * r - 0.3678 * g - 0.0714 * b).round().clamp(0.0, 255.0) as u8;
        }
    }
    for (plane, src) in [(1usize, &u), (2usize, &v)] {
        let s = f.stride(plane);
        let d = f.data_mut(plane);
        d.fill(128);
        for y in 0..ch {
            d[y * s..y * s + cw].copy_from_slice(&src[y * cw..(y + 1) * cw]);
        }
        for y in ch..(h16 as usize / 2) {
            d.copy_within((ch - 1) * s..ch * s, y * s);
        }
    }
    f.set_width(width);
    f.set_height(height);
    f
}

/// Unix seconds → `YYYY-MM-DDTHH:MM:SS.ffffffZ` (H. Hinnant's civil_from_days).
fn iso8601(t: f64) -> String {
    let secs = t.floor() as i64;
    let micros = ((t - t.floor()) * 1e6).round() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{micros:06}Z", rem / 3600, rem / 60 % 60, rem % 60)
}
