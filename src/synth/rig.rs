//! The camera rig: hand-held cameras around the area, looking at it; moving ones pan and sway.

use super::rng::Rng;
use crate::geometry::look_at;
use crate::scene::{Camera, Distortion, Extrinsics};
use nalgebra::{Matrix3, Vector3};
use std::f64::consts::TAU;

pub struct RigParams {
    pub cameras: usize,
    pub width: u32,
    pub height: u32,
    pub area_radius: f64,
    pub moving: bool,
}

/// Cameras evenly around the area (with jitter), at hand-held heights, with per-camera lenses.
/// `frames[c]` and `fps[c]` size the per-frame poses of moving cameras.
pub fn make_rig(rng: &mut Rng, p: &RigParams, frames: &[usize], fps: &[f64]) -> Vec<Camera> {
    let ring = p.area_radius + 2.5;
    (0..p.cameras)
        .map(|i| {
            let a = TAU * i as f64 / p.cameras as f64 + rng.range(-0.12, 0.12);
            let centre = Vector3::new(ring * a.cos(), ring * a.sin(), rng.range(1.4, 1.8));
            let target = Vector3::new(rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), rng.range(0.8, 1.1));
            let roll = rng.range(-0.03, 0.03);
            let hfov = rng.range(68.0f64, 78.0).to_radians();
            let f = p.width as f64 / 2.0 / (hfov / 2.0).tan();
            let k = Matrix3::new(
                f,
                0.0,
                p.width as f64 / 2.0 + rng.range(-4.0, 4.0),
                0.0,
                f * rng.range(0.998, 1.002),
                p.height as f64 / 2.0 + rng.range(-4.0, 4.0),
                0.0,
                0.0,
                1.0,
            );
            let distortion =
                Distortion { coeffs: [rng.range(-0.06, 0.02), rng.range(-0.01, 0.02), 0.0, 0.0, 0.0], fisheye: false };
            let extrinsics = if p.moving {
                // a hand-held operator: slow pans, a little tilt, body sway
                let (pan_amp, pan_hz, pan_ph) = (rng.range(0.05, 0.14), rng.range(0.04, 0.12), rng.range(0.0, TAU));
                let (tilt_amp, tilt_hz) = (rng.range(0.01, 0.03), rng.range(0.1, 0.3));
                let (sway, sway_hz) = (rng.range(0.01, 0.04), rng.range(0.3, 0.9));
                let poses = (0..frames[i])
                    .map(|f| {
                        let t = f as f64 / fps[i];
                        let pan = pan_amp * (TAU * pan_hz * t + pan_ph).sin();
                        let tilt = tilt_amp * (TAU * tilt_hz * t).sin();
                        let c = centre
                            + Vector3::new(
                                sway * (TAU * sway_hz * t).sin(),
                                sway * (TAU * sway_hz * 0.7 * t).cos(),
                                0.3 * sway * (TAU * 2.0 * sway_hz * t).sin(),
                            );
                        let dir = target - centre;
                        let (cs, sn) = (pan.cos(), pan.sin());
                        let panned =
                            Vector3::new(cs * dir.x - sn * dir.y, sn * dir.x + cs * dir.y, dir.z + tilt * dir.norm());
                        look_at(c, c + panned, roll)
                    })
                    .collect();
                Extrinsics::PerFrame(poses)
            } else {
                Extrinsics::Static(look_at(centre, target, roll))
            };
            Camera {
                name: format!("cam{:02}", i + 1),
                width: p.width,
                height: p.height,
                fps: Some(fps[i]),
                k,
                distortion,
                extrinsics,
                calibrated: true,
            }
        })
        .collect()
}
