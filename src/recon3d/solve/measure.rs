//! What the solve measures of a person from their per-frame triangulation before solving: each
//! limb's median length, each rigid pair's median distance and spread.

use crate::recon3d::Track3d;
use crate::scene::Layout;
use nalgebra::Vector3;

/// Each limb's median length over the frames where both its ends were triangulated (0.3 m if never).
pub(super) fn median_lengths(layout: Layout, init: &Track3d) -> Vec<f64> {
    (0..layout.spec().limbs.len())
        .map(|q| median_length(layout, init.values().map(|v| v.as_slice()), q).unwrap_or(0.3))
        .collect()
}

pub(super) fn median_length<'v>(
    layout: Layout,
    frames: impl Iterator<Item = &'v [Option<Vector3<f64>>]>,
    q: usize,
) -> Option<f64> {
    let (a, b) = layout.spec().limbs[q];
    let mut l: Vec<f64> = frames.filter_map(|v| Some((v[a]? - v[b]?).norm())).collect();
    l.sort_by(f64::total_cmp);
    l.get(l.len() / 2).copied()
}

/// Each rigid pair's median distance and robust spread (1.4826 × the median absolute deviation)
/// over the frames where both its ends were triangulated; pairs seen in fewer than three are left out.
pub(super) fn measured_rigid(layout: Layout, init: &Track3d) -> Vec<(usize, usize, f64, f64)> {
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    layout
        .spec()
        .rigid
        .iter()
        .filter_map(|&(a, b)| {
            let mut d: Vec<f64> = init.values().filter_map(|v| Some((v[a]? - v[b]?).norm())).collect();
            if d.len() < 3 {
                return None;
            }
            let m = median(&mut d);
            let mut dev: Vec<f64> = d.iter().map(|x| (x - m).abs()).collect();
            Some((a, b, m, 1.4826 * median(&mut dev)))
        })
        .collect()
}
