//! The built-in pose-guided appearance descriptor: no model needed, so every scene with pixels has
//! one on a fresh machine. In the spirit of the paper's keypoint-heatmap input, colour and texture
//! statistics are pooled over the body parts the keypoints define (head, torso, upper/lower arms and
//! legs, both sides): per part a saturation-weighted hue histogram, a brightness histogram, the mean
//! colour and the gradient energy, each part normalised, the whole unit-norm.

use crate::scene::{Detection, Layout};

/// Detections with fewer keypoints get no descriptor (paper §5.1).
pub const MIN_KEYPOINTS: usize = 9;

const HUE_BINS: usize = 8;
const VALUE_BINS: usize = 3;
/// Per part: hue histogram, value histogram, mean r g b, gradient energy.
const PART_DIMS: usize = HUE_BINS + VALUE_BINS + 3 + 1;

/// Body parts as joint-name segments and their half-width as a share of the person's height.
const PARTS: [(&str, &str, f32); 10] = [
    ("Nose", "Neck", 0.06),
    ("Neck", "MidHip", 0.1),
    ("LShoulder", "LElbow", 0.035),
    ("LElbow", "LWrist", 0.03),
    ("RShoulder", "RElbow", 0.035),
    ("RElbow", "RWrist", 0.03),
    ("LHip", "LKnee", 0.045),
    ("LKnee", "LAnkle", 0.035),
    ("RHip", "RKnee", 0.045),
    ("RKnee", "RAnkle", 0.035),
];

pub const DIMS: usize = PARTS.len() * PART_DIMS;

/// A joint's pixel by name, with layouts' stand-ins (COCO-17 has no Neck or MidHip: mid-shoulders, mid-hips).
fn joint(layout: Layout, d: &Detection, name: &str) -> Option<(f32, f32)> {
    let get = |n: &str| {
        layout.joint_index(n).and_then(|i| d.keypoints.get(i)).filter(|k| k.visible() && k.c > 0.2).map(|k| (k.x, k.y))
    };
    let mid = |a: &str, b: &str| Some(((get(a)?.0 + get(b)?.0) / 2.0, (get(a)?.1 + get(b)?.1) / 2.0));
    match name {
        "Neck" => get("Neck").or_else(|| mid("LShoulder", "RShoulder")),
        "MidHip" => get("MidHip").or_else(|| get("Hip")).or_else(|| mid("LHip", "RHip")),
        n => get(n),
    }
}

fn hsv(r: f32, g: f32, b: f32) -> (f32, f32, f32) {
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let c = max - min;
    let h = if c < 1e-6 {
        0.0
    } else if max == r {
        ((g - b) / c).rem_euclid(6.0)
    } else if max == g {
        (b - r) / c + 2.0
    } else {
        (r - g) / c + 4.0
    } / 6.0;
    (h, if max > 0.0 { c / max } else { 0.0 }, max)
}

/// The descriptor of one detection in a packed RGB8 frame, `None` with too few keypoints.
pub fn describe(layout: Layout, d: &Detection, rgb: &[u8], w: usize, h: usize) -> Option<Vec<f32>> {
    if d.visible_count() < MIN_KEYPOINTS {
        return None;
    }
    let b = d.bbox()?;
    let height = b.height().max(b.width()).max(20.0);
    let px = |x: f32, y: f32| -> Option<(f32, f32, f32)> {
        let (xi, yi) = (x as isize, y as isize);
        (xi >= 0 && yi >= 0 && (xi as usize) < w && (yi as usize) < h).then(|| {
            let i = (yi as usize * w + xi as usize) * 3;
            (rgb[i] as f32 / 255.0, rgb[i + 1] as f32 / 255.0, rgb[i + 2] as f32 / 255.0)
        })
    };
    let mut out = vec![0.0f32; DIMS];
    let mut any = false;
    for (k, (ja, jb, half)) in PARTS.iter().enumerate() {
        let (Some(a), Some(bp)) = (joint(layout, d, ja), joint(layout, d, jb)) else { continue };
        let (dx, dy) = (bp.0 - a.0, bp.1 - a.1);
        let len = (dx * dx + dy * dy).sqrt().max(1.0);
        let (nx, ny) = (-dy / len, dx / len);
        let hw = half * height;
        let f = &mut out[k * PART_DIMS..(k + 1) * PART_DIMS];
        let mut n = 0.0f32;
        // a grid of samples along the segment and across it (the inner 80 % of its length)
        let steps_l = ((len / 2.0) as usize).clamp(4, 24);
        let steps_w = ((2.0 * hw / 2.0) as usize).clamp(2, 10);
        for i in 0..steps_l {
            let t = 0.1 + 0.8 * (i as f32 + 0.5) / steps_l as f32;
            for j in 0..steps_w {
                let s = (j as f32 + 0.5) / steps_w as f32 * 2.0 - 1.0;
                let (x, y) = (a.0 + dx * t + nx * s * hw, a.1 + dy * t + ny * s * hw);
                let Some((r, g, bb)) = px(x, y) else { continue };
                let (hue, sat, val) = hsv(r, g, bb);
                let hb = ((hue * HUE_BINS as f32) as usize).min(HUE_BINS - 1);
                f[hb] += sat;
                f[HUE_BINS + ((val * VALUE_BINS as f32) as usize).min(VALUE_BINS - 1)] += 1.0;
                f[HUE_BINS + VALUE_BINS] += r;
                f[HUE_BINS + VALUE_BINS + 1] += g;
                f[HUE_BINS + VALUE_BINS + 2] += bb;
                if let (Some(p1), Some(p2)) = (px(x + 1.0, y), px(x, y + 1.0)) {
                    let gx = (p1.0 + p1.1 + p1.2) - (r + g + bb);
                    let gy = (p2.0 + p2.1 + p2.2) - (r + g + bb);
                    f[PART_DIMS - 1] += (gx * gx + gy * gy).sqrt();
                }
                n += 1.0;
            }
        }
        if n > 0.0 {
            for v in f.iter_mut() {
                *v /= n;
            }
            let norm = f.iter().map(|v| v * v).sum::<f32>().sqrt();
            if norm > 0.0 {
                f.iter_mut().for_each(|v| *v /= norm);
                any = true;
            }
        }
    }
    if !any {
        return None;
    }
    let norm = out.iter().map(|v| v * v).sum::<f32>().sqrt();
    out.iter_mut().for_each(|v| *v /= norm);
    Some(out)
}
