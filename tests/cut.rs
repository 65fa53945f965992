//! The multi-angle cut on a synthetic scene's true skeletons: visibility first, γ trades switches,
//! pins are obeyed.

use troupe::cut::{cut_person, node_costs, CutParams, Pin};
use troupe::synth::{generate, write_scene, SynthParams};

fn setup() -> (tempfile::TempDir, troupe::scene::Scene, std::collections::BTreeMap<i64, troupe::recon3d::Track3d>) {
    let dir = tempfile::tempdir().unwrap();
    write_scene(
        &generate(&SynthParams {
            seed: 61,
            people: 6,
            bystanders: 1,
            cameras: 4,
            frames: 150,
            max_offset: 10,
            ..Default::default()
        }),
        dir.path(),
    )
    .unwrap();
    let mut s = troupe::ingest::open_scene(dir.path()).unwrap();
    let off = troupe::io::truth_csv::read_offsets(&dir.path().join("gt/offsets.json")).unwrap();
    for (c, cam) in s.cameras.clone().iter().enumerate() {
        s.timeline.offsets[c] = off[&cam.name];
    }
    let rows = troupe::io::truth_csv::read_skeletons(&dir.path().join("gt/skeletons3d.csv")).unwrap();
    let people = troupe::recon3d::tracks_from_rows(&rows, s.layout.unwrap());
    (dir, s, people)
}

#[test]
fn visible_cameras_first_gamma_trades_switches_pins_hold() {
    let (_d, s, people) = setup();
    let p = CutParams::default();
    let nodes = node_costs(&s, 0, &people, &p);
    let cut = cut_person(&s, 0, &people, &[], &p);
    assert_eq!(cut.len(), nodes.len());
    for (f, (t, costs)) in cut.iter().zip(&nodes) {
        assert_eq!(f.frame, *t);
        if !f.visible {
            assert!(costs.iter().all(|c| !c.1), "frame {t}: on an invisible camera while another sees the person");
        }
    }
    let switches = |g: f64| {
        let c = cut_person(&s, 0, &people, &[], &CutParams { switch: g, min_shot: 1, ..Default::default() });
        c.windows(2).filter(|w| w[0].camera != w[1].camera).count()
    };
    let (a, b, c) = (switches(0.05), switches(1.0), switches(20.0));
    assert!(a >= b && b >= c && a > c, "switches {a} ≥ {b} ≥ {c}");
    // a pin on the camera the cut likes least is obeyed exactly
    let (lo, hi) = (nodes[20].0, nodes[60].0);
    let worst = (0..s.cameras.len()).max_by(|&x, &y| nodes[40].1[x].0.total_cmp(&nodes[40].1[y].0)).unwrap();
    let pinned = cut_person(&s, 0, &people, &[Pin { from: lo, to: hi, camera: worst }], &p);
    assert!(pinned.iter().filter(|f| (lo..=hi).contains(&f.frame)).all(|f| f.camera == worst));
    assert!(
        pinned.iter().any(|f| !(lo..=hi).contains(&f.frame) && f.camera != worst),
        "outside the pin the cut is free"
    );
}

/// The EDL and OTIO exports read back: one event per shot, lengths adding up to the cut; and, where
/// the opentimelineio Python package is installed (scripts/setup installs it), it reads them too.
#[test]
fn edl_and_otio_read_back() {
    let (dir, s, people) = setup();
    let cut = cut_person(&s, 0, &people, &[], &CutParams::default());
    let shots = troupe::cut::shots(&s, &cut);
    let edl = troupe::cut::edl(&s, "person_0", &shots);
    let events: Vec<&str> = edl.lines().filter(|l| l.len() > 3 && l[..3].chars().all(|c| c.is_ascii_digit())).collect();
    assert_eq!(events.len(), shots.len());
    let otio: serde_json::Value = serde_json::from_str(&troupe::cut::otio(&s, "person_0", &shots)).unwrap();
    let clips = otio["tracks"]["children"][0]["children"].as_array().unwrap();
    assert_eq!(clips.len(), shots.len());
    let total: f64 = clips.iter().map(|c| c["source_range"]["duration"]["value"].as_f64().unwrap()).sum();
    assert_eq!(total as usize, cut.len());
    let (pe, po) = (dir.path().join("p.edl"), dir.path().join("p.otio"));
    std::fs::write(&pe, &edl).unwrap();
    std::fs::write(&po, troupe::cut::otio(&s, "person_0", &shots)).unwrap();
    let check = format!(
        "import opentimelineio as otio\nt = otio.adapters.read_from_file('{}')\ne = otio.adapters.read_from_file('{}', rate=30)\nprint(len(t.tracks[0]), len(e.tracks[0]), t.duration().value, e.duration().value)",
        po.display(),
        pe.display()
    );
    match std::process::Command::new("python3").arg("-c").arg(&check).output() {
        Ok(o) if o.status.success() => {
            let got = String::from_utf8_lossy(&o.stdout).trim().to_string();
            assert_eq!(
                got,
                format!("{} {} {}.0 {}.0", shots.len(), shots.len(), cut.len(), cut.len()),
                "opentimelineio read: {got}"
            );
        }
        Ok(o) if String::from_utf8_lossy(&o.stderr).contains("No module named") => {
            eprintln!("skipped: opentimelineio is not installed")
        }
        Ok(o) => panic!("opentimelineio refused the exports: {}", String::from_utf8_lossy(&o.stderr)),
        Err(_) => eprintln!("skipped: no python3"),
    }
}

/// The paper's Fig. 13: a person walking between the camera and the person followed makes the cut
/// leave that camera while the view is blocked, and come back after.
#[test]
fn a_crossing_person_makes_the_cut_switch_away_while_they_block_the_view() {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams { seed: 5, people: 1, bystanders: 0, cameras: 3, frames: 60, ..Default::default() };
    write_scene(&generate(&p), dir.path()).unwrap();
    let mut s = troupe::ingest::open_scene(dir.path()).unwrap();
    s.timeline.offsets = vec![Some(0.0); 3];
    let rows = troupe::io::truth_csv::read_skeletons(&dir.path().join("gt/skeletons3d.csv")).unwrap();
    let truth = troupe::recon3d::tracks_from_rows(&rows, s.layout.unwrap());
    let pose = truth[&0].values().next().unwrap().clone();
    // A stands still all along
    let still: troupe::recon3d::Track3d = (0..60).map(|f| (f, pose.clone())).collect();
    let mut people = std::collections::BTreeMap::from([(0, still)]);
    let params = CutParams { min_shot: 3, ..Default::default() };
    let alone = cut_person(&s, 0, &people, &[], &params);
    let at = |cut: &[troupe::cut::CutFrame], f: i64| cut.iter().find(|x| x.frame == f).unwrap().camera;
    let preferred = at(&alone, 30);
    assert!(alone.iter().all(|x| x.camera == preferred), "alone and still, the cut stays on one camera");
    // B walks across the line of sight from `preferred` to A, 40 % of the way to the camera
    let centre = |v: &[Option<nalgebra::Vector3<f64>>]| {
        let pts: Vec<_> = v.iter().flatten().collect();
        pts.iter().fold(nalgebra::Vector3::zeros(), |a, p| a + **p) / pts.len() as f64
    };
    let a = centre(&pose);
    let cam = s.cameras[preferred].pose(0).centre();
    let towards = nalgebra::Vector3::new(cam.x - a.x, cam.y - a.y, 0.0);
    let side = towards.cross(&nalgebra::Vector3::z()).normalize();
    let crossing: troupe::recon3d::Track3d = (0..60)
        .map(|f| {
            let shift = towards * 0.4 + side * ((f as f64 - 30.0) * 0.08);
            (f, pose.iter().map(|j| j.map(|j| j + shift)).collect())
        })
        .collect();
    people.insert(1, crossing);
    let crossed = cut_person(&s, 0, &people, &[], &params);
    for f in [29, 30, 31] {
        assert_ne!(at(&crossed, f), preferred, "frame {f}: the view from camera {preferred} is blocked");
    }
    assert_eq!(at(&crossed, 5), preferred, "before the crossing");
    assert_eq!(at(&crossed, 55), preferred, "after the crossing");
    let nodes = node_costs(&s, 0, &people, &params);
    assert!(!nodes.iter().find(|n| n.0 == 30).unwrap().1[preferred].1, "camera {preferred} counts as occluded");
}
