//! Tuning helper for the adapt stage: `cargo run --release --example tune_adapt <scene> <out>`
//! (after `troupe run <scene> --out <out>`): adapts the stored pretrained descriptors under a few
//! parameter sets and prints the cross-view 1-NN accuracy of each against gt/identities.csv.
mod common;
use troupe::adapt::{head::TrainParams, AdaptParams};
use troupe::io::npy::Matrix;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (dir, out) = (std::path::PathBuf::from(&args[1]), std::path::PathBuf::from(&args[2]));
    let (scene, names, truth) = common::scene_and_truth(&dir);
    let params = troupe::pipeline::Params::default();
    let (tx, _rx) = std::sync::mpsc::channel();
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let o = troupe::pipeline::run(&scene, &out, &[troupe::pipeline::Stage::Sync], &params, &tx, cancel).unwrap();
    let pre = o.descriptors.unwrap();
    let tracklets = o.tracklets.unwrap();
    let matches = o.sync.unwrap().matches;
    let people: Vec<i64> = pre.index.iter().map(|k| truth.get(k).copied().unwrap_or(-1)).collect();
    let cams: Vec<usize> = pre.index.iter().map(|k| k.0).collect();
    let nn = |d: &troupe::descriptor::Descriptors| {
        let m = Matrix { rows: d.index.len(), cols: d.dims, data: d.data.clone() };
        troupe::eval::descriptor_metrics("x", &m, &people, &cams, 2000).nn_accuracy
    };
    println!("pretrained {:.1}", nn(&pre));
    let t = TrainParams::default();
    let v = |per_group, iterations, lr, epochs, hidden| AdaptParams {
        per_group,
        iterations,
        max_triplets: 100_000,
        labelled: None,
        train: TrainParams { learning_rate: lr, epochs, hidden, ..t.clone() },
    };
    let variants: Vec<(&str, AdaptParams)> = vec![
        ("pg 64 it 4 lr 1e-2 ep 4", v(64, 4, 1e-2, 4, 128)),
        ("pg 64 it 4 lr 1e-2 ep 8", v(64, 4, 1e-2, 8, 128)),
        ("pg 64 it 6 lr 1e-2 ep 4", v(64, 6, 1e-2, 4, 128)),
        ("pg 64 it 4 lr 3e-2 ep 4", v(64, 4, 3e-2, 4, 128)),
        ("pg 64 it 4 lr 1e-2 h 256", v(64, 4, 1e-2, 4, 256)),
    ];
    for (n, p) in variants {
        let t0 = std::time::Instant::now();
        let a = troupe::adapt::adapt(&pre, &tracklets, &matches, &names, None, &p, &troupe::job::Job::default())
            .unwrap()
            .unwrap();
        println!(
            "{n:>20}: adapted {:.1}  rounds {:?}  ({:.1} s)",
            nn(&a.descriptors),
            a.rounds,
            t0.elapsed().as_secs_f64()
        );
    }
}
