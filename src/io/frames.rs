//! A camera's footage as frames in order over a frame range — the whole take, or one chunk of it
//! (a shard: `troupe run --frames A..B`). Every per-frame stage streams through this, so that a
//! chunk sees exactly the pixels the whole run sees: a video seeks to the key frame before `A` and
//! decodes forward (H.264 decoding from a key frame is bit-exact), an image sequence starts at
//! its `A`-th file.

use super::error::{FormatError, Result};
use super::images;
use super::video::{RgbFrame, VideoReader};
use crate::scene::MediaSource;
use std::ops::Range;

/// The next frame of the range, or `None` past its end (or the footage's).
pub type NextFrame<'a> = Box<dyn FnMut() -> Result<Option<RgbFrame>> + 'a>;

/// Frames `range` of `media`, scaled to `size` when given (else at their own size), in order.
pub fn stream(media: &MediaSource, size: Option<(u32, u32)>, range: Range<usize>) -> Result<NextFrame<'_>> {
    match media {
        MediaSource::Video(p) => {
            let mut r = VideoReader::open(p, size)?;
            let mut first = None;
            if range.start > 0 {
                match r.seek_frame(range.start)? {
                    Some(f) if f.index == range.start => first = Some(f),
                    // (a container whose seek lands past the frame: decode from the start instead)
                    Some(_) => {
                        r = VideoReader::open(p, size)?;
                    }
                    None => return Ok(Box::new(|| Ok(None))),
                }
            }
            let end = range.end;
            let start = range.start;
            Ok(Box::new(move || {
                if let Some(f) = first.take() {
                    return Ok(Some(f));
                }
                // (frames before the range are decoded, not converted)
                Ok(r.next_from(start)?.filter(|f| f.index < end))
            }))
        }
        MediaSource::Images(list) => {
            let mut i = range.start;
            let end = range.end.min(list.len());
            Ok(Box::new(move || {
                if i >= end {
                    return Ok(None);
                }
                let p = &list[i];
                let f = images::read_image(p, i)?;
                i += 1;
                match size {
                    Some(s) if s != (f.width, f.height) => {
                        let img = image::RgbImage::from_raw(f.width, f.height, f.data)
                            .ok_or_else(|| FormatError::new(p, "bad image buffer"))?;
                        let img = image::imageops::resize(&img, s.0, s.1, image::imageops::FilterType::Triangle);
                        Ok(Some(RgbFrame { index: f.index, width: s.0, height: s.1, data: img.into_raw() }))
                    }
                    _ => Ok(Some(f)),
                }
            }))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sequence(n: usize) -> (tempfile::TempDir, MediaSource) {
        let dir = tempfile::tempdir().unwrap();
        let list = (0..n)
            .map(|i| {
                let p = dir.path().join(format!("{i:04}.png"));
                image::RgbImage::from_fn(8, 6, |x, y| image::Rgb([(x * 30) as u8, (y * 40) as u8, (i * 20) as u8]))
                    .save(&p)
                    .unwrap();
                p
            })
            .collect();
        (dir, MediaSource::Images(list))
    }

    fn collect(media: &MediaSource, size: Option<(u32, u32)>, range: Range<usize>) -> Vec<RgbFrame> {
        let mut next = stream(media, size, range).unwrap();
        let mut out = Vec::new();
        while let Some(f) = next().unwrap() {
            out.push(f);
        }
        out
    }

    #[test]
    fn a_range_of_an_image_sequence_is_those_frames_of_the_whole() {
        let (_d, media) = sequence(6);
        let whole = collect(&media, None, 0..usize::MAX);
        assert_eq!(whole.len(), 6);
        let part = collect(&media, None, 2..4);
        assert_eq!(part.iter().map(|f| f.index).collect::<Vec<_>>(), vec![2, 3]);
        for f in &part {
            assert_eq!(f.data, whole[f.index].data);
        }
        let scaled = collect(&media, Some((4, 3)), 5..9);
        assert_eq!((scaled.len(), scaled[0].width, scaled[0].height, scaled[0].index), (1, 4, 3, 5));
        assert!(collect(&media, None, 7..9).is_empty());
    }
}

#[cfg(test)]
mod video_tests {
    use super::*;
    use crate::io::video_writer::VideoWriter;

    /// A 40-frame video (key frames every 30) whose frame i is a flat grey of level 5·i.
    fn video(dir: &std::path::Path) -> MediaSource {
        let p = dir.join("v.mp4");
        let mut w = VideoWriter::create(&p, 64, 48, 30.0, 1, None).unwrap();
        for i in 0..40u8 {
            w.push_rgb(&vec![i * 5; 64 * 48 * 3]).unwrap();
        }
        w.finish().unwrap();
        MediaSource::Video(p)
    }

    #[test]
    fn a_range_of_a_video_is_those_frames_of_the_whole_to_the_last() {
        let dir = tempfile::tempdir().unwrap();
        let media = video(dir.path());
        let all = |r: Range<usize>| {
            let mut next = stream(&media, None, r).unwrap();
            let mut v = Vec::new();
            while let Some(f) = next().unwrap() {
                v.push(f);
            }
            v
        };
        let whole = all(0..usize::MAX);
        assert_eq!(whole.iter().map(|f| f.index).collect::<Vec<_>>(), (0..40).collect::<Vec<_>>());
        for r in [13..32, 28..40, 32..40, 32..usize::MAX, 39..40] {
            let part = all(r.clone());
            let want: Vec<usize> = (r.start..r.end.min(40)).collect();
            assert_eq!(part.iter().map(|f| f.index).collect::<Vec<_>>(), want, "{r:?}");
            for f in &part {
                assert!(f.data == whole[f.index].data, "frame {} of {r:?} differs from the whole video's", f.index);
            }
        }
    }
}
