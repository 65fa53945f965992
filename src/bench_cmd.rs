//! `troupe bench`: times the stages on synthetic scenes of a stated size. Figures go to BENCHMARKS.md.

use std::time::Instant;
use troupe::job::Job;
use troupe::synth::{generate, write_scene, SynthParams};

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Smaller scenes (a quick check that the benchmark runs).
    #[arg(long)]
    quick: bool,
}

fn time<T>(what: &str, f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let r = f();
    let s = t.elapsed().as_secs_f64();
    println!("{what:<58} {s:>8.3} s");
    (r, s)
}

pub fn bench(a: BenchArgs) -> anyhow::Result<()> {
    let (cams, frames, people) = if a.quick { (4, 120, 6) } else { (10, 600, 14) };
    println!("threads: {}", rayon::current_num_threads());
    for moving in [false, true] {
        let p = SynthParams {
            seed: 1,
            people,
            bystanders: 2,
            cameras: cams,
            frames,
            max_offset: 60,
            moving,
            ..Default::default()
        };
        let dir = tempfile::tempdir()?;
        let label =
            format!("{cams} cameras × {frames} frames × {people}+2 people{}", if moving { ", moving" } else { "" });
        println!("\n{label}");
        let (scene, _) = time("  synth (generate + write)", || {
            write_scene(&generate(&p), dir.path())?;
            troupe::ingest::open_scene(dir.path()).map_err(anyhow::Error::from)
        });
        let scene = scene?;
        let dets = scene.detection_count();
        let (tracklets, t_link) =
            time("  tracklets (JSON-only linking)", || troupe::track2d::tracklets(&scene, &Default::default()));
        println!("  {:<56} {:>8.0} detections/s", "", dets as f64 / t_link);
        let (sync, t_sync) = time("  sync stage (offset scan over [-120, 120], all pairs)", || {
            troupe::sync::synchronise(&scene, &tracklets, &Default::default(), &Job::default())
        });
        let sync = sync?;
        let pairs = cams * (cams - 1) / 2;
        println!("  {:<56} {:>8.1} pair-offsets/ms", "", (pairs * 241) as f64 / (t_sync * 1000.0));
        let mut synced = scene.clone();
        for (c, cam) in scene.cameras.iter().enumerate() {
            synced.timeline.offsets[c] = sync.offsets.get(&cam.name).copied().flatten();
        }
        time("  cluster (geometry: multi-view graph + merge)", || {
            troupe::cluster::identities_from_geometry(&synced, &tracklets, &Default::default(), &Job::default())
        })
        .0?;
    }
    Ok(())
}
