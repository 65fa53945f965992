//! Single-view tracklets (paper §3.2.1 "Single-view triplets"): short, pure tracks of one person in
//! one camera. Purity beats length: a link is made only when the trackers agree and nothing else
//! could have been that person; anything doubtful ends the tracklet and starts a new one.

mod link;
mod mot;

pub use link::{link_camera, LinkParams};
pub use mot::mot_lines;

use crate::io::truth_csv::Tracklet;
use crate::scene::Scene;
use rayon::prelude::*;

/// Tracklets of every camera (in parallel), ids unique within each camera.
pub fn tracklets(scene: &Scene, params: &LinkParams) -> Vec<Tracklet> {
    let per_cam: Vec<Vec<Tracklet>> =
        scene.poses.par_iter().enumerate().map(|(c, track)| link_camera(c, track, params)).collect();
    per_cam.into_iter().flatten().collect()
}
