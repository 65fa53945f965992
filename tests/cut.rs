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
