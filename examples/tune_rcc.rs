//! Tuning helper for the appearance clustering: `cargo run --release --example tune_rcc <scene> <out>`
//! (after `troupe run <scene> --out <out>`): clusters the stored adapted descriptors with RCC over
//! the tracklet graph under a few parameter sets (before the pipeline's size filter) and prints ARI / accuracy / clusters against
//! gt/identities.csv.
mod common;
use std::collections::HashMap;
use troupe::cluster::appearance::{cluster_tracklets, AppearanceParams, Known};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (dir, out) = (std::path::PathBuf::from(&args[1]), std::path::PathBuf::from(&args[2]));
    let (scene, names, truth) = common::scene_and_truth(&dir);
    let tracklets = troupe::io::truth_csv::read_tracklets(&out.join("tracklets.csv"), &names).unwrap();
    let set = args.get(3).map_or("adapted", |s| s.as_str());
    let d = troupe::descriptor::load_descriptors(&out, &names, set).unwrap();
    let sync: troupe::sync::SyncResult =
        serde_json::from_slice(&std::fs::read(out.join("sync.json")).unwrap()).unwrap();
    let index: HashMap<(usize, usize), usize> =
        tracklets.iter().enumerate().map(|(k, t)| ((t.camera, t.id), k)).collect();
    let cam = |n: &str| names.iter().position(|m| m == n).unwrap();
    let links: Vec<(usize, usize)> = sync
        .matches
        .iter()
        .filter_map(|m| {
            Some((*index.get(&(cam(&m.camera_a), m.tracklet_a))?, *index.get(&(cam(&m.camera_b), m.tracklet_b))?))
        })
        .collect();
    {
        let labels = troupe::cluster::kmeans::kmeans(&d.data, d.dims, 12, 100, 7);
        let gt: Vec<i64> = d.index.iter().map(|k| truth.get(k).copied().unwrap_or(-1)).collect();
        let pred: Vec<i64> = labels.iter().map(|l| *l as i64).collect();
        println!(
            "k-means 12 on {} descriptors: ARI {:.3} acc {:.1} %",
            pred.len(),
            troupe::eval::adjusted_rand_index(&pred, &gt),
            100.0 * troupe::eval::clustering_accuracy(&pred, &gt)
        );
        if std::env::var_os("KMEANS_ONLY").is_some() {
            return;
        }
    }
    let base = AppearanceParams::default();
    let variants: Vec<(&str, AppearanceParams, bool)> = vec![
        ("default", base.clone(), true),
        ("no RCC (tracklet means)", AppearanceParams { rcc_refine: false, ..base.clone() }, true),
        ("no sync matches", base.clone(), false),
        ("no trim", AppearanceParams { trim: 0.0, ..base.clone() }, true),
        ("10 neighbours", AppearanceParams { neighbours: 10, ..base.clone() }, true),
    ];
    for (name, p, use_links) in variants {
        let t0 = std::time::Instant::now();
        let l = if use_links { links.clone() } else { Vec::new() };
        let labels = cluster_tracklets(&scene, &tracklets, &d, Known { matches: &l, ..Default::default() }, &p).labels;
        let mut pred = Vec::new();
        let mut gt = Vec::new();
        for (t, lab) in tracklets.iter().zip(&labels) {
            for &(f, det) in &t.members {
                pred.push(lab.map_or(-1, |l| l as i64));
                gt.push(truth.get(&(t.camera, f, det)).copied().unwrap_or(-1));
            }
        }
        if let Ok(path) = std::env::var("DUMP") {
            let text: String = pred.iter().zip(&gt).map(|(p, g)| format!("{p},{g}\n")).collect();
            std::fs::write(format!("{path}.{}.csv", name.replace(' ', "_")), text).unwrap();
        }
        let clusters: std::collections::HashSet<i64> = pred.iter().copied().filter(|&p| p >= 0).collect();
        let unassigned = pred.iter().filter(|&&p| p < 0).count();
        println!(
            "{name:16} ARI {:.3} acc {:.1} % clusters {} unassigned {unassigned}/{} ({:.1} s)",
            troupe::eval::adjusted_rand_index(&pred, &gt),
            100.0 * troupe::eval::clustering_accuracy(&pred, &gt),
            clusters.len(),
            pred.len(),
            t0.elapsed().as_secs_f64()
        );
    }
}
