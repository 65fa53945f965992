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
    audio: Option<AudioCopy>,
}

/// Audio carried over from another file's audio stream, packet by packet (not re-encoded).
struct AudioCopy {
    input: ff::format::context::Input,
    stream: usize,
    in_tb: ff::Rational,
    /// Source seconds of the source video's frame 0.
    origin: f64,
    out_tb: ff::Rational,
    pending: Option<ff::Packet>,
    last_dts: Option<i64>,
    eof: bool,
}

/// The audio of `source` (its best audio stream) to carry into a written video; `origin`: the
/// source time (s) of its video's frame 0.
#[derive(Debug, Clone)]
pub struct AudioSource {
    pub path: PathBuf,
    pub origin: f64,
}

/// A file's sound: channels and sample rate of its best audio stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AudioInfo {
    pub channels: u16,
    pub rate: u32,
}

/// The file's audio stream, if it has one (`None` also when it cannot be opened).
pub fn audio_info(path: &Path) -> Option<AudioInfo> {
    super::video::init_ffmpeg();
    let input = ff::format::input(&path).ok()?;
    let st = input.streams().best(ff::media::Type::Audio)?;
    let dec = ff::codec::context::Context::from_parameters(st.parameters()).ok()?.decoder().audio().ok()?;
    Some(AudioInfo { channels: dec.channels(), rate: dec.rate() })
}

pub fn has_audio(path: &Path) -> bool {
    audio_info(path).is_some()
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
        Self::create_with_audio(path, width, height, fps, threads, creation_time, None)
    }

    /// As `create`, with a second stream that carries `audio`'s sound (see `copy_audio`).
    pub fn create_with_audio(
        path: &Path,
        width: u32,
        height: u32,
        fps: f64,
        threads: usize,
        creation_time: Option<f64>,
        audio: Option<&AudioSource>,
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
        let mut audio_in = None;
        if let Some(a) = audio {
            let input = ff::format::input(&a.path).map_err(|e| err(&a.path, "cannot open for its audio", e))?;
            let Some(ist) = input.streams().best(ff::media::Type::Audio) else {
                return Err(FormatError::new(&a.path, "has no audio stream"));
            };
            let (index, in_tb, params) = (ist.index(), ist.time_base(), ist.parameters());
            let mut ost = out
                .add_stream(ff::encoder::find(ff::codec::Id::None))
                .map_err(|e| err(path, "cannot add the audio stream", e))?;
            ost.set_parameters(params);
            // the source container's codec tag may not fit mp4's: let the muxer choose
            unsafe {
                (*ost.parameters().as_mut_ptr()).codec_tag = 0;
            }
            audio_in = Some((input, index, in_tb, a.origin));
        }
        if let Some(t) = creation_time {
            let mut md = ff::Dictionary::new();
            md.set("creation_time", &iso8601(t));
            out.set_metadata(md);
        }
        out.write_header().map_err(|e| err(path, "cannot write the header", e))?;
        let stream_tb = out.stream(0).map(|s| s.time_base()).unwrap_or(codec_tb);
        let audio = audio_in.map(|(input, stream, in_tb, origin)| AudioCopy {
            input,
            stream,
            in_tb,
            origin,
            out_tb: out.stream(1).map(|s| s.time_base()).unwrap_or(in_tb),
            pending: None,
            last_dts: None,
            eof: false,
        });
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
            audio,
        })
    }

    /// Carries the audio of source seconds `[from, to)` (packets by their start) to the output at
    /// `out_from` seconds on. Spans must come in increasing source time: the source is read once,
    /// in order; audio between spans is left out (the cut jumps there).
    pub fn copy_audio(&mut self, from: f64, to: f64, out_from: f64) -> Result<()> {
        let Some(a) = self.audio.as_mut() else { return Ok(()) };
        let tb = f64::from(a.in_tb);
        loop {
            let packet = match a.pending.take() {
                Some(p) => p,
                None if a.eof => return Ok(()),
                None => {
                    let mut p = ff::Packet::empty();
                    match p.read(&mut a.input) {
                        Ok(()) if p.stream() == a.stream => p,
                        Ok(()) => continue,
                        Err(ff::Error::Eof) => {
                            a.eof = true;
                            return Ok(());
                        }
                        Err(e) => return Err(err(&self.path, "cannot read the audio", e)),
                    }
                }
            };
            let Some(pts) = packet.pts() else { continue };
            let t = pts as f64 * tb - a.origin;
            if t >= to {
                a.pending = Some(packet);
                return Ok(());
            }
            if t < from {
                continue;
            }
            let shift = ((out_from - from - a.origin) / tb).round() as i64;
            let mut p = packet;
            p.set_pts(Some(pts + shift));
            p.set_dts(p.dts().map(|d| d + shift));
            p.rescale_ts(a.in_tb, a.out_tb);
            let dts = p.dts().or(p.pts());
            if dts.is_some_and(|d| d < 0 || a.last_dts.is_some_and(|l| d <= l)) {
                continue; // where two spans meet, a packet that would go back in time is dropped
            }
            a.last_dts = dts;
            p.set_stream(1);
            p.set_position(-1);
            p.write_interleaved(&mut self.out).map_err(|e| err(&self.path, "cannot write the audio", e))?;
        }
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
            // one frame long (the codec's time base is 1/fps): without a duration MP4's edit list
            // ends at the last frame's start, and readers drop that frame
            if packet.duration() <= 0 {
                packet.set_duration(1);
            }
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

/// For tests: `video` with a mono AAC track added whose tone at source second t is `hz(t)` Hz
/// (48 kHz, the video's length), written to `out`.
#[cfg(test)]
pub(crate) fn with_test_tone(video: &Path, out: &Path, hz: impl Fn(f64) -> f64) -> Result<()> {
    super::video::init_ffmpeg();
    let mut input = ff::format::input(&video).map_err(|e| err(video, "open", e))?;
    let mut octx = ff::format::output(&out).map_err(|e| err(out, "create", e))?;
    let ist = input.streams().best(ff::media::Type::Video).ok_or_else(|| FormatError::new(video, "no video"))?;
    let (vindex, vtb, duration) = (ist.index(), ist.time_base(), ist.duration() as f64 * f64::from(ist.time_base()));
    let mut ost = octx.add_stream(ff::encoder::find(ff::codec::Id::None)).map_err(|e| err(out, "stream", e))?;
    ost.set_parameters(ist.parameters());
    unsafe {
        (*ost.parameters().as_mut_ptr()).codec_tag = 0;
    }
    let codec = ff::encoder::find(ff::codec::Id::AAC).ok_or_else(|| FormatError::new(out, "no AAC encoder"))?;
    let mut enc =
        ff::codec::context::Context::new_with_codec(codec).encoder().audio().map_err(|e| err(out, "aac", e))?;
    let rate = 48_000;
    enc.set_rate(rate);
    enc.set_channel_layout(ff::ChannelLayout::MONO);
    enc.set_format(ff::format::Sample::F32(ff::format::sample::Type::Planar));
    enc.set_time_base(ff::Rational::new(1, rate));
    if octx.format().flags().contains(ff::format::Flags::GLOBAL_HEADER) {
        enc.set_flags(ff::codec::Flags::GLOBAL_HEADER);
    }
    let mut enc = enc.open_as(codec).map_err(|e| err(out, "open aac", e))?;
    let mut ast = octx.add_stream(codec).map_err(|e| err(out, "stream", e))?;
    ast.set_parameters(&enc);
    ast.set_time_base(ff::Rational::new(1, rate));
    octx.write_header().map_err(|e| err(out, "header", e))?;
    let (vout_tb, aout_tb) = (octx.stream(0).unwrap().time_base(), octx.stream(1).unwrap().time_base());
    for (stream, mut packet) in input.packets() {
        if stream.index() != vindex {
            continue;
        }
        packet.rescale_ts(vtb, vout_tb);
        packet.set_stream(0);
        packet.set_position(-1);
        packet.write_interleaved(&mut octx).map_err(|e| err(out, "video", e))?;
    }
    let n = enc.frame_size().max(1024) as usize;
    let total = (duration * rate as f64) as usize;
    let mut phase = 0.0f64;
    let drain = |enc: &mut ff::encoder::Audio, octx: &mut ff::format::context::Output| -> Result<()> {
        let mut p = ff::Packet::empty();
        while enc.receive_packet(&mut p).is_ok() {
            p.set_stream(1);
            p.rescale_ts(ff::Rational::new(1, rate), aout_tb);
            p.write_interleaved(octx).map_err(|e| err(out, "audio", e))?;
        }
        Ok(())
    };
    let mut at = 0;
    while at < total {
        let mut f = ff::frame::Audio::new(
            ff::format::Sample::F32(ff::format::sample::Type::Planar),
            n,
            ff::ChannelLayout::MONO,
        );
        f.set_rate(rate as u32);
        for (k, x) in f.plane_mut::<f32>(0).iter_mut().enumerate() {
            let t = (at + k) as f64 / rate as f64;
            phase += std::f64::consts::TAU * hz(t) / rate as f64;
            *x = (0.5 * phase.sin()) as f32;
        }
        f.set_pts(Some(at as i64));
        enc.send_frame(&f).map_err(|e| err(out, "encode", e))?;
        drain(&mut enc, &mut octx)?;
        at += n;
    }
    enc.send_eof().map_err(|e| err(out, "flush", e))?;
    drain(&mut enc, &mut octx)?;
    octx.write_trailer().map_err(|e| err(out, "trailer", e))
}

/// For tests: the mono samples (f32) of a file's audio, their rate and the first packet's time (s).
#[cfg(test)]
pub(crate) fn read_test_audio(path: &Path) -> Result<(Vec<f32>, u32, f64)> {
    super::video::init_ffmpeg();
    let mut input = ff::format::input(&path).map_err(|e| err(path, "open", e))?;
    let ist = input.streams().best(ff::media::Type::Audio).ok_or_else(|| FormatError::new(path, "no audio"))?;
    let (index, tb) = (ist.index(), f64::from(ist.time_base()));
    let mut first = None;
    let ctx = ff::codec::context::Context::from_parameters(ist.parameters()).map_err(|e| err(path, "params", e))?;
    let mut dec = ctx.decoder().audio().map_err(|e| err(path, "decoder", e))?;
    let mut samples = Vec::new();
    let take = |dec: &mut ff::decoder::Audio, samples: &mut Vec<f32>| {
        let mut f = ff::frame::Audio::empty();
        while dec.receive_frame(&mut f).is_ok() {
            samples.extend_from_slice(&f.plane::<f32>(0)[..f.samples()]);
        }
    };
    for (stream, packet) in input.packets() {
        if stream.index() == index {
            first = first.or(packet.pts().map(|p| p as f64 * tb));
            dec.send_packet(&packet).map_err(|e| err(path, "decode", e))?;
            take(&mut dec, &mut samples);
        }
    }
    let _ = dec.send_eof();
    take(&mut dec, &mut samples);
    Ok((samples, dec.rate(), first.unwrap_or(f64::NAN)))
}
