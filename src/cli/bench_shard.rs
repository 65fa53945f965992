//! `troupe bench --shard SCENE`: the cost of sharding detection alone, then the per-frame stages
//! (detect, the tracklets' pixel votes, descriptors), and the throughput of k local workers. Every process gets one CPU
//! (`taskset` where it exists, one ONNX worker, one rayon thread), so that a chunk's time is what
//! one worker of a cluster spends on it:
//! - the single run's wall time, and the sum of the chunks' wall times (sharding's overhead: the
//!   extra seeks from each chunk's key frame, one more frame detected per chunk, process and
//!   model start-up);
//! - the wall time of the chunks on k = 1 and 2 workers (frames per second), and the merge's;
//! - that the merge equals the single run (poses byte for byte, tracklets, descriptors).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// Runs `troupe <args>` on one CPU (`cpu`), returning its wall time; fails with its stderr.
fn timed(troupe: &Path, args: &[String], cpu: usize) -> anyhow::Result<f64> {
    static PINNED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let pinned = *PINNED.get_or_init(|| Command::new("taskset").arg("-V").output().is_ok_and(|o| o.status.success()));
    let mut cmd = if pinned {
        let mut c = Command::new("taskset");
        c.arg("-c").arg(cpu.to_string()).arg(troupe);
        c
    } else {
        Command::new(troupe)
    };
    cmd.args(args).env("RAYON_NUM_THREADS", "1");
    let t0 = Instant::now();
    let out = cmd.output()?;
    let s = t0.elapsed().as_secs_f64();
    if !out.status.success() {
        anyhow::bail!("troupe {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr));
    }
    Ok(s)
}

/// Chunks on `k` workers (worker i pinned to CPU i mod cores); returns (wall time, each chunk's time).
fn on_workers(troupe: &Path, chunks: &[Vec<String>], k: usize) -> anyhow::Result<(f64, Vec<f64>)> {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let t0 = Instant::now();
    let times: Vec<anyhow::Result<Vec<(usize, f64)>>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..k)
            .map(|w| {
                let next = &next;
                s.spawn(move || {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(args) = chunks.get(i) else { break };
                        mine.push((i, timed(troupe, args, w % cores)?));
                    }
                    Ok(mine)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("worker thread")).collect()
    });
    let wall = t0.elapsed().as_secs_f64();
    let mut each = vec![0.0; chunks.len()];
    for r in times {
        for (i, s) in r? {
            each[i] = s;
        }
    }
    Ok((wall, each))
}

pub fn shard(scene: &Path, chunks: usize, extra: &[String]) -> anyhow::Result<()> {
    let opened = troupe::ingest::open_scene(scene)?;
    let root = std::path::absolute(scene)?;
    let frames: usize =
        (0..opened.cameras.len()).filter(|&c| opened.media[c].is_some()).map(|c| opened.frames[c]).sum();
    println!("scene {} ({} frames with footage), {chunks} chunks, one CPU per process", root.display(), frames);
    println!("\ndetection alone (`troupe detect`, chunks by `troupe detect --cameras C --frames A..B`)");
    measure(&opened, &root, chunks, &[], true)?;
    println!("\nthe per-frame stages (detect, tracklets' votes, describe; `troupe run --stages tracklets,describe`)");
    measure(&opened, &root, chunks, extra, false)
}

/// One row set: the single run, then the chunks on 1 and 2 workers, merged and compared.
fn measure(
    opened: &troupe::scene::Scene,
    root: &Path,
    chunks: usize,
    extra: &[String],
    detect_only: bool,
) -> anyhow::Result<()> {
    let troupe = std::env::current_exe()?;
    let frames: usize =
        (0..opened.cameras.len()).filter(|&c| opened.media[c].is_some()).map(|c| opened.frames[c]).sum();
    let tmp = tempfile::tempdir()?;
    let mut extra = extra.to_vec();
    extra.extend(["--workers".to_string(), "1".to_string()]);
    let single_out = tmp.path().join("single");
    let mut single = if detect_only {
        vec!["detect".to_string(), root.display().to_string()]
    } else {
        vec!["run".to_string(), root.display().to_string(), "--stages".into(), "tracklets,describe".into()]
    };
    single.extend(["--out".to_string(), single_out.display().to_string()]);
    single.extend(extra.iter().cloned());
    let t_single = timed(&troupe, &single, 0)?;
    println!("{:<44} {t_single:>8.2} s  ({:.1} frames/s)", "single run", frames as f64 / t_single);

    let mut walls = Vec::new();
    for k in [1usize, 2] {
        let shards = tmp.path().join(format!("chunks-{k}"));
        let plan = troupe::shard::plan_chunks(opened, Some(chunks), 1800, &shards);
        let args: Vec<Vec<String>> = plan
            .iter()
            .map(|c| {
                let mut a = troupe::shard::plan::chunk_args(root, c, &extra);
                if detect_only {
                    // `troupe detect SCENE --cameras … --frames … --out …` (no stages)
                    a[0] = "detect".into();
                    a.drain(2..4);
                }
                a
            })
            .collect();
        let (wall, each) = on_workers(&troupe, &args, k)?;
        let merged = tmp.path().join(format!("merged-{k}"));
        let t_merge = timed(&troupe, &troupe::shard::plan::merge_args(&plan, &merged), 0)?;
        let sum: f64 = each.iter().sum();
        if k == 1 {
            println!(
                "{:<44} {sum:>8.2} s  (overhead {:.3}× the single run)",
                format!("sum of the {} chunks", plan.len()),
                sum / t_single
            );
            let longest = each.iter().cloned().fold(0.0, f64::max);
            println!("{:<44} {longest:>8.2} s", "longest chunk");
        }
        println!(
            "{:<44} {wall:>8.2} s  ({:.1} frames/s; merge {t_merge:.2} s)",
            format!("{} chunks on {k} worker{}", plan.len(), if k > 1 { "s" } else { "" }),
            frames as f64 / wall
        );
        walls.push(wall);
        let same = compare(&single_out, &merged)?;
        println!("{:<44} {same}", "merged against the single run");
    }
    println!("{:<44} {:>8.2}×", "speed-up of 2 workers over 1", walls[0] / walls[1]);
    Ok(())
}

/// Whether the merged folder holds the single run's artifacts: pose files byte for byte, the
/// tracklets' files, descriptors within 1e-5 (an ONNX backbone batches differently per chunk).
fn compare(single: &Path, merged: &Path) -> anyhow::Result<String> {
    fn files(dir: &Path, under: &Path, out: &mut Vec<PathBuf>) {
        if let Ok(rd) = std::fs::read_dir(dir) {
            for e in rd.flatten() {
                let p = e.path();
                if p.is_dir() {
                    files(&p, under, out);
                } else if let Ok(rel) = p.strip_prefix(under) {
                    out.push(rel.to_path_buf());
                }
            }
        }
    }
    let mut list = Vec::new();
    for sub in ["pose", "tracks/tracklets"] {
        files(&single.join(sub), single, &mut list);
    }
    list.extend([PathBuf::from("tracklets.csv"), PathBuf::from("descriptors/index.csv")]);
    list.retain(|rel| single.join(rel).exists());
    let mut differ = Vec::new();
    for rel in &list {
        if std::fs::read(single.join(rel)).ok() != std::fs::read(merged.join(rel)).ok() {
            differ.push(rel.display().to_string());
        }
    }
    let npy = |d: &Path| troupe::io::npy::read_npy(&d.join("descriptors/pretrained.npy")).ok();
    let worst = match (npy(single), npy(merged)) {
        (Some(a), Some(b)) if a.rows == b.rows && a.cols == b.cols => {
            a.data.iter().zip(&b.data).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max)
        }
        (None, None) => 0.0,
        _ => f32::INFINITY,
    };
    Ok(if differ.is_empty() && worst <= 1e-5 {
        format!("identical ({} files; descriptors differ by at most {worst:.1e})", list.len())
    } else {
        format!(
            "DIFFERENT: {} of {} files ({}…); descriptors up to {worst:.1e}",
            differ.len(),
            list.len(),
            differ.first().cloned().unwrap_or_default()
        )
    })
}
