//! Clustering detections into people (paper §5.1). Scenes with geometry but no appearance
//! descriptors (OpenPose-JSON-only scenes) cluster their tracklet graph by multi-view consistency.

mod agglomerative;
mod graph;
mod trajectory;

pub use agglomerative::{merge, Span};
pub use graph::{multiview_edges, GraphParams, SignedEdges};
pub use trajectory::{join_by_trajectory, TrajectoryParams};

use crate::io::truth_csv::{IdentityRow, Tracklet};
use crate::job::{Cancelled, Job};
use crate::scene::Scene;

#[derive(Debug, Clone, serde::Serialize)]
pub struct ClusterParams {
    pub graph: GraphParams,
    pub trajectory: TrajectoryParams,
    /// A cluster seen by one camera only needs this many detections to be a person.
    pub min_single_view_detections: usize,
}

impl Default for ClusterParams {
    fn default() -> Self {
        ClusterParams {
            graph: GraphParams::default(),
            trajectory: TrajectoryParams::default(),
            min_single_view_detections: 60,
        }
    }
}

/// Who each detection is: one row per detection of the scene, person −1 when unassigned.
pub fn identities_from_geometry(
    scene: &Scene,
    tracklets: &[Tracklet],
    p: &ClusterParams,
    job: &Job,
) -> Result<Vec<IdentityRow>, Cancelled> {
    job.progress(0.0, "multi-view evidence");
    let edges = multiview_edges(scene, tracklets, &p.graph);
    job.check()?;
    job.progress(0.6, "merging tracklets");
    let spans: Vec<Vec<Span>> = tracklets
        .iter()
        .map(|t| {
            vec![Span {
                camera: t.camera,
                first: t.members.first().map_or(0, |m| m.0),
                last: t.members.last().map_or(0, |m| m.0),
            }]
        })
        .collect();
    let first = merge(&spans, &edges, &[], &[]);
    job.check()?;
    // second pass: whole clusters joined by where they are over time
    job.progress(0.8, "joining clusters by trajectory");
    let mut ids: Vec<usize> = first.clone();
    ids.sort();
    ids.dedup();
    let pos = |l: usize| ids.binary_search(&l).expect("a label");
    let mut members: Vec<Vec<trajectory::Member>> = vec![Vec::new(); ids.len()];
    let mut cspans: Vec<Vec<Span>> = vec![Vec::new(); ids.len()];
    for (k, t) in tracklets.iter().enumerate() {
        let i = pos(first[k]);
        members[i].extend(t.members.iter().map(|&(f, d)| (t.camera, f, d)));
        cspans[i].extend(spans[k].iter().copied());
    }
    let joined = join_by_trajectory(scene, &members, &cspans, &p.trajectory);
    let labels: Vec<usize> = first.iter().map(|&l| joined[pos(l)]).collect();
    job.check()?;
    // clusters → people, largest first; tiny single-view clusters stay unassigned
    let mut size: std::collections::HashMap<usize, (usize, std::collections::BTreeSet<usize>)> =
        std::collections::HashMap::new();
    for (t, l) in tracklets.iter().zip(&labels) {
        let e = size.entry(*l).or_default();
        e.0 += t.members.len();
        e.1.insert(t.camera);
    }
    let mut order: Vec<(usize, usize)> = size
        .iter()
        .filter(|(_, (n, cams))| cams.len() >= 2 || *n >= p.min_single_view_detections)
        .map(|(l, (n, _))| (*l, *n))
        .collect();
    order.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let person: std::collections::HashMap<usize, i64> =
        order.iter().enumerate().map(|(i, (l, _))| (*l, i as i64)).collect();
    let mut rows = Vec::with_capacity(scene.detection_count());
    let mut assigned: std::collections::HashMap<(usize, usize, usize), i64> = std::collections::HashMap::new();
    for (t, l) in tracklets.iter().zip(&labels) {
        if let Some(p) = person.get(l) {
            for &(f, d) in &t.members {
                assigned.insert((t.camera, f, d), *p);
            }
        }
    }
    for (c, track) in scene.poses.iter().enumerate() {
        for (f, dets) in track.frames.iter().enumerate() {
            for d in 0..dets.len() {
                rows.push(IdentityRow {
                    camera: c,
                    frame: f,
                    detection: d,
                    person: assigned.get(&(c, f, d)).copied().unwrap_or(-1),
                });
            }
        }
    }
    job.progress(1.0, "done");
    Ok(rows)
}
