//! A check that detection, calibration and geometry agree on real footage: in one frame, the
//! people whose detections in every calibrated camera triangulate to one skeleton that reprojects
//! within a few pixels.

use crate::geometry::{project, triangulate_dlt, View};
use crate::scene::{Camera, Detection};

/// One person found consistently in all cameras.
#[derive(Debug, Clone, PartialEq)]
pub struct Consistent {
    /// The detection's index in each camera's frame.
    pub detections: Vec<usize>,
    /// Median reprojection error over the joints seen by ≥ 3 views, in pixels.
    pub median_px: f64,
    pub joints: usize,
}

/// Every assignment of one detection per camera, scored by its median reprojection error;
/// disjoint assignments below `max_median_px` are kept, best first. `frame` picks the poses of
/// moving cameras.
pub fn consistent_people(
    cams: &[Camera],
    dets: &[&[Detection]],
    frame: usize,
    min_conf: f32,
    max_median_px: f64,
) -> Vec<Consistent> {
    let n = cams.len();
    if n < 2 || dets.iter().any(|d| d.is_empty()) {
        return Vec::new();
    }
    let joints = dets.iter().flat_map(|d| d.iter()).map(|d| d.keypoints.len()).min().unwrap_or(0);
    let min_views = n.min(3);
    let mut scored = Vec::new();
    let mut pick = vec![0usize; n];
    loop {
        let mut errors = Vec::new();
        let mut used = 0;
        for j in 0..joints {
            let views: Vec<View> = (0..n)
                .filter_map(|c| {
                    let k = dets[c][pick[c]].keypoints[j];
                    (k.visible() && k.c >= min_conf).then(|| View {
                        camera: &cams[c],
                        pose: cams[c].pose(frame),
                        pixel: nalgebra::Vector2::new(k.x as f64, k.y as f64),
                        weight: k.c as f64,
                    })
                })
                .collect();
            if views.len() < min_views {
                continue;
            }
            if let Some(x) = triangulate_dlt(&views) {
                used += 1;
                for v in &views {
                    if let Some(p) = project(v.camera, frame, x) {
                        errors.push((p - v.pixel).norm());
                    }
                }
            }
        }
        if used >= 6 {
            errors.sort_by(f64::total_cmp);
            let median_px = errors[errors.len() / 2];
            if median_px <= max_median_px {
                scored.push(Consistent { detections: pick.clone(), median_px, joints: used });
            }
        }
        // next assignment (odometer)
        let mut c = 0;
        loop {
            if c == n {
                return keep_disjoint(scored);
            }
            pick[c] += 1;
            if pick[c] < dets[c].len() {
                break;
            }
            pick[c] = 0;
            c += 1;
        }
    }
}

fn keep_disjoint(mut scored: Vec<Consistent>) -> Vec<Consistent> {
    scored.sort_by(|a, b| a.median_px.total_cmp(&b.median_px));
    let mut kept: Vec<Consistent> = Vec::new();
    for s in scored {
        if kept.iter().all(|k| k.detections.iter().zip(&s.detections).all(|(a, b)| a != b)) {
            kept.push(s);
        }
    }
    kept
}
