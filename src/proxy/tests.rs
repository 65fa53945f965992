use super::*;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

fn rendered() -> (tempfile::TempDir, crate::scene::Scene) {
    let dir = tempfile::tempdir().unwrap();
    let p = crate::synth::SynthParams {
        people: 2,
        bystanders: 0,
        cameras: 1,
        frames: 30,
        width: 320,
        height: 180,
        render: true,
        ..Default::default()
    };
    crate::synth::write_scene(&crate::synth::generate(&p), dir.path()).unwrap();
    let scene = crate::ingest::open_scene(dir.path()).unwrap();
    (dir, scene)
}

fn job(cancel: bool) -> Job {
    Job::new(Arc::new(AtomicBool::new(cancel)), Arc::new(|_, _: &str| {}))
}

fn mean_abs_diff(a: &[u8], b: &[u8]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).abs()).sum::<f64>() / a.len() as f64
}

#[test]
fn a_proxy_holds_every_frame_and_reads_them_back_in_any_order() {
    let (dir, scene) = rendered();
    let out = dir.path().join("troupe");
    let src = scene.media[0].clone().unwrap();
    let MediaSource::Video(video) = &src else { panic!("the synthetic scene has video") };
    let name = &scene.cameras[0].name;
    assert!(open_proxy(&out, name, &src).is_none());
    let index = build_proxy(&out, name, &src, &job(false)).unwrap().unwrap();
    assert_eq!(index.frames(), scene.frames[0]);
    assert_eq!((index.width, index.height), (320, 180), "small footage is not upscaled");
    let mut proxy = open_proxy(&out, name, &src).expect("an up-to-date proxy");
    for k in [17, 3, 29, 0] {
        let p = proxy.frame(k).unwrap();
        let original = crate::io::video::decode_frame(video, k).unwrap();
        assert_eq!(p.index, k);
        let d = mean_abs_diff(&p.data, &original.data);
        assert!(d < 4.0, "frame {k}: proxy differs from the footage by {d:.2} per channel");
        // and from a different frame by more: the proxy is not a still
        let other = crate::io::video::decode_frame(video, (k + 15) % 30).unwrap();
        assert!(mean_abs_diff(&p.data, &other.data) > d);
    }
    // the display source reads the proxy; the same frames as the footage decoded at display size
    let mut from_proxy = DisplaySource::new(&out, name, src.clone(), (320, 180));
    assert!(from_proxy.has_proxy());
    let mut direct = DisplaySource::new(&dir.path().join("elsewhere"), name, src.clone(), (320, 180));
    assert!(!direct.has_proxy());
    for k in [0, 1, 2, 20, 5] {
        let a = from_proxy.frame(k).unwrap().unwrap();
        let b = direct.frame(k).unwrap().unwrap();
        assert_eq!(b.index, k);
        assert!(mean_abs_diff(&a.data, &b.data) < 4.0, "frame {k}");
    }
    assert!(from_proxy.frame(30).unwrap().is_none());
}

#[test]
fn a_changed_source_makes_the_proxy_stale_and_a_cancel_leaves_none() {
    let (dir, scene) = rendered();
    let out = dir.path().join("troupe");
    let src = scene.media[0].clone().unwrap();
    let name = &scene.cameras[0].name;
    assert!(build_proxy(&out, name, &src, &job(true)).is_err(), "cancelled");
    assert!(open_proxy(&out, name, &src).is_none());
    let leftovers: Vec<_> = std::fs::read_dir(proxy_dir(&out)).unwrap().collect();
    assert!(leftovers.is_empty(), "a cancelled proxy leaves nothing behind");
    build_proxy(&out, name, &src, &job(false)).unwrap().unwrap();
    assert!(open_proxy(&out, name, &src).is_some());
    let MediaSource::Video(video) = &src else { unreachable!() };
    let mut bytes = std::fs::read(video).unwrap();
    bytes.extend_from_slice(&[0; 16]);
    std::fs::write(video, bytes).unwrap();
    assert!(open_proxy(&out, name, &src).is_none(), "the footage changed");
}

#[test]
fn proxy_sizes_keep_the_aspect_and_are_even() {
    assert_eq!(proxy_size(1920, 1080), (640, 360));
    assert_eq!(proxy_size(1088, 1920), (362, 640));
    assert_eq!(proxy_size(320, 180), (320, 180));
    assert_eq!(proxy_size(641, 481), (640, 480));
}
