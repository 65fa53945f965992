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
            None,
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

/// The multitask term α·E_SM: a labelled corpus of other people (cut by `troupe synth --labelled`
/// from another rendered scene) trains the classifier beside the triplets; the adapted descriptor
/// still beats the pretrained one, and the head carries the classifier.
#[test]
fn a_labelled_corpus_of_other_people_adds_the_softmax_term() {
    let dir = tempfile::tempdir().unwrap();
    let small = |seed, people, cameras, frames| SynthParams {
        seed,
        people,
        bystanders: 0,
        cameras,
        frames,
        render: true,
        width: 640,
        height: 360,
        ..Default::default()
    };
    let other = generate(&small(9, 5, 2, 60));
    let other_dir = dir.path().join("other");
    write_scene(&other, &other_dir).unwrap();
    let corpus = dir.path().join("corpus");
    let n = troupe::synth::write_labelled_corpus(&other, &other_dir, &corpus, 5).unwrap();
    assert!(n > 50, "{n} crops");
    assert_eq!(std::fs::read_dir(&corpus).unwrap().count(), 5, "one folder per person");

    let scene_dir = dir.path().join("scene");
    write_scene(&generate(&small(5, 6, 4, 150)), &scene_dir).unwrap();
    let scene = troupe::ingest::open_scene(&scene_dir).unwrap();
    let out = scene_dir.join("troupe");
    let mut params = Params::default();
    params.adapt.labelled = Some(corpus.clone());
    let (tx, _rx) = channel();
    run(&scene, &out, &[Stage::Adapt], &params, &tx, Arc::new(AtomicBool::new(false))).unwrap();
    let report = troupe::eval::evaluate(&scene, &out).unwrap();
    let d = report.descriptors.unwrap();
    eprintln!("cross-view 1-NN with E_SM: pretrained {:.1} %, adapted {:.1} %", d[0].nn_accuracy, d[1].nn_accuracy);
    assert!(d[1].nn_accuracy >= d[0].nn_accuracy + 5.0, "{:.1} → {:.1}", d[0].nn_accuracy, d[1].nn_accuracy);
    let head = std::fs::read(out.join("descriptors/head.safetensors")).unwrap();
    let len = u64::from_le_bytes(head[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&head[8..8 + len]).unwrap();
    assert!(header.contains("\"classifier_W\"") && header.contains("[150,5]"), "{header}");

    // a corpus of one person is refused, naming the folder; nothing of the earlier run is lost
    let one = dir.path().join("one");
    std::fs::create_dir_all(one.join("0001")).unwrap();
    std::fs::copy(
        std::fs::read_dir(corpus.join("0000")).unwrap().next().unwrap().unwrap().path(),
        one.join("0001/a.png"),
    )
    .unwrap();
    params.adapt.labelled = Some(one.clone());
    let err = run(&scene, &out, &[Stage::Adapt], &params, &tx, Arc::new(AtomicBool::new(false))).err().unwrap();
    assert!(err.to_string().contains(&one.display().to_string()), "{err}");
    assert!(out.join("descriptors/adapted.npy").exists());
}
