//! 3D accuracy: MPJPE and PCP of reconstructed skeletons against ground truth, people matched by
//! their mean 3D distance over shared frames.

use super::hungarian::max_weight_assignment;
use crate::io::truth_csv::SkeletonRow;
use crate::scene::Layout;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};

#[derive(Debug, Serialize)]
pub struct PersonAccuracy {
    pub person: i64,
    pub truth: i64,
    /// Mean per-joint position error (m).
    pub mpjpe: f64,
    /// Percentage of correct parts (both ends within half the limb length, averaged).
    pub pcp: f64,
    pub frames: usize,
}

type Track = BTreeMap<i64, HashMap<String, [f64; 3]>>;

fn by_person(rows: &[SkeletonRow]) -> BTreeMap<i64, Track> {
    let mut m: BTreeMap<i64, Track> = BTreeMap::new();
    for r in rows {
        m.entry(r.person).or_default().entry(r.frame).or_default().insert(r.joint.clone(), r.xyz);
    }
    m
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Mean joint error of a predicted track against a true one over shared frames and joints.
fn mean_error(p: &Track, t: &Track) -> (f64, usize) {
    let (mut sum, mut n) = (0.0, 0usize);
    for (f, joints) in p {
        if let Some(tj) = t.get(f) {
            for (name, x) in joints {
                if let Some(y) = tj.get(name) {
                    sum += dist(x, y);
                    n += 1;
                }
            }
        }
    }
    (if n > 0 { sum / n as f64 } else { f64::INFINITY }, n)
}

pub fn skeleton_accuracy(pred: &[SkeletonRow], truth: &[SkeletonRow], layout: Layout) -> Vec<PersonAccuracy> {
    let (p, t) = (by_person(pred), by_person(truth));
    let pk: Vec<i64> = p.keys().copied().collect();
    let tk: Vec<i64> = t.keys().copied().collect();
    let errors: Vec<Vec<(f64, usize)>> =
        pk.iter().map(|a| tk.iter().map(|b| mean_error(&p[a], &t[b])).collect()).collect();
    // weight: closeness, only for plausible matches (within 0.5 m on average)
    let w: Vec<Vec<f64>> = errors
        .iter()
        .map(|row| row.iter().map(|(e, _)| if *e < 0.5 { 1.0 / (0.01 + e) } else { 0.0 }).collect())
        .collect();
    let spec = layout.spec();
    max_weight_assignment(&w)
        .into_iter()
        .enumerate()
        .filter_map(|(i, j)| {
            let j = j.filter(|&j| w[i][j] > 0.0)?;
            let (pt, tt) = (&p[&pk[i]], &t[&tk[j]]);
            let (mut good, mut parts, mut frames) = (0usize, 0usize, 0usize);
            for (f, joints) in pt {
                let Some(tj) = tt.get(f) else { continue };
                frames += 1;
                for &(a, b) in &spec.limbs {
                    let (na, nb) = (spec.joints[a], spec.joints[b]);
                    if let (Some(pa), Some(pb), Some(ta), Some(tb)) =
                        (joints.get(na), joints.get(nb), tj.get(na), tj.get(nb))
                    {
                        parts += 1;
                        let len = dist(ta, tb);
                        if 0.5 * (dist(pa, ta) + dist(pb, tb)) <= 0.5 * len {
                            good += 1;
                        }
                    }
                }
            }
            Some(PersonAccuracy {
                person: pk[i],
                truth: tk[j],
                mpjpe: errors[i][j].0,
                pcp: 100.0 * good as f64 / parts.max(1) as f64,
                frames,
            })
        })
        .collect()
}

/// The ten parts the Shelf/Campus literature scores (MVPose, Dong et al. CVPR 2019; VoxelPose, Tu
/// et al. ECCV 2020), over its 14-joint skeleton: 0 RAnkle, 1 RKnee, 2 RHip, 3 LHip, 4 LKnee,
/// 5 LAnkle, 6 RWrist, 7 RElbow, 8 RShoulder, 9 LShoulder, 10 LElbow, 11 LWrist, 12 head bottom,
/// 13 head top; the torso runs from the hips' midpoint to the head bottom.
pub const PROTOCOL_PARTS: [(&str, usize, usize); 9] = [
    ("right lower leg", 0, 1),
    ("right upper leg", 1, 2),
    ("left upper leg", 3, 4),
    ("left lower leg", 4, 5),
    ("right lower arm", 6, 7),
    ("right upper arm", 7, 8),
    ("left upper arm", 9, 10),
    ("left lower arm", 10, 11),
    ("head", 12, 13),
];

type P3 = nalgebra::Vector3<f64>;

/// A skeleton's 14 protocol joints, mapped from the layout's joints by name as MVPose's evaluation
/// maps COCO (`coco2shelf3D`, α = 0.75): the head bottom and top interpolated from the shoulders'
/// midpoint, the nose and the ears' midpoint (world Z up). A joint whose sources are missing is
/// missing.
pub fn protocol_joints(joints: &HashMap<String, [f64; 3]>) -> [Option<P3>; 14] {
    let g = |n: &str| joints.get(n).map(|x| P3::new(x[0], x[1], x[2]));
    let mut out = [None; 14];
    let limbs = [
        "RAnkle",
        "RKnee",
        "RHip",
        "LHip",
        "LKnee",
        "LAnkle",
        "RWrist",
        "RElbow",
        "RShoulder",
        "LShoulder",
        "LElbow",
        "LWrist",
    ];
    for (i, n) in limbs.iter().enumerate() {
        out[i] = g(n);
    }
    if let (Some(rs), Some(ls), Some(nose), Some(le), Some(re)) =
        (g("RShoulder"), g("LShoulder"), g("Nose"), g("LEar"), g("REar"))
    {
        const ALPHA: f64 = 0.75;
        let neck = (rs + ls) / 2.0;
        let head_bottom = (neck + nose) / 2.0;
        let head_centre = (le + re) / 2.0;
        let head_top = head_bottom + (head_centre - head_bottom) * 2.0;
        let top = neck + (nose - neck).component_mul(&P3::new(0.75, 0.75, 1.5));
        let bottom = neck + (nose - neck) * 0.5;
        out[12] = Some(bottom * ALPHA + head_bottom * (1.0 - ALPHA));
        out[13] = Some(top * ALPHA + head_top * (1.0 - ALPHA));
    }
    out
}

#[derive(Debug, Serialize)]
pub struct ProtocolPerson {
    pub truth: i64,
    /// Percentage of the ten parts correct over the person's frames (missing counts as wrong).
    pub pcp: f64,
    pub frames: usize,
}

/// PCP as the Shelf/Campus literature scores it: for every true person in every frame where they
/// are present, the reconstructed skeleton nearest to them in that frame (mean error over the
/// protocol joints it has); a part is correct when the mean of its two ends' errors is at most half
/// its true length, and a part with a missing end — or a person with no skeleton — is wrong.
#[derive(Debug, Serialize)]
pub struct ProtocolPcp {
    pub people: Vec<ProtocolPerson>,
    /// Mean over people of their PCP (the literature's "Average").
    pub average: f64,
    /// Each part's percentage correct over all people and frames.
    pub parts: BTreeMap<String, f64>,
}

/// `present`: the (true person, reference frame) pairs to score.
pub fn protocol_pcp(pred: &[SkeletonRow], truth: &[SkeletonRow], present: &[(i64, i64)]) -> ProtocolPcp {
    let (p, t) = (by_person(pred), by_person(truth));
    let mut at_frame: BTreeMap<i64, Vec<[Option<P3>; 14]>> = BTreeMap::new();
    for track in p.values() {
        for (f, joints) in track {
            at_frame.entry(*f).or_default().push(protocol_joints(joints));
        }
    }
    let n_parts = PROTOCOL_PARTS.len() + 1;
    let mut per_person: BTreeMap<i64, (usize, usize)> = BTreeMap::new();
    let mut per_part = vec![0usize; n_parts];
    let mut scored = 0usize;
    for &(person, f) in present {
        let Some(gt) = t.get(&person).and_then(|tr| tr.get(&f)).map(protocol_joints) else { continue };
        if gt.iter().any(Option::is_none) {
            continue; // a truth without the protocol's joints cannot be scored
        }
        let gt: Vec<P3> = gt.iter().map(|x| x.expect("checked")).collect();
        let error = |s: &[Option<P3>; 14]| {
            let e: Vec<f64> = s.iter().zip(&gt).filter_map(|(x, g)| Some((x.as_ref()? - g).norm())).collect();
            if e.is_empty() {
                f64::INFINITY
            } else {
                e.iter().sum::<f64>() / e.len() as f64
            }
        };
        let best = at_frame
            .get(&f)
            .and_then(|v| {
                v.iter().map(|s| (error(s), s)).filter(|(e, _)| e.is_finite()).min_by(|a, b| a.0.total_cmp(&b.0))
            })
            .map(|(_, s)| s);
        let ok = |a: Option<P3>, b: Option<P3>, ga: P3, gb: P3| match (a, b) {
            (Some(a), Some(b)) => 0.5 * ((a - ga).norm() + (b - gb).norm()) <= 0.5 * (ga - gb).norm(),
            _ => false,
        };
        let entry = per_person.entry(person).or_default();
        entry.1 += 1;
        scored += 1;
        let Some(s) = best else { continue };
        for (i, &(_, a, b)) in PROTOCOL_PARTS.iter().enumerate() {
            if ok(s[a], s[b], gt[a], gt[b]) {
                per_part[i] += 1;
                entry.0 += 1;
            }
        }
        let hip = s[2].zip(s[3]).map(|(r, l)| (r + l) / 2.0);
        if ok(hip, s[12], (gt[2] + gt[3]) / 2.0, gt[12]) {
            per_part[n_parts - 1] += 1;
            entry.0 += 1;
        }
    }
    let people: Vec<ProtocolPerson> = per_person
        .into_iter()
        .map(|(truth, (good, frames))| ProtocolPerson {
            truth,
            pcp: 100.0 * good as f64 / (n_parts * frames.max(1)) as f64,
            frames,
        })
        .collect();
    let names = PROTOCOL_PARTS.iter().map(|p| p.0).chain(["torso"]);
    let parts = names.zip(&per_part).map(|(n, k)| (n.to_string(), 100.0 * *k as f64 / scored.max(1) as f64)).collect();
    let average = people.iter().map(|p| p.pcp).sum::<f64>() / people.len().max(1) as f64;
    ProtocolPcp { people, average, parts }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn standing(person: i64, frame: i64, shift: f64, drop: &[&str]) -> Vec<SkeletonRow> {
        let layout = Layout::Coco18;
        crate::recon3d::fill::standard_body(layout)
            .into_iter()
            .zip(layout.spec().joints)
            .filter(|(_, n)| !drop.contains(n))
            .map(|(x, n)| SkeletonRow {
                person,
                frame,
                joint: n.to_string(),
                xyz: [x.x + shift, x.y, x.z],
                support: None,
            })
            .collect()
    }

    #[test]
    fn the_protocol_counts_a_missing_end_as_wrong_and_picks_the_nearest_skeleton() {
        let truth = standing(0, 0, 0.0, &[]);
        let present = [(0, 0)];
        let exact = protocol_pcp(&truth, &truth, &present);
        assert_eq!(exact.average, 100.0);
        // a far skeleton and the right one without its right wrist: the right one is chosen, one part of ten lost
        let mut pred = standing(7, 0, 5.0, &[]);
        pred.extend(standing(3, 0, 0.01, &["RWrist"]));
        let r = protocol_pcp(&pred, &truth, &present);
        assert!((r.average - 90.0).abs() < 1e-9, "{}", r.average);
        assert_eq!(r.parts["right lower arm"], 0.0);
        assert_eq!(r.parts["torso"], 100.0);
        // no skeleton at all in a present frame: every part wrong
        let r = protocol_pcp(&pred, &truth, &[(0, 0), (0, 1)]);
        let truth2: Vec<SkeletonRow> = truth.iter().cloned().chain(standing(0, 1, 0.0, &[])).collect();
        let r2 = protocol_pcp(&pred, &truth2, &[(0, 0), (0, 1)]);
        assert_eq!(r.people[0].frames, 1, "a frame without truth is not scored");
        assert!((r2.average - 45.0).abs() < 1e-9, "{}", r2.average);
        // a missing nose: no head bottom, so the head and the torso are wrong too
        let r = protocol_pcp(&standing(0, 0, 0.0, &["Nose"]), &truth, &present);
        assert!((r.average - 80.0).abs() < 1e-9, "{}", r.average);
    }
}

/// How a self-calibrated reconstruction was carried into the truth's frame before scoring.
#[derive(Debug, Clone, Serialize)]
pub struct Alignment {
    /// The similarity's scale: 1 when the metric scale from the people's stature was right.
    pub scale: f64,
    /// Joint pairs the similarity was fitted to (after the worst were left out).
    pub pairs: usize,
}

/// A reconstruction from a self-calibration is known up to a similarity (its origin, heading and
/// the scale from an assumed stature): it is scored after the similarity that best maps its
/// joints onto the true ones (Umeyama), each predicted person paired with the true person most
/// of their detections are, fitted again without the pairs more than three times the median
/// error off (wrong identities, swapped limbs). `None` when fewer than three pairs exist.
pub fn align_to_truth(
    pred: &mut [SkeletonRow],
    truth: &[SkeletonRow],
    pred_ids: &[crate::io::truth_csv::IdentityRow],
    truth_ids: &[crate::io::truth_csv::IdentityRow],
) -> Option<Alignment> {
    let who: HashMap<(usize, usize, usize), i64> =
        truth_ids.iter().map(|r| ((r.camera, r.frame, r.detection), r.person)).collect();
    let mut votes: HashMap<i64, HashMap<i64, usize>> = HashMap::new();
    for r in pred_ids.iter().filter(|r| r.person >= 0) {
        if let Some(&t) = who.get(&(r.camera, r.frame, r.detection)).filter(|t| **t >= 0) {
            *votes.entry(r.person).or_default().entry(t).or_default() += 1;
        }
    }
    let majority: HashMap<i64, i64> = votes
        .into_iter()
        .filter_map(|(p, v)| v.into_iter().max_by_key(|&(t, n)| (n, -t)).map(|(t, _)| (p, t)))
        .collect();
    let at: HashMap<(i64, i64, &str), [f64; 3]> =
        truth.iter().map(|r| ((r.person, r.frame, r.joint.as_str()), r.xyz)).collect();
    let mut pairs: Vec<(P3, P3)> = pred
        .iter()
        .filter_map(|r| {
            let t = at.get(&(*majority.get(&r.person)?, r.frame, r.joint.as_str()))?;
            Some((P3::from(r.xyz), P3::from(*t)))
        })
        .collect();
    // a few tens of thousands of pairs fix seven parameters as well as all of them
    let step = pairs.len().div_ceil(40_000).max(1);
    pairs = pairs.into_iter().step_by(step).collect();
    let fit = |pairs: &[(P3, P3)]| {
        let (src, dst): (Vec<P3>, Vec<P3>) = pairs.iter().copied().unzip();
        crate::geometry::similarity_fit(&src, &dst)
    };
    let (s, r, t) = fit(&pairs)?;
    let mut errors: Vec<f64> = pairs.iter().map(|(a, b)| (s * (r * a) + t - b).norm()).collect();
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    let limit = 3.0 * sorted[sorted.len() / 2];
    let kept: Vec<(P3, P3)> = pairs.iter().zip(&mut errors).filter(|(_, e)| **e <= limit).map(|(p, _)| *p).collect();
    let (s, r, t) = fit(&kept).unwrap_or((s, r, t));
    for row in pred.iter_mut() {
        let x = s * (r * P3::from(row.xyz)) + t;
        row.xyz = [x.x, x.y, x.z];
    }
    Some(Alignment { scale: s, pairs: kept.len() })
}
