//! Reliability: fuzzed readers, kill -9 in the middle of runs and of edits, two runs on one output
//! folder, a full disk, hostile sizes and places. CI runs reduced counts; the full counts of
//! RELIABILITY.md come from the same tests with `TROUPE_KILLS`, `TROUPE_EDIT_KILLS` and
//! `TROUPE_FUZZ_EXECS` set. Every randomised test prints its seed (`TROUPE_RELIABILITY_SEED` replays it).

mod common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use troupe::fuzzing::mutate::Rng;

fn troupe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_troupe"))
}

fn count(var: &str, default: usize) -> usize {
    std::env::var(var).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// A fresh seed per run (printed), or the one given to replay a failure.
fn seed(test: &str) -> u64 {
    let s = std::env::var("TROUPE_RELIABILITY_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or_else(|| {
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64 % 1_000_000
    });
    eprintln!("{test}: seed {s} (TROUPE_RELIABILITY_SEED={s} replays it)");
    s
}

fn synth(dir: &Path, seed: u64) {
    synth_with(dir, seed, &[]);
}

fn synth_with(dir: &Path, seed: u64, extra: &[&str]) {
    let st = troupe()
        .arg("synth")
        .arg(dir)
        .args(["--people", "4", "--bystanders", "1", "--cams", "3", "--frames", "150", "--seed", &seed.to_string()])
        .args(extra)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "troupe synth failed");
}

fn run_to_end(scene: &Path, out: &Path) {
    let o = troupe().arg("run").arg(scene).arg("--out").arg(out).output().unwrap();
    assert!(o.status.success(), "troupe run failed: {}", String::from_utf8_lossy(&o.stderr));
}

/// The artifact files of an output folder by relative path, without the manifest (its records
/// carry the time they were written), the lock and hidden temp files.
fn artifacts(out: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![out.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().to_string();
            if p.is_dir() {
                stack.push(p);
            } else if name != "manifest.json" && name != troupe::pipeline::RUN_OPTIONS && !name.starts_with('.') {
                // (run_options.json: how the CLI was asked to run, not something the stages compute)
                let rel = p.strip_prefix(out).unwrap().to_string_lossy().to_string();
                files.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    files
}

/// The files on which two outputs differ (for messages that name them rather than dump bytes).
fn differing(a: &BTreeMap<String, Vec<u8>>, b: &BTreeMap<String, Vec<u8>>) -> Vec<String> {
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter().filter(|k| a.get(*k) != b.get(*k)).cloned().collect()
}

/// Hidden files a writer leaves behind (temp files of atomic writes, locks).
fn leftovers(out: &Path) -> Vec<String> {
    let mut found = Vec::new();
    let mut stack = vec![out.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            if e.path().is_dir() {
                stack.push(e.path());
            } else if e.file_name().to_string_lossy().starts_with('.') {
                found.push(e.path().display().to_string());
            }
        }
    }
    found
}

/// Lines of a child's stream, collected on a thread.
fn collect_lines(stream: impl std::io::Read + Send + 'static) -> std::sync::mpsc::Receiver<String> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

fn kill(child: &mut Child) {
    let _ = child.kill(); // SIGKILL on Unix
    let _ = child.wait();
}

const STAGES: [&str; 7] = ["tracklets", "describe", "sync", "calibrate", "adapt", "cluster", "reconstruct"];

/// Runs `troupe run` to the end, returning when each stage's line arrived (from the start).
fn timed_run(scene: &Path, out: &Path) -> Vec<Duration> {
    let t0 = Instant::now();
    let mut child = troupe()
        .arg("run")
        .arg(scene)
        .arg("--out")
        .arg(out)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let lines = collect_lines(child.stderr.take().unwrap());
    let mut at = vec![Duration::ZERO; STAGES.len()];
    for l in lines.iter() {
        if let Some(i) = stage_of_line(&l) {
            at[i] = t0.elapsed();
        }
    }
    assert!(child.wait().unwrap().success());
    at
}

/// The stage a summary line of `troupe run` reports on (`"   sync done: …"`).
fn stage_of_line(l: &str) -> Option<usize> {
    STAGES.iter().position(|st| l.trim_start().starts_with(&format!("{st} ")))
}

#[test]
fn kill_9_at_random_moments_tears_nothing_and_resumed_runs_are_identical() {
    let kills = count("TROUPE_KILLS", 12);
    let s = seed("kill -9 during runs");
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("scene");
    // TROUPE_KILL_FOOTAGE=1: a rendered scene, so that describe and adapt do real work when killed
    let footage = std::env::var_os("TROUPE_KILL_FOOTAGE").is_some();
    synth_with(&scene, s, if footage { &["--render", "--size", "320x180"] } else { &[] });
    let reference = d.path().join("reference");
    let ends = timed_run(&scene, &reference);
    // how long each stage took (the first includes opening the scene)
    let took: Vec<Duration> =
        (0..STAGES.len()).map(|i| ends[i] - if i == 0 { Duration::ZERO } else { ends[i - 1] }).collect();
    let want = artifacts(&reference);
    assert!(want.contains_key("identities.csv") && want.contains_key("skeletons3d.csv"), "{:?}", want.keys());
    let mut rng = Rng::new(s);
    let out = d.path().join("out");
    let (mut done, mut resumed) = (0, 0);
    let mut per_stage: BTreeMap<&str, usize> = BTreeMap::new();
    while done < kills {
        // sometimes from nothing, else resuming what the last kill left
        if rng.chance(0.25) && out.exists() {
            std::fs::remove_dir_all(&out).unwrap();
        }
        // a stage at random, and a moment inside it: after the line of the stage before it, a
        // random share of the stage's own duration (resumed runs skip what is up to date)
        let target = rng.below(STAGES.len());
        let mut child = troupe()
            .arg("run")
            .arg(&scene)
            .arg("--out")
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let lines = collect_lines(child.stderr.take().unwrap());
        let mut seen: Vec<String> = Vec::new();
        if target > 0 {
            while let Ok(l) = lines.recv_timeout(Duration::from_secs(120)) {
                let before = stage_of_line(&l).is_some_and(|i| i + 1 >= target);
                seen.push(l);
                if before {
                    break;
                }
            }
        }
        std::thread::sleep(took[target].mul_f64(rng.below(1000) as f64 / 1000.0));
        if let Some(status) = child.try_wait().unwrap() {
            // it finished first: the resumed run must equal the uninterrupted one
            assert!(status.success());
            let _ = lines.iter().count();
            assert_eq!(artifacts(&out), want, "a resumed run differs from the uninterrupted one (seed {s})");
            resumed += 1;
            std::fs::remove_dir_all(&out).unwrap();
            continue;
        }
        kill(&mut child);
        done += 1;
        seen.extend(lines.try_iter());
        let last = seen.iter().filter_map(|l| stage_of_line(l)).max();
        let killed_in = match last {
            None => "tracklets",
            Some(i) if i + 1 < STAGES.len() => STAGES[i + 1],
            Some(_) => "after the last stage",
        };
        *per_stage.entry(killed_in).or_default() += 1;
        // every file there is whole and is exactly what the uninterrupted run wrote
        for (rel, bytes) in artifacts(&out) {
            let w = want.get(&rel).unwrap_or_else(|| panic!("{rel}: a file the uninterrupted run has not (seed {s})"));
            assert!(w == &bytes, "{rel}: torn or different after a kill in {killed_in} (seed {s})");
        }
        let store = troupe::store::Store::open(&out).expect("the manifest stays readable after a kill");
        assert_eq!(store.verify(), Vec::<String>::new(), "recorded files match their hashes (seed {s})");
        // now and then, resume to the end right away: the answer is the uninterrupted run's
        if rng.chance(0.2) {
            run_to_end(&scene, &out);
            let got = artifacts(&out);
            assert!(
                got == want,
                "a run resumed after a kill in {killed_in} differs (seed {s}): {:?}",
                differing(&got, &want)
            );
            resumed += 1;
        }
    }
    run_to_end(&scene, &out);
    assert_eq!(artifacts(&out), want, "the run resumed after the last kill differs (seed {s})");
    assert_eq!(leftovers(&out), Vec::<String>::new(), "temp files are cleaned up");
    eprintln!("{done} kills survived, {} resumed runs identical; kills per stage: {per_stage:?}", resumed + 1);
}

/// The child side of the edit-kill test: edits at random through the review API, printing each
/// edit once `apply` has returned (it is fsynced then: acknowledged). Run only by that test.
#[test]
#[ignore = "the child process of kill_9_during_edits_loses_no_acknowledged_edit"]
fn edit_driver_child() {
    let (Ok(scene), Ok(out), Ok(seed)) =
        (std::env::var("TROUPE_EDIT_SCENE"), std::env::var("TROUPE_EDIT_OUT"), std::env::var("TROUPE_EDIT_SEED"))
    else {
        return;
    };
    use std::io::Write;
    let scene = troupe::ingest::open_scene(Path::new(&scene)).unwrap();
    let (mut r, _) = troupe::review::open_review(&scene, Path::new(&out)).unwrap();
    let mut rng = Rng::new(seed.parse().unwrap());
    let stdout = std::io::stdout();
    for _ in 0..100_000 {
        let people: Vec<i64> = r.people().iter().map(|p| p.id).collect();
        let n_tracklets = r.tracklets.len();
        let pick = |rng: &mut Rng| people[rng.below(people.len())];
        let before = r.edit_log().len();
        let res = match rng.below(7) {
            _ if people.len() < 2 => r.undo(),
            0 => r.merge(pick(&mut rng), pick(&mut rng)),
            1 => {
                let p = pick(&mut rng);
                let ts: Vec<usize> = (0..n_tracklets).filter(|&k| r.association().tracklet_person[k] == p).collect();
                r.split_tracklets(p, &ts[..ts.len() / 2])
            }
            2 => r.assign(rng.below(n_tracklets), pick(&mut rng)),
            3 | 4 => r.undo(),
            5 => r.redo(),
            _ => r.rename(pick(&mut rng), &format!("p{}", rng.below(100))),
        };
        if res.is_ok() && r.edit_log().len() > before {
            let line = serde_json::to_string(r.edit_log().last().unwrap()).unwrap();
            let mut o = stdout.lock();
            writeln!(o, "\nACK\t{line}").unwrap();
            o.flush().unwrap();
        }
    }
}

#[test]
fn kill_9_during_edits_loses_no_acknowledged_edit() {
    let kills = count("TROUPE_EDIT_KILLS", 20);
    let s = seed("kill -9 during edits");
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("scene");
    synth(&scene, s);
    let out = d.path().join("out");
    run_to_end(&scene, &out);
    let log_path = out.join(troupe::cluster::edits::EDIT_LOG);
    let mut rng = Rng::new(s);
    let (mut acked_total, mut kept) = (0, 0usize);
    for k in 0..kills {
        let mut child = Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "edit_driver_child", "--ignored", "--nocapture", "--test-threads=1"])
            .env("TROUPE_EDIT_SCENE", &scene)
            .env("TROUPE_EDIT_OUT", &out)
            .env("TROUPE_EDIT_SEED", (s * 1000 + k as u64).to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let lines = collect_lines(child.stdout.take().unwrap());
        // wait for the first acknowledged edit, then a random moment more
        let first = lines.recv_timeout(Duration::from_secs(60));
        std::thread::sleep(Duration::from_micros(rng.below(300_000) as u64));
        kill(&mut child);
        let acked: Vec<troupe::cluster::edits::Edit> = first
            .into_iter()
            .chain(lines.iter())
            .filter_map(|l| l.strip_prefix("ACK\t").map(|j| serde_json::from_str(j).unwrap()))
            .collect();
        let log = troupe::cluster::edits::read_edit_log(&log_path).expect("the log stays readable after a kill");
        assert!(log.len() >= kept + acked.len(), "edits acknowledged before the kill are missing (seed {s}, kill {k})");
        assert_eq!(&log[kept..kept + acked.len()], acked.as_slice(), "the log holds what was acknowledged (seed {s})");
        assert!(log.len() <= kept + acked.len() + 1, "at most the one edit in flight is extra");
        // the log replays: the review opens with every edit in it
        let sc = troupe::ingest::open_scene(&scene).unwrap();
        let (r, _) = troupe::review::open_review(&sc, &out).expect("the review reopens after a kill");
        assert_eq!(r.edit_log().len(), log.len());
        kept = log.len();
        acked_total += acked.len();
    }
    assert!(acked_total > kills, "the driver made edits ({acked_total})");
    eprintln!("{kills} kills during edits: {acked_total} acknowledged edits, all in the log and replayed");
}

#[test]
fn a_second_run_is_refused_naming_the_first_or_waits_for_it_and_a_stale_lock_is_taken() {
    let s = seed("two runs");
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("scene");
    synth(&scene, s);
    let reference = d.path().join("reference");
    run_to_end(&scene, &reference);
    let out = d.path().join("out");
    let mut first = troupe().arg("run").arg(&scene).arg("--out").arg(&out).stderr(Stdio::null()).spawn().unwrap();
    let lock = out.join(troupe::store::LOCK_FILE);
    let t0 = Instant::now();
    while !lock.exists() {
        assert!(t0.elapsed() < Duration::from_secs(30), "the first run takes the lock");
        std::thread::sleep(Duration::from_millis(5));
    }
    let second = troupe().arg("run").arg(&scene).arg("--out").arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success());
    assert!(err.contains(&format!("pid {}", first.id())) && err.contains("--wait"), "{err}");
    let waiter = troupe().arg("run").arg(&scene).arg("--out").arg(&out).arg("--wait").output().unwrap();
    assert!(first.wait().unwrap().success());
    assert!(waiter.status.success(), "{}", String::from_utf8_lossy(&waiter.stderr));
    assert!(String::from_utf8_lossy(&waiter.stderr).contains("waiting for"));
    assert_eq!(artifacts(&out), artifacts(&reference));
    // a lock whose process was killed
    let mut victim = troupe().arg("run").arg(&scene).arg("--out").arg(d.path().join("out2")).spawn().unwrap();
    while !d.path().join("out2").join(troupe::store::LOCK_FILE).exists() {
        std::thread::sleep(Duration::from_millis(5));
    }
    kill(&mut victim);
    run_to_end(&scene, &d.path().join("out2"));
    assert_eq!(artifacts(&d.path().join("out2")), artifacts(&reference));
}

#[test]
fn a_full_disk_during_an_artifact_write_or_an_edit_loses_nothing() {
    use troupe::pipeline::{run, Params, Stage};
    let d = tempfile::tempdir().unwrap();
    let scene_dir = d.path().join("scene");
    synth(&scene_dir, 3);
    let reference = d.path().join("reference");
    run_to_end(&scene_dir, &reference);
    let scene = troupe::ingest::open_scene(&scene_dir).unwrap();
    let out = d.path().join("out");
    let (tx, _rx) = std::sync::mpsc::channel();
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    // the suffix names this test's own file, so tests running beside it are not affected
    let target = out.join("identities.csv");
    troupe::store::simulate_full_disk(Some(&target.to_string_lossy()));
    let e = run(&scene, &out, &[Stage::Reconstruct], &Params::default(), &tx, cancel.clone()).unwrap_err().to_string();
    troupe::store::simulate_full_disk(None);
    assert!(e.contains("identities.csv") && e.contains("No space left"), "{e}");
    assert!(!target.exists(), "no half-written identities");
    assert_eq!(leftovers(&out), Vec::<String>::new(), "the temp file went with the failure");
    let store = troupe::store::Store::open(&out).unwrap();
    assert_eq!(store.verify(), Vec::<String>::new());
    assert!(store.existing("sync").is_some() && store.existing("cluster").is_none());
    drop(store);
    run(&scene, &out, &[Stage::Reconstruct], &Params::default(), &tx, cancel).unwrap();
    let (got, want) = (artifacts(&out), artifacts(&reference));
    assert!(got == want, "after the disk has room again the run completes as usual: {:?}", differing(&got, &want));

    // an edit that cannot be written is not acknowledged, and the log before it stands
    let (mut r, _) = troupe::review::open_review(&scene, &out).unwrap();
    let people: Vec<i64> = r.people().iter().map(|p| p.id).collect();
    r.rename(people[0], "Ada").unwrap();
    let log = out.join(troupe::cluster::edits::EDIT_LOG);
    troupe::store::simulate_full_disk(Some(&log.to_string_lossy()));
    let e = r.rename(people[1], "Grace").unwrap_err().to_string();
    troupe::store::simulate_full_disk(None);
    assert!(e.contains("No space left"), "{e}");
    r.rename(people[2], "Edsger").unwrap();
    let back = troupe::cluster::edits::read_edit_log(&log).unwrap();
    let names: Vec<String> = back
        .iter()
        .filter_map(|e| match e {
            troupe::cluster::edits::Edit::Rename { name, .. } => Some(name.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(names, ["Ada", "Edsger"], "the failed edit left no trace, the others are all there");
}

#[test]
fn fuzz_targets_survive_seeded_mutations() {
    let execs = count("TROUPE_FUZZ_EXECS", 10_000);
    let s = seed("fuzz");
    let data = std::env::var_os("TROUPE_TEST_DATA").map(PathBuf::from);
    let scratch = tempfile::tempdir().unwrap();
    let t0 = Instant::now();
    let mut failures = Vec::new();
    for t in troupe::fuzzing::TARGETS {
        let corpus = troupe::fuzzing::seeds::corpus(t.name, data.as_deref()).unwrap();
        let rep = troupe::fuzzing::run_campaign(t, &corpus, execs, s, scratch.path());
        eprintln!(
            "{:<16} {:>3} seeds {:>7} inputs {:>6} accepted, slowest {:.1} ms, {} findings",
            t.name,
            rep.seeds,
            rep.executions,
            rep.accepted,
            rep.slowest.as_secs_f64() * 1e3,
            rep.findings.len()
        );
        assert!(rep.accepted > 0, "{}: no input got through; the seeds are not the format", t.name);
        for f in rep.findings {
            let saved = troupe::fuzzing::save_finding(&f, &std::env::temp_dir().join("troupe-fuzz-findings")).unwrap();
            failures.push(format!("{} {}: {} (input: {})", f.kind, f.target, f.message, saved.display()));
        }
    }
    eprintln!("{} targets × {execs} inputs in {:.0} s", troupe::fuzzing::TARGETS.len(), t0.elapsed().as_secs_f64());
    assert!(failures.is_empty(), "seed {s}:\n{}", failures.join("\n"));
}

/// Inputs that once crashed, hung or misbehaved (`tests/data/fuzz/<target>/`): each stays fixed.
#[test]
fn inputs_that_once_broke_a_reader_stay_fixed() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz");
    let scratch = tempfile::tempdir().unwrap();
    let mut n = 0;
    for t in troupe::fuzzing::TARGETS {
        let Ok(rd) = std::fs::read_dir(root.join(t.name)) else { continue };
        for e in rd.flatten() {
            let input = std::fs::read(e.path()).unwrap();
            let t0 = Instant::now();
            let v = t.run_one(&scratch.path().join(t.name), &input);
            assert!(v.is_ok(), "{}: {:?}", e.path().display(), v);
            assert!(t0.elapsed() < troupe::fuzzing::HANG, "{}: {:?}", e.path().display(), t0.elapsed());
            n += 1;
        }
    }
    assert!(n >= 5, "the regression inputs are there ({n})");
}

#[test]
fn hostile_sizes_are_refused_or_bounded() {
    let d = tempfile::tempdir().unwrap();
    // a .npy header claiming 10^12 rows (and one whose byte count overflows)
    for shape in ["(1000000000000, 1)", "(4611686018427387904, 1)"] {
        let mut h = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
        h.push_str(&" ".repeat(63 - (10 + h.len()) % 64));
        h.push('\n');
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        let p = d.path().join("big.npy");
        std::fs::write(&p, &b).unwrap();
        let e = troupe::io::npy::read_npy(&p).unwrap_err().to_string();
        assert!(e.contains("big.npy") && e.contains("data bytes"), "{e}");
    }
    // a pose file of a gigabyte (sparse: nothing is really written) is refused without being read
    let p = d.path().join(troupe::io::openpose::pose_file_name("cam01", 0));
    std::fs::File::create(&p).unwrap().set_len(1 << 30).unwrap();
    let e = troupe::io::openpose::read_frame(&p, 0, None).unwrap_err().to_string();
    assert!(e.contains("cam01_000000000000_keypoints.json") && e.contains("bytes"), "{e}");
    // 10^6 people in one frame
    let people = vec!["{\"pose_keypoints_2d\":[]}"; 1_000_000].join(",");
    std::fs::write(&p, format!("{{\"people\":[{people}]}}")).unwrap();
    let e = troupe::io::openpose::read_frame(&p, 0, None).unwrap_err().to_string();
    assert!(e.contains("1000000 people"), "{e}");
    // a frame number that would make the frame list ~10^12 long
    let dir = d.path().join("pose");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("cam01_999999999999_keypoints.json"), "{\"people\":[]}").unwrap();
    let e = troupe::io::openpose::read_pose_folder(&dir, None).unwrap_err().to_string();
    assert!(e.contains("frame 999999999999"), "{e}");
    // a calibration of 10^5 cameras reads in bounded time (the scene uses the ones it has)
    let cam = |i: usize| {
        format!(
            "[cam_{i}]\nname = \"cam{i}\"\nsize = [1920.0, 1080.0]\nmatrix = [[1000.0, 0.0, 960.0], [0.0, 1000.0, 540.0], [0.0, 0.0, 1.0]]\ndistortions = [0.0, 0.0, 0.0, 0.0]\nrotation = [0.1, 0.2, 0.3]\ntranslation = [1.0, 2.0, 3.0]\nfisheye = false\n\n"
        )
    };
    // a video whose header claims 10^9 frames (the MP4 sample table and durations patched): the
    // scene opens with a warning and the whole pipeline runs on the frames really there
    let clip = d.path().join("claims");
    let st = troupe()
        .arg("synth")
        .arg(&clip)
        .args(["--people", "2", "--bystanders", "0", "--cams", "2", "--frames", "20", "--size", "160x96", "--render"])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let mp4 = clip.join("videos/cam01.mp4");
    let mut b = std::fs::read(&mp4).unwrap();
    let at = |b: &[u8], tag: &[u8]| b.windows(4).position(|w| w == tag).unwrap();
    let stts = at(&b, b"stts");
    b[stts + 12..stts + 16].copy_from_slice(&1_000_000_000u32.to_be_bytes());
    for tag in [b"mvhd", b"mdhd"] {
        let j = at(&b, tag);
        if b[j + 4] == 0 {
            b[j + 20..j + 24].copy_from_slice(&u32::MAX.to_be_bytes());
        }
    }
    std::fs::write(&mp4, b).unwrap();
    let info = troupe::io::video::probe(&mp4).unwrap();
    assert!(info.frames >= 1_000_000_000, "the header's claim is what the file says: {}", info.frames);
    run_to_end(&clip, &clip.join("troupe"));
    assert!(clip.join("troupe/identities.csv").exists());
    let text: String = (0..100_000).map(cam).collect();
    let p = d.path().join("Calib.toml");
    std::fs::write(&p, text).unwrap();
    let t0 = Instant::now();
    let cams = troupe::io::calib_toml::read_calibration_toml(&p).unwrap();
    assert_eq!(cams.len(), 100_000);
    eprintln!("10^5 cameras read in {:.1} s", t0.elapsed().as_secs_f64());
}

#[test]
fn scenes_in_paths_with_spaces_and_accents_run_and_a_read_only_scene_asks_for_out() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("Tournage d'été 2026").join("scène n°1 — 🎭");
    synth(&scene, 4);
    run_to_end(&scene, &scene.join("troupe"));
    let eval = troupe().arg("eval").arg(&scene).arg("--json").output().unwrap();
    assert!(eval.status.success(), "{}", String::from_utf8_lossy(&eval.stderr));
    // read-only: the immutable attribute holds even for root (skipped where chattr cannot set it)
    let ro = d.path().join("read-only");
    synth(&ro, 4);
    let locked = Command::new("chattr").arg("+i").arg(&ro).status().is_ok_and(|s| s.success());
    if !locked {
        eprintln!("skipped the read-only part: chattr +i is not available here");
        return;
    }
    let o = troupe().arg("run").arg(&ro).output().unwrap();
    let _ = Command::new("chattr").arg("-i").arg(&ro).status();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--out") && err.contains("read-only"), "{err}");
    let elsewhere = d.path().join("elsewhere");
    let o = troupe().arg("run").arg(&ro).arg("--out").arg(&elsewhere).output().unwrap();
    assert!(o.status.success() && elsewhere.join("identities.csv").exists());
}
