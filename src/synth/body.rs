//! An articulated body: proportions that vary per person, and the 3D joints of a walking, running
//! or standing pose (a sinusoidal gait: thighs, knees, arm swing and torso lean follow the speed).

use super::rng::Rng;
use crate::scene::Layout;
use nalgebra::Vector3;

/// One person's proportions (metres).
#[derive(Debug, Clone)]
pub struct Body {
    pub height: f64,
    pub thigh: f64,
    pub shin: f64,
    pub upper_arm: f64,
    pub forearm: f64,
    pub shoulder_half: f64,
    pub hip_half: f64,
    /// Torso + head radius for occlusion and rendering.
    pub girth: f64,
}

impl Body {
    pub fn random(rng: &mut Rng) -> Body {
        let h = rng.range(1.55, 1.95);
        let leg = rng.range(0.94, 1.06);
        let arm = rng.range(0.94, 1.06);
        let wide = rng.range(0.9, 1.12);
        Body {
            height: h,
            thigh: 0.245 * h * leg,
            shin: 0.246 * h * leg,
            upper_arm: 0.172 * h * arm,
            forearm: 0.157 * h * arm,
            shoulder_half: 0.105 * h * wide,
            hip_half: 0.058 * h * wide,
            girth: 0.16 * wide,
        }
    }
}

/// What a person is doing at an instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseState {
    pub x: f64,
    pub y: f64,
    /// Facing direction (radians, world z up).
    pub heading: f64,
    /// Ground speed (m/s): drives stride amplitude, knee bend, arm swing and lean.
    pub speed: f64,
    /// Gait phase (radians).
    pub phase: f64,
}

/// All joints Troupe's layouts name, by name; layouts pick theirs.
pub struct Joints {
    names: Vec<&'static str>,
    pos: Vec<Vector3<f64>>,
}

impl Joints {
    pub fn get(&self, name: &str) -> Option<Vector3<f64>> {
        let key = match name {
            "Hip" => "MidHip",
            n => n,
        };
        self.names.iter().position(|n| *n == key).map(|i| self.pos[i])
    }

    /// The joints of a layout, in its order.
    pub fn for_layout(&self, layout: Layout) -> Vec<Vector3<f64>> {
        layout.spec().joints.iter().map(|j| self.get(j).unwrap_or_else(|| panic!("body has no joint {j}"))).collect()
    }
}

/// Joints of a body in a pose, in world coordinates.
pub fn pose_joints(b: &Body, s: &PoseState) -> Joints {
    let h = b.height;
    let v = s.speed.clamp(0.0, 4.0);
    let stride = if v < 0.05 { 0.0 } else { (0.22 + 0.12 * v).min(0.62) };
    let running = ((v - 1.8) / 0.8).clamp(0.0, 1.0);
    let lean = 0.03 + 0.05 * v;
    let hip_z = (b.thigh + b.shin) * (1.0 - 0.03 * running) + 0.045 * h;
    let mut names = Vec::with_capacity(27);
    let mut pos = Vec::with_capacity(27);
    let mut put = |n: &'static str, p: Vector3<f64>| {
        names.push(n);
        pos.push(p);
    };
    // torso (body frame: x forward, y left, z up)
    let torso_at = |z: f64| lean * (z - hip_z);
    let sh_z = 0.818 * h;
    let neck = Vector3::new(torso_at(0.86 * h), 0.0, 0.86 * h);
    let nose = neck + Vector3::new(0.05 * h, 0.0, 0.062 * h);
    put("Neck", neck);
    put("MidHip", Vector3::new(0.0, 0.0, hip_z));
    put("Nose", nose);
    put("Head", neck + Vector3::new(0.012 * h, 0.0, 0.135 * h));
    for (side, sign, phase) in [("L", 1.0, s.phase), ("R", -1.0, s.phase + std::f64::consts::PI)] {
        let name = |j: &str| -> &'static str {
            // the fixed set of names the layouts use
            match (side, j) {
                ("L", "Hip") => "LHip",
                ("R", "Hip") => "RHip",
                ("L", "Knee") => "LKnee",
                ("R", "Knee") => "RKnee",
                ("L", "Ankle") => "LAnkle",
                ("R", "Ankle") => "RAnkle",
                ("L", "BigToe") => "LBigToe",
                ("R", "BigToe") => "RBigToe",
                ("L", "SmallToe") => "LSmallToe",
                ("R", "SmallToe") => "RSmallToe",
                ("L", "Heel") => "LHeel",
                ("R", "Heel") => "RHeel",
                ("L", "Shoulder") => "LShoulder",
                ("R", "Shoulder") => "RShoulder",
                ("L", "Elbow") => "LElbow",
                ("R", "Elbow") => "RElbow",
                ("L", "Wrist") => "LWrist",
                ("R", "Wrist") => "RWrist",
                ("L", "Eye") => "LEye",
                ("R", "Eye") => "REye",
                ("L", "Ear") => "LEar",
                ("R", "Ear") => "REar",
                _ => unreachable!(),
            }
        };
        let hip = Vector3::new(0.0, sign * b.hip_half, hip_z);
        let theta = stride * phase.sin();
        let bend = 0.05 + (0.9 + 0.8 * running) * stride * phase.cos().max(0.0);
        let knee = hip + b.thigh * Vector3::new(theta.sin(), 0.0, -theta.cos());
        let shin_angle = theta - bend;
        let ankle = knee + b.shin * Vector3::new(shin_angle.sin(), 0.0, -shin_angle.cos());
        let foot = 0.115 * h;
        put(name("Hip"), hip);
        put(name("Knee"), knee);
        put(name("Ankle"), ankle);
        put(name("BigToe"), ankle + Vector3::new(foot, sign * 0.01, -0.035 * h));
        put(name("SmallToe"), ankle + Vector3::new(0.85 * foot, sign * 0.045, -0.035 * h));
        put(name("Heel"), ankle + Vector3::new(-0.03 * h, 0.0, -0.03 * h));
        let shoulder = Vector3::new(torso_at(sh_z), sign * b.shoulder_half, sh_z);
        let swing = -(0.5 + 0.4 * running) * stride * phase.sin();
        let elbow = shoulder + b.upper_arm * Vector3::new(swing.sin(), sign * 0.08, -swing.cos());
        let fore = swing + 0.25 + 0.3 * stride + 1.0 * running;
        let wrist = elbow + b.forearm * Vector3::new(fore.sin(), 0.0, -fore.cos());
        put(name("Shoulder"), shoulder);
        put(name("Elbow"), elbow);
        put(name("Wrist"), wrist);
        put(name("Eye"), nose + Vector3::new(-0.012 * h, sign * 0.019 * h, 0.02 * h));
        put(name("Ear"), nose + Vector3::new(-0.055 * h, sign * 0.045 * h, 0.008 * h));
    }
    let (c, sn) = (s.heading.cos(), s.heading.sin());
    for p in pos.iter_mut() {
        *p = Vector3::new(s.x + c * p.x - sn * p.y, s.y + sn * p.x + c * p.y, p.z);
    }
    Joints { names, pos }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limbs_keep_their_length_through_the_gait() {
        let b = Body::random(&mut Rng::new(3));
        let l = Layout::Coco18;
        let idx = |n: &str| l.joint_index(n).unwrap();
        let mut lengths = Vec::new();
        for k in 0..40 {
            let s =
                PoseState { x: 1.0, y: -2.0, heading: 0.3 * k as f64, speed: 0.1 * k as f64, phase: 0.7 * k as f64 };
            let j = pose_joints(&b, &s).for_layout(l);
            lengths.push(((j[idx("LKnee")] - j[idx("LHip")]).norm(), (j[idx("RWrist")] - j[idx("RElbow")]).norm()));
            // upright: the nose is above the hips, the ankles near the ground (a running swing foot lifts)
            assert!(j[idx("Nose")].z > j[idx("RHip")].z + 0.4);
            assert!(j[idx("LAnkle")].z < 0.45 && j[idx("LAnkle")].z > -0.05);
        }
        for (a, w) in &lengths {
            assert!((a - b.thigh).abs() < 1e-12 && (w - b.forearm).abs() < 1e-12);
        }
    }

    #[test]
    fn left_is_left_of_the_heading() {
        let b = Body::random(&mut Rng::new(1));
        let s = PoseState { x: 0.0, y: 0.0, heading: std::f64::consts::FRAC_PI_2, speed: 0.0, phase: 0.0 };
        let j = pose_joints(&b, &s);
        // facing +y, the left side is −x
        assert!(j.get("LShoulder").unwrap().x < 0.0 && j.get("RShoulder").unwrap().x > 0.0);
        assert!(j.get("Nose").unwrap().y > 0.0);
    }
}
