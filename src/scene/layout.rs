//! Skeleton layouts as data: joint names in file order, limbs, and left/right pairs derived from
//! the names. Joint names follow OpenPose / Pose2Sim (`RShoulder`, `LKnee`, …).

use std::fmt;
use std::sync::OnceLock;

/// The keypoint layouts Troupe reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Layout {
    /// OpenPose BODY_25.
    #[serde(rename = "BODY_25")]
    Body25,
    /// OpenPose COCO (18 joints, with Neck) — the paper's layout.
    #[serde(rename = "COCO_18")]
    Coco18,
    /// MS-COCO 17 keypoints (MoveNet, YOLO-pose, RTMO).
    #[serde(rename = "COCO_17")]
    Coco17,
    /// Halpe 26 (AlphaPose, RTMPose body26).
    #[serde(rename = "HALPE_26")]
    Halpe26,
}

/// Joints and limbs of one layout, with indices resolved.
#[derive(Debug)]
pub struct LayoutSpec {
    pub name: &'static str,
    pub joints: &'static [&'static str],
    /// Limbs as joint index pairs.
    pub limbs: Vec<(usize, usize)>,
    /// Left/right joint pairs (`LKnee` ↔ `RKnee`).
    pub mirror_joints: Vec<(usize, usize)>,
    /// Left/right limb pairs, as indices into `limbs` (for the symmetry term).
    pub mirror_limbs: Vec<(usize, usize)>,
    /// Joint pairs that are not limbs but keep their distance on a body: across the torso (shoulder
    /// and hip widths, shoulder to hip) and the head (ear to ear, eye to eye, nose to ear). With
    /// the limbs they make the torso and the head near-rigid, so that one view of them fixes their
    /// depth (a rigid body's pose from one view) where the kinematic tree alone leaves it free.
    pub rigid: Vec<(usize, usize)>,
}

/// The candidate rigid pairs by name; a layout keeps those whose joints it has and that are not
/// already limbs.
const RIGID_PAIRS: &[(&str, &str)] = &[
    ("LShoulder", "RShoulder"),
    ("LHip", "RHip"),
    ("LShoulder", "LHip"),
    ("RShoulder", "RHip"),
    ("LShoulder", "RHip"),
    ("RShoulder", "LHip"),
    ("LEar", "REar"),
    ("LEye", "REye"),
    ("Nose", "LEar"),
    ("Nose", "REar"),
];

const BODY_25: &[&str] = &[
    "Nose",
    "Neck",
    "RShoulder",
    "RElbow",
    "RWrist",
    "LShoulder",
    "LElbow",
    "LWrist",
    "MidHip",
    "RHip",
    "RKnee",
    "RAnkle",
    "LHip",
    "LKnee",
    "LAnkle",
    "REye",
    "LEye",
    "REar",
    "LEar",
    "LBigToe",
    "LSmallToe",
    "LHeel",
    "RBigToe",
    "RSmallToe",
    "RHeel",
];
const BODY_25_LIMBS: &[(&str, &str)] = &[
    ("Neck", "MidHip"),
    ("Neck", "RShoulder"),
    ("Neck", "LShoulder"),
    ("RShoulder", "RElbow"),
    ("RElbow", "RWrist"),
    ("LShoulder", "LElbow"),
    ("LElbow", "LWrist"),
    ("MidHip", "RHip"),
    ("RHip", "RKnee"),
    ("RKnee", "RAnkle"),
    ("MidHip", "LHip"),
    ("LHip", "LKnee"),
    ("LKnee", "LAnkle"),
    ("Neck", "Nose"),
    ("Nose", "REye"),
    ("REye", "REar"),
    ("Nose", "LEye"),
    ("LEye", "LEar"),
    ("LAnkle", "LBigToe"),
    ("LBigToe", "LSmallToe"),
    ("LAnkle", "LHeel"),
    ("RAnkle", "RBigToe"),
    ("RBigToe", "RSmallToe"),
    ("RAnkle", "RHeel"),
];

const COCO_18: &[&str] = &[
    "Nose",
    "Neck",
    "RShoulder",
    "RElbow",
    "RWrist",
    "LShoulder",
    "LElbow",
    "LWrist",
    "RHip",
    "RKnee",
    "RAnkle",
    "LHip",
    "LKnee",
    "LAnkle",
    "REye",
    "LEye",
    "REar",
    "LEar",
];
const COCO_18_LIMBS: &[(&str, &str)] = &[
    ("Neck", "RShoulder"),
    ("Neck", "LShoulder"),
    ("RShoulder", "RElbow"),
    ("RElbow", "RWrist"),
    ("LShoulder", "LElbow"),
    ("LElbow", "LWrist"),
    ("Neck", "RHip"),
    ("RHip", "RKnee"),
    ("RKnee", "RAnkle"),
    ("Neck", "LHip"),
    ("LHip", "LKnee"),
    ("LKnee", "LAnkle"),
    ("Neck", "Nose"),
    ("Nose", "REye"),
    ("REye", "REar"),
    ("Nose", "LEye"),
    ("LEye", "LEar"),
];

const COCO_17: &[&str] = &[
    "Nose",
    "LEye",
    "REye",
    "LEar",
    "REar",
    "LShoulder",
    "RShoulder",
    "LElbow",
    "RElbow",
    "LWrist",
    "RWrist",
    "LHip",
    "RHip",
    "LKnee",
    "RKnee",
    "LAnkle",
    "RAnkle",
];
const COCO_17_LIMBS: &[(&str, &str)] = &[
    ("LAnkle", "LKnee"),
    ("LKnee", "LHip"),
    ("RAnkle", "RKnee"),
    ("RKnee", "RHip"),
    ("LHip", "RHip"),
    ("LShoulder", "LHip"),
    ("RShoulder", "RHip"),
    ("LShoulder", "RShoulder"),
    ("LShoulder", "LElbow"),
    ("RShoulder", "RElbow"),
    ("LElbow", "LWrist"),
    ("RElbow", "RWrist"),
    ("LEye", "REye"),
    ("Nose", "LEye"),
    ("Nose", "REye"),
    ("LEye", "LEar"),
    ("REye", "REar"),
    ("LEar", "LShoulder"),
    ("REar", "RShoulder"),
];

const HALPE_26: &[&str] = &[
    "Nose",
    "LEye",
    "REye",
    "LEar",
    "REar",
    "LShoulder",
    "RShoulder",
    "LElbow",
    "RElbow",
    "LWrist",
    "RWrist",
    "LHip",
    "RHip",
    "LKnee",
    "RKnee",
    "LAnkle",
    "RAnkle",
    "Head",
    "Neck",
    "Hip",
    "LBigToe",
    "RBigToe",
    "LSmallToe",
    "RSmallToe",
    "LHeel",
    "RHeel",
];
const HALPE_26_LIMBS: &[(&str, &str)] = &[
    ("LAnkle", "LKnee"),
    ("LKnee", "LHip"),
    ("RAnkle", "RKnee"),
    ("RKnee", "RHip"),
    ("LHip", "Hip"),
    ("RHip", "Hip"),
    ("Hip", "Neck"),
    ("Neck", "Head"),
    ("Head", "Nose"),
    ("Neck", "LShoulder"),
    ("LShoulder", "LElbow"),
    ("LElbow", "LWrist"),
    ("Neck", "RShoulder"),
    ("RShoulder", "RElbow"),
    ("RElbow", "RWrist"),
    ("Nose", "LEye"),
    ("LEye", "LEar"),
    ("Nose", "REye"),
    ("REye", "REar"),
    ("LAnkle", "LBigToe"),
    ("LBigToe", "LSmallToe"),
    ("LAnkle", "LHeel"),
    ("RAnkle", "RBigToe"),
    ("RBigToe", "RSmallToe"),
    ("RAnkle", "RHeel"),
];

impl Layout {
    pub const ALL: [Layout; 4] = [Layout::Body25, Layout::Coco18, Layout::Coco17, Layout::Halpe26];

    /// The layout's file name (`BODY_25`, `COCO_18`, …).
    pub fn name(self) -> &'static str {
        self.spec().name
    }

    pub fn joint_count(self) -> usize {
        self.spec().joints.len()
    }

    /// The layout an OpenPose `pose_keypoints_2d` array of `n` values (x, y, c per joint) belongs to.
    pub fn from_value_count(n: usize) -> Option<Layout> {
        Layout::ALL.into_iter().find(|l| l.joint_count() * 3 == n)
    }

    /// Parses `BODY_25`, `body25`, `coco18`, `COCO-17`, `halpe_26`, ….
    pub fn parse(s: &str) -> Option<Layout> {
        let key: String = s.chars().filter(|c| c.is_ascii_alphanumeric()).collect::<String>().to_ascii_lowercase();
        Layout::ALL.into_iter().find(|l| l.name().replace('_', "").to_ascii_lowercase() == key)
    }

    pub fn joint_index(self, name: &str) -> Option<usize> {
        self.spec().joints.iter().position(|j| *j == name)
    }

    pub fn spec(self) -> &'static LayoutSpec {
        static SPECS: OnceLock<[LayoutSpec; 4]> = OnceLock::new();
        let specs = SPECS.get_or_init(|| {
            [
                LayoutSpec::build("BODY_25", BODY_25, BODY_25_LIMBS),
                LayoutSpec::build("COCO_18", COCO_18, COCO_18_LIMBS),
                LayoutSpec::build("COCO_17", COCO_17, COCO_17_LIMBS),
                LayoutSpec::build("HALPE_26", HALPE_26, HALPE_26_LIMBS),
            ]
        });
        &specs[self as usize]
    }
}

impl fmt::Display for Layout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The mirror of a joint name: `LKnee` ↔ `RKnee`; `None` for central joints.
fn mirror_name(name: &str) -> Option<String> {
    let mut chars = name.chars();
    let side = chars.next()?;
    let rest: String = chars.collect();
    let second_is_upper = rest.chars().next().is_some_and(|c| c.is_ascii_uppercase());
    match side {
        'L' if second_is_upper => Some(format!("R{rest}")),
        'R' if second_is_upper => Some(format!("L{rest}")),
        _ => None,
    }
}

impl LayoutSpec {
    fn build(name: &'static str, joints: &'static [&'static str], limbs: &[(&str, &str)]) -> Self {
        let idx = |j: &str| joints.iter().position(|n| *n == j).unwrap_or_else(|| panic!("{name}: no joint {j}"));
        let limbs: Vec<(usize, usize)> = limbs.iter().map(|(a, b)| (idx(a), idx(b))).collect();
        let mut mirror_joints = Vec::new();
        for (i, j) in joints.iter().enumerate() {
            if let Some(m) = mirror_name(j).and_then(|m| joints.iter().position(|n| *n == m)) {
                if j.starts_with('L') {
                    mirror_joints.push((i, m));
                }
            }
        }
        let mirror_of = |i: usize| {
            mirror_joints
                .iter()
                .find_map(|&(l, r)| {
                    if l == i {
                        Some(r)
                    } else if r == i {
                        Some(l)
                    } else {
                        None
                    }
                })
                .unwrap_or(i)
        };
        let mut mirror_limbs = Vec::new();
        for (a, &(p, q)) in limbs.iter().enumerate() {
            let (mp, mq) = (mirror_of(p), mirror_of(q));
            if (mp, mq) == (p, q) || (mq, mp) == (p, q) {
                continue; // a central limb
            }
            let left_side = joints[p].starts_with('L') || joints[q].starts_with('L');
            if let Some(b) = limbs.iter().position(|&(x, y)| (x, y) == (mp, mq) || (y, x) == (mp, mq)) {
                if left_side && !mirror_limbs.iter().any(|&(x, y)| x == b || y == b) {
                    mirror_limbs.push((a, b));
                }
            }
        }
        let rigid = RIGID_PAIRS
            .iter()
            .filter_map(|(a, b)| {
                let (a, b) = (joints.iter().position(|n| n == a)?, joints.iter().position(|n| n == b)?);
                (!limbs.iter().any(|&l| l == (a, b) || l == (b, a))).then_some((a, b))
            })
            .collect();
        LayoutSpec { name, joints, limbs, mirror_joints, mirror_limbs, rigid }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_counts_pick_layouts() {
        assert_eq!(Layout::from_value_count(75), Some(Layout::Body25));
        assert_eq!(Layout::from_value_count(54), Some(Layout::Coco18));
        assert_eq!(Layout::from_value_count(51), Some(Layout::Coco17));
        assert_eq!(Layout::from_value_count(78), Some(Layout::Halpe26));
        assert_eq!(Layout::from_value_count(50), None);
    }

    #[test]
    fn names_parse_loosely() {
        assert_eq!(Layout::parse("body25"), Some(Layout::Body25));
        assert_eq!(Layout::parse("COCO-18"), Some(Layout::Coco18));
        assert_eq!(Layout::parse("coco_17"), Some(Layout::Coco17));
        assert_eq!(Layout::parse("Halpe26"), Some(Layout::Halpe26));
        assert_eq!(Layout::parse("smpl"), None);
    }

    #[test]
    fn mirrors_are_derived_from_names() {
        let s = Layout::Coco18.spec();
        let rk = Layout::Coco18.joint_index("RKnee").unwrap();
        let lk = Layout::Coco18.joint_index("LKnee").unwrap();
        assert!(s.mirror_joints.contains(&(lk, rk)));
        // shoulder, elbow, wrist, hip, knee, ankle, eye, ear
        assert_eq!(s.mirror_joints.len(), 8);
        // neck–shoulder, upper arm, forearm, neck–hip, thigh, shin, nose–eye, eye–ear
        assert_eq!(s.mirror_limbs.len(), 8);
        for &(a, b) in &s.mirror_limbs {
            let (p, q) = s.limbs[a];
            let (mp, mq) = s.limbs[b];
            let names = |i: usize, j: usize| format!("{}-{}", s.joints[i], s.joints[j]).replace(['L', 'R'], "");
            assert_eq!(names(p, q), names(mp, mq));
        }
        assert!(Layout::Body25.spec().mirror_limbs.len() >= 11);
    }

    #[test]
    fn every_layout_has_a_rigid_torso_and_no_rigid_pair_is_a_limb() {
        for l in Layout::ALL {
            let s = l.spec();
            let name = |(a, b): (usize, usize)| format!("{}-{}", s.joints[a], s.joints[b]);
            // the torso's widths and diagonals are held, as limbs (COCO-17 has some) or rigid pairs
            let held: Vec<String> =
                s.rigid.iter().chain(&s.limbs).flat_map(|&(a, b)| [name((a, b)), name((b, a))]).collect();
            for want in ["LShoulder-RShoulder", "LHip-RHip", "LShoulder-LHip", "RShoulder-RHip", "LShoulder-RHip"] {
                assert!(held.iter().any(|p| p == want), "{l}: {want} is neither a limb nor rigid");
            }
            for &(a, b) in &s.rigid {
                assert!(!s.limbs.iter().any(|&q| q == (a, b) || q == (b, a)), "{l}: {} is a limb", name((a, b)));
            }
        }
    }
}
