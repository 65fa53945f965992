mod common;
use troupe::track2d::{LinkParams, TrackletParams};
fn main() {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).unwrap());
    let (scene, _, truth) = common::scene_and_truth(&dir);
    let base = LinkParams::default();
    let variants = vec![
        ("motion only", TrackletParams { no_pixels: true, ..Default::default() }),
        ("pixels", TrackletParams::default()),
        (
            "pixels r1.2",
            TrackletParams {
                link: LinkParams { ratio: 1.2, ratio_crowded: 1.4, ..base.clone() },
                ..Default::default()
            },
        ),
    ];
    for (n, p) in variants {
        let t0 = std::time::Instant::now();
        let t = troupe::track2d::tracklets(&scene, &p, &troupe::job::Job::default()).unwrap().unwrap();
        let m = troupe::eval::tracklet_metrics(&t, &truth);
        println!(
            "{n:>14}: noise {:.2} % len {:.1} frag {:.2} n {}  ({:.1} s)",
            m.noise_pct,
            m.mean_length,
            m.fragmentation,
            m.tracklets,
            t0.elapsed().as_secs_f64()
        );
    }
}
