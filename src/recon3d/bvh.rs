//! Biovision BVH motion of one person, for Blender, MotionBuilder and the like: a hierarchy from
//! the layout's limbs (rooted at the mid-hip where the layout has one, else the neck, else the
//! joint with the most limbs), a rest pose of a standing body with the person's own solved limb
//! lengths, and per frame each joint's rotation (Z X Y Euler angles, degrees, intrinsic — the usual
//! BVH order) and translation.
//!
//! Rotations: each joint is turned so that the directions to its children best match those of the
//! rest pose (the one rotation between the two directions for one child, the least-squares rotation
//! of the unit directions — Kabsch — for several). Translations: every joint carries its own
//! `Xposition Yposition Zposition` channels, the bone vector in its parent's frame, as readers that
//! take a joint's position channels in place of its OFFSET do (bvhio, MotionBuilder): the solve's
//! limb lengths vary by millimetres from frame to frame and a branching joint's children are not a
//! rigid set, so rotations alone could not reproduce the solved joints; with the translations the
//! forward kinematics give them back exactly. A reader that ignores non-root translations still
//! gets the motion from the rotations, on the rest lengths.
//!
//! Axes and units: Y up, centimetres, as BVH files usually are; Troupe's world is Z up in metres, so
//! (X, Y, Z) = 100·(y, z, x), as the TRC export maps it.

use super::Track3d;
use crate::scene::Layout;
use nalgebra::{Matrix3, Rotation3, Vector3};
use std::fmt::Write as _;

/// The joints as a tree: parent of each joint (`None` for the root), children in order.
pub struct Hierarchy {
    pub root: usize,
    pub parent: Vec<Option<usize>>,
    pub children: Vec<Vec<usize>>,
}

/// The layout's limbs as a tree (breadth first from the root; a layout whose limbs form cycles
/// keeps the first way each joint is reached).
pub fn hierarchy(layout: Layout) -> Hierarchy {
    let spec = layout.spec();
    let n = spec.joints.len();
    let degree = |j: usize| spec.limbs.iter().filter(|(a, b)| *a == j || *b == j).count();
    let root = ["MidHip", "Hip", "Neck"]
        .iter()
        .find_map(|name| layout.joint_index(name))
        .unwrap_or_else(|| (0..n).max_by_key(|&j| (degree(j), std::cmp::Reverse(j))).unwrap_or(0));
    let mut parent = vec![None; n];
    let mut children = vec![Vec::new(); n];
    let mut reached = vec![false; n];
    reached[root] = true;
    let mut queue = std::collections::VecDeque::from([root]);
    while let Some(j) = queue.pop_front() {
        for &(a, b) in &spec.limbs {
            let other = if a == j {
                b
            } else if b == j {
                a
            } else {
                continue;
            };
            if !reached[other] {
                reached[other] = true;
                parent[other] = Some(j);
                children[j].push(other);
                queue.push_back(other);
            }
        }
    }
    Hierarchy { root, parent, children }
}

/// Troupe's world (Z up, m) to BVH's (Y up, cm).
fn to_bvh(x: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(x.y, x.z, x.x) * 100.0
}

/// The rotation that best turns the unit vectors `from` onto `to` (Kabsch; one pair: the shortest turn).
fn best_rotation(from: &[Vector3<f64>], to: &[Vector3<f64>]) -> Matrix3<f64> {
    let unit = |v: &Vector3<f64>| v.try_normalize(1e-12);
    let pairs: Vec<(Vector3<f64>, Vector3<f64>)> =
        from.iter().zip(to).filter_map(|(a, b)| Some((unit(a)?, unit(b)?))).collect();
    match pairs.len() {
        0 => Matrix3::identity(),
        1 => Rotation3::rotation_between(&pairs[0].0, &pairs[0].1)
            .unwrap_or_else(|| {
                // opposite directions: half a turn about any axis perpendicular to them
                let a = pairs[0].0;
                let axis = if a.x.abs() < 0.9 { a.cross(&Vector3::x()) } else { a.cross(&Vector3::y()) };
                Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), std::f64::consts::PI)
            })
            .into_inner(),
        _ => {
            let h: Matrix3<f64> = pairs.iter().map(|(a, b)| b * a.transpose()).sum();
            let svd = h.svd(true, true);
            let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v_t"));
            let d = (u * vt).determinant().signum();
            u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt
        }
    }
}

/// Z, X, Y Euler angles (degrees) of R = Rz·Rx·Ry.
fn zxy_degrees(r: &Matrix3<f64>) -> [f64; 3] {
    let x = r[(2, 1)].clamp(-1.0, 1.0).asin();
    let (z, y) = if x.cos().abs() > 1e-9 {
        ((-r[(0, 1)]).atan2(r[(1, 1)]), (-r[(2, 0)]).atan2(r[(2, 2)]))
    } else {
        // gimbal lock: put the whole turn about the vertical into Z
        (r[(1, 0)].atan2(r[(0, 0)]), 0.0)
    };
    [z.to_degrees(), x.to_degrees(), y.to_degrees()]
}

/// The BVH text of one person's track; `lengths` are the person's limb lengths (m, in the layout's
/// limb order) for the rest pose. Frames without a skeleton, and joints missing in a frame, repeat
/// the nearest earlier pose (BVH has no missing values); the first frame is the track's first.
pub fn bvh_text(track: &Track3d, layout: Layout, lengths: &[f64], fps: f64) -> String {
    let spec = layout.spec();
    let h = hierarchy(layout);
    let n = spec.joints.len();
    let rest_dir = super::fill::standard_body(layout).iter().map(to_bvh).collect::<Vec<_>>();
    // rest offsets: the standing body's bone directions with the person's limb lengths
    let length_of = |a: usize, b: usize| {
        spec.limbs.iter().position(|&(p, q)| (p, q) == (a, b) || (p, q) == (b, a)).and_then(|q| lengths.get(q).copied())
    };
    let mut rest = vec![Vector3::zeros(); n];
    for j in 0..n {
        if let Some(p) = h.parent[j] {
            let d = rest_dir[j] - rest_dir[p];
            let l = length_of(p, j).unwrap_or(d.norm() / 100.0) * 100.0;
            rest[j] = d.try_normalize(1e-12).unwrap_or(Vector3::y()) * l;
        }
    }
    let mut s = String::from("HIERARCHY\n");
    write_joint(&mut s, &h, spec.joints, &rest, h.root, 0);
    let (first, last) = match (track.keys().next(), track.keys().last()) {
        (Some(a), Some(b)) => (*a, *b),
        _ => (0, -1),
    };
    let frames = (last - first + 1).max(0);
    let _ = writeln!(s, "MOTION\nFrames: {frames}\nFrame Time: {:.8}", 1.0 / fps.max(1e-9));
    let mut pose: Vec<Vector3<f64>> = vec![Vector3::zeros(); n];
    let mut have = false;
    for t in first..=last {
        if let Some(v) = track.get(&t) {
            for (j, x) in v.iter().enumerate() {
                if let Some(x) = x {
                    pose[j] = to_bvh(x);
                } else if !have {
                    pose[j] = pose[h.root]; // a joint not yet seen sits at the root until it is
                }
            }
            have = true;
        }
        let mut line = Vec::with_capacity(6 * n);
        let mut global = vec![Matrix3::identity(); n];
        emit(&h, &rest, &pose, h.root, &mut global, &mut line);
        let text: Vec<String> = line.iter().map(|v| format!("{v:.6}")).collect();
        s.push_str(&text.join(" "));
        s.push('\n');
    }
    s
}

fn write_joint(s: &mut String, h: &Hierarchy, names: &[&str], rest: &[Vector3<f64>], j: usize, depth: usize) {
    let pad = "  ".repeat(depth);
    let kind = if depth == 0 { "ROOT" } else { "JOINT" };
    let o = rest[j];
    let _ = writeln!(s, "{pad}{kind} {}\n{pad}{{", names[j]);
    let _ = writeln!(s, "{pad}  OFFSET {:.6} {:.6} {:.6}", o.x, o.y, o.z);
    let _ = writeln!(s, "{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation");
    if h.children[j].is_empty() {
        let _ = writeln!(s, "{pad}  End Site\n{pad}  {{\n{pad}    OFFSET 0.000000 0.000000 0.000000\n{pad}  }}");
    }
    for &c in &h.children[j] {
        write_joint(s, h, names, rest, c, depth + 1);
    }
    let _ = writeln!(s, "{pad}}}");
}

/// One frame's channel values in the hierarchy's order: each joint's translation in its parent's
/// frame (the root's in the world) and its rotation relative to its parent.
fn emit(
    h: &Hierarchy,
    rest: &[Vector3<f64>],
    pose: &[Vector3<f64>],
    j: usize,
    global: &mut [Matrix3<f64>],
    out: &mut Vec<f64>,
) {
    let parent_rot = h.parent[j].map_or(Matrix3::identity(), |p| global[p]);
    let translation = match h.parent[j] {
        Some(p) => parent_rot.transpose() * (pose[j] - pose[p]),
        None => pose[j],
    };
    let from: Vec<Vector3<f64>> = h.children[j].iter().map(|&c| rest[c]).collect();
    let to: Vec<Vector3<f64>> = h.children[j].iter().map(|&c| pose[c] - pose[j]).collect();
    // a leaf keeps its parent's orientation
    global[j] = if from.is_empty() { parent_rot } else { best_rotation(&from, &to) };
    let local = parent_rot.transpose() * global[j];
    out.extend(translation.iter());
    out.extend(zxy_degrees(&local));
    for &c in &h.children[j] {
        emit(h, rest, pose, c, global, out);
    }
}

/// Forward kinematics of a frame's channel values (position channels in place of OFFSET, ZXY
/// intrinsic rotations): each joint's position, in BVH axes and units. The reader the tests hold
/// the writer to, beside the independent one.
pub fn forward_kinematics(h: &Hierarchy, values: &[f64]) -> Vec<Vector3<f64>> {
    let n = h.parent.len();
    let mut pos = vec![Vector3::zeros(); n];
    let mut rot = vec![Matrix3::identity(); n];
    let mut k = 0;
    fn walk(
        h: &Hierarchy,
        j: usize,
        values: &[f64],
        k: &mut usize,
        pos: &mut [Vector3<f64>],
        rot: &mut [Matrix3<f64>],
    ) {
        let v = &values[*k..*k + 6];
        *k += 6;
        let t = Vector3::new(v[0], v[1], v[2]);
        let r = |axis: Vector3<f64>, deg: f64| {
            Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), deg.to_radians()).into_inner()
        };
        let local = r(Vector3::z(), v[3]) * r(Vector3::x(), v[4]) * r(Vector3::y(), v[5]);
        match h.parent[j] {
            Some(p) => {
                pos[j] = pos[p] + rot[p] * t;
                rot[j] = rot[p] * local;
            }
            None => {
                pos[j] = t;
                rot[j] = local;
            }
        }
        for &c in &h.children[j] {
            walk(h, c, values, k, pos, rot);
        }
    }
    walk(h, h.root, values, &mut k, &mut pos, &mut rot);
    pos
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_layout_becomes_one_tree() {
        for layout in [Layout::Coco18, Layout::Body25, Layout::Coco17, Layout::Halpe26] {
            let h = hierarchy(layout);
            let roots = h.parent.iter().filter(|p| p.is_none()).count();
            assert_eq!(roots, 1, "{layout}: one root, every joint reached");
        }
        assert_eq!(Layout::Body25.spec().joints[hierarchy(Layout::Body25).root], "MidHip");
    }

    #[test]
    fn euler_angles_round_trip() {
        let r = |axis: Vector3<f64>, deg: f64| {
            Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), deg.to_radians()).into_inner()
        };
        for (z, x, y) in [(10.0, 20.0, 30.0), (-170.0, 80.0, 5.0), (0.0, -45.0, 179.0)] {
            let m = r(Vector3::z(), z) * r(Vector3::x(), x) * r(Vector3::y(), y);
            let [a, b, c] = zxy_degrees(&m);
            let back = r(Vector3::z(), a) * r(Vector3::x(), b) * r(Vector3::y(), c);
            assert!((back - m).norm() < 1e-9, "{z} {x} {y} → {a} {b} {c}");
        }
    }

    #[test]
    fn forward_kinematics_give_back_every_joint_of_every_frame() {
        let layout = Layout::Coco18;
        let body = super::super::fill::standard_body(layout);
        let mut track = Track3d::new();
        for t in 0..20 {
            let yaw = 0.2 * t as f64;
            let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
            // turning, walking, and each joint a little off the rigid body (lengths vary)
            let v = body
                .iter()
                .enumerate()
                .map(|(j, x)| {
                    let wobble = Vector3::new((j as f64 + t as f64).sin(), (j as f64 * 1.3).cos(), 0.5) * 0.01;
                    Some(rot * x + Vector3::new(0.05 * t as f64, 1.0, 0.0) + wobble)
                })
                .collect();
            track.insert(t, v);
        }
        let lengths = vec![0.3; layout.spec().limbs.len()];
        let text = bvh_text(&track, layout, &lengths, 30.0);
        let h = hierarchy(layout);
        let motion: Vec<&str> = text.lines().skip_while(|l| !l.starts_with("Frame Time")).skip(1).collect();
        assert_eq!(motion.len(), 20);
        for (t, line) in motion.iter().enumerate() {
            let values: Vec<f64> = line.split(' ').map(|v| v.parse().unwrap()).collect();
            assert_eq!(values.len(), 6 * 18);
            let fk = forward_kinematics(&h, &values);
            for (j, x) in track[&(t as i64)].iter().enumerate() {
                let e = (fk[j] - to_bvh(&x.unwrap())).norm();
                assert!(e < 0.01, "frame {t} joint {j}: {e} cm off");
            }
        }
        assert!(text.contains("ROOT Neck") && text.contains("End Site"));
    }
}
