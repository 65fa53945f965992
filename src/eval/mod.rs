//! `troupe eval`: what the pipeline wrote, compared with a scene's `gt/`. Each metric whose
//! artifact is missing says so instead of failing.

mod association;
mod hungarian;
mod skeleton;
mod tracklets;

pub use association::{adjusted_rand_index, clustering_accuracy};
pub use hungarian::max_weight_assignment;
pub use skeleton::{skeleton_accuracy, PersonAccuracy};
pub use tracklets::{tracklet_metrics, TrackletMetrics};

use crate::io::error::{FormatError, Result};
use crate::io::truth_csv::{read_identities, read_offsets, read_skeletons, read_tracklets};
use crate::scene::Scene;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt::Write as _;
use std::path::Path;

#[derive(Debug, Serialize)]
pub struct AssociationMetrics {
    pub detections: usize,
    pub ari: f64,
    /// Hungarian clustering accuracy (%).
    pub accuracy: f64,
    pub clusters: usize,
    pub people: usize,
    /// Percentage of detections given a person.
    pub assigned_pct: f64,
}

#[derive(Debug, Serialize)]
pub struct SyncMetrics {
    pub max_error: f64,
    pub mean_error: f64,
    /// Cameras the pipeline could not align (offset unknown).
    pub unknown: Vec<String>,
    pub per_camera: BTreeMap<String, Option<f64>>,
}

/// Each section is a result or the reason it could not be computed.
#[derive(Debug, Serialize)]
pub struct EvalReport {
    pub association: std::result::Result<AssociationMetrics, String>,
    pub tracklets: std::result::Result<TrackletMetrics, String>,
    pub sync: std::result::Result<SyncMetrics, String>,
    pub skeletons: std::result::Result<Vec<PersonAccuracy>, String>,
}

fn missing(dir: &Path, file: &str) -> String {
    format!("missing: no {}", dir.join(file).display())
}

pub fn evaluate(scene: &Scene, out: &Path) -> Result<EvalReport> {
    let gt = scene.root.join("gt");
    if !gt.is_dir() {
        return Err(FormatError::new(&gt, "no ground truth folder (eval needs gt/ as `troupe synth` writes it)"));
    }
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let truth_rows = read_identities(&gt.join("identities.csv"), &names)?;
    let truth: HashMap<(usize, usize, usize), i64> =
        truth_rows.iter().map(|r| ((r.camera, r.frame, r.detection), r.person)).collect();

    let association = if out.join("identities.csv").exists() {
        let pred = read_identities(&out.join("identities.csv"), &names)?;
        Ok(association(&truth_rows, &pred))
    } else {
        Err(missing(out, "identities.csv"))
    };
    let tracklets = if out.join("tracklets.csv").exists() {
        Ok(tracklet_metrics(&read_tracklets(&out.join("tracklets.csv"), &names)?, &truth))
    } else {
        Err(missing(out, "tracklets.csv"))
    };
    let sync = if out.join("sync.json").exists() {
        let est = read_offsets(&out.join("sync.json"))?;
        let gt_off = read_offsets(&gt.join("offsets.json"))?;
        Ok(sync_metrics(&names, &est, &gt_off))
    } else {
        Err(missing(out, "sync.json"))
    };
    let skeletons = match (out.join("skeletons3d.csv").exists(), scene.layout) {
        (true, Some(layout)) => Ok(skeleton_accuracy(
            &read_skeletons(&out.join("skeletons3d.csv"))?,
            &read_skeletons(&gt.join("skeletons3d.csv"))?,
            layout,
        )),
        (true, None) => Err("the scene has no layout".into()),
        (false, _) => Err(missing(out, "skeletons3d.csv")),
    };
    Ok(EvalReport { association, tracklets, sync, skeletons })
}

fn association(
    truth: &[crate::io::truth_csv::IdentityRow],
    pred: &[crate::io::truth_csv::IdentityRow],
) -> AssociationMetrics {
    let p: HashMap<(usize, usize, usize), i64> =
        pred.iter().map(|r| ((r.camera, r.frame, r.detection), r.person)).collect();
    // unassigned detections (and spurious ones in the truth) are singletons: unique negative labels
    let (mut a, mut b) = (Vec::with_capacity(truth.len()), Vec::with_capacity(truth.len()));
    let mut next = -2i64;
    let mut unique = || {
        next -= 1;
        next
    };
    let mut assigned = 0;
    for r in truth {
        let key = (r.camera, r.frame, r.detection);
        let pl = p.get(&key).copied().unwrap_or(-1);
        if pl >= 0 {
            assigned += 1;
        }
        a.push(if pl >= 0 { pl } else { unique() });
        b.push(if r.person >= 0 { r.person } else { unique() });
    }
    // accuracy: the matched share, where a spurious detection left unassigned counts as right
    let matched = clustering_accuracy(&a, &b) * a.len() as f64;
    let people: HashSet<i64> = truth.iter().filter(|r| r.person >= 0).map(|r| r.person).collect();
    let clusters: HashSet<i64> = pred.iter().filter(|r| r.person >= 0).map(|r| r.person).collect();
    AssociationMetrics {
        detections: truth.len(),
        ari: adjusted_rand_index(&a, &b),
        accuracy: 100.0 * matched / a.len().max(1) as f64,
        clusters: clusters.len(),
        people: people.len(),
        assigned_pct: 100.0 * assigned as f64 / truth.len().max(1) as f64,
    }
}

fn sync_metrics(
    names: &[String],
    est: &BTreeMap<String, Option<f64>>,
    gt: &BTreeMap<String, Option<f64>>,
) -> SyncMetrics {
    let mut per_camera = BTreeMap::new();
    let mut unknown = Vec::new();
    // both are relative to the first camera; compare after re-referencing to it
    let e0 = est.get(&names[0]).copied().flatten().unwrap_or(0.0);
    let g0 = gt.get(&names[0]).copied().flatten().unwrap_or(0.0);
    for n in names {
        let e = est.get(n).copied().flatten();
        let g = gt.get(n).copied().flatten();
        let err = match (e, g) {
            (Some(e), Some(g)) => Some(((e - e0) - (g - g0)).abs()),
            _ => {
                unknown.push(n.clone());
                None
            }
        };
        per_camera.insert(n.clone(), err);
    }
    let errs: Vec<f64> = per_camera.values().flatten().copied().collect();
    SyncMetrics {
        max_error: errs.iter().copied().fold(0.0, f64::max),
        mean_error: errs.iter().sum::<f64>() / errs.len().max(1) as f64,
        unknown,
        per_camera,
    }
}

impl EvalReport {
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        match &self.association {
            Ok(a) => {
                let _ = writeln!(s, "association   ARI {:.4}   accuracy {:.2} %   clusters {} / people {}   assigned {:.1} %   ({} detections)", a.ari, a.accuracy, a.clusters, a.people, a.assigned_pct, a.detections);
            }
            Err(e) => {
                let _ = writeln!(s, "association   {e}");
            }
        }
        match &self.tracklets {
            Ok(t) => {
                let _ = writeln!(
                    s,
                    "tracklets     noise {:.2} %   mean length {:.1}   fragmentation {:.2}   ({} tracklets)",
                    t.noise_pct, t.mean_length, t.fragmentation, t.tracklets
                );
            }
            Err(e) => {
                let _ = writeln!(s, "tracklets     {e}");
            }
        }
        match &self.sync {
            Ok(m) => {
                let _ = write!(s, "sync          max error {:.2} frames   mean {:.2}", m.max_error, m.mean_error);
                if !m.unknown.is_empty() {
                    let _ = write!(s, "   unknown: {}", m.unknown.join(", "));
                }
                s.push('\n');
            }
            Err(e) => {
                let _ = writeln!(s, "sync          {e}");
            }
        }
        match &self.skeletons {
            Ok(v) if !v.is_empty() => {
                let mpjpe = v.iter().map(|p| p.mpjpe).sum::<f64>() / v.len() as f64;
                let pcp = v.iter().map(|p| p.pcp).sum::<f64>() / v.len() as f64;
                let _ = writeln!(
                    s,
                    "3D            MPJPE {:.1} mm   PCP {:.1} %   ({} people matched)",
                    1000.0 * mpjpe,
                    pcp,
                    v.len()
                );
            }
            Ok(_) => {
                let _ = writeln!(s, "3D            no reconstructed person matches a true one");
            }
            Err(e) => {
                let _ = writeln!(s, "3D            {e}");
            }
        }
        let _ = writeln!(s, "descriptors   missing: no descriptor artifact yet");
        let _ = writeln!(s, "cut           missing: no cut artifact yet");
        s
    }
}
