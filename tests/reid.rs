//! The ONNX ReID backbone: bad models are refused before decoding, and on real footage the same
//! person seen by two cameras is closer than two different people.

mod common;

use common::{models, test_data};
use troupe::descriptor::reid::{crop_box, crop_resize, ReidCard, ReidModel};
use troupe::io::{openpose, video};
use troupe::scene::Layout;

fn err(card: &ReidCard) -> String {
    ReidModel::open(card, 1).err().expect("must fail").to_string()
}

#[test]
fn bad_reid_models_are_named_errors() {
    let e = err(&ReidCard::new("/nonexistent/osnet.onnx".into()));
    assert!(e.contains("/nonexistent/osnet.onnx") && e.contains("no such model file"), "{e}");
    let (Some(pose), Some(reid)) =
        (models("movenet_multipose_lightning.onnx"), models("osnet_x0_25_msmt17_torchreid.onnx"))
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("reid.onnx");
    std::fs::write(&junk, [0u8; 64]).unwrap();
    let e = err(&ReidCard::new(junk));
    assert!(e.contains("reid.onnx") && e.contains("not a model"), "{e}");
    let e = err(&ReidCard::new(pose));
    assert!(e.contains("not a ReID model") && e.contains("input i32 [1, ?, ?, 3]"), "{e}");
    let e = err(&ReidCard { input: Some([64, 128]), ..ReidCard::new(reid.clone()) });
    assert!(e.contains("64×128 does not fit the model's 128×256"), "{e}");
    let e = err(&ReidCard { output: Some("logits".into()), ..ReidCard::new(reid.clone()) });
    assert!(e.contains("no output named `logits`") && e.contains("features f32 [?, 512]"), "{e}");
    let m = ReidModel::open(&ReidCard::new(reid), 1).unwrap();
    assert_eq!((m.input, m.dims, m.dynamic_batch), ((128, 256), 512, true));
}

/// Frame 30 of the Pose2Sim demo, the two central people in 4 cameras (datasets/README.md):
/// same-person cosine across cameras beats different-person cosine, for both OSNet exports.
#[test]
fn osnet_separates_the_two_central_people_across_cameras() {
    let Some(root) = test_data("pose2sim_demo_multiperson") else {
        return;
    };
    for file in ["osnet_x0_25_msmt17_torchreid.onnx", "osnet_x0_25_msmt17_boxmot_fz.onnx"] {
        let Some(path) = models(file) else {
            return;
        };
        let mut m = ReidModel::open(&ReidCard::new(path), 2).unwrap();
        // which detection is which person in each camera
        let people = [[0usize, 1, 0, 1], [1, 0, 1, 0]];
        let mut feats = [Vec::new(), Vec::new()];
        for (c, cam) in ["cam01", "cam02", "cam03", "cam04"].iter().enumerate() {
            let frame = video::decode_frame(&root.join(format!("videos/{cam}.mp4")), 30).unwrap();
            let dets = openpose::read_frame(
                &root.join("pose_frame30_movenet").join(openpose::pose_file_name(cam, 30)),
                30,
                Some(Layout::Coco17),
            )
            .unwrap()
            .0;
            for (p, f) in feats.iter_mut().enumerate() {
                let d = &dets[people[p][c]];
                let b = crop_box(d, frame.width, frame.height).unwrap();
                let crop = crop_resize(&frame.data, (frame.width, frame.height), b, m.input);
                f.push(m.features(&[crop]).unwrap().remove(0));
            }
        }
        let cos = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>();
        let (mut same, mut other) = (Vec::new(), Vec::new());
        for a in 0..4 {
            for b in 0..4 {
                if a != b {
                    same.push(cos(&feats[0][a], &feats[0][b]));
                    same.push(cos(&feats[1][a], &feats[1][b]));
                }
                other.push(cos(&feats[0][a], &feats[1][b]));
            }
        }
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        eprintln!("{file}: same-person cosine {:.3}, different people {:.3}", mean(&same), mean(&other));
        assert!(mean(&same) > mean(&other) + 0.1, "{file}");
        assert!((cos(&feats[0][0], &feats[0][0]) - 1.0).abs() < 1e-4, "unit norm");
    }
}
