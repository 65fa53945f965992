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
