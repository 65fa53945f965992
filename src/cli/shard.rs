//! One chunk of a sharded run (`troupe run|detect … --cameras C --frames A..B --out CHUNK`), and
//! `troupe merge` and `troupe plan`, which combine and plan chunks.

use super::detect::ModelArgs;
use std::path::{Path, PathBuf};
use troupe::pipeline::{RunOptions, Stage};
use troupe::scene::Scene;
use troupe::shard::{self, ChunkRequest};

#[derive(clap::Args, Clone, Default)]
pub struct ChunkArgs {
    /// Compute one chunk of a sharded run: these cameras only (comma-separated names; default:
    /// every camera with footage). The chunk goes to `--out` (its own folder), for `troupe merge`.
    #[arg(long, value_delimiter = ',')]
    pub cameras: Vec<String>,
    /// Compute one chunk of a sharded run: frames A..B only (B excluded), or A.. to the end.
    #[arg(long)]
    pub frames: Option<String>,
}

impl ChunkArgs {
    pub fn given(&self) -> bool {
        !self.cameras.is_empty() || self.frames.is_some()
    }
}

/// What a verb asks a chunk for.
pub enum ChunkOf<'a> {
    /// `troupe run … --cameras/--frames`: the stages named (None: both per-frame stages), with
    /// detection first where the scene needs it.
    Run { stages: Option<&'a [Stage]>, options: RunOptions },
    /// `troupe detect … --cameras/--frames`: detection only.
    Detect,
}

/// Computes one chunk of `scene` (at `root`) into `out`.
pub fn compute_chunk(
    scene: Scene,
    root: &Path,
    chunk: &ChunkArgs,
    out: Option<&Path>,
    model: &ModelArgs,
    what: ChunkOf,
) -> anyhow::Result<()> {
    let detect_only = matches!(what, ChunkOf::Detect);
    let (stages, options) = match what {
        ChunkOf::Run { stages, options } => (stages, options),
        ChunkOf::Detect => (Some(&[][..]), RunOptions::default()),
    };
    let Some(out) = out else {
        anyhow::bail!(
            "a chunk (--cameras/--frames) needs its own folder: --out CHUNK_DIR (merged later with `troupe merge`)"
        )
    };
    let per_frame = [Stage::Tracklets, Stage::Describe];
    let stages = stages.map(<[Stage]>::to_vec).unwrap_or_else(|| per_frame.to_vec());
    if let Some(s) = stages.iter().find(|s| !per_frame.contains(s)) {
        anyhow::bail!(
            "--stages {}: a chunk computes only the per-frame stages (tracklets, describe); {} and the stages after \
             it are global: run them on the merged folder (`troupe merge CHUNK… --out OUT`, then `troupe run SCENE \
             --out OUT`)",
            s.name(),
            s.name()
        );
    }
    let cameras: Vec<usize> = if chunk.cameras.is_empty() {
        (0..scene.cameras.len()).filter(|&c| scene.media[c].is_some()).collect()
    } else {
        chunk
            .cameras
            .iter()
            .map(|n| {
                scene.camera_index(n.trim()).ok_or_else(|| {
                    let all: Vec<&str> = scene.cameras.iter().map(|c| c.name.as_str()).collect();
                    anyhow::anyhow!("--cameras {n}: no such camera in {} (cameras: {})", root.display(), all.join(", "))
                })
            })
            .collect::<anyhow::Result<_>>()?
    };
    if cameras.is_empty() {
        anyhow::bail!("{}: no camera has footage: there is nothing to compute per frame", root.display());
    }
    let frames = match &chunk.frames {
        Some(f) => shard::parse_frames(f).map_err(anyhow::Error::msg)?,
        None => 0..usize::MAX,
    };
    let longest = cameras.iter().map(|&c| scene.frames[c]).max().unwrap_or(0);
    if frames.start >= longest {
        anyhow::bail!(
            "--frames {}: past the end of the take ({longest} frames in the longest of these cameras)",
            shard::show(&frames)
        );
    }
    let footage = cameras.iter().any(|&c| scene.media[c].is_some());
    let no_poses = scene.poses.iter().all(|t| t.detection_count() == 0);
    let named = super::detect::model_card(model, root)?;
    let card = match named {
        Some(card) if footage => Some(card),
        _ if footage && (no_poses || detect_only) => Some(super::detect::bundled_card(model)?),
        _ => None,
    };
    let opts = super::detect::options(model);
    let req = ChunkRequest {
        cameras,
        frames: frames.clone(),
        detect: card.as_ref().map(|c| (c, &opts)),
        votes: stages.contains(&Stage::Tracklets),
        describe: stages.contains(&Stage::Describe),
        options: &options,
    };
    let _lock = super::lock_output(out, false)?;
    let (bar, job) = super::progress_job("chunk")?;
    let record = shard::compute_chunk(scene, &req, out, &job);
    bar.finish_and_clear();
    let record = record?;
    let times: Vec<String> = record.seconds.iter().map(|(k, s)| format!("{k} {s:.1} s")).collect();
    println!(
        "chunk {} frames {}: {} → {}",
        record.cameras.join(","),
        shard::show(&frames),
        if times.is_empty() { "nothing to compute".to_string() } else { times.join(", ") },
        out.display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct MergeArgs {
    /// The chunk folders (each with its shard.json).
    #[arg(required = true)]
    chunks: Vec<PathBuf>,
    /// The output folder to merge into (then `troupe run SCENE --out OUT` continues from it).
    #[arg(long)]
    out: PathBuf,
    /// The scene folder, when it is mounted here at another path than the chunks read it.
    #[arg(long)]
    scene: Option<PathBuf>,
}

pub fn merge(a: MergeArgs) -> anyhow::Result<()> {
    let _lock = super::lock_output(&a.out, false)?;
    let (bar, job) = super::progress_job("merge")?;
    let t0 = std::time::Instant::now();
    let s = shard::merge_shards(&a.chunks, &a.out, a.scene.as_deref(), &job);
    bar.finish_and_clear();
    let s = s?;
    let opt = |n: Option<usize>| n.map(|n| n.to_string()).unwrap_or_else(|| "—".into());
    println!(
        "merged {} chunks of {} cameras in {:.1} s: {} pose files, {} tracklets, {} descriptors (the chunks computed \
         for {:.1} s in all)",
        s.chunks,
        s.cameras,
        t0.elapsed().as_secs_f64(),
        s.pose_files,
        opt(s.tracklets),
        opt(s.descriptors),
        s.chunk_seconds
    );
    println!("outputs in {} (continue with `troupe run <scene> --out {}`)", a.out.display(), a.out.display());
    Ok(())
}

#[derive(clap::Args)]
pub struct PlanArgs {
    /// The scene folder (every worker must reach it at this path: a shared filesystem).
    scene: PathBuf,
    /// Where the chunk folders go (one per chunk).
    #[arg(long)]
    shards: PathBuf,
    /// The merged output folder.
    #[arg(long)]
    out: PathBuf,
    /// At least this many chunks (each camera cut into equal windows) …
    #[arg(long)]
    chunks: Option<usize>,
    /// … or windows of this many frames (default 1800: a minute at 30 fps).
    #[arg(long, default_value_t = 1800)]
    chunk_frames: usize,
    /// Print the plan as JSON (chunks with their `troupe` arguments, and the merge's) for a driver.
    #[arg(long)]
    json: bool,
    /// Write Slurm scripts into this folder: a job array of the chunks, the merge, and submit.sh.
    #[arg(long, value_name = "DIR")]
    slurm: Option<PathBuf>,
    /// CPUs per chunk (Slurm's --cpus-per-task; each chunk's detection workers).
    #[arg(long, default_value_t = 4)]
    cpus_per_chunk: usize,
    /// The troupe binary the workers run (default: this one).
    #[arg(long)]
    troupe: Option<PathBuf>,
    /// Further `troupe run` flags for every chunk (models, detection options), after `--`.
    #[arg(last = true)]
    extra: Vec<String>,
}

pub fn plan(a: PlanArgs) -> anyhow::Result<()> {
    let scene = troupe::ingest::open_scene(&a.scene)?;
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (root, shards, out) = (abs(&a.scene), abs(&a.shards), abs(&a.out));
    let plan = shard::plan_chunks(&scene, a.chunks, a.chunk_frames, &shards);
    if plan.is_empty() {
        anyhow::bail!("{}: no camera has footage: there is nothing to compute per frame", a.scene.display());
    }
    let mut extra = a.extra.clone();
    if !extra.iter().any(|x| x == "--workers") {
        extra.extend(["--workers".to_string(), a.cpus_per_chunk.to_string()]);
    }
    let troupe = match a.troupe {
        Some(t) => t,
        None => std::env::current_exe()?,
    };
    if let Some(dir) = &a.slurm {
        std::fs::create_dir_all(dir)?;
        let logs = abs(dir).join("logs");
        // (Slurm opens a job's --output file before the script runs: the folder must exist)
        std::fs::create_dir_all(&logs)?;
        for (name, text, exec) in shard::slurm_scripts(&troupe, &root, &plan, &extra, &out, a.cpus_per_chunk, &logs) {
            let p = dir.join(&name);
            troupe::store::write_atomic(&p, text.as_bytes())?;
            if exec {
                use std::os::unix::fs::PermissionsExt;
                std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755))?;
            }
        }
        eprintln!(
            "{} chunks: Slurm scripts in {} (submit with {})",
            plan.len(),
            dir.display(),
            dir.join("submit.sh").display()
        );
    }
    if a.json {
        let chunks: Vec<serde_json::Value> = plan
            .iter()
            .map(|c| {
                serde_json::json!({ "id": c.id, "cameras": c.cameras, "frames": c.frames,
                "out": c.out, "args": shard::plan::chunk_args(&root, c, &extra) })
            })
            .collect();
        let v = serde_json::json!({ "scene": root, "troupe": troupe, "chunks": chunks,
            "merge": { "args": shard::plan::merge_args(&plan, &out) } });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else if a.slurm.is_none() {
        let t = troupe.display().to_string();
        for c in &plan {
            let words: Vec<String> =
                shard::plan::chunk_args(&root, c, &extra).iter().map(|w| shard::plan::shell_word(w)).collect();
            println!("{} {}", shard::plan::shell_word(&t), words.join(" "));
        }
        let words: Vec<String> =
            shard::plan::merge_args(&plan, &out).iter().map(|w| shard::plan::shell_word(w)).collect();
        println!("{} {}", shard::plan::shell_word(&t), words.join(" "));
    }
    Ok(())
}
