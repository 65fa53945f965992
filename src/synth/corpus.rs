//! A labelled person corpus cut from a rendered synthetic scene (`troupe synth --render --labelled
//! DIR`): crops of every truly identified detection, `<person>/<camera>_<frame>.png`, the folder
//! convention `--labelled` reads — a stand-in for a public ReID set (other people than the scene's
//! being adapted) in tests and demos on a machine without one.

use super::SynthScene;
use crate::descriptor::{builtin::MIN_KEYPOINTS, reid};
use crate::scene::MediaSource;
use std::path::Path;

/// Crop size (w, h): the ReID convention's 1:2.
const CROP: (u32, u32) = (64, 128);

/// Writes the crops of every `every`-th frame; returns how many.
pub fn write_labelled_corpus(scene: &SynthScene, scene_dir: &Path, out: &Path, every: usize) -> anyhow::Result<usize> {
    let s = crate::ingest::open_scene(scene_dir)?;
    let mut written = 0;
    for (c, cam) in s.cameras.iter().enumerate() {
        let Some(MediaSource::Video(path)) = &s.media[c] else {
            anyhow::bail!(
                "{}: no rendered footage for {} (synth --labelled needs --render)",
                scene_dir.display(),
                cam.name
            )
        };
        let mut r = crate::io::video::VideoReader::open(path, None)?;
        while let Some(f) = r.next_frame()? {
            if f.index % every.max(1) != 0 {
                continue;
            }
            for d in s.poses[c].at(f.index) {
                let person = scene.truth[c].get(f.index).and_then(|t| t.get(d.index)).copied().unwrap_or(-1);
                if person < 0 || d.visible_count() < MIN_KEYPOINTS {
                    continue;
                }
                let Some(b) = reid::crop_box(d, f.width, f.height) else { continue };
                let rgb = reid::crop_resize(&f.data, (f.width, f.height), b, CROP);
                let dir = out.join(format!("{person:04}"));
                std::fs::create_dir_all(&dir)?;
                let img = image::RgbImage::from_raw(CROP.0, CROP.1, rgb).expect("crop size");
                img.save(dir.join(format!("{}_{:06}.png", cam.name, f.index)))?;
                written += 1;
            }
        }
    }
    Ok(written)
}
