//! Difference-of-Gaussian feature points inside a detection's box: the extrema of (G₁ − G₂)·I, the
//! blob detector under SIFT, as points with texture around them that Lucas–Kanade can follow.

use super::pyramid::Grey;
use crate::scene::BBox;

/// Up to `max` DoG extrema inside `b` (strongest first, at least 3 px apart), in image pixels.
pub fn dog_points(img: &Grey, b: &BBox, max: usize, threshold: f32) -> Vec<(f32, f32)> {
    let margin = 4usize;
    let x0 = (b.left.max(0.0) as usize).saturating_sub(margin);
    let y0 = (b.top.max(0.0) as usize).saturating_sub(margin);
    let (x1, y1) = ((b.right.max(0.0) as usize + margin).min(img.w), (b.bottom.max(0.0) as usize + margin).min(img.h));
    if x1 <= x0 + 8 || y1 <= y0 + 8 {
        return Vec::new();
    }
    let crop = img.crop(x0, y0, x1, y1);
    let g1 = crop.blur();
    let g2 = g1.blur().blur();
    let dog: Vec<f32> = g1.px.iter().zip(&g2.px).map(|(a, b)| a - b).collect();
    let (w, h) = (crop.w, crop.h);
    let mut cands = Vec::new();
    for y in margin..h - margin {
        for x in margin..w - margin {
            let v = dog[y * w + x];
            if v.abs() < threshold {
                continue;
            }
            let mut extreme = true;
            'n: for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    if dx == 0 && dy == 0 {
                        continue;
                    }
                    let u = dog[(y as isize + dy) as usize * w + (x as isize + dx) as usize];
                    if (v > 0.0 && u >= v) || (v < 0.0 && u <= v) {
                        extreme = false;
                        break 'n;
                    }
                }
            }
            let (ix, iy) = ((x + x0) as f32, (y + y0) as f32);
            if extreme && b.contains(ix, iy) {
                cands.push((v.abs(), ix, iy));
            }
        }
    }
    cands.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut out: Vec<(f32, f32)> = Vec::with_capacity(max);
    for (_, x, y) in cands {
        if out.iter().all(|(ox, oy)| (ox - x).powi(2) + (oy - y).powi(2) >= 9.0) {
            out.push((x, y));
            if out.len() == max {
                break;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_blobs_inside_the_box_only() {
        let (w, h) = (120, 80);
        let mut px = vec![50.0f32; w * h];
        // two bright dots inside the box, one outside
        for &(cx, cy) in &[(30usize, 30usize), (50, 40), (100, 40)] {
            for y in cy - 1..=cy + 1 {
                for x in cx - 1..=cx + 1 {
                    px[y * w + x] = 200.0;
                }
            }
        }
        let img = Grey { w, h, px };
        let b = BBox { left: 10.0, top: 10.0, right: 70.0, bottom: 70.0 };
        let pts = dog_points(&img, &b, 10, 2.0);
        assert!(pts.iter().any(|p| (p.0 - 30.0).abs() < 1.5 && (p.1 - 30.0).abs() < 1.5), "{pts:?}");
        assert!(pts.iter().any(|p| (p.0 - 50.0).abs() < 1.5 && (p.1 - 40.0).abs() < 1.5), "{pts:?}");
        assert!(pts.iter().all(|p| b.contains(p.0, p.1)));
    }
}
