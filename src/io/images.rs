//! Image-sequence folders (`images/<cam>/*.jpg|png`), decoded with `image`.

use super::error::{FormatError, Result};
use super::video::RgbFrame;
use std::path::{Path, PathBuf};

const EXTENSIONS: [&str; 4] = ["jpg", "jpeg", "png", "bmp"];

/// The images of a folder in file-name order.
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| FormatError::io(dir, e))?;
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        })
        .collect();
    v.sort();
    Ok(v)
}

/// Size of an image without decoding it.
pub fn image_size(path: &Path) -> Result<(u32, u32)> {
    image::image_dimensions(path).map_err(|e| FormatError::new(path, format!("not a readable image: {e}")))
}

pub fn read_image(path: &Path, index: usize) -> Result<RgbFrame> {
    let img = image::open(path).map_err(|e| FormatError::new(path, format!("not a readable image: {e}")))?.to_rgb8();
    Ok(RgbFrame { index, width: img.width(), height: img.height(), data: img.into_raw() })
}

/// Bilinear resampling of packed RGB8 (the letterboxes of the pose models, the ReID crops):
/// output pixel (x, y) < `out` samples the source at `origin + (x + ½, y + ½)·step − ½` (pixel
/// centres aligned, OpenCV's INTER_LINEAR), clamped to the image, into the top-left of `dst`,
/// whose rows are `dst_width` pixels.
pub fn resample_rgb(
    rgb: &[u8],
    size: (u32, u32),
    origin: (f64, f64),
    step: (f64, f64),
    out: (usize, usize),
    dst: &mut [u8],
    dst_width: usize,
) {
    let (fw, fh) = (size.0 as usize, size.1 as usize);
    let tap = |o: usize, origin: f64, step: f64, max: usize| {
        let s = ((o as f64 + 0.5) * step - 0.5 + origin).clamp(0.0, (max - 1) as f64);
        let i0 = s.floor() as usize;
        (i0, (i0 + 1).min(max - 1), (s - i0 as f64) as f32)
    };
    let cols: Vec<(usize, usize, f32)> = (0..out.0).map(|x| tap(x, origin.0, step.0, fw)).collect();
    for y in 0..out.1 {
        let (y0, y1, fy) = tap(y, origin.1, step.1, fh);
        let (r0, r1) = (&rgb[y0 * fw * 3..(y0 + 1) * fw * 3], &rgb[y1 * fw * 3..(y1 + 1) * fw * 3]);
        let row = &mut dst[y * dst_width * 3..];
        for (x, &(x0, x1, fx)) in cols.iter().enumerate() {
            for c in 0..3 {
                let top = r0[x0 * 3 + c] as f32 * (1.0 - fx) + r0[x1 * 3 + c] as f32 * fx;
                let bottom = r1[x0 * 3 + c] as f32 * (1.0 - fx) + r1[x1 * 3 + c] as f32 * fx;
                row[x * 3 + c] = (top * (1.0 - fy) + bottom * fy + 0.5) as u8;
            }
        }
    }
}
