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
    scaler: ff::software::scaling::Context,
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
    pub fn create(path: &Path, width: u32, height: u32, fps: f64, threads: usize) -> Result<Self> {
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
        if threads > 0 {
            opts.set("threads", &threads.to_string());
        }
        let codec_name = codec.name().to_string();
        let encoder = enc.open_with(opts).map_err(|e| err(path, "cannot open the encoder", e))?;
        let mut st = out.add_stream(codec).map_err(|e| err(path, "cannot add a stream", e))?;
        st.set_parameters(&encoder);
        st.set_time_base(codec_tb);
        out.write_header().map_err(|e| err(path, "cannot write the header", e))?;
        let stream_tb = out.stream(0).map(|s| s.time_base()).unwrap_or(codec_tb);
        let scaler = ff::software::scaling::Context::get(
            ff::format::Pixel::RGB24,
            width,
            height,
            ff::format::Pixel::YUV420P,
            width,
            height,
            ff::software::scaling::Flags::BILINEAR,
        )
        .map_err(|e| err(path, "cannot convert from RGB", e))?;
        Ok(VideoWriter {
            path: path.to_path_buf(),
            tmp,
            out,
            encoder,
            scaler,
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
        let mut src = ff::frame::Video::new(ff::format::Pixel::RGB24, self.width, self.height);
        let stride = src.stride(0);
        let data = src.data_mut(0);
        for y in 0..h {
            data[y * stride..y * stride + w * 3].copy_from_slice(&rgb[y * w * 3..(y + 1) * w * 3]);
        }
        let mut yuv = ff::frame::Video::empty();
        self.scaler.run(&src, &mut yuv).map_err(|e| err(&self.path, "cannot convert from RGB", e))?;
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
