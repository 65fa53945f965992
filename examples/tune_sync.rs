//! Sync on a real scene after `troupe run`: offsets found for several agreement thresholds.
//!   cargo run --release --example tune_sync -- SCENE
use troupe::sync::SyncParams;
fn main() {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).expect("a scene folder"));
    let out = troupe::store::default_out_dir(&dir);
    let mut scene = troupe::ingest::open_scene(&dir).unwrap();
    if out.join("pose").is_dir() {
        troupe::ingest::attach_pose_folders(&mut scene, &out.join("pose")).unwrap();
    }
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let tracklets = troupe::io::truth_csv::read_tracklets(&out.join("tracklets.csv"), &names).unwrap();
    let d = troupe::descriptor::load_descriptors(&out, &names, "pretrained").ok();
    for (tau, frac) in [(8.0, 0.75), (16.0, 0.75), (24.0, 0.75), (16.0, 0.6), (32.0, 0.6)] {
        let p = SyncParams { tau_px: tau, joint_frac: frac, ..Default::default() };
        let r = troupe::sync::synchronise(&scene, &tracklets, d.as_ref(), &p, &troupe::job::Job::default()).unwrap();
        let scores: Vec<String> = r.pairs.iter().map(|q| format!("{:.0}/{:.0}", q.score, q.runner_up)).collect();
        println!("tau {tau:>4} frac {frac}: {:?} matches {} pairs {:?}", r.offsets, r.matches.len(), scores);
    }
}
