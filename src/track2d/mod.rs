//! Single-view tracklets (paper §3.2.1 "Single-view triplets"): short, pure tracks of one person in
//! one camera. Purity beats length: a link is made only when the trackers agree and nothing else
//! could have been that person; anything doubtful ends the tracklet and starts a new one.

pub mod dog;
mod link;
pub mod lk;
mod mot;
pub mod pixels;
pub mod pyramid;

pub use link::{is_duplicate, link_camera, LinkParams};
pub use mot::mot_lines;
pub use pixels::{camera_votes, votes_and_descriptors, PixelParams, Vote};

use crate::io::error::Result;
use crate::io::truth_csv::Tracklet;
use crate::job::{Cancelled, Job};
use crate::scene::Scene;
use rayon::prelude::*;

#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TrackletParams {
    pub link: LinkParams,
    pub pixels: PixelParams,
    /// Use the footage (LK of keypoints and DoG points) where the scene has it.
    pub no_pixels: bool,
}

/// Tracklets of every camera (cameras in parallel), ids unique within each camera. Cameras with
/// footage stream it once, in order, for the pixel trackers.
pub fn tracklets(
    scene: &Scene,
    p: &TrackletParams,
    job: &Job,
) -> std::result::Result<Result<Vec<Tracklet>>, Cancelled> {
    let done = std::sync::atomic::AtomicUsize::new(0);
    let n = scene.cameras.len();
    let per_cam: Vec<std::result::Result<Result<Vec<Tracklet>>, Cancelled>> = (0..n)
        .into_par_iter()
        .map(|c| {
            let votes = match (&scene.media[c], p.no_pixels) {
                (Some(src), false) => {
                    match camera_votes(src, &scene.poses[c].frames, scene.layout, 0..usize::MAX, &p.pixels, job)? {
                        Ok(v) => Some(v),
                        Err(e) => return Ok(Err(e)),
                    }
                }
                _ => None,
            };
            let t = link_camera(c, &scene.poses[c], &p.link, votes.as_deref());
            let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            job.progress(k as f64 / n as f64, &format!("{k}/{n} cameras"));
            Ok(Ok(t))
        })
        .collect();
    let mut all = Vec::new();
    for r in per_cam {
        match r? {
            Ok(t) => all.extend(t),
            Err(e) => return Ok(Err(e)),
        }
    }
    Ok(Ok(all))
}
