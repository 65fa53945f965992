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
    let nodes = node_costs(&s, 0, &people, None, &p);
    // without a shortest shot the path never rests on a camera that does not see the person while
    // another one does
    let free = cut_person(&s, 0, &people, None, &[], &CutParams { min_shot_s: 0.0, ..Default::default() });
    assert_eq!(free.len(), nodes.len());
    for (f, (t, costs)) in free.iter().zip(&nodes) {
        assert_eq!(f.frame, *t);
        if !f.visible {
            assert!(costs.iter().all(|c| !c.1), "frame {t}: on an invisible camera while another sees the person");
        }
    }
    // with the default 2 s: every shot lasts 2 s unless its camera lost the person at its end, and
    // visibility stays close to what is possible
    let cut = cut_person(&s, 0, &people, None, &[], &p);
    let min = p.min_shot_frames(s.timeline.reference_fps);
    let mut start = 0;
    for i in 1..=cut.len() {
        if i < cut.len() && cut[i].camera == cut[start].camera {
            continue;
        }
        if i < cut.len() {
            let lost = !nodes[i].1[cut[start].camera].1;
            assert!(
                i - start >= min || lost,
                "a shot of {} frames at {} ends while its camera sees the person",
                i - start,
                cut[start].frame
            );
        }
        start = i;
    }
    let possible = nodes.iter().filter(|n| n.1.iter().any(|c| c.1)).count();
    let shown = cut.iter().filter(|f| f.visible).count();
    assert!(shown as f64 >= 0.95 * possible as f64, "visible on {shown} of {possible} possible frames");
    let shots = |c: &[troupe::cut::CutFrame]| 1 + c.windows(2).filter(|w| w[0].camera != w[1].camera).count();
    assert!(shots(&cut) < shots(&free), "the shortest shot makes fewer shots ({} vs {})", shots(&cut), shots(&free));
    let switches = |g: f64| {
        let c = cut_person(&s, 0, &people, None, &[], &CutParams { switch: g, min_shot_s: 0.0, ..Default::default() });
        c.windows(2).filter(|w| w[0].camera != w[1].camera).count()
    };
    let (a, b, c) = (switches(0.05), switches(1.0), switches(20.0));
    assert!(a >= b && b >= c && a > c, "switches {a} ≥ {b} ≥ {c}");
    // a pin on the camera the cut likes least is obeyed exactly
    let (lo, hi) = (nodes[20].0, nodes[60].0);
    let worst = (0..s.cameras.len()).max_by(|&x, &y| nodes[40].1[x].0.total_cmp(&nodes[40].1[y].0)).unwrap();
    let pinned = cut_person(&s, 0, &people, None, &[Pin { from: lo, to: hi, camera: worst }], &p);
    assert!(pinned.iter().filter(|f| (lo..=hi).contains(&f.frame)).all(|f| f.camera == worst));
    assert!(
        pinned.iter().any(|f| !(lo..=hi).contains(&f.frame) && f.camera != worst),
        "outside the pin the cut is free"
    );
}

/// Every export read back by an independent reader (scripts/setup installs OpenTimelineIO and its
/// CMX 3600, FCPXML and FCP 7 XML adapters; tests/readers/read_exports.py drives them): the same
/// cut points, cameras and source frames, frame-exact, and the angles at their sync offsets.
#[test]
fn exports_read_back_with_independent_readers() {
    let (dir, s, people) = setup();
    let cut = cut_person(&s, 0, &people, None, &[], &CutParams { min_shot_s: 0.5, ..Default::default() });
    let shots = troupe::cut::shots(&s, &cut);
    assert!(shots.len() >= 3, "a cut with several shots to check ({})", shots.len());
    let title = "person_0";
    for (ext, text) in [
        ("edl", troupe::cut::edl(&s, title, &shots)),
        ("otio", troupe::cut::otio(&s, title, &shots)),
        ("fcpxml", troupe::cut::fcpxml(&s, title, &shots)),
        ("xml", troupe::cut::xmeml(&s, title, &shots)),
    ] {
        std::fs::write(dir.path().join(format!("{title}.{ext}")), text).unwrap();
    }
    let edl = troupe::cut::edl(&s, title, &shots);
    let events = edl.lines().filter(|l| l.len() > 3 && l[..3].chars().all(|c| c.is_ascii_digit())).count();
    assert_eq!(events, shots.len());
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/readers/read_exports.py");
    let fps = s.timeline.reference_fps;
    let o = match std::process::Command::new("python3")
        .arg(&script)
        .arg(dir.path())
        .arg(title)
        .arg(fps.to_string())
        .output()
    {
        Ok(o) => o,
        Err(_) => return eprintln!("skipped: no python3"),
    };
    if o.status.code() == Some(3) {
        return eprintln!("skipped: opentimelineio or an adapter is not installed (scripts/setup installs them)");
    }
    assert!(o.status.success(), "a reader refused the exports: {}", String::from_utf8_lossy(&o.stderr));
    let got: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let mc = troupe::cut::multicam(&s);
    let first = shots[0].start;
    let name = |c: usize| s.cameras[c].name.clone();
    let len = |sh: &troupe::cut::Shot| sh.end - sh.start + 1;
    let points = |key: &str| -> Vec<Vec<serde_json::Value>> {
        got[key]["cut"].as_array().unwrap().iter().map(|c| c.as_array().unwrap().clone()).collect()
    };
    let int = |v: &serde_json::Value| v.as_i64().unwrap();
    // OTIO: the cut track on the multicam's timeline, each clip's angle in its metadata
    let otio = points("otio");
    assert_eq!(otio.len(), shots.len());
    for (c, sh) in otio.iter().zip(&shots) {
        assert_eq!((int(&c[0]), int(&c[1])), (sh.start - mc.origin, len(sh)), "otio cut point");
        assert_eq!((c[2].as_str().unwrap(), int(&c[3])), (name(sh.camera).as_str(), sh.source_start.round() as i64));
    }
    let meta: Vec<String> =
        got["otio"]["angle_meta"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().into()).collect();
    assert_eq!(meta, shots.iter().map(|sh| name(sh.camera)).collect::<Vec<_>>());
    // the flat lists from the first shot: EDL, FCP 7 XML's cut, FCPXML's flattened project
    for key in ["edl", "xmeml"] {
        let p = points(key);
        assert_eq!(p.len(), shots.len(), "{key}");
        for (c, sh) in p.iter().zip(&shots) {
            assert_eq!(
                (int(&c[0]), int(&c[1]), int(&c[3])),
                (sh.start - first, len(sh), sh.source_start.round() as i64),
                "{key}"
            );
        }
    }
    // otio-fcpx-xml-adapter 1.0.0 turns "k/30s" into frames as int(k / 30 · 30.0), which floors to
    // k − 1 for some k (123, 245 …): our times are exact (checked below with fractions), so a
    // point one frame early is accepted exactly where that float product falls short
    let adapter_frames = |k: i64| ((k as f64) / fps * fps) as i64;
    let flat = points("fcpxml_adapter");
    assert_eq!(flat.len(), shots.len());
    for (c, sh) in flat.iter().zip(&shots) {
        let want = [sh.start - first, len(sh), sh.source_start.round() as i64];
        let (start, dur, src) = (int(&c[0]), int(&c[1]), int(&c[3]));
        assert_eq!(start, adapter_frames(want[0]), "fcpxml flattened: offset of {sh:?}");
        assert_eq!(src, adapter_frames(want[2]), "fcpxml flattened: start of {sh:?}");
        assert!(dur == want[1] || dur == adapter_frames(want[1]), "fcpxml flattened: duration of {sh:?}");
        assert_eq!(c[2].as_str().unwrap(), name(sh.camera));
    }
    // the multicam project, exact: one mc-clip per shot selecting its camera's angle
    let multi = points("fcpxml_multicam");
    assert_eq!(multi.len(), shots.len());
    for (c, sh) in multi.iter().zip(&shots) {
        assert_eq!((int(&c[0]), int(&c[1]), int(&c[3])), (sh.start - first, len(sh), sh.start - mc.origin));
        assert_eq!(c[2].as_str().unwrap(), name(sh.camera));
    }
    // the angles line up at their sync offsets, in every multicam form
    let want: Vec<(String, i64)> = mc.angles.iter().map(|a| (a.name.clone(), a.place)).collect();
    assert_eq!(want.len(), s.cameras.len());
    assert!(want.iter().any(|a| a.1 > 0), "the scene has cameras starting at different times");
    for key in ["otio", "fcpxml_multicam", "xmeml"] {
        let angles: Vec<(String, i64)> = got[key]["angles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| (a[0].as_str().unwrap().to_string(), int(&a[1])))
            .collect();
        assert_eq!(angles, want, "{key} angles");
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
    let params = CutParams { min_shot_s: 0.1, ..Default::default() };
    let alone = cut_person(&s, 0, &people, None, &[], &params);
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
    let crossed = cut_person(&s, 0, &people, None, &[], &params);
    for f in [29, 30, 31] {
        assert_ne!(at(&crossed, f), preferred, "frame {f}: the view from camera {preferred} is blocked");
    }
    assert_eq!(at(&crossed, 5), preferred, "before the crossing");
    assert_eq!(at(&crossed, 55), preferred, "after the crossing");
    let nodes = node_costs(&s, 0, &people, None, &params);
    assert!(!nodes.iter().find(|n| n.0 == 30).unwrap().1[preferred].1, "camera {preferred} counts as occluded");
}

/// `troupe cut` as a user runs it, on a scene whose stages are the truth's (sync, identities, 3D):
/// it writes the cut and the four exports and says how long the shots are; footage that is not
/// in the folder is named; a person no camera ever sees is an error that says so, and writes nothing.
#[test]
fn troupe_cut_writes_every_export_and_refuses_a_person_nobody_sees() {
    let (dir, _s, _people) = setup();
    let out = dir.path().join("troupe");
    std::fs::create_dir_all(&out).unwrap();
    for (from, to) in
        [("offsets.json", "sync.json"), ("skeletons3d.csv", "skeletons3d.csv"), ("identities.csv", "identities.csv")]
    {
        std::fs::copy(dir.path().join("gt").join(from), out.join(to)).unwrap();
    }
    let cut = |person: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_troupe"))
            .args(["cut", dir.path().to_str().unwrap(), "--person", person])
            .output()
            .unwrap()
    };
    let o = cut("0");
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{text}");
    assert!(text.contains("median") && text.contains("shots"), "{text}");
    assert!(text.contains("no footage in the scene folder for cam01"), "JSON-only scene: {text}");
    for ext in ["csv", "edl", "otio", "fcpxml", "xml"] {
        assert!(out.join(format!("cut/person_0.{ext}")).is_file(), "{ext}");
    }
    // person 1's detections all made unassigned: no camera sees them, whatever the skeleton says
    let ids = std::fs::read_to_string(out.join("identities.csv")).unwrap();
    let blind: String = ids
        .lines()
        .map(|l| if l.ends_with(",1") { format!("{},-1\n", l.rsplit_once(',').unwrap().0) } else { format!("{l}\n") })
        .collect();
    std::fs::write(out.join("identities.csv"), blind).unwrap();
    let o = cut("1");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("person 1 is never visible"), "{err}");
    assert!(!out.join("cut/person_1.csv").exists(), "nothing written for a cut that cannot be made");
}
