//! Pyramidal Lucas–Kanade point tracking (Bouguet's formulation: per level, iterate the 2×2 normal
//! equations of the window's brightness constancy), forward and backward: a point whose
//! forward-backward error exceeds a threshold does not vote.

use super::pyramid::Level;

#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct LkParams {
    /// Half window (the window is (2r+1)²).
    pub radius: usize,
    pub iterations: usize,
    /// Stop when the update is below this (px).
    pub epsilon: f32,
    /// Largest forward-backward error (px) of a point that votes.
    pub max_fb_error: f32,
    /// Smallest eigenvalue of the structure tensor (per pixel) of a trackable window.
    pub min_eigen: f32,
}

impl Default for LkParams {
    fn default() -> Self {
        LkParams { radius: 5, iterations: 10, epsilon: 0.02, max_fb_error: 1.0, min_eigen: 1e-3 }
    }
}

/// Tracks one point from pyramid `a` to pyramid `b`; `None` when the window is flat or leaves the image.
pub fn track_point(a: &[Level], b: &[Level], x: f32, y: f32, p: &LkParams) -> Option<(f32, f32)> {
    let levels = a.len().min(b.len());
    let mut g = (0.0f32, 0.0f32); // the guess, at the current level's scale
    let r = p.radius as isize;
    for l in (0..levels).rev() {
        let scale = (1u32 << l) as f32;
        let (px, py) = (x / scale, y / scale);
        let (la, lb) = (&a[l], &b[l]);
        // structure tensor of the window in a
        let (mut gxx, mut gxy, mut gyy) = (0.0f32, 0.0f32, 0.0f32);
        let n = ((2 * r + 1) * (2 * r + 1)) as f32;
        let mut patch = Vec::with_capacity(n as usize);
        for dy in -r..=r {
            for dx in -r..=r {
                let (sx, sy) = (px + dx as f32, py + dy as f32);
                let (ix, iy) = (la.gx.sample(sx, sy), la.gy.sample(sx, sy));
                gxx += ix * ix;
                gxy += ix * iy;
                gyy += iy * iy;
                patch.push((la.img.sample(sx, sy), ix, iy));
            }
        }
        let det = gxx * gyy - gxy * gxy;
        let tr = gxx + gyy;
        let min_eig = 0.5 * (tr - ((gxx - gyy).powi(2) + 4.0 * gxy * gxy).sqrt()) / n;
        if min_eig < p.min_eigen || det.abs() < 1e-9 {
            return None;
        }
        let mut v = (0.0f32, 0.0f32);
        for _ in 0..p.iterations {
            let (mut bx, mut by) = (0.0f32, 0.0f32);
            let mut k = 0;
            for dy in -r..=r {
                for dx in -r..=r {
                    let (ia, ix, iy) = patch[k];
                    k += 1;
                    let ib = lb.img.sample(px + dx as f32 + g.0 + v.0, py + dy as f32 + g.1 + v.1);
                    let e = ia - ib;
                    bx += e * ix;
                    by += e * iy;
                }
            }
            let step = ((gyy * bx - gxy * by) / det, (gxx * by - gxy * bx) / det);
            v.0 += step.0;
            v.1 += step.1;
            if step.0.abs() < p.epsilon && step.1.abs() < p.epsilon {
                break;
            }
        }
        g = if l > 0 { (2.0 * (g.0 + v.0), 2.0 * (g.1 + v.1)) } else { (g.0 + v.0, g.1 + v.1) };
    }
    let (nx, ny) = (x + g.0, y + g.1);
    let (w, h) = (b[0].img.w as f32, b[0].img.h as f32);
    (nx.is_finite() && ny.is_finite() && nx >= 0.0 && ny >= 0.0 && nx < w && ny < h).then_some((nx, ny))
}

/// Forward then backward; the forward result when it comes back within `max_fb_error`.
pub fn track_bidirectional(a: &[Level], b: &[Level], x: f32, y: f32, p: &LkParams) -> Option<(f32, f32)> {
    let (fx, fy) = track_point(a, b, x, y, p)?;
    let (bx, by) = track_point(b, a, fx, fy, p)?;
    (((bx - x).powi(2) + (by - y).powi(2)).sqrt() <= p.max_fb_error).then_some((fx, fy))
}

#[cfg(test)]
mod tests {
    use super::super::pyramid::{pyramid, Grey};
    use super::*;

    fn textured(w: usize, h: usize, shift: (f32, f32)) -> Grey {
        // smooth texture sampled at (x − shift): the image moved by +shift
        let f = |x: f32, y: f32| {
            100.0
                + 40.0 * (0.21 * x).sin() * (0.17 * y).cos()
                + 30.0 * (0.05 * x + 0.08 * y).sin()
                + 20.0 * (0.33 * y - 0.1 * x).cos()
        };
        let px = (0..w * h).map(|i| f((i % w) as f32 - shift.0, (i / w) as f32 - shift.1)).collect();
        Grey { w, h, px }
    }

    #[test]
    fn recovers_a_known_subpixel_shift() {
        let a = pyramid(&textured(160, 120, (0.0, 0.0)), 3);
        let b = pyramid(&textured(160, 120, (3.4, -1.7)), 3);
        for (x, y) in [(60.0, 50.0), (80.0, 70.0), (100.0, 40.0)] {
            let (nx, ny) = track_bidirectional(&a, &b, x, y, &LkParams::default()).expect("tracked");
            assert!((nx - x - 3.4).abs() < 0.05 && (ny - y + 1.7).abs() < 0.05, "({x},{y}) -> ({nx},{ny})");
        }
    }

    #[test]
    fn forward_backward_rejects_an_occluded_point() {
        let a0 = textured(160, 120, (0.0, 0.0));
        let mut b0 = textured(160, 120, (2.0, 0.0));
        // an occluder with its own texture covers the point's destination in the second frame
        for y in 40..80 {
            for x in 70..110 {
                b0.px[y * 160 + x] = 60.0 + 50.0 * ((x * 7 + y * 13) % 11) as f32 / 11.0;
            }
        }
        let (a, b) = (pyramid(&a0, 3), pyramid(&b0, 3));
        assert!(track_bidirectional(&a, &b, 88.0, 60.0, &LkParams::default()).is_none());
        // a point away from the occluder still tracks
        assert!(track_bidirectional(&a, &b, 30.0, 60.0, &LkParams::default()).is_some());
    }
}
