//! Aspect-keeping resize into a model's input (content top-left, the rest padded), and the map back
//! to full-resolution pixels; tiles for small people in large frames.

/// Where a region of the frame lands in the model input: `input = (frame - origin) * scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    /// Top-left of the region in frame pixels.
    pub origin: (f64, f64),
    pub scale: f64,
    /// Size of the scaled content inside the input (≤ the input size).
    pub content: (u32, u32),
    pub input: (u32, u32),
}

impl Letterbox {
    /// Fits a `region` (w, h) of the frame starting at `origin` into an input of (w, h).
    pub fn fit(origin: (f64, f64), region: (f64, f64), input: (u32, u32)) -> Letterbox {
        let scale = (input.0 as f64 / region.0).min(input.1 as f64 / region.1);
        let content = (
            ((region.0 * scale).round() as u32).clamp(1, input.0),
            ((region.1 * scale).round() as u32).clamp(1, input.1),
        );
        Letterbox { origin, scale, content, input }
    }

    /// Input pixels → frame pixels.
    pub fn to_frame(&self, x: f64, y: f64) -> (f64, f64) {
        (x / self.scale + self.origin.0, y / self.scale + self.origin.1)
    }
}

/// The input size for a frame when the model's is dynamic: the longer side `long_side`, the other
/// side keeping the aspect ratio, both rounded up to multiples of `multiple` (MoveNet: 32).
pub fn dynamic_input_size(frame: (u32, u32), long_side: u32, multiple: u32) -> (u32, u32) {
    let (w, h) = (frame.0 as f64, frame.1 as f64);
    let s = long_side as f64 / w.max(h);
    let up = |v: f64| ((v / multiple as f64).ceil() as u32).max(1) * multiple;
    (up(w * s - 1e-6), up(h * s - 1e-6))
}

/// Tiles of a frame: `n`×`n` regions overlapping by `overlap` of their size, each with the input's
/// aspect ratio extended as needed (`n = 1`: the whole frame).
pub fn tiles(frame: (u32, u32), n: u32, overlap: f64) -> Vec<((f64, f64), (f64, f64))> {
    let (w, h) = (frame.0 as f64, frame.1 as f64);
    if n <= 1 {
        return vec![((0.0, 0.0), (w, h))];
    }
    let k = n as f64;
    let (tw, th) = (w / (k - (k - 1.0) * overlap), h / (k - (k - 1.0) * overlap));
    let mut out = Vec::new();
    for r in 0..n {
        for c in 0..n {
            let x = (c as f64 * tw * (1.0 - overlap)).min(w - tw);
            let y = (r as f64 * th * (1.0 - overlap)).min(h - th);
            out.push(((x, y), (tw, th)));
        }
    }
    out
}

/// Bilinear resample of a region of a packed RGB8 image into a padded `input`-sized RGB8 buffer
/// (padding value `pad`). Pixel centres are aligned (OpenCV's INTER_LINEAR convention).
pub fn resample(rgb: &[u8], size: (u32, u32), lb: &Letterbox, pad: u8) -> Vec<u8> {
    let iw = lb.input.0 as usize;
    let mut out = vec![pad; iw * lb.input.1 as usize * 3];
    let step = 1.0 / lb.scale;
    let content = (lb.content.0 as usize, lb.content.1 as usize);
    crate::io::images::resample_rgb(rgb, size, lb.origin, (step, step), content, &mut out, iw);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn portrait_and_landscape_sizes() {
        // the MoveNet README's example: a 1088×1920 portrait frame → 256×448
        assert_eq!(dynamic_input_size((1088, 1920), 448, 32), (256, 448));
        assert_eq!(dynamic_input_size((1920, 1080), 448, 32), (448, 256));
        assert_eq!(dynamic_input_size((3840, 2160), 640, 32), (640, 384));
    }

    #[test]
    fn maps_back_to_frame_pixels() {
        let lb = Letterbox::fit((0.0, 0.0), (1088.0, 1920.0), (256, 448));
        assert_eq!(lb.content, (254, 448));
        let (x, y) = lb.to_frame(127.0, 224.0);
        assert!((x - 127.0 * 1920.0 / 448.0).abs() < 1e-9 && (y - 960.0).abs() < 1e-9);
        // a tile's origin is added back
        let t = Letterbox::fit((1000.0, 500.0), (640.0, 640.0), (320, 320));
        assert_eq!(t.to_frame(0.0, 160.0), (1000.0, 820.0));
    }

    #[test]
    fn tiles_cover_the_frame_with_overlap() {
        let t = tiles((3840, 2160), 2, 0.2);
        assert_eq!(t.len(), 4);
        let right = t.iter().map(|(o, s)| o.0 + s.0).fold(0.0, f64::max);
        let bottom = t.iter().map(|(o, s)| o.1 + s.1).fold(0.0, f64::max);
        assert!((right - 3840.0).abs() < 1e-6 && (bottom - 2160.0).abs() < 1e-6);
        // neighbours overlap by 20 % of a tile
        let (a, b) = (t[0], t[1]);
        assert!(((a.0 .0 + a.1 .0 - b.0 .0) / a.1 .0 - 0.2).abs() < 1e-9);
    }

    #[test]
    fn resample_keeps_a_gradient_and_pads() {
        // a horizontal ramp: resampling to half size keeps it a ramp, the pad stays the pad value
        let (w, h) = (40u32, 20u32);
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        for y in 0..h as usize {
            for x in 0..w as usize {
                rgb[(y * w as usize + x) * 3] = (x * 6) as u8;
            }
        }
        let lb = Letterbox::fit((0.0, 0.0), (40.0, 20.0), (20, 20));
        assert_eq!(lb.content, (20, 10));
        let out = resample(&rgb, (w, h), &lb, 114);
        for x in 1..20 {
            assert!(out[x * 3] > out[(x - 1) * 3], "ramp kept");
        }
        assert_eq!(out[(15 * 20 + 3) * 3], 114, "padding below the content");
        assert!((out[(5 * 20 + 10) * 3] as i32 - (20.5 * 6.0) as i32).abs() <= 2);
    }
}
