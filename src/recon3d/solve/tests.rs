use super::*;
use crate::geometry::project;
use crate::scene::{Distortion, Extrinsics};
use nalgebra::Matrix3;

fn cams() -> Vec<Camera> {
    (0..4)
        .map(|i| {
            let a = i as f64 * std::f64::consts::FRAC_PI_2 + 0.3;
            let c = Vector3::new(5.0 * a.cos(), 5.0 * a.sin(), 1.6);
            Camera {
                name: format!("c{i}"),
                width: 960,
                height: 540,
                fps: Some(30.0),
                k: Matrix3::new(700.0, 0.0, 480.0, 0.0, 700.0, 270.0, 0.0, 0.0, 1.0),
                distortion: Distortion { coeffs: [-0.05, 0.01, 0.0, 0.0, 0.0], fisheye: false },
                extrinsics: Extrinsics::Static(crate::geometry::look_at(c, Vector3::new(0.0, 0.0, 1.0), 0.0)),
                calibrated: true,
            }
        })
        .collect()
}

/// A symmetric standing COCO-18 skeleton (constant limb lengths, equal left and right).
fn skeleton(shift: Vector3<f64>) -> Vec<Vector3<f64>> {
    let b = crate::synth::Body {
        height: 1.75,
        thigh: 0.43,
        shin: 0.43,
        upper_arm: 0.3,
        forearm: 0.27,
        shoulder_half: 0.18,
        hip_half: 0.1,
        girth: 0.16,
    };
    let s = crate::synth::PoseState { x: shift.x, y: shift.y, heading: 0.4, speed: 0.0, phase: 0.0 };
    crate::synth::pose_joints(&b, &s).for_layout(Layout::Coco18)
}

fn problem<'a>(cams: &'a [Camera], frames: i64, noise: f64, init_error: f64) -> (Problem<'a>, Vec<Vec<Vector3<f64>>>) {
    let mut rng = crate::synth::Rng::new(5);
    let truth: Vec<Vec<Vector3<f64>>> = (0..frames).map(|_| skeleton(Vector3::zeros())).collect();
    let mut init = Track3d::new();
    for (t, joints) in truth.iter().enumerate() {
        init.insert(
            t as i64,
            joints
                .iter()
                .map(|x| Some(x + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * init_error))
                .collect(),
        );
    }
    let mut p = Problem::new(Layout::Coco18, &init, 30.0, 10);
    for (t, joints) in truth.iter().enumerate() {
        for (j, x) in joints.iter().enumerate() {
            for c in cams {
                let px = project(c, 0, *x).unwrap() + Vector2::new(rng.normal(), rng.normal()) * noise;
                p.observations.push(Observation {
                    var: p.vars[&(t as i64, j)],
                    camera: c,
                    frame: 0,
                    pixel: px,
                    weight: 1.0,
                });
            }
        }
    }
    (p, truth)
}

#[test]
fn recovers_a_known_skeleton_from_exact_projections() {
    let cams = cams();
    let (mut p, truth) = problem(&cams, 5, 0.0, 0.03);
    let history = p.solve(&SolveParams { iterations: 50, ..Default::default() });
    assert!(history.windows(2).all(|w| w[1] <= w[0]), "energy never rises: {history:?}");
    let track = p.track();
    let err = track
        .iter()
        .flat_map(|(t, v)| v.iter().zip(&truth[*t as usize]).map(|(a, b)| (a.unwrap() - b).norm()))
        .fold(0.0, f64::max);
    assert!(err < 1e-6, "max joint error {err}");
}

#[test]
fn the_jacobian_matches_finite_differences() {
    let cams = cams();
    let (mut p, _) = problem(&cams, 4, 2.0, 0.05);
    // E is the robust cost itself, so its finite differences check the IRLS-weighted gradient too
    let sp = SolveParams::default();
    let g = p.gradient(&sp);
    let h = 1e-6;
    for &i in &[0usize, 7, 31, 100, 3 * p.x.len() + 2] {
        let bump = |p: &mut Problem, d: f64| {
            if i < 3 * p.x.len() {
                p.x[i / 3][i % 3] += d;
            } else {
                p.lengths[i - 3 * p.x.len()] += d;
            }
        };
        bump(&mut p, h);
        let up = p.energy(&sp);
        bump(&mut p, -2.0 * h);
        let down = p.energy(&sp);
        bump(&mut p, h);
        let fd = (up - down) / (2.0 * h);
        assert!((fd - g[i]).abs() <= 1e-3 * fd.abs().max(1.0), "parameter {i}: analytic {} vs numeric {fd}", g[i]);
    }
}

#[test]
fn one_camera_for_a_stretch_does_not_blow_up() {
    let cams = cams();
    let (mut p, truth) = problem(&cams, 30, 2.0, 0.02);
    // frames 10–19 are seen by the first camera only
    let first: *const Camera = &cams[0];
    let keep: std::collections::HashSet<usize> =
        p.vars.iter().filter(|((t, _), _)| (10..20).contains(t)).map(|(_, v)| *v).collect();
    p.observations.retain(|o| !keep.contains(&o.var) || std::ptr::eq(o.camera, first));
    p.solve(&SolveParams::default());
    let track = p.track();
    let spec = Layout::Coco18.spec();
    for t in 10..20 {
        let v = &track[&t];
        for (j, x) in v.iter().enumerate() {
            assert!((x.unwrap() - truth[t as usize][j]).norm() < 0.25, "frame {t} joint {j} far off");
        }
        for (q, &(a, b)) in spec.limbs.iter().enumerate() {
            let l = (v[a].unwrap() - v[b].unwrap()).norm();
            assert!((l - p.lengths[q]).abs() < 0.03, "frame {t} limb {q}: {l} vs {}", p.lengths[q]);
        }
    }
}

#[test]
fn a_torso_seen_by_one_camera_keeps_its_measured_shape() {
    let cams = cams();
    let (mut p, truth) = problem(&cams, 12, 1.0, 0.0);
    let j = |n: &str| Layout::Coco18.joint_index(n).unwrap();
    let (ls, rs, lh, rh) = (j("LShoulder"), j("RShoulder"), j("LHip"), j("RHip"));
    // the rigid pairs are this person's own measured distances
    let width = (truth[0][ls] - truth[0][rs]).norm();
    let measured = p.rigid.iter().find(|r| (r.0, r.1) == (ls, rs)).expect("shoulder width measured");
    assert!((measured.2 - width).abs() < 0.01, "shoulder width {} vs {width}", measured.2);
    // frames 4–7: one camera sees the person, and the right shoulder and hip start 25 cm off
    // along that camera's ray (a wrong depth, which the one view cannot see and a limb's length
    // from the neck allows); no motion term to pull them back from the frames around
    let first: *const Camera = &cams[0];
    let stretch: std::collections::HashSet<usize> =
        p.vars.iter().filter(|((t, _), _)| (4..8).contains(t)).map(|(_, v)| *v).collect();
    p.observations.retain(|o| !stretch.contains(&o.var) || std::ptr::eq(o.camera, first));
    let centre = cams[0].pose(0).centre();
    for t in 4..8 {
        for k in [rs, rh] {
            let v = p.vars[&(t, k)];
            let ray = (p.x[v] - centre).normalize();
            p.x[v] -= ray * 0.25;
        }
    }
    p.solve(&SolveParams { sigma_motion: f64::INFINITY, ..Default::default() });
    let track = p.track();
    for t in 4..8usize {
        let (v, want) = (&track[&(t as i64)], &truth[t]);
        for (a, b) in [(ls, rs), (lh, rh), (ls, rh), (rs, lh)] {
            let (got, true_d) = ((v[a].unwrap() - v[b].unwrap()).norm(), (want[a] - want[b]).norm());
            assert!((got - true_d).abs() < 0.02, "frame {t}: joints {a}–{b} {got:.3} m apart, truly {true_d:.3}");
        }
    }
}

#[test]
fn limb_and_motion_terms_steady_noisy_skeletons() {
    let cams = cams();
    let (mut p, truth) = problem(&cams, 30, 3.0, 0.0);
    // per-frame least squares alone: only the image term
    let image_only = SolveParams { sigma_limb: 1e6, sigma_symmetry: 1e6, sigma_motion: 1e6, ..Default::default() };
    let (mut q, _) = problem(&cams, 30, 3.0, 0.0);
    q.solve(&image_only);
    p.solve(&SolveParams::default());
    let jitter = |tr: &Track3d| -> f64 {
        let spec = Layout::Coco18.spec();
        let mut dev = 0.0;
        for &(a, b) in &spec.limbs {
            let l: Vec<f64> = tr.values().map(|v| (v[a].unwrap() - v[b].unwrap()).norm()).collect();
            let m = l.iter().sum::<f64>() / l.len() as f64;
            dev += (l.iter().map(|x| (x - m).powi(2)).sum::<f64>() / l.len() as f64).sqrt();
        }
        dev / spec.limbs.len() as f64
    };
    let (with, without) = (jitter(&p.track()), jitter(&q.track()));
    assert!(with < 0.5 * without, "bone jitter {with} with the priors vs {without} without");
    let err = |tr: &Track3d| {
        tr.iter()
            .flat_map(|(t, v)| v.iter().zip(&truth[*t as usize]).map(|(a, b)| (a.unwrap() - b).norm()))
            .sum::<f64>()
    };
    assert!(err(&p.track()) < err(&q.track()));
}
