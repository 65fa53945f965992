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
