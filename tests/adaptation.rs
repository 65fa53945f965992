//! Self-supervised descriptor adaptation on a rendered synthetic scene (shared uniforms): the
//! adapted descriptor recognises people across views better than the pretrained one, with no
//! labels; the artifacts are written; a seed makes it repeatable.

use std::sync::atomic::AtomicBool;
use std::sync::mpsc::channel;
use std::sync::Arc;
use troupe::pipeline::{run, Params, Stage};
use troupe::synth::{generate, write_scene, SynthParams};

#[test]
fn adaptation_beats_the_pretrained_descriptor_without_labels() {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams {
        seed: 5,
        people: 6,
        bystanders: 1,
        cameras: 4,
        frames: 150,
        render: true,
        width: 640,
        height: 360,
        ..Default::default()
    };
    write_scene(&generate(&p), dir.path()).unwrap();
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let out = dir.path().join("troupe");
    let (tx, _rx) = channel();
    let o = run(&scene, &out, &[Stage::Adapt], &Params::default(), &tx, Arc::new(AtomicBool::new(false))).unwrap();
    let report = troupe::eval::evaluate(&scene, &out).unwrap();
    let d = report.descriptors.unwrap();
    let (pre, ada) = (&d[0], &d[1]);
    assert_eq!((pre.name.as_str(), ada.name.as_str()), ("pretrained", "adapted"));
    eprintln!("cross-view 1-NN: pretrained {:.1} %, adapted {:.1} %", pre.nn_accuracy, ada.nn_accuracy);
    assert!(ada.nn_accuracy >= pre.nn_accuracy + 5.0, "{:.1} → {:.1}", pre.nn_accuracy, ada.nn_accuracy);
    assert!(ada.cmc[4] >= pre.cmc[4], "rank-5 no worse");

    // the triplets: nine columns naming described detections
    let text = std::fs::read_to_string(out.join("descriptors/triplets.csv")).unwrap();
    assert!(text.lines().count() > 1000);
    assert!(text.lines().skip(1).all(|l| l.split(',').count() == 9));
    // the head: safetensors (8-byte header length, then a JSON header naming W, b, A, B)
    let head = std::fs::read(out.join("descriptors/head.safetensors")).unwrap();
    let n = u64::from_le_bytes(head[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&head[8..8 + n]).unwrap();
    for k in ["\"W\"", "\"b\"", "\"A\"", "\"B\""] {
        assert!(header.contains(k), "{header}");
    }

    // repeatable for a seed: adapting the same inputs again gives the same descriptors
    let pretrained = {
        let m = troupe::io::npy::read_npy(&out.join("descriptors/pretrained.npy")).unwrap();
        troupe::descriptor::Descriptors {
            index: o.descriptors.as_ref().unwrap().index.clone(),
            dims: m.cols,
            data: m.data,
        }
    };
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let adapt = || {
        troupe::adapt::adapt(
            &pretrained,
            o.tracklets.as_deref().unwrap(),
            &o.sync.as_ref().unwrap().matches,
            &names,
            &troupe::adapt::AdaptParams { iterations: 2, per_group: 8, ..Default::default() },
            &troupe::job::Job::default(),
        )
        .unwrap()
        .unwrap()
        .descriptors
        .data
    };
    assert!(adapt() == adapt(), "not deterministic");
}
