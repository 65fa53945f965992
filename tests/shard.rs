//! Sharding the per-frame stages: chunks computed apart and merged equal one run (poses byte for
//! byte, tracklets across chunk edges, descriptors), `troupe run` continues from the merge, the
//! Slurm scripts run the plan, a local Ray cluster runs the Pose2Sim demo in 8 chunks — and
//! `troupe merge` refuses chunks that are missing, duplicated, overlapping, computed otherwise or
//! disagreeing, naming them.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_troupe");

fn troupe<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> Output {
    Command::new(BIN).args(args).output().expect("the binary runs")
}

fn ok(o: &Output) -> String {
    assert!(o.status.success(), "{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr)
}

fn refused(o: &Output) -> String {
    assert!(!o.status.success(), "expected a refusal: {}", String::from_utf8_lossy(&o.stdout));
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// A rendered scene (footage + pose files) of 3 cameras.
fn rendered(frames: usize) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let s = dir.path().join("scene");
    let frames = frames.to_string();
    ok(&troupe(&[
        "synth",
        s.to_str().unwrap(),
        "--render",
        "--people",
        "3",
        "--bystanders",
        "1",
        "--cams",
        "3",
        "--frames",
        &frames,
        "--seed",
        "21",
    ]));
    dir
}

/// The plan as JSON: (chunk folder, its troupe arguments) per chunk, and the merge's arguments.
fn plan(
    scene: &Path,
    shards: &Path,
    out: &Path,
    chunks: usize,
    extra: &[&str],
) -> (Vec<(PathBuf, Vec<String>)>, Vec<String>) {
    let mut args =
        vec!["plan".to_string(), scene.display().to_string(), "--shards".into(), shards.display().to_string()];
    args.extend(["--out".into(), out.display().to_string(), "--chunks".into(), chunks.to_string(), "--json".into()]);
    args.extend(["--cpus-per-chunk".into(), "1".into(), "--".into()]);
    args.extend(extra.iter().map(|s| s.to_string()));
    let o = troupe(&args);
    ok(&o);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let strings = |a: &serde_json::Value| -> Vec<String> {
        a.as_array().unwrap().iter().map(|x| x.as_str().unwrap().to_string()).collect()
    };
    let chunks = v["chunks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (PathBuf::from(c["out"].as_str().unwrap()), strings(&c["args"])))
        .collect();
    (chunks, strings(&v["merge"]["args"]))
}

fn same_bytes(a: &Path, b: &Path, rel: &str) {
    let (x, y) = (std::fs::read(a.join(rel)), std::fs::read(b.join(rel)));
    assert!(x.is_ok(), "{} is missing", a.join(rel).display());
    assert!(x.ok() == y.ok(), "{rel} differs between {} and {}", a.display(), b.display());
}

fn same_tree(a: &Path, b: &Path, rel: &str) -> usize {
    let mut names: Vec<String> =
        std::fs::read_dir(a.join(rel)).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().to_string()).collect();
    names.sort();
    let mut theirs: Vec<String> =
        std::fs::read_dir(b.join(rel)).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().to_string()).collect();
    theirs.sort();
    assert_eq!(names, theirs, "{rel}: other files");
    for n in &names {
        same_bytes(a, b, &format!("{rel}/{n}"));
    }
    names.len()
}

fn descriptors_close(a: &Path, b: &Path, tolerance: f32) {
    same_bytes(a, b, "descriptors/index.csv");
    let x = troupe::io::npy::read_npy(&a.join("descriptors/pretrained.npy")).unwrap();
    let y = troupe::io::npy::read_npy(&b.join("descriptors/pretrained.npy")).unwrap();
    assert_eq!((x.rows, x.cols), (y.rows, y.cols));
    assert!(x.rows > 0, "no descriptors");
    let worst = x.data.iter().zip(&y.data).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
    assert!(worst <= tolerance, "descriptors differ by {worst}");
}

fn edit_record(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let p = dir.join("shard.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

fn merge(chunks: &[&Path], out: &Path) -> Output {
    let mut a: Vec<String> = vec!["merge".into()];
    a.extend(chunks.iter().map(|c| c.display().to_string()));
    a.extend(["--out".into(), out.display().to_string()]);
    troupe(&a)
}

#[test]
fn chunks_of_a_rendered_scene_merge_into_one_run_and_bad_chunks_are_refused() {
    let dir = rendered(40);
    let scene = dir.path().join("scene");
    let single = dir.path().join("single");
    ok(&troupe(&["run", scene.to_str().unwrap(), "--stages", "tracklets,describe", "--out", single.to_str().unwrap()]));
    let (shards, merged) = (dir.path().join("chunks"), dir.path().join("merged"));
    // 3 cameras × 3 windows (14 frames: the chunk edges fall inside tracklets)
    let (chunks, merge_args) = plan(&scene, &shards, &merged, 7, &[]);
    assert_eq!(chunks.len(), 9, "{chunks:?}");
    for (_, args) in &chunks {
        ok(&troupe(args));
    }
    let said = ok(&troupe(&merge_args));
    assert!(said.contains("merged 9 chunks of 3 cameras"), "{said}");
    same_bytes(&single, &merged, "tracklets.csv");
    assert_eq!(same_tree(&single, &merged, "tracks/tracklets"), 3);
    descriptors_close(&single, &merged, 0.0);
    // the tracklets cross the chunk edges (frames 14, 28) as the single run's do
    let csv = std::fs::read_to_string(merged.join("tracklets.csv")).unwrap();
    assert!(csv.lines().count() > 1);

    // the global stages continue from the merge; the per-frame ones are up to date
    let said = ok(&troupe(&["run", scene.to_str().unwrap(), "--out", merged.to_str().unwrap(), "--stages", "sync"]));
    assert!(said.contains("tracklets up to date") && said.contains("describe up to date"), "{said}");
    let good = std::fs::read(merged.join("tracklets.csv")).unwrap();

    let dirs: Vec<&Path> = chunks.iter().map(|(d, _)| d.as_path()).collect();
    let elsewhere = dir.path().join("refused");
    // a missing chunk
    let e = refused(&merge(&[&dirs[..4], &dirs[5..]].concat(), &elsewhere));
    assert!(e.contains("missing chunk") && e.contains("cam02") && e.contains("14..28"), "{e}");
    // a duplicated chunk
    let twin = dir.path().join("twin");
    copy_dir(dirs[4], &twin);
    let e = refused(&merge(&[&dirs[..], &[twin.as_path()]].concat(), &elsewhere));
    assert!(e.contains("duplicated chunk") && e.contains(&twin.display().to_string()), "{e}");
    // overlapping ranges
    let extra = dir.path().join("extra");
    ok(&troupe(&[
        "run",
        scene.to_str().unwrap(),
        "--stages",
        "tracklets,describe",
        "--cameras",
        "cam01",
        "--frames",
        "10..20",
        "--out",
        extra.to_str().unwrap(),
    ]));
    let e = refused(&merge(&[&dirs[..], &[extra.as_path()]].concat(), &elsewhere));
    assert!(e.contains("overlapping") && e.contains("cam01 frames 10..14"), "{e}");
    // computed with other parameters, or by another build
    edit_record(&twin, |v| v["votes"]["params"]["pixels"]["levels"] = 2.into());
    let e = refused(&merge(&[&dirs[..4], &[twin.as_path()], &dirs[5..]].concat(), &elsewhere));
    assert!(e.contains("not computed alike") && e.contains("votes"), "{e}");
    edit_record(&twin, |v| v["build"] = "0.0.0+other".into());
    let e = refused(&merge(&[&dirs[..4], &[twin.as_path()], &dirs[5..]].concat(), &elsewhere));
    assert!(e.contains("troupe build") && e.contains(&twin.display().to_string()), "{e}");
    // every chunk of another build than the merge's own
    let e = refused(&merge(&[twin.as_path()], &elsewhere));
    assert!(e.contains("computed by troupe 0.0.0+other"), "{e}");
    // a chunk that did not finish
    std::fs::remove_file(twin.join("shard.json")).unwrap();
    let e = refused(&merge(&[&dirs[..4], &[twin.as_path()], &dirs[5..]].concat(), &elsewhere));
    assert!(e.contains("did not finish"), "{e}");
    // refusals write nothing; the good merge is untouched
    assert!(!elsewhere.join("tracklets.csv").exists());
    assert_eq!(std::fs::read(merged.join("tracklets.csv")).unwrap(), good);
    // a chunk is refused the global stages
    let e = refused(&troupe(&[
        "run",
        scene.to_str().unwrap(),
        "--stages",
        "cluster",
        "--frames",
        "0..10",
        "--out",
        extra.to_str().unwrap(),
    ]));
    assert!(e.contains("global"), "{e}");
}

#[test]
fn detection_in_chunks_is_byte_for_byte_one_detection() {
    let dir = rendered(40);
    let scene = dir.path().join("scene");
    // footage only: the poses are the detector's
    std::fs::remove_dir_all(scene.join("pose")).unwrap();
    let single = dir.path().join("single");
    ok(&troupe(&["detect", scene.to_str().unwrap(), "--out", single.to_str().unwrap()]));
    let mut chunk_dirs = Vec::new();
    for cam in ["cam01", "cam02", "cam03"] {
        // (the writer puts a key frame every 30 frames: windows that start between key frames
        // decode from the one before, frame 0 or frame 30)
        for (a, b) in [(0, 13), (13, 32), (32, 40)] {
            let out = dir.path().join(format!("chunks/{cam}_{a}"));
            let frames = format!("{a}..{b}");
            ok(&troupe(&[
                "detect",
                scene.to_str().unwrap(),
                "--cameras",
                cam,
                "--frames",
                &frames,
                "--out",
                out.to_str().unwrap(),
            ]));
            chunk_dirs.push(out);
        }
    }
    let merged = dir.path().join("merged");
    let dirs: Vec<&Path> = chunk_dirs.iter().map(PathBuf::as_path).collect();
    ok(&merge(&dirs, &merged));
    for cam in ["cam01", "cam02", "cam03"] {
        assert_eq!(same_tree(&single, &merged, &format!("pose/{cam}_json")), 40);
    }
}

#[test]
fn slurm_scripts_run_the_plan() {
    let dir = rendered(24);
    let scene = dir.path().join("scene");
    let single = dir.path().join("single");
    ok(&troupe(&["run", scene.to_str().unwrap(), "--stages", "tracklets,describe", "--out", single.to_str().unwrap()]));
    let (shards, merged, slurm) = (dir.path().join("chunks"), dir.path().join("merged"), dir.path().join("slurm"));
    let said = ok(&troupe(&[
        "plan",
        scene.to_str().unwrap(),
        "--shards",
        shards.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
        "--chunks",
        "6",
        "--cpus-per-chunk",
        "1",
        "--slurm",
        slurm.to_str().unwrap(),
    ]));
    assert!(said.contains("6 chunks"), "{said}");
    let chunks = std::fs::read_to_string(slurm.join("chunks.sbatch")).unwrap();
    assert!(chunks.contains("#SBATCH --array=0-5") && chunks.contains("#SBATCH --cpus-per-task=1"), "{chunks}");
    let submit = std::fs::read_to_string(slurm.join("submit.sh")).unwrap();
    assert!(submit.contains("--dependency=afterok:"), "{submit}");
    for f in ["chunks.sbatch", "merge.sbatch", "submit.sh"] {
        let o = Command::new("bash").arg("-n").arg(slurm.join(f)).output().unwrap();
        assert!(o.status.success(), "{f}: {}", String::from_utf8_lossy(&o.stderr));
    }
    let cluster = LocalSlurm::start(&dir.path().join("slurm-cluster"));
    if let Some(c) = &cluster {
        // a real (one-node) Slurm: the dry run, then the array and the merge that waits for it
        let o = Command::new("sbatch")
            .arg("--test-only")
            .arg(slurm.join("chunks.sbatch"))
            .env("SLURM_CONF", &c.conf)
            .output()
            .unwrap();
        assert!(o.status.success(), "sbatch --test-only: {}", String::from_utf8_lossy(&o.stderr));
        let said = ok(&Command::new("bash").arg(slurm.join("submit.sh")).env("SLURM_CONF", &c.conf).output().unwrap());
        assert!(said.contains("merge: job"), "{said}");
        let t0 = std::time::Instant::now();
        loop {
            let q = Command::new("squeue").arg("-h").env("SLURM_CONF", &c.conf).output().unwrap();
            if String::from_utf8_lossy(&q.stdout).trim().is_empty() {
                break;
            }
            assert!(
                t0.elapsed().as_secs() < 300,
                "the Slurm jobs did not finish: {}",
                String::from_utf8_lossy(&q.stdout)
            );
            std::thread::sleep(std::time::Duration::from_millis(500));
        }
        let log = std::fs::read_to_string(slurm.join("logs/merge.log")).unwrap_or_default();
        assert!(log.contains("merged 6 chunks"), "the merge job: {log}");
        for i in 0..6 {
            assert!(slurm.join(format!("logs/chunk-{i}.log")).exists(), "array task {i} left no log");
        }
    } else {
        eprintln!("no Slurm to start here (scripts/slurm-local needs slurm-wlm, munge and root): the scripts run as Slurm runs them, task by task");
        for i in 0..6 {
            let o = Command::new("bash")
                .arg(slurm.join("chunks.sbatch"))
                .env("SLURM_ARRAY_TASK_ID", i.to_string())
                .output()
                .unwrap();
            ok(&o);
        }
        ok(&Command::new("bash").arg(slurm.join("merge.sbatch")).output().unwrap());
    }
    let o = Command::new("bash").arg(slurm.join("chunks.sbatch")).env("SLURM_ARRAY_TASK_ID", "6").output().unwrap();
    assert!(!o.status.success(), "a task id past the plan must fail");
    same_bytes(&single, &merged, "tracklets.csv");
    descriptors_close(&single, &merged, 0.0);
}

/// A one-node Slurm cluster of this machine (`scripts/slurm-local`), stopped when dropped; `None`
/// where it cannot start (no slurm-wlm, not root).
struct LocalSlurm {
    dir: PathBuf,
    conf: PathBuf,
}

impl LocalSlurm {
    fn start(dir: &Path) -> Option<LocalSlurm> {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm-local");
        let o = Command::new(&script).arg("start").arg(dir).output().ok()?;
        if !o.status.success() {
            eprintln!("scripts/slurm-local: {}", String::from_utf8_lossy(&o.stderr));
            let _ = Command::new(&script).arg("stop").arg(dir).output();
            return None;
        }
        Some(LocalSlurm { dir: dir.to_path_buf(), conf: dir.join("slurm.conf") })
    }
}

impl Drop for LocalSlurm {
    fn drop(&mut self) {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm-local");
        let _ = Command::new(script).arg("stop").arg(&self.dir).output();
    }
}

/// The check: the Pose2Sim demo (4 real videos, detection with the bundled MoveNet) in 8
/// chunks on a local Ray cluster — a head and 2 worker nodes — equals one run, and `troupe run`
/// continues from the merge; a chunk whose overlap frame was detected otherwise is refused.
#[test]
fn the_pose2sim_demo_in_8_chunks_on_a_local_ray_cluster_equals_one_run() {
    let Some(demo) = common::test_data("pose2sim_demo_multiperson") else { return };
    let has_ray = Command::new("python3").args(["-c", "import ray"]).output().is_ok_and(|o| o.status.success());
    assert!(has_ray, "TROUPE_TEST_DATA is set but Ray is not installed (scripts/setup installs it: pip install ray)");
    let dir = tempfile::tempdir().unwrap();
    let single = dir.path().join("single");
    ok(&troupe(&["run", demo.to_str().unwrap(), "--stages", "tracklets,describe", "--out", single.to_str().unwrap()]));
    let (shards, merged, report) =
        (dir.path().join("chunks"), dir.path().join("merged"), dir.path().join("report.json"));
    let driver = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/troupe_ray.py");
    let o = Command::new("python3")
        .arg(&driver)
        .arg(&demo)
        .args(["--shards", shards.to_str().unwrap(), "--out", merged.to_str().unwrap()])
        .args(["--local-cluster", "2", "--chunks", "8", "--troupe", BIN, "--report", report.to_str().unwrap()])
        .output()
        .unwrap();
    let said = ok(&o);
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(r["chunks"].as_array().unwrap().len(), 8, "{said}");
    assert_eq!(r["nodes"].as_array().unwrap().len(), 2, "both worker nodes ran chunks: {said}");
    for cam in ["cam01", "cam02", "cam03", "cam04"] {
        assert_eq!(same_tree(&single, &merged, &format!("pose/{cam}_json")), 100);
    }
    same_bytes(&single, &merged, "tracklets.csv");
    descriptors_close(&single, &merged, 1e-5);
    let said = ok(&troupe(&["run", demo.to_str().unwrap(), "--out", merged.to_str().unwrap(), "--stages", "cluster"]));
    assert!(said.contains("tracklets up to date") && said.contains("describe up to date"), "{said}");
    assert!(said.contains("cluster done"), "{said}");

    // the first chunk of cam01 detected frame 50 too (its link into the next chunk): tampered, refused
    let first = shards.join("cam01_000000-000050");
    let f50 = first.join("pose/cam01_json").join(troupe::io::openpose::pose_file_name("cam01", 50));
    let text = std::fs::read_to_string(&f50).unwrap();
    std::fs::write(&f50, text + "\n").unwrap();
    let mut chunks: Vec<PathBuf> = std::fs::read_dir(&shards).unwrap().map(|e| e.unwrap().path()).collect();
    chunks.sort();
    let dirs: Vec<&Path> = chunks.iter().map(PathBuf::as_path).collect();
    let e = refused(&merge(&dirs, &dir.path().join("again")));
    assert!(e.contains("disagree on cam01 frame 50") && e.contains("cam01_000050-000100"), "{e}");
    // a chunk detected with another model file (its detection key differs)
    edit_record(&shards.join("cam03_000050-000100"), |v| v["detect"]["key"] = "0123456789abcdef0123".into());
    let e = refused(&merge(&dirs, &dir.path().join("again")));
    assert!(e.contains("not computed alike") && e.contains("detection") && e.contains("cam03_000050-000100"), "{e}");
    assert!(!dir.path().join("again/pose").exists(), "a refused merge wrote poses");
}
