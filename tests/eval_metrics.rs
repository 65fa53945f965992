//! `troupe eval` on outputs whose answers are known: the ground truth itself scores perfectly, a
//! damaged copy scores worse, and missing artifacts are reported, not fatal.

use std::fmt::Write as _;
use troupe::io::npy::{npy_bytes, Matrix};
use troupe::io::truth_csv::read_identities;
use troupe::synth::{generate, write_scene, SynthParams};

#[test]
fn ground_truth_scores_perfectly_and_damage_shows() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(
        &generate(&SynthParams { seed: 31, people: 5, cameras: 3, frames: 40, max_offset: 8, ..Default::default() }),
        dir.path(),
    )
    .unwrap();
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let out = dir.path().join("troupe");
    std::fs::create_dir_all(out.join("descriptors")).unwrap();
    std::fs::create_dir_all(out.join("cut")).unwrap();
    let gt = dir.path().join("gt");
    let empty = troupe::eval::evaluate(&scene, &out).unwrap();
    assert!(
        empty.association.is_err() && empty.sync.is_err() && empty.skeletons.is_err() && empty.descriptors.is_err()
    );

    std::fs::copy(gt.join("identities.csv"), out.join("identities.csv")).unwrap();
    std::fs::copy(gt.join("offsets.json"), out.join("sync.json")).unwrap();
    std::fs::copy(gt.join("skeletons3d.csv"), out.join("skeletons3d.csv")).unwrap();
    // one-hot descriptors of the true person; spurious detections get a shared junk vector
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let ids = read_identities(&gt.join("identities.csv"), &names).unwrap();
    let mut index = String::from("camera,frame,detection\n");
    let mut data = Vec::new();
    for r in &ids {
        let _ = writeln!(index, "{},{},{}", names[r.camera], r.frame, r.detection);
        let mut v = vec![0.0f32; 8];
        v[(r.person + 1) as usize] = 1.0;
        data.extend(v);
    }
    std::fs::write(out.join("descriptors/index.csv"), index).unwrap();
    std::fs::write(out.join("descriptors/pretrained.npy"), npy_bytes(&Matrix { rows: ids.len(), cols: 8, data }))
        .unwrap();
    // a cut for person 0 on a camera that sees them at each frame
    let mut cut = String::from("frame,camera,cost,visible\n");
    let offsets = troupe::io::truth_csv::read_offsets(&gt.join("offsets.json")).unwrap();
    for r in ids.iter().filter(|r| r.person == 0 && r.camera == 0) {
        let _ = writeln!(cut, "{},{},0.5,1", r.frame as f64 + offsets[&names[0]].unwrap(), names[0]);
    }
    std::fs::write(out.join("cut/person_0.csv"), cut).unwrap();

    let r = troupe::eval::evaluate(&scene, &out).unwrap();
    let a = r.association.as_ref().unwrap();
    assert!((a.ari - 1.0).abs() < 1e-12 && (a.accuracy - 100.0).abs() < 1e-9, "{a:?}");
    assert_eq!(a.people, 7); // 5 actors + 2 bystanders
    let s = r.sync.as_ref().unwrap();
    assert_eq!((s.max_error, s.unknown.len()), (0.0, 0));
    let sk = r.skeletons.as_ref().unwrap();
    assert_eq!(sk.len(), 7);
    assert!(sk.iter().all(|p| p.mpjpe < 1e-4 && (p.pcp - 100.0).abs() < 1e-9 && p.person == p.truth));
    let protocol = r.skeletons_protocol.as_ref().unwrap();
    assert_eq!((protocol.average, protocol.people.len()), (100.0, 7));
    // as JSON: plain objects per section
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["association"]["people"], 7);
    assert_eq!(json["skeletons_protocol"]["average"], 100.0);
    let d = &r.descriptors.as_ref().unwrap()[0];
    assert_eq!(d.nn_accuracy, 100.0);
    let c = &r.cut.as_ref().unwrap()[0];
    assert_eq!((c.switches, c.visible_pct), (0, 100.0));
    assert!((c.median_shot_s - c.frames as f64 / 30.0).abs() < 1e-9, "one shot: the whole cut");

    // damage: merge person 1 into 0 and shift a camera by 3 frames
    let text = std::fs::read_to_string(out.join("identities.csv")).unwrap();
    let damaged: String = text
        .lines()
        .map(|l| match l.strip_suffix(",1") {
            Some(head) => format!("{head},0\n"),
            None => format!("{l}\n"),
        })
        .collect();
    std::fs::write(out.join("identities.csv"), damaged).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(gt.join("offsets.json")).unwrap()).unwrap();
    let mut v2 = v.clone();
    let o = v["offsets"]["cam02"].as_f64().unwrap();
    v2["offsets"]["cam02"] = serde_json::json!(o + 3.0);
    std::fs::write(out.join("sync.json"), v2.to_string()).unwrap();
    let r = troupe::eval::evaluate(&scene, &out).unwrap();
    let a = r.association.unwrap();
    assert!(a.ari < 0.95 && a.accuracy < 95.0 && a.clusters == 6, "{a:?}");
    assert_eq!(r.sync.unwrap().max_error, 3.0);
}

/// A truth file that is missing skips the sections that need it, with the reason, and the others
/// are scored (a scene without gt/skeletons3d.csv used to fail with nothing printed).
#[test]
fn a_missing_truth_file_skips_its_sections_only() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(
        &generate(&SynthParams { seed: 32, people: 3, cameras: 2, frames: 20, ..Default::default() }),
        dir.path(),
    )
    .unwrap();
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let (gt, out) = (dir.path().join("gt"), dir.path().join("troupe"));
    std::fs::create_dir_all(&out).unwrap();
    std::fs::copy(gt.join("identities.csv"), out.join("identities.csv")).unwrap();
    std::fs::copy(gt.join("skeletons3d.csv"), out.join("skeletons3d.csv")).unwrap();
    std::fs::remove_file(gt.join("skeletons3d.csv")).unwrap();
    let r = troupe::eval::evaluate(&scene, &out).unwrap();
    assert!(r.association.as_ref().unwrap().ari > 0.999);
    let e = r.skeletons.as_ref().unwrap_err();
    assert!(e.contains("gt") && e.contains("skeletons3d.csv"), "{e}");
    let json = serde_json::to_value(&r).unwrap();
    assert!(json["skeletons"]["error"].as_str().unwrap().contains("skeletons3d.csv"), "{json}");
    std::fs::remove_file(gt.join("identities.csv")).unwrap();
    let r = troupe::eval::evaluate(&scene, &out).unwrap();
    assert!(r.to_text().lines().next().unwrap().contains("identities.csv"), "{}", r.to_text());
    assert!(r.association.unwrap_err().contains("identities.csv"));
}
