use super::*;

fn person(offset: f32, layout: Layout) -> Vec<Option<Vec3>> {
    (0..layout.joint_count()).map(|j| Some(Vec3::new(offset + 0.01 * j as f32, 0.0, 0.1 * j as f32))).collect()
}

#[test]
fn every_limb_with_both_joints_is_one_bone_and_every_joint_one_sphere() {
    let layout = Layout::Coco18;
    let limbs = layout.spec().limbs.len();
    let mut people: Vec<(i64, Vec<Option<Vec3>>)> = (0..60).map(|p| (p, person(p as f32, layout))).collect();
    // person 7 misses a joint: every limb touching it goes
    people[7].1[1] = None;
    let touching = layout.spec().limbs.iter().filter(|(a, b)| *a == 1 || *b == 1).count();
    let (bones, joints) = skeleton_instances(&people, layout, &|_| [1.0; 4], &[3], &|_, _| false);
    assert_eq!(bones.len(), 60 * limbs - touching);
    assert_eq!(joints.len(), 60 * layout.joint_count() - 1);
    // a bone's matrix takes the unit cylinder's ends to the two joints
    let (a, b) = layout.spec().limbs[0];
    let m = Mat4::from_cols_array_2d(&bones[0].model);
    let (pa, pb) = (people[0].1[a].unwrap(), people[0].1[b].unwrap());
    assert!((m.transform_point3(Vec3::ZERO) - pa).length() < 1e-5);
    assert!((m.transform_point3(Vec3::Z) - pb).length() < 1e-5);
    // its radius: a unit x offset lands BONE_RADIUS from the axis
    let side = m.transform_point3(Vec3::X) - pa;
    assert!((side.length() - BONE_RADIUS).abs() < 1e-5);
    // highlighted people are thicker
    let thick = bones.iter().find(|i| {
        let m = Mat4::from_cols_array_2d(&i.model);
        (m.transform_point3(Vec3::ZERO) - people[3].1[a].unwrap()).length() < 1e-5
    });
    let m3 = Mat4::from_cols_array_2d(&thick.unwrap().model);
    assert!((m3.transform_point3(Vec3::X) - m3.transform_point3(Vec3::ZERO)).length() > BONE_RADIUS * 1.5);
}

#[test]
fn skeletons_read_by_frame_and_picking_finds_the_nearest_person() {
    let layout = Layout::Coco18;
    let names = layout.spec().joints;
    let mut rows = Vec::new();
    for (p, x) in [(0, -1.0), (4, 1.0)] {
        for (j, name) in names.iter().enumerate() {
            rows.push(SkeletonRow {
                person: p,
                frame: 10,
                joint: name.to_string(),
                xyz: [x, 0.0, 0.1 * j as f64],
                support: None,
            });
        }
    }
    let s = Skeletons::from_rows(&rows, layout);
    assert_eq!(s.at(10.2).len(), 2);
    assert!(s.at(11.0).is_empty());
    let c = s.centre_of(10.0, 4).unwrap();
    assert!((c.x - 1.0).abs() < 1e-6);
    let mut orbit = Orbit::default();
    let (lo, hi) = s.bounds().unwrap();
    orbit.frame(lo, hi);
    orbit.yaw = -std::f32::consts::FRAC_PI_2; // looking along +y: x to the right
    orbit.pitch = 0.0;
    let vp = orbit.view_proj(1.0);
    let size = [400.0, 400.0];
    // the person at x = +1 appears right of centre
    let right = pick_person(s.at(10.0), vp, size, [300.0, 200.0], 120.0);
    let left = pick_person(s.at(10.0), vp, size, [100.0, 200.0], 120.0);
    assert_eq!((left, right), (Some(0), Some(4)));
    assert_eq!(pick_person(s.at(10.0), vp, size, [200.0, 5.0], 3.0), None);
}

#[test]
fn frusta_and_grid_lines_come_in_pairs() {
    let p = crate::synth::SynthParams { cameras: 3, frames: 5, people: 1, bystanders: 0, ..Default::default() };
    let d = tempfile::tempdir().unwrap();
    crate::synth::write_scene(&crate::synth::generate(&p), d.path()).unwrap();
    let scene = crate::ingest::open_scene(d.path()).unwrap();
    let lines = scene_lines(&scene, 5.0, 0.5, &|_| [1.0; 4]);
    let grid = 4 * 11;
    assert_eq!(lines.len(), grid + 3 * 16);
    // each frustum's apex is its camera's centre
    let c = scene.cameras[0].pose(0).centre();
    let apex = lines[grid].pos;
    assert!((apex[0] as f64 - c.x).abs() < 1e-4 && (apex[2] as f64 - c.z).abs() < 1e-4);
}

#[test]
fn trails_follow_each_person_over_the_window() {
    let layout = Layout::Coco18;
    let names = layout.spec().joints;
    let mut rows = Vec::new();
    for f in 0..20 {
        for name in names.iter() {
            rows.push(SkeletonRow {
                person: 1,
                frame: f,
                joint: name.to_string(),
                xyz: [f as f64 * 0.1, 0.0, 1.0],
                support: None,
            });
        }
    }
    let s = Skeletons::from_rows(&rows, layout);
    let lines = trail_lines(&s, 15.0, 10, &|_| [1.0; 4]);
    assert_eq!(lines.len(), 2 * 10, "11 points over frames 5..=15, 10 segments");
    assert!((lines[0].pos[0] - 0.5).abs() < 1e-5 && (lines.last().unwrap().pos[0] - 1.5).abs() < 1e-5);
}

#[test]
fn joints_placed_with_a_low_confidence_and_their_bones_are_drawn_darker() {
    let layout = Layout::Coco18;
    let names = layout.spec().joints;
    let row = |j: usize, confidence: f64| SkeletonRow {
        person: 4,
        frame: 10,
        joint: names[j].to_string(),
        xyz: [0.1 * j as f64, 0.0, 1.0],
        support: Some((if confidence < 0.5 { 0 } else { 3 }, confidence)),
    };
    // every joint seen well but the first limb's second end, which the priors placed
    let (a, b) = layout.spec().limbs[0];
    let rows: Vec<SkeletonRow> = (0..layout.joint_count()).map(|j| row(j, if j == b { 0.2 } else { 0.9 })).collect();
    let s = Skeletons::from_rows(&rows, layout);
    assert!(s.is_unsure(10.0, 4, b) && !s.is_unsure(10.0, 4, a) && !s.is_unsure(11.0, 4, b));
    let unsure = |p: i64, j: usize| s.is_unsure(10.0, p, j);
    let (bones, joints) = skeleton_instances(s.at(10.0), layout, &|_| [1.0; 4], &[], &unsure);
    let dark = |i: &Instance| i.colour[0] < 0.5;
    assert_eq!(joints.iter().filter(|i| dark(i)).count(), 1);
    let touching = layout.spec().limbs.iter().filter(|(x, y)| *x == b || *y == b).count();
    assert_eq!(bones.iter().filter(|i| dark(i)).count(), touching);
    assert!(dark(&bones[0]));
}
