//! First guesses for the complete solve: every joint of every frame in which a person is present,
//! also where the per-frame triangulation found nothing (a joint seen by one view or none, a frame
//! where only one camera sees the person). The spatiotemporal solve then refines these guesses with
//! the rays it has and the limb, symmetry and motion priors; the guess only has to be near.
//!
//! The guess of joint j at frame t is the body's centre c(t) plus the joint's offset from it: c(t)
//! from the joints triangulated at t (each corrected by its mean offset, so that which joints are
//! there does not move the centre), interpolated in time over frames without any; the offset
//! interpolated in time between the frames where j was triangulated. A joint never triangulated
//! for the person comes from a standard body turned (about the vertical) and moved onto the joints
//! guessed for that frame.

use super::Track3d;
use crate::scene::Layout;
use nalgebra::Vector3;
use std::collections::BTreeMap;

/// Runs of presence: the sorted frames split where two consecutive ones are more than `max_gap`
/// apart; each run is (first, last).
pub fn presence_runs(frames: &[i64], max_gap: i64) -> Vec<(i64, i64)> {
    let mut runs: Vec<(i64, i64)> = Vec::new();
    for &t in frames {
        match runs.last_mut() {
            Some((_, last)) if t - *last <= max_gap.max(1) => *last = (*last).max(t),
            _ => runs.push((t, t)),
        }
    }
    runs
}

/// Linear interpolation of time-stamped values at `t` (held constant beyond the ends).
fn interpolate(known: &[(i64, Vector3<f64>)], t: i64) -> Option<Vector3<f64>> {
    let i = known.partition_point(|(s, _)| *s < t);
    match (i.checked_sub(1).map(|k| known[k]), known.get(i)) {
        (_, Some(&(s, x))) if s == t => Some(x),
        (Some((s0, a)), Some(&(s1, b))) => Some(a + (b - a) * ((t - s0) as f64 / (s1 - s0) as f64)),
        (Some((_, a)), None) => Some(a),
        (None, Some(&(_, b))) => Some(b),
        (None, None) => None,
    }
}

/// A standing body of average build in the layout's joints (heading along +x).
pub fn standard_body(layout: Layout) -> Vec<Vector3<f64>> {
    let body = crate::synth::Body {
        height: 1.72,
        thigh: 0.43,
        shin: 0.42,
        upper_arm: 0.29,
        forearm: 0.26,
        shoulder_half: 0.18,
        hip_half: 0.1,
        girth: 0.16,
    };
    let s = crate::synth::PoseState { x: 0.0, y: 0.0, heading: 0.0, speed: 0.0, phase: 0.0 };
    crate::synth::pose_joints(&body, &s).for_layout(layout)
}

/// The turn about the vertical and the shift that best map `from` onto `to` (least squares).
fn fit_yaw(from: &[Vector3<f64>], to: &[Vector3<f64>]) -> (f64, Vector3<f64>, Vector3<f64>) {
    let n = from.len().max(1) as f64;
    let (cf, ct) = (from.iter().sum::<Vector3<f64>>() / n, to.iter().sum::<Vector3<f64>>() / n);
    let (mut dot, mut cross) = (0.0, 0.0);
    for (a, b) in from.iter().zip(to) {
        let (a, b) = (a - cf, b - ct);
        dot += a.x * b.x + a.y * b.y;
        cross += a.x * b.y - a.y * b.x;
    }
    let yaw = if dot.abs() + cross.abs() > 1e-9 { cross.atan2(dot) } else { 0.0 };
    (yaw, cf, ct)
}

/// First guesses for frames `lo..=hi` of one person from their per-frame triangulation; `None`
/// when nothing in the track can place the run (no triangulated joint at all).
pub fn initial_guess(layout: Layout, init: &Track3d, lo: i64, hi: i64) -> Option<BTreeMap<i64, Vec<Vector3<f64>>>> {
    let nj = layout.joint_count();
    let frames: Vec<(i64, &Vec<Option<Vector3<f64>>>)> =
        init.range(lo..=hi).filter(|(_, v)| v.iter().any(Option::is_some)).map(|(t, v)| (*t, v)).collect();
    if frames.is_empty() {
        return None;
    }
    // the centre, first as the mean of what is there, then corrected by each joint's mean offset
    let mean_of = |v: &[Option<Vector3<f64>>], offset: &[Option<Vector3<f64>>]| -> Option<Vector3<f64>> {
        let pts: Vec<Vector3<f64>> =
            v.iter().zip(offset).filter_map(|(x, o)| Some(x.as_ref()? - o.unwrap_or_else(Vector3::zeros))).collect();
        (!pts.is_empty()).then(|| pts.iter().sum::<Vector3<f64>>() / pts.len() as f64)
    };
    let mut offset: Vec<Option<Vector3<f64>>> = vec![None; nj];
    let mut centre: Vec<(i64, Vector3<f64>)> = Vec::new();
    // (a few rounds: each makes the centre less dependent on which joints a frame has)
    for _ in 0..4 {
        centre = frames.iter().filter_map(|(t, v)| Some((*t, mean_of(v, &offset)?))).collect();
        let mut sum = vec![(Vector3::zeros(), 0usize); nj];
        for ((_, v), (_, c)) in frames.iter().zip(&centre) {
            for (j, x) in v.iter().enumerate() {
                if let Some(x) = x {
                    sum[j].0 += x - c;
                    sum[j].1 += 1;
                }
            }
        }
        offset = sum.iter().map(|(s, n)| (*n > 0).then(|| s / *n as f64)).collect();
    }
    // each joint's offset from the centre where it was triangulated
    let per_joint: Vec<Vec<(i64, Vector3<f64>)>> = (0..nj)
        .map(|j| frames.iter().zip(&centre).filter_map(|((t, v), (_, c))| Some((*t, v[j]? - c))).collect())
        .collect();
    let template = standard_body(layout);
    let mut out = BTreeMap::new();
    for t in lo..=hi {
        let c = interpolate(&centre, t)?;
        let mut joints: Vec<Option<Vector3<f64>>> = (0..nj).map(|j| Some(c + interpolate(&per_joint[j], t)?)).collect();
        if joints.iter().any(Option::is_none) {
            let have: Vec<usize> = (0..nj).filter(|&j| joints[j].is_some()).collect();
            let from: Vec<Vector3<f64>> = have.iter().map(|&j| template[j]).collect();
            let to: Vec<Vector3<f64>> = have.iter().map(|&j| joints[j].expect("kept")).collect();
            let (yaw, cf, ct) = fit_yaw(&from, &to);
            let r = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
            for (j, x) in joints.iter_mut().enumerate() {
                x.get_or_insert_with(|| ct + r * (template[j] - cf));
            }
        }
        out.insert(t, joints.into_iter().map(|x| x.expect("every joint guessed")).collect());
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_split_at_gaps_longer_than_allowed() {
        assert_eq!(presence_runs(&[1, 2, 3, 10, 11, 50], 30), vec![(1, 11), (50, 50)]);
        assert_eq!(presence_runs(&[1, 2, 40], 30), vec![(1, 2), (40, 40)]);
        assert_eq!(presence_runs(&[], 30), vec![]);
    }

    #[test]
    fn a_missing_joint_follows_its_body_and_a_never_seen_one_comes_from_the_template() {
        let layout = Layout::Coco18;
        let body = standard_body(layout);
        let wrist = layout.joint_index("RWrist").unwrap();
        let ear = layout.joint_index("LEar").unwrap();
        // the body walks 1 cm per frame along x, turned by 90° (facing +y); the wrist is triangulated
        // at frames 0 and 20 only, the left ear never
        let r = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let at = |t: i64| -> Vec<Vector3<f64>> {
            body.iter().map(|x| r * x + Vector3::new(0.01 * t as f64, 2.0, 0.0)).collect()
        };
        let mut init = Track3d::new();
        for t in 0..=20 {
            let v: Vec<Option<Vector3<f64>>> = at(t)
                .into_iter()
                .enumerate()
                .map(|(j, x)| (j != ear && (j != wrist || t == 0 || t == 20)).then_some(x))
                .collect();
            init.insert(t, v);
        }
        let g = initial_guess(layout, &init, 0, 25).unwrap();
        assert_eq!(g.len(), 26, "every frame of the run, also those after the last triangulation");
        let truth = at(10);
        let e = (g[&10][wrist] - truth[wrist]).norm();
        assert!(e < 1e-3, "the wrist moves with the body: {e} m off");
        let e = (g[&10][ear] - truth[ear]).norm();
        assert!(e < 1e-3, "the template, turned and moved onto the body: {e} m off");
        assert!((g[&25][0] - at(20)[0]).norm() < 1e-3, "held at the last known place beyond the end");
        assert!(initial_guess(layout, &Track3d::new(), 0, 5).is_none());
    }
}
