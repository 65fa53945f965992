//! The people as calibration targets: tracklets that sync matched across cameras are one person;
//! at a reference instant every joint that two or more of their views see is one 3D point. A
//! camera whose frames fall between two of the instant's frames contributes the keypoint
//! interpolated at the fractional frame (sync places cameras to a fraction of a frame, and at
//! walking speed a third of a frame is a few centimetres).

use crate::io::truth_csv::Tracklet;
use crate::scene::Scene;
use nalgebra::Vector2;

/// One multi-view point: a joint of one person (a group of matched tracklets) at one instant.
#[derive(Debug, Clone)]
pub struct Point {
    /// (camera, pixel) per view.
    pub views: Vec<(usize, Vector2<f64>)>,
    /// Which instant of which person (an index into [`Points::instants`]).
    pub instant: usize,
    pub joint: usize,
}

/// A person at a reference instant.
#[derive(Debug, Clone, Copy)]
pub struct Instant {
    /// The matched-tracklet group (one person, or a fragment of one).
    pub group: usize,
    pub reference_frame: f64,
}

#[derive(Debug, Clone, Default)]
pub struct Points {
    pub points: Vec<Point>,
    pub instants: Vec<Instant>,
}

/// Keypoints under this confidence are not used as calibration targets (as everywhere else in
/// the geometry: `undistort_track`'s threshold).
const MIN_CONFIDENCE: f32 = 0.3;

/// The multi-view points of the people that `links` (pairs of indices into `tracklets`, with
/// the frames they agreed in) tie across cameras, sampled every `stride` reference frames (chosen so that about `budget` points
/// result).
pub fn gather(scene: &Scene, tracklets: &[Tracklet], links: &[(usize, usize, u32)], budget: usize) -> Points {
    let groups = groups(tracklets, links);
    // how many (instant, camera) views there would be at every frame, to choose the stride
    let joints = scene.layout.map_or(17, |l| l.joint_count()) as f64;
    let views_per_frame: usize =
        groups.iter().filter(|g| cameras_of(g, tracklets) >= 2).flatten().map(|&k| tracklets[k].members.len()).sum();
    let stride = ((views_per_frame as f64 * joints * 0.5) / budget.max(1) as f64).ceil().max(1.0);
    let mut out = Points::default();
    for (gi, g) in groups.iter().enumerate() {
        if cameras_of(g, tracklets) < 2 {
            continue;
        }
        let spans: Vec<Option<(f64, f64)>> = g
            .iter()
            .map(|&k| {
                let t = &tracklets[k];
                let first = t.members.first()?.0 as f64;
                let last = t.members.last()?.0 as f64;
                Some((
                    scene.timeline.reference_frame(t.camera, first)?,
                    scene.timeline.reference_frame(t.camera, last)?,
                ))
            })
            .collect();
        let lo = spans.iter().flatten().map(|s| s.0).fold(f64::INFINITY, f64::min);
        let hi = spans.iter().flatten().map(|s| s.1).fold(f64::NEG_INFINITY, f64::max);
        if !lo.is_finite() || !hi.is_finite() {
            continue;
        }
        let mut t = (lo / stride).ceil() * stride;
        while t <= hi {
            collect_instant(scene, tracklets, g, &spans, gi, t, &mut out);
            t += stride;
        }
    }
    out
}

/// The points of one group at reference frame `t`.
fn collect_instant(
    scene: &Scene,
    tracklets: &[Tracklet],
    group: &[usize],
    spans: &[Option<(f64, f64)>],
    gi: usize,
    t: f64,
    out: &mut Points,
) {
    // per camera the group's one tracklet there at t (two at once: a conflict, left out)
    let mut views: Vec<(usize, Vec<Option<Vector2<f64>>>)> = Vec::new();
    let mut conflicted: Vec<usize> = Vec::new();
    for (&k, span) in group.iter().zip(spans) {
        let Some((a, b)) = *span else { continue };
        if t < a || t > b {
            continue;
        }
        let tr = &tracklets[k];
        let Some(keypoints) = keypoints_at(scene, tr, t) else { continue };
        if let Some(i) = views.iter().position(|v| v.0 == tr.camera) {
            views.remove(i);
            conflicted.push(tr.camera);
        } else if !conflicted.contains(&tr.camera) {
            views.push((tr.camera, keypoints));
        }
    }
    if views.len() < 2 {
        return;
    }
    let instant = out.instants.len();
    let joints = views[0].1.len();
    let mut any = false;
    for j in 0..joints {
        let seen: Vec<(usize, Vector2<f64>)> =
            views.iter().filter_map(|(c, k)| Some((*c, k.get(j).copied().flatten()?))).collect();
        if seen.len() >= 2 {
            out.points.push(Point { views: seen, instant, joint: j });
            any = true;
        }
    }
    if any {
        out.instants.push(Instant { group: gi, reference_frame: t });
    }
}

/// The tracklet's keypoints at reference frame `t`, interpolated between the two camera frames
/// around it (both must be the tracklet's); joints missing from either are `None`.
fn keypoints_at(scene: &Scene, tr: &Tracklet, t: f64) -> Option<Vec<Option<Vector2<f64>>>> {
    let f = scene.timeline.camera_frame(tr.camera, t)?;
    let f0 = f.floor();
    let w = f - f0;
    let find = |frame: usize| {
        let i = tr.members.binary_search_by_key(&frame, |m| m.0).ok()?;
        scene.poses[tr.camera].frames.get(frame)?.get(tr.members[i].1)
    };
    let d0 = find(f0 as usize)?;
    let d1 = if w > 1e-6 { find(f0 as usize + 1)? } else { d0 };
    Some(
        d0.keypoints
            .iter()
            .zip(&d1.keypoints)
            .map(|(a, b)| {
                (a.visible() && b.visible() && a.c >= MIN_CONFIDENCE && b.c >= MIN_CONFIDENCE).then(|| {
                    Vector2::new(a.x as f64 * (1.0 - w) + b.x as f64 * w, a.y as f64 * (1.0 - w) + b.y as f64 * w)
                })
            })
            .collect(),
    )
}

fn cameras_of(group: &[usize], tracklets: &[Tracklet]) -> usize {
    let mut c: Vec<usize> = group.iter().map(|&k| tracklets[k].camera).collect();
    c.sort_unstable();
    c.dedup();
    c.len()
}

/// People from the matches: groups of tracklets joined strongest match first (union–find), a join
/// refused when it would put two tracklets of one camera that overlap in time into one person (one
/// person is one tracklet per camera at a time). Plain connected components chain different
/// people together through a single wrong match; this cannot.
fn groups(tracklets: &[Tracklet], links: &[(usize, usize, u32)]) -> Vec<Vec<usize>> {
    let n = tracklets.len();
    let span = |k: usize| {
        let m = &tracklets[k].members;
        (m.first().map_or(0, |x| x.0), m.last().map_or(0, |x| x.0))
    };
    let mut parent: Vec<usize> = (0..n).collect();
    let mut members: Vec<Vec<usize>> = (0..n).map(|i| vec![i]).collect();
    fn root(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    let mut order: Vec<&(usize, usize, u32)> = links.iter().filter(|l| l.0 < n && l.1 < n).collect();
    order.sort_by(|x, y| y.2.cmp(&x.2).then((x.0, x.1).cmp(&(y.0, y.1))));
    for &&(a, b, _) in &order {
        let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
        if ra == rb {
            continue;
        }
        let clash = members[ra].iter().any(|&i| {
            members[rb].iter().any(|&j| {
                let (si, sj) = (span(i), span(j));
                tracklets[i].camera == tracklets[j].camera && si.0 <= sj.1 && sj.0 <= si.1
            })
        });
        if clash {
            continue;
        }
        let (keep, gone) = (ra.min(rb), ra.max(rb));
        parent[gone] = keep;
        let moved = std::mem::take(&mut members[gone]);
        members[keep].extend(moved);
    }
    (0..n)
        .filter(|&i| parent[i] == i)
        .map(|i| {
            let mut g = members[i].clone();
            g.sort_unstable();
            g
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tracklet(camera: usize, id: usize, frames: std::ops::Range<usize>) -> Tracklet {
        Tracklet { camera, id, members: frames.map(|f| (f, 0)).collect() }
    }

    #[test]
    fn a_match_that_would_put_one_camera_twice_at_once_into_a_person_is_refused() {
        // t0 and t2 are two people camera 0 sees at the same time; camera 1's t1 matches t0
        // strongly and t2 weakly (a wrong match): chaining would make them one person
        let ts = vec![tracklet(0, 0, 0..10), tracklet(1, 0, 0..10), tracklet(0, 1, 5..15), tracklet(2, 0, 8..20)];
        let g = groups(&ts, &[(1, 2, 3), (0, 1, 9), (2, 3, 6)]);
        assert!(g.contains(&vec![0, 1]), "{g:?}");
        assert!(g.contains(&vec![2, 3]), "{g:?}");
        assert_eq!(g.len(), 2);
    }
}
