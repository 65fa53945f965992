//! Joining clusters into whole people by where they are: each cluster's ground trajectory
//! (hips triangulated where ≥ 2 of its cameras see it, else its feet's ray met with the ground),
//! then clusters that stand in the same place at the same time, or where one ends and the other
//! begins as the first's motion predicts, are merged; clusters apart at the same time repel.

use super::agglomerative::{merge, Span};
use crate::geometry::{project_pose, triangulate_dlt, undistort_pixel, View};
use crate::scene::{Layout, Scene};
use nalgebra::{Vector2, Vector3};
use std::collections::{BTreeMap, HashMap};

#[derive(Debug, Clone, serde::Serialize)]
pub struct TrajectoryParams {
    /// Same place (m) at the same time.
    pub together: f64,
    /// Same place (m) when together at least `long_s` seconds.
    pub together_long: f64,
    pub long_s: f64,
    /// Surely different people (m) at the same time.
    pub apart: f64,
    /// Longest gap (s) bridged between the end of one cluster and the start of another.
    pub max_gap_s: f64,
    /// Allowed miss (m) of a bridge: base and per second of gap.
    pub bridge_base: f64,
    pub bridge_per_s: f64,
    /// With descriptors: gaps up to this long are bridged between clusters this similar (cosine of
    /// their mean descriptors) whose ends a walk at `walk_speed` m/s connects.
    pub appearance_min: f64,
    pub appearance_gap_s: f64,
    pub walk_speed: f64,
}

impl Default for TrajectoryParams {
    fn default() -> Self {
        TrajectoryParams {
            together: 0.3,
            together_long: 0.5,
            long_s: 1.3,
            apart: 0.8,
            max_gap_s: 1.0,
            bridge_base: 0.35,
            bridge_per_s: 0.6,
            appearance_min: 0.9,
            appearance_gap_s: 8.0,
            walk_speed: 2.0,
        }
    }
}

fn cosine(a: &[f32], b: &[f32]) -> f64 {
    let (mut ab, mut aa, mut bb) = (0.0f64, 0.0f64, 0.0f64);
    for (x, y) in a.iter().zip(b) {
        ab += (*x as f64) * (*y as f64);
        aa += (*x as f64).powi(2);
        bb += (*y as f64).powi(2);
    }
    ab / (aa * bb).sqrt().max(1e-12)
}

/// One detection of a cluster: camera, camera frame, detection index.
pub type Member = (usize, usize, usize);

fn joints(layout: Layout, names: &[&str]) -> Vec<usize> {
    names.iter().filter_map(|n| layout.joint_index(n)).collect()
}

/// Ground-plane (x, y) of each cluster at each reference frame.
pub(super) fn trajectories(scene: &Scene, clusters: &[Vec<Member>]) -> Vec<BTreeMap<i64, Vector2<f64>>> {
    let Some(layout) = scene.layout else {
        return vec![BTreeMap::new(); clusters.len()];
    };
    let hips = joints(layout, &["LHip", "RHip"]);
    let ankles = joints(layout, &["LAnkle", "RAnkle"]);
    let reference = |c: usize, f: usize| scene.timeline.reference_frame(c, f as f64).map(|t| t.round() as i64);
    // per cluster and reference frame: its detections
    let by_frame: Vec<BTreeMap<i64, Vec<Member>>> = clusters
        .iter()
        .map(|ms| {
            let mut m: BTreeMap<i64, Vec<Member>> = BTreeMap::new();
            for &(c, f, d) in ms {
                if let Some(t) = reference(c, f) {
                    m.entry(t).or_default().push((c, f, d));
                }
            }
            m
        })
        .collect();
    let tri = |ms: &[Member], j: usize| -> Option<Vector3<f64>> {
        let views: Vec<View> = ms
            .iter()
            .filter_map(|&(c, f, d)| {
                let k = scene.poses[c].at(f).get(d)?.keypoints.get(j)?;
                (k.visible() && k.c > 0.3).then(|| View {
                    camera: &scene.cameras[c],
                    pose: scene.cameras[c].pose(f),
                    pixel: Vector2::new(k.x as f64, k.y as f64),
                    weight: k.c as f64,
                })
            })
            .collect();
        let x = triangulate_dlt(&views)?;
        // a wrong pairing triangulates far from its rays: keep only consistent points
        let ok = views.iter().all(|v| project_pose(v.camera, v.pose, x).is_some_and(|p| (p - v.pixel).norm() < 25.0));
        ok.then_some(x)
    };
    // the ground: where multi-view ankles are
    let mut ankle_z: Vec<f64> = Vec::new();
    for m in &by_frame {
        for ms in m.values().filter(|ms| ms.len() >= 2).take(50) {
            for &j in &ankles {
                if let Some(x) = tri(ms, j) {
                    ankle_z.push(x.z);
                }
            }
        }
    }
    ankle_z.sort_by(f64::total_cmp);
    let ground = if ankle_z.is_empty() { 0.0 } else { ankle_z[ankle_z.len() / 2] };
    // and the typical hip height, for people whose feet are out of the frame (near a camera)
    let mut hip_z: Vec<f64> = Vec::new();
    for m in &by_frame {
        for ms in m.values().filter(|ms| ms.len() >= 2).take(50) {
            hip_z.extend(hips.iter().filter_map(|&j| tri(ms, j)).map(|x| x.z));
        }
    }
    hip_z.sort_by(f64::total_cmp);
    let hip_height = if hip_z.is_empty() { ground + 0.9 } else { hip_z[hip_z.len() / 2] };
    let mean_of = |det: &crate::scene::Detection, js: &[usize]| -> Option<Vector2<f64>> {
        let pts: Vec<Vector2<f64>> = js
            .iter()
            .filter_map(|&j| {
                det.keypoints.get(j).filter(|k| k.visible() && k.c > 0.3).map(|k| Vector2::new(k.x as f64, k.y as f64))
            })
            .collect();
        (!pts.is_empty()).then(|| pts.iter().sum::<Vector2<f64>>() / pts.len() as f64)
    };
    let on_ground = |&(c, f, d): &Member| -> Option<Vector2<f64>> {
        let det = scene.poses[c].at(f).get(d)?;
        let (px, plane) = match mean_of(det, &ankles) {
            Some(p) => (p, ground),
            None => (mean_of(det, &hips)?, hip_height),
        };
        let cam = &scene.cameras[c];
        let pose = cam.pose(f);
        let n = undistort_pixel(cam, px);
        let dir = pose.r.transpose() * Vector3::new(n.x, n.y, 1.0);
        let centre = pose.centre();
        if dir.z.abs() < 1e-9 {
            return None;
        }
        let s = (plane - centre.z) / dir.z;
        (s > 0.0 && s < 100.0).then(|| {
            let x = centre + dir * s;
            Vector2::new(x.x, x.y)
        })
    };
    by_frame
        .iter()
        .map(|m| {
            m.iter()
                .filter_map(|(t, ms)| {
                    let multi: Vec<Vector3<f64>> =
                        if ms.len() >= 2 { hips.iter().filter_map(|&j| tri(ms, j)).collect() } else { vec![] };
                    let p = if !multi.is_empty() {
                        let x = multi.iter().sum::<Vector3<f64>>() / multi.len() as f64;
                        Some(Vector2::new(x.x, x.y))
                    } else {
                        let g: Vec<Vector2<f64>> = ms.iter().filter_map(on_ground).collect();
                        (!g.is_empty()).then(|| g.iter().sum::<Vector2<f64>>() / g.len() as f64)
                    };
                    p.map(|p| (*t, p))
                })
                .collect()
        })
        .collect()
}

/// Merges clusters by their trajectories; returns a new label per cluster.
/// `cannot`: cluster pairs a human kept apart.
pub fn join_by_trajectory(
    scene: &Scene,
    clusters: &[Vec<Member>],
    spans: &[Vec<Span>],
    cannot: &[(usize, usize)],
    appearance: Option<&[Option<Vec<f32>>]>,
    p: &TrajectoryParams,
) -> Vec<usize> {
    let traj = trajectories(scene, clusters);
    let fps = scene.timeline.reference_fps;
    let max_gap = (p.max_gap_s * fps).round() as i64;
    let mut edges: HashMap<(usize, usize), f64> = HashMap::new();
    let n = clusters.len();
    for a in 0..n {
        let (Some((&a0, _)), Some((&a1, _))) = (traj[a].first_key_value(), traj[a].last_key_value()) else {
            continue;
        };
        for b in (a + 1)..n {
            let (Some((&b0, _)), Some((&b1, _))) = (traj[b].first_key_value(), traj[b].last_key_value()) else {
                continue;
            };
            let shared: Vec<f64> = traj[a].iter().filter_map(|(t, x)| traj[b].get(t).map(|y| (x - y).norm())).collect();
            let w = if shared.len() >= 3 {
                let mut s = shared.clone();
                s.sort_by(f64::total_cmp);
                let med = s[s.len() / 2];
                if med < p.together {
                    shared.len() as f64
                } else if med < p.together_long && shared.len() as f64 >= p.long_s * fps {
                    // near each other for a long time: single-view ground estimates are noisy
                    0.5 * shared.len() as f64
                } else if med > p.apart {
                    -2.0 * shared.len() as f64
                } else {
                    0.0
                }
            } else if shared.is_empty() {
                // a bridge from the end of the earlier to the start of the later, as its motion predicts
                let (first, later, gap) = if a1 < b0 {
                    (a, b, b0 - a1)
                } else if b1 < a0 {
                    (b, a, a0 - b1)
                } else {
                    continue;
                };
                let similar = appearance.and_then(|ap| Some(cosine(ap[a].as_ref()?, ap[b].as_ref()?)));
                // a longer gap is bridged only by someone who looks the same and could have walked it
                let long_ok = similar.is_some_and(|s| s >= p.appearance_min) && gap as f64 <= p.appearance_gap_s * fps;
                if gap > max_gap && !long_ok {
                    continue;
                }
                let (end_t, end_p) = traj[first].last_key_value().map(|(t, x)| (*t, *x)).expect("non-empty");
                let start_p = traj[later].first_key_value().map(|(_, x)| *x).expect("non-empty");
                let back = traj[first].range(..=end_t - 5).next_back().map(|(t, x)| (end_t - t, *x));
                let v = back.map(|(dt, x)| (end_p - x) / dt as f64).unwrap_or_else(Vector2::zeros);
                let predicted = end_p + v * gap as f64;
                let miss = (predicted - start_p).norm();
                if gap <= max_gap && miss < p.bridge_base + p.bridge_per_s * gap as f64 / fps {
                    4.0 * (1.0 - gap as f64 / (max_gap + 1) as f64) + 1.0
                } else if long_ok && (end_p - start_p).norm() < 0.5 + p.walk_speed * gap as f64 / fps {
                    1.0
                } else {
                    continue;
                }
            } else {
                continue;
            };
            if w != 0.0 {
                edges.insert((a, b), w);
            }
        }
    }
    merge(spans, &edges, &[], cannot)
}
