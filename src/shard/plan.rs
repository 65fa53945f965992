//! Planning a sharded run: the chunks (a camera × a frame window each) and the command that
//! computes each, for whichever engine runs them — Ray (`scripts/troupe_ray.py` reads the plan as
//! JSON), Slurm (`slurm_scripts`: a job array and a merge job that waits for it), or a shell loop.

use crate::scene::Scene;
use std::path::{Path, PathBuf};

/// One chunk of the plan and the folder it writes.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PlannedChunk {
    /// Stable name (`<camera>_<start>-<end>`), also the chunk folder's name.
    pub id: String,
    pub cameras: Vec<String>,
    pub frames: [usize; 2],
    pub out: PathBuf,
}

/// The chunks of `scene`: each camera with footage cut into windows of `chunk_frames`, or —
/// given `chunks` — into as many equal windows per camera as make at least that many chunks.
/// (One camera per chunk: a chunk then decodes one video; windows cost one key-frame seek each.)
pub fn plan_chunks(scene: &Scene, chunks: Option<usize>, chunk_frames: usize, shards: &Path) -> Vec<PlannedChunk> {
    let cams: Vec<usize> = (0..scene.cameras.len()).filter(|&c| scene.media[c].is_some()).collect();
    let mut plan = Vec::new();
    for &c in &cams {
        let n = scene.frames[c];
        let window = match chunks {
            Some(k) => n.div_ceil(k.div_ceil(cams.len().max(1)).max(1)),
            None => chunk_frames,
        }
        .max(1);
        let name = &scene.cameras[c].name;
        let mut a = 0;
        while a < n {
            let b = (a + window).min(n);
            let id = format!("{name}_{a:06}-{b:06}");
            plan.push(PlannedChunk { out: shards.join(&id), id, cameras: vec![name.clone()], frames: [a, b] });
            a = b;
        }
    }
    plan
}

/// The arguments of `troupe` that compute one chunk (after the binary's name).
pub fn chunk_args(scene: &Path, chunk: &PlannedChunk, extra: &[String]) -> Vec<String> {
    let mut a = vec![
        "run".to_string(),
        scene.display().to_string(),
        "--stages".into(),
        "tracklets,describe".into(),
        "--cameras".into(),
        chunk.cameras.join(","),
        "--frames".into(),
        format!("{}..{}", chunk.frames[0], chunk.frames[1]),
        "--out".into(),
        chunk.out.display().to_string(),
    ];
    a.extend(extra.iter().cloned());
    a
}

/// The arguments of `troupe` that merge the plan's chunks into `out`.
pub fn merge_args(plan: &[PlannedChunk], out: &Path) -> Vec<String> {
    let mut a = vec!["merge".to_string()];
    a.extend(plan.iter().map(|c| c.out.display().to_string()));
    a.push("--out".into());
    a.push(out.display().to_string());
    a
}

/// A word for a POSIX shell: single-quoted unless it is plainly safe.
pub fn shell_word(s: &str) -> String {
    let safe = !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c));
    if safe {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

fn command_line(troupe: &Path, args: &[String]) -> String {
    std::iter::once(shell_word(&troupe.display().to_string()))
        .chain(args.iter().map(|a| shell_word(a)))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Slurm's view of the plan: `chunks.sbatch` (a job array, task i computes chunk i), `merge.sbatch`
/// (the merge), and `submit.sh`, which submits the array and then the merge with
/// `--dependency=afterok:<array>` — the merge starts only when every chunk succeeded. Returns
/// (file name, contents, executable).
pub fn slurm_scripts(
    troupe: &Path,
    scene: &Path,
    plan: &[PlannedChunk],
    extra: &[String],
    out: &Path,
    cpus_per_chunk: usize,
    logs: &Path,
) -> Vec<(String, String, bool)> {
    let mut chunks = format!(
        "#!/bin/bash\n\
         # Troupe: the per-frame stages of {scene}, one chunk per array task ({n} chunks).\n\
         # Every node must see the scene, the models and the chunk folders at these paths (a shared filesystem).\n\
         #SBATCH --job-name=troupe-chunks\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --cpus-per-task={cpus_per_chunk}\n\
         #SBATCH --output={logs}/chunk-%a.log\n\
         set -euo pipefail\n\
         export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-{cpus_per_chunk}}}\"\n\
         case \"$SLURM_ARRAY_TASK_ID\" in\n",
        scene = scene.display(),
        n = plan.len(),
        last = plan.len().saturating_sub(1),
        logs = logs.display(),
    );
    for (i, c) in plan.iter().enumerate() {
        chunks.push_str(&format!(
            "  {i}) exec {} ;;  # {}\n",
            command_line(troupe, &chunk_args(scene, c, extra)),
            c.id
        ));
    }
    chunks.push_str("  *) echo \"no chunk $SLURM_ARRAY_TASK_ID in this plan\" >&2; exit 2 ;;\nesac\n");
    let merge = format!(
        "#!/bin/bash\n\
         # Troupe: merge the {n} chunks into {out} (submitted by submit.sh after every chunk succeeded).\n\
         #SBATCH --job-name=troupe-merge\n\
         #SBATCH --cpus-per-task={cpus_per_chunk}\n\
         #SBATCH --output={logs}/merge.log\n\
         set -euo pipefail\n\
         exec {}\n",
        command_line(troupe, &merge_args(plan, out)),
        n = plan.len(),
        out = out.display(),
        logs = logs.display(),
    );
    let submit = "#!/bin/bash\n\
         # Submits the chunks as a job array, then the merge to run once all of them succeeded.\n\
         set -euo pipefail\n\
         here=\"$(cd \"$(dirname \"$0\")\" && pwd)\"\n\
         array=$(sbatch --parsable \"$here/chunks.sbatch\")\n\
         array=${array%%;*}\n\
         merge=$(sbatch --parsable --dependency=afterok:\"$array\" \"$here/merge.sbatch\")\n\
         echo \"chunks: job $array; merge: job $merge (after every chunk succeeded)\"\n"
        .to_string();
    vec![
        ("chunks.sbatch".into(), chunks, false),
        ("merge.sbatch".into(), merge, false),
        ("submit.sh".into(), submit, true),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_words_survive_spaces_and_quotes() {
        assert_eq!(shell_word("/data/scene_1"), "/data/scene_1");
        assert_eq!(shell_word("my scene"), "'my scene'");
        assert_eq!(shell_word("it's"), r"'it'\''s'");
    }
}
