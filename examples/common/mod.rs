//! What the tuning examples share: a scene and the true person of each detection.
use std::collections::HashMap;

/// The true person of each (camera, frame, detection).
pub type Truth = HashMap<(usize, usize, usize), i64>;

/// The scene at `dir`, its camera names, and `gt/identities.csv` by (camera, frame, detection).
pub fn scene_and_truth(dir: &std::path::Path) -> (troupe::scene::Scene, Vec<String>, Truth) {
    let scene = troupe::ingest::open_scene(dir).unwrap();
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let truth = troupe::io::truth_csv::read_identities(&dir.join("gt/identities.csv"), &names)
        .unwrap()
        .into_iter()
        .map(|r| ((r.camera, r.frame, r.detection), r.person))
        .collect();
    (scene, names, truth)
}
