//! `troupe eval`: what the pipeline wrote, compared with a scene's `gt/`. Each metric whose
//! artifact is missing says so instead of failing.

mod association;
mod cut;
mod descriptors;
mod hungarian;
mod skeleton;
mod tracklets;

pub use association::{adjusted_rand_index, clustering_accuracy};
pub use cut::{cut_metrics, read_cut, CutMetrics};
pub use descriptors::{descriptor_metrics, DescriptorMetrics};
pub use hungarian::max_weight_assignment;
pub use skeleton::{protocol_joints, protocol_pcp, skeleton_accuracy, PersonAccuracy, ProtocolPcp, ProtocolPerson};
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

/// Each section is a result or the reason it could not be computed. As JSON: one plain object per
/// section, `{"error": "…"}` for a section that could not be scored.
#[derive(Debug)]
pub struct EvalReport {
    pub association: std::result::Result<AssociationMetrics, String>,
    pub tracklets: std::result::Result<TrackletMetrics, String>,
    pub sync: std::result::Result<SyncMetrics, String>,
    pub skeletons: std::result::Result<Vec<PersonAccuracy>, String>,
    /// PCP in the Shelf/Campus protocol (14 joints, missing = wrong).
    pub skeletons_protocol: std::result::Result<ProtocolPcp, String>,
    pub descriptors: std::result::Result<Vec<DescriptorMetrics>, String>,
    pub cut: std::result::Result<Vec<CutMetrics>, String>,
    /// Set when the skeletons came from a self-calibration: the similarity they were scored after.
    pub skeletons_alignment: Option<skeleton::Alignment>,
}

/// Where the descriptor artifacts are (`index.csv` lists camera,frame,detection per row).
pub const DESCRIPTOR_DIR: &str = "descriptors";
pub const DESCRIPTOR_SETS: [&str; 2] = ["pretrained", "adapted"];

fn missing(dir: &Path, file: &str) -> String {
    format!("missing: no {}", dir.join(file).display())
}

pub fn evaluate(scene: &Scene, out: &Path) -> Result<EvalReport> {
    let gt = scene.root.join("gt");
    if !gt.is_dir() {
        return Err(FormatError::new(&gt, "no ground truth folder (eval needs gt/ as `troupe synth` writes it)"));
    }
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    // a truth file that is missing skips the sections that need it, with the reason
    let truth_rows = if gt.join("identities.csv").exists() {
        Ok(read_identities(&gt.join("identities.csv"), &names)?)
    } else {
        Err(missing(&gt, "identities.csv"))
    };
    let gt_offsets = if gt.join("offsets.json").exists() {
        Ok(read_offsets(&gt.join("offsets.json"))?)
    } else {
        Err(missing(&gt, "offsets.json"))
    };
    let truth: HashMap<(usize, usize, usize), i64> = truth_rows
        .as_ref()
        .map(|rows| rows.iter().map(|r| ((r.camera, r.frame, r.detection), r.person)).collect())
        .unwrap_or_default();

    let association = match (&truth_rows, out.join("identities.csv").exists()) {
        (Err(e), _) => Err(e.clone()),
        (Ok(t), true) => Ok(association(t, &read_identities(&out.join("identities.csv"), &names)?)),
        (Ok(_), false) => Err(missing(out, "identities.csv")),
    };
    let tracklets = match (&truth_rows, out.join("tracklets.csv").exists()) {
        (Err(e), _) => Err(e.clone()),
        (Ok(_), true) => Ok(tracklet_metrics(&read_tracklets(&out.join("tracklets.csv"), &names)?, &truth)),
        (Ok(_), false) => Err(missing(out, "tracklets.csv")),
    };
    let sync = match (&gt_offsets, out.join("sync.json").exists()) {
        (Err(e), _) => Err(e.clone()),
        (Ok(g), true) => Ok(sync_metrics(&names, &read_offsets(&out.join("sync.json"))?, g)),
        (Ok(_), false) => Err(missing(out, "sync.json")),
    };
    let (skeletons, skeletons_protocol, skeletons_alignment) =
        skeleton_sections(scene, out, &gt, &truth_rows, &gt_offsets)?;
    let (descriptors, cut) = match &truth_rows {
        Ok(rows) => (descriptor_section(out, &names, &truth)?, cut_section(scene, out, &names, rows)?),
        Err(e) => (Err(e.clone()), Err(e.clone())),
    };
    Ok(EvalReport {
        association,
        tracklets,
        sync,
        skeletons,
        skeletons_protocol,
        descriptors,
        cut,
        skeletons_alignment,
    })
}

type Section<T> = std::result::Result<T, String>;

type SkeletonSections = (Section<Vec<PersonAccuracy>>, Section<ProtocolPcp>, Option<skeleton::Alignment>);

/// MPJPE / per-joint PCP, and PCP in the benchmark protocol over the frames where each true person
/// is detected in some camera (their presence). Skeletons from a self-calibration (the scene has
/// no calibration, the output a `selfcal.json`) are scored after their similarity to the truth.
fn skeleton_sections(
    scene: &Scene,
    out: &Path,
    gt: &Path,
    truth_rows: &Section<Vec<crate::io::truth_csv::IdentityRow>>,
    gt_offsets: &Section<BTreeMap<String, Option<f64>>>,
) -> Result<SkeletonSections> {
    let Some(layout) = scene.layout else {
        return Ok((Err("the scene has no layout".into()), Err("the scene has no layout".into()), None));
    };
    if !gt.join("skeletons3d.csv").exists() {
        let m = missing(gt, "skeletons3d.csv");
        return Ok((Err(m.clone()), Err(m), None));
    }
    if !out.join("skeletons3d.csv").exists() {
        let m = missing(out, "skeletons3d.csv");
        return Ok((Err(m.clone()), Err(m), None));
    }
    let mut pred = read_skeletons(&out.join("skeletons3d.csv"))?;
    let truth = read_skeletons(&gt.join("skeletons3d.csv"))?;
    let self_calibrated =
        scene.cameras.iter().filter(|c| c.calibrated).count() < 2 && out.join(crate::pipeline::SELFCAL_REPORT).exists();
    let mut alignment = None;
    if self_calibrated {
        let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
        if let (Ok(t), true) = (truth_rows, out.join("identities.csv").exists()) {
            let ids = read_identities(&out.join("identities.csv"), &names)?;
            alignment = skeleton::align_to_truth(&mut pred, &truth, &ids, t);
        }
    }
    let accuracy = Ok(skeleton_accuracy(&pred, &truth, layout));
    let protocol = match (truth_rows, gt_offsets) {
        (Ok(rows), Ok(off)) => {
            let tl = &scene.timeline;
            let mut present: Vec<(i64, i64)> = rows
                .iter()
                .filter(|r| r.person >= 0)
                .filter_map(|r| {
                    let o = off.get(&scene.cameras[r.camera].name).copied().flatten()?;
                    let t = r.frame as f64 * tl.reference_fps / tl.fps[r.camera] + o;
                    ((t - t.round()).abs() <= 0.25).then_some((r.person, t.round() as i64))
                })
                .collect();
            present.sort_unstable();
            present.dedup();
            Ok(protocol_pcp(&pred, &truth, &present))
        }
        (Err(e), _) | (_, Err(e)) => Err(e.clone()),
    };
    Ok((accuracy, protocol, alignment))
}

fn descriptor_section(
    out: &Path,
    names: &[String],
    truth: &HashMap<(usize, usize, usize), i64>,
) -> Result<std::result::Result<Vec<DescriptorMetrics>, String>> {
    let dir = out.join(DESCRIPTOR_DIR);
    let index = dir.join("index.csv");
    if !index.exists() {
        return Ok(Err(missing(&dir, "index.csv")));
    }
    let text = crate::io::error::read_text(&index)?;
    let (mut people, mut cams) = (Vec::new(), Vec::new());
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let bad = || FormatError::at(&index, format!("line {}", i + 1), "expected camera,frame,detection");
        let c = names.iter().position(|n| f.first() == Some(&n.as_str())).ok_or_else(bad)?;
        let fr: usize = f.get(1).and_then(|s| s.trim().parse().ok()).ok_or_else(bad)?;
        let d: usize = f.get(2).and_then(|s| s.trim().parse().ok()).ok_or_else(bad)?;
        people.push(truth.get(&(c, fr, d)).copied().unwrap_or(-1));
        cams.push(c);
    }
    let mut v = Vec::new();
    for set in DESCRIPTOR_SETS {
        let p = dir.join(format!("{set}.npy"));
        if p.exists() {
            let m = crate::io::npy::read_npy(&p)?;
            if m.rows != people.len() {
                return Err(FormatError::new(&p, format!("{} rows, index.csv has {}", m.rows, people.len())));
            }
            v.push(descriptor_metrics(set, &m, &people, &cams, 2000));
        }
    }
    Ok(if v.is_empty() { Err(missing(&dir, "pretrained.npy")) } else { Ok(v) })
}

fn cut_section(
    scene: &Scene,
    out: &Path,
    names: &[String],
    truth_rows: &[crate::io::truth_csv::IdentityRow],
) -> Result<std::result::Result<Vec<CutMetrics>, String>> {
    let dir = out.join("cut");
    let mut files: Vec<(i64, std::path::PathBuf)> = match std::fs::read_dir(&dir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter_map(|p| {
                let n = p.file_name()?.to_str()?.strip_prefix("person_")?.strip_suffix(".csv")?.parse().ok()?;
                Some((n, p))
            })
            .collect(),
        Err(_) => return Ok(Err(missing(&dir, "person_<P>.csv"))),
    };
    files.sort();
    if files.is_empty() || !out.join("identities.csv").exists() {
        return Ok(Err(missing(&dir, "person_<P>.csv (and identities.csv)")));
    }
    // the pipeline's person P is the true person most of its detections belong to
    let pred = read_identities(&out.join("identities.csv"), names)?;
    let truth: HashMap<(usize, usize, usize), i64> =
        truth_rows.iter().map(|r| ((r.camera, r.frame, r.detection), r.person)).collect();
    let offsets = scene.root.join("gt/offsets.json");
    if !offsets.exists() {
        return Ok(Err(missing(&scene.root.join("gt"), "offsets.json")));
    }
    let gt_off = read_offsets(&offsets)?;
    let mut v = Vec::new();
    for (p, path) in files {
        let mut votes: HashMap<i64, usize> = HashMap::new();
        for r in pred.iter().filter(|r| r.person == p) {
            if let Some(t) = truth.get(&(r.camera, r.frame, r.detection)).filter(|t| **t >= 0) {
                *votes.entry(*t).or_default() += 1;
            }
        }
        let Some((who, _)) = votes.into_iter().max_by_key(|(t, n)| (*n, -*t)) else { continue };
        let seen: HashSet<(String, i64)> = truth_rows
            .iter()
            .filter(|r| r.person == who)
            .filter_map(|r| {
                let off = gt_off.get(&names[r.camera]).copied().flatten()?;
                Some((names[r.camera].clone(), (r.frame as f64 + off).round() as i64))
            })
            .collect();
        v.push(cut_metrics(p, &read_cut(&path)?, &seen, scene.timeline.reference_fps));
    }
    Ok(Ok(v))
}

/// The association line of `troupe eval`: ARI, accuracy, clusters and the assigned share of the
/// predicted rows against the truth (unassigned and spurious detections count as singletons).
pub fn association(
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
    // each is relative to its own reference camera: compare after re-referencing both to the
    // first camera that both place
    let both = |n: &String| Some((est.get(n).copied().flatten()?, gt.get(n).copied().flatten()?));
    let (e0, g0) = names.iter().find_map(both).unwrap_or((0.0, 0.0));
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

impl Serialize for EvalReport {
    fn serialize<S: serde::Serializer>(&self, ser: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        fn section<T: Serialize>(r: &Section<T>) -> serde_json::Value {
            match r {
                Ok(v) => serde_json::to_value(v).unwrap_or_else(|e| serde_json::json!({ "error": e.to_string() })),
                Err(e) => serde_json::json!({ "error": e }),
            }
        }
        let mut m = ser.serialize_map(Some(8))?;
        m.serialize_entry("association", &section(&self.association))?;
        m.serialize_entry("tracklets", &section(&self.tracklets))?;
        m.serialize_entry("sync", &section(&self.sync))?;
        m.serialize_entry("skeletons", &section(&self.skeletons))?;
        m.serialize_entry("skeletons_protocol", &section(&self.skeletons_protocol))?;
        m.serialize_entry("descriptors", &section(&self.descriptors))?;
        m.serialize_entry("cut", &section(&self.cut))?;
        m.serialize_entry("skeletons_alignment", &self.skeletons_alignment)?;
        m.end()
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
                let _ = write!(
                    s,
                    "3D            MPJPE {:.1} mm   PCP {:.1} %   ({} people matched)",
                    1000.0 * mpjpe,
                    pcp,
                    v.len()
                );
                if let Some(a) = &self.skeletons_alignment {
                    let _ = write!(
                        s,
                        "   self-calibrated: scored after a similarity to the truth (scale ×{:.3}, {} joint pairs)",
                        a.scale, a.pairs
                    );
                }
                s.push('\n');
            }
            Ok(_) => {
                let _ = writeln!(s, "3D            no reconstructed person matches a true one");
            }
            Err(e) => {
                let _ = writeln!(s, "3D            {e}");
            }
        }
        if let Ok(p) = &self.skeletons_protocol {
            let each: Vec<String> = p.people.iter().map(|q| format!("{:.1}", q.pcp)).collect();
            let _ = writeln!(
                s,
                "3D protocol   PCP {:.1} %   (Shelf/Campus: 14 joints, missing = wrong; per true person {})",
                p.average,
                each.join(" / ")
            );
        }
        match &self.descriptors {
            Ok(v) => {
                for d in v {
                    let cmc: Vec<String> =
                        [1usize, 5, 10, 20].iter().map(|k| format!("r{k} {:.1}", d.cmc[k - 1])).collect();
                    let _ = writeln!(
                        s,
                        "descriptors   {:<10} cross-view 1-NN {:.1} %   CMC {}   ({} queries)",
                        d.name,
                        d.nn_accuracy,
                        cmc.join(" "),
                        d.queries
                    );
                }
            }
            Err(e) => {
                let _ = writeln!(s, "descriptors   {e}");
            }
        }
        match &self.cut {
            Ok(v) => {
                for c in v {
                    let _ = writeln!(
                        s,
                        "cut           person {}: {} switches over {} frames (median shot {:.1} s), on a camera that sees them {:.1} %",
                        c.person, c.switches, c.frames, c.median_shot_s, c.visible_pct
                    );
                }
            }
            Err(e) => {
                let _ = writeln!(s, "cut           {e}");
            }
        }
        s
    }
}
