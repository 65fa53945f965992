//! `--render`: footage of the synthetic scene, so that appearance descriptors and Lucas–Kanade have
//! real pixels. Each body is drawn from its 3D capsules (the same ones that occlude joints in the
//! detector), depth-ordered, with clothing colours and stripe textures — several people share a
//! "uniform" (the paper's hard case) — over a textured ground, with per-camera colour gain and noise.

use super::body::pose_joints;
use super::detector::project_capsules;
use super::rng::Rng;
use super::SynthScene;
use crate::geometry::undistort_pixel;
use crate::scene::{Camera, Pose};
use nalgebra::{Vector2, Vector3};

/// What a person wears.
#[derive(Debug, Clone, PartialEq)]
pub struct Look {
    pub uniform: usize,
    pub top: [f32; 3],
    pub bottom: [f32; 3],
    pub skin: [f32; 3],
    pub hair: [f32; 3],
    pub shoes: [f32; 3],
    /// Stripe period on the top in metres (0: plain).
    pub stripes: f32,
}

fn colour(rng: &mut Rng) -> [f32; 3] {
    [rng.range(0.1, 0.95) as f32, rng.range(0.1, 0.95) as f32, rng.range(0.1, 0.95) as f32]
}

/// Looks for `actors` actors in `uniforms` shared uniforms, and bystanders in their own clothes.
pub fn make_looks(rng: &mut Rng, actors: usize, bystanders: usize, uniforms: usize) -> Vec<Look> {
    let kits: Vec<([f32; 3], [f32; 3], f32)> = (0..uniforms.max(1))
        .map(|_| (colour(rng), colour(rng), if rng.chance(0.5) { rng.range(0.06, 0.18) as f32 } else { 0.0 }))
        .collect();
    (0..actors + bystanders)
        .map(|i| {
            let (uniform, (top, bottom, stripes)) = if i < actors {
                (i % kits.len(), kits[i % kits.len()])
            } else {
                (kits.len() + i, (colour(rng), colour(rng), 0.0))
            };
            let tone = rng.range(0.35, 0.95) as f32;
            let hair = rng.range(0.05, 0.6) as f32;
            Look {
                uniform,
                top,
                bottom,
                skin: [tone, tone * 0.78, tone * 0.62],
                hair: [hair, hair * 0.8, hair * 0.6],
                shoes: colour(rng).map(|c| c * 0.4),
                stripes,
            }
        })
        .collect()
}

/// A cheap deterministic hash to [0, 1) (pixel noise and ground texture).
fn hash(a: u64, b: u64, c: u64) -> f32 {
    let mut x = a.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ c.wrapping_mul(0x1656_67B1_9E37_79F9);
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 29;
    (x >> 40) as f32 / (1u64 << 24) as f32
}

/// Smooth value noise on a grid of `cell` metres.
fn value_noise(x: f64, y: f64, cell: f64, seed: u64) -> f32 {
    let (gx, gy) = (x / cell, y / cell);
    let (ix, iy) = (gx.floor(), gy.floor());
    let (fx, fy) = ((gx - ix) as f32, (gy - iy) as f32);
    let h = |dx: i64, dy: i64| hash((ix as i64 + dx) as u64, (iy as i64 + dy) as u64, seed);
    let (a, b, c, d) = (h(0, 0), h(1, 0), h(0, 1), h(1, 1));
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    a + (b - a) * sx + (c - a) * sy + (a - b - c + d) * sx * sy
}

/// The scene without people as this camera sees it at this pose: textured ground, a wall of
/// windows at the horizon, sky.
pub fn background(cam: &Camera, pose: &Pose, seed: u64) -> Vec<f32> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut img = vec![0.0f32; w * h * 3];
    let centre = pose.centre();
    let rt = pose.r.transpose();
    for y in 0..h {
        for x in 0..w {
            let n = undistort_pixel(cam, Vector2::new(x as f64 + 0.5, y as f64 + 0.5));
            let d = rt * Vector3::new(n.x, n.y, 1.0);
            let rgb = if d.z < -1e-6 {
                let s = -centre.z / d.z;
                let g = centre + d * s;
                let tiles = if ((g.x.floor() + g.y.floor()) as i64).rem_euclid(2) == 0 { 0.06 } else { 0.0 };
                let coarse = value_noise(g.x, g.y, 0.7, seed);
                let fine = value_noise(g.x, g.y, 0.09, seed + 1);
                let fade = (1.0 / (1.0 + 0.02 * s)) as f32;
                let v = 0.3 + (0.18 * coarse + 0.14 * fine + tiles) * fade;
                [v * 0.85, v, v * 0.75]
            } else {
                let az = d.y.atan2(d.x);
                let el = d.z / (d.x * d.x + d.y * d.y).sqrt();
                if el < 0.12 {
                    // a far wall with windows
                    let win = ((az * 40.0).sin() > 0.3 && ((el * 60.0).sin()) > -0.2) as i32 as f32;
                    let v = 0.55 - 0.25 * win + 0.1 * value_noise(az * 10.0, el * 10.0, 0.3, seed + 2);
                    [v, v * 0.95, v * 0.9]
                } else {
                    let v = (0.7 + 0.2 * el.min(1.0)) as f32;
                    [v * 0.8, v * 0.88, v]
                }
            };
            img[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&rgb);
        }
    }
    img
}

/// Per-camera colour response.
pub fn camera_gain(seed: u64, cam: usize) -> [f32; 3] {
    let mut r = Rng::new(seed ^ 0xC0_FFEE).fork(cam as u64);
    [r.range(0.85, 1.15) as f32, r.range(0.85, 1.15) as f32, r.range(0.85, 1.15) as f32]
}

/// The scene's shelves and pillars, in front of whatever is farther at each pixel: per pixel the
/// ray (pinhole, ignoring the lens distortion: an edge may sit a pixel or two off the detector's
/// occlusion test) enters the box at a camera depth, compared with the depth drawn there.
fn draw_occluders(
    scene: &SynthScene,
    cam: usize,
    frame: usize,
    canvas: &mut [f32],
    depth: &mut [f32],
    mut mask: Option<&mut [u16]>,
) {
    let c = &scene.cameras[cam];
    let pose = c.pose(frame);
    let (w, h) = (c.width as usize, c.height as usize);
    let (fx, fy, cx, cy) = (c.k[(0, 0)], c.k[(1, 1)], c.k[(0, 2)], c.k[(1, 2)]);
    let centre = pose.centre();
    for (i, o) in scene.occluders.iter().enumerate() {
        // the image box of its corners (all of the image when a corner is behind the camera)
        let mut bx = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        let mut behind = false;
        for k in 0..8 {
            let l = nalgebra::Vector3::new(
                if k & 1 == 0 { -o.half.x } else { o.half.x },
                if k & 2 == 0 { -o.half.y } else { o.half.y },
                if k & 4 == 0 { 0.0 } else { 2.0 * o.half.z },
            );
            let (cs, sn) = (o.yaw.cos(), o.yaw.sin());
            let x = o.centre + nalgebra::Vector3::new(cs * l.x - sn * l.y, sn * l.x + cs * l.y, l.z);
            let xc = pose.r * x + pose.t;
            if xc.z <= 0.05 {
                behind = true;
                continue;
            }
            let (u, v) = (fx * xc.x / xc.z + cx, fy * xc.y / xc.z + cy);
            bx = (bx.0.min(u), bx.1.max(u), bx.2.min(v), bx.3.max(v));
        }
        let (x0, x1, y0, y1) = if behind {
            (0, w, 0, h)
        } else {
            (
                (bx.0 - 2.0).max(0.0) as usize,
                ((bx.1 + 2.0).max(0.0) as usize).min(w),
                (bx.2 - 2.0).max(0.0) as usize,
                ((bx.3 + 2.0).max(0.0) as usize).min(h),
            )
        };
        // shelves wood-brown, pillars concrete-grey; faces shaded by which one the ray enters
        let base: [f32; 3] = if i % 2 == 0 { [0.46, 0.36, 0.26] } else { [0.58, 0.58, 0.56] };
        for y in y0..y1 {
            for x in x0..x1 {
                let d_cam = nalgebra::Vector3::new((x as f64 + 0.5 - cx) / fx, (y as f64 + 0.5 - cy) / fy, 1.0);
                // with d_cam's z = 1, the ray parameter is the camera depth
                let dir = pose.r.transpose() * d_cam;
                let Some((t, axis)) = o.entry(centre, dir) else { continue };
                let p = y * w + x;
                if (t as f32) >= depth[p] {
                    continue;
                }
                depth[p] = t as f32;
                let shade = [0.72f32, 0.86, 1.0][axis];
                for k in 0..3 {
                    canvas[p * 3 + k] = base[k] * shade;
                }
                if let Some(m) = mask.as_deref_mut() {
                    m[p] = 0;
                }
            }
        }
    }
}

/// Renders one camera frame as packed RGB8; `mask` (if given) gets 1 + the person index of the
/// nearest body at each pixel (0 = background).
pub fn render_frame(
    scene: &SynthScene,
    cam: usize,
    frame: usize,
    bg: &[f32],
    rgb: &mut [u8],
    mut mask: Option<&mut [u16]>,
) {
    let c = &scene.cameras[cam];
    let pose = c.pose(frame);
    let (w, h) = (c.width as usize, c.height as usize);
    let t = scene.starts[cam] + frame as f64 / scene.fps(cam);
    let f_px = c.k[(0, 0)] as f32;
    let mut canvas: Vec<f32> = bg.to_vec();
    // camera depth of what each pixel shows (for the occluders, drawn after the people)
    let mut depth = vec![f32::INFINITY; if scene.occluders.is_empty() { 0 } else { w * h }];
    if let Some(m) = mask.as_deref_mut() {
        m.fill(0);
    }
    // far people first, each person's far parts first
    let mut bodies: Vec<(f64, usize, Vec<super::detector::Capsule2d>)> = scene
        .people
        .iter()
        .enumerate()
        .filter(|(_, p)| p.present(t))
        .map(|(i, p)| {
            let j = pose_joints(&p.body, &p.at(t));
            let mut caps = project_capsules(c, pose, &j);
            caps.sort_by(|a, b| b.depth.total_cmp(&a.depth));
            let depth = caps.iter().map(|c| c.depth).fold(f64::INFINITY, f64::min);
            (depth, i, caps)
        })
        .filter(|b| !b.2.is_empty())
        .collect();
    bodies.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (_, pi, caps) in &bodies {
        let look = &scene.looks[*pi];
        for cap in caps {
            let r = cap.radius as f32;
            let (x0, x1) = (
                (cap.a.x.min(cap.b.x) as f32 - r).floor().max(0.0) as usize,
                ((cap.a.x.max(cap.b.x) as f32 + r).ceil() as usize).min(w),
            );
            let (y0, y1) = (
                (cap.a.y.min(cap.b.y) as f32 - r).floor().max(0.0) as usize,
                ((cap.a.y.max(cap.b.y) as f32 + r).ceil() as usize).min(h),
            );
            let (ax, ay) = (cap.a.x as f32, cap.a.y as f32);
            let (dx, dy) = ((cap.b.x - cap.a.x) as f32, (cap.b.y - cap.a.y) as f32);
            let len2 = (dx * dx + dy * dy).max(1e-6);
            let len = len2.sqrt();
            let stripe_px = look.stripes * f_px / cap.depth as f32;
            for y in y0..y1 {
                for x in x0..x1 {
                    let (px, py) = (x as f32 + 0.5 - ax, y as f32 + 0.5 - ay);
                    let s = ((px * dx + py * dy) / len2).clamp(0.0, 1.0);
                    let (ex, ey) = (px - s * dx, py - s * dy);
                    let d2 = ex * ex + ey * ey;
                    if d2 >= r * r {
                        continue;
                    }
                    let shade = 0.55 + 0.45 * (1.0 - d2 / (r * r)).sqrt();
                    let (base, pattern) = match cap.part {
                        0 | 2 => {
                            let p = if stripe_px > 1.5 {
                                0.8 + 0.2 * (std::f32::consts::TAU * s * len / stripe_px).sin()
                            } else {
                                1.0
                            };
                            (look.top, p)
                        }
                        1 => (if s > 0.55 { look.hair } else { look.skin }, 1.0),
                        3..=6 => (look.bottom, 1.0),
                        7 | 9 => (look.top, 1.0),
                        8 | 10 => (if s > 0.75 { look.skin } else { look.top }, 1.0),
                        _ => (look.shoes, 1.0),
                    };
                    let o = (y * w + x) * 3;
                    for k in 0..3 {
                        canvas[o + k] = base[k] * pattern * shade;
                    }
                    if let Some(m) = mask.as_deref_mut() {
                        m[y * w + x] = *pi as u16 + 1;
                    }
                    if let Some(z) = depth.get_mut(y * w + x) {
                        *z = cap.depth as f32;
                    }
                }
            }
        }
    }
    draw_occluders(scene, cam, frame, &mut canvas, &mut depth, mask);
    let gain = camera_gain(scene.params.seed, cam);
    let seed = scene.params.seed;
    for (i, px) in rgb.chunks_exact_mut(3).enumerate() {
        let noise = (hash(i as u64, frame as u64, seed ^ cam as u64) - 0.5) * 0.04;
        for k in 0..3 {
            px[k] = ((canvas[i * 3 + k] * gain[k] + noise).clamp(0.0, 1.0) * 255.0) as u8;
        }
    }
}
