use std::collections::HashMap;
use troupe::track2d::LinkParams;
fn main() {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).unwrap());
    let scene = troupe::ingest::open_scene(&dir).unwrap();
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let truth: HashMap<_, _> = troupe::io::truth_csv::read_identities(&dir.join("gt/identities.csv"), &names)
        .unwrap()
        .into_iter()
        .map(|r| ((r.camera, r.frame, r.detection), r.person))
        .collect();
    let base = LinkParams::default();
    let variants = vec![
        ("default", base.clone()),
        ("ratio1.3", LinkParams { ratio: 1.3, ratio_crowded: 2.0, ..base.clone() }),
        ("ratio1.2c1.5", LinkParams { ratio: 1.2, ratio_crowded: 1.5, ..base.clone() }),
        ("r1.4c1.8", LinkParams { ratio: 1.4, ratio_crowded: 1.8, ..base.clone() }),
        ("r1.3c1.6", LinkParams { ratio: 1.3, ratio_crowded: 1.6, ..base.clone() }),
        ("jump5", LinkParams { speed_jump: 5.0, ..base.clone() }),
        ("nojump", LinkParams { speed_jump: 1e9, ..base.clone() }),
    ];
    for (n, p) in variants {
        let t = troupe::track2d::tracklets(&scene, &p);
        let m = troupe::eval::tracklet_metrics(&t, &truth);
        println!(
            "{n:>14}: noise {:.2} % len {:.1} frag {:.2} n {}",
            m.noise_pct, m.mean_length, m.fragmentation, m.tracklets
        );
    }
}
