//! Fuzz targets: every reader of an outside file and of every artifact the pipeline reads back,
//! fed raw bytes through its real entry point (the bytes are written to a scratch file and the
//! reader opens it, as it would a user's file). A target may *reject* its input — with an error
//! that names the file — but must not panic, hang, or allocate beyond what the input really holds.
//! Where a writer exists, what was read must survive being written and read again.
//!
//! The same targets run in two harnesses: libFuzzer through cargo-fuzz (`fuzz/`, nightly,
//! coverage-guided, [`fuzz_one`]) and the seeded mutation run on the stable toolchain
//! ([`run_campaign`], in `cargo test` and `troupe fuzz`), with the seed corpora of [`seeds`].

pub mod mutate;
pub mod seeds;

use crate::io::error::FormatError;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// One fuzz target.
pub struct Target {
    pub name: &'static str,
    /// What it reads.
    pub what: &'static str,
    /// The scratch file the bytes are written to (inside the target's own folder).
    pub file: &'static str,
    run: fn(&Path, &[u8]) -> Result<(), String>,
}

/// Every target.
pub const TARGETS: &[Target] = &[
    Target {
        name: "openpose_json",
        what: "OpenPose per-frame JSON",
        file: "cam01_000000000000_keypoints.json",
        run: openpose_json,
    },
    Target { name: "calib_toml", what: "Pose2Sim/anipose calibration TOML", file: "Calib.toml", run: calib_toml },
    Target { name: "qualisys_xml", what: "Qualisys .qca.txt calibration", file: "Calib.qca.txt", run: qualisys_xml },
    Target { name: "opencv_xml", what: "OpenCV FileStorage XML calibration", file: "intrinsic.xml", run: opencv_xml },
    Target {
        name: "panoptic_json",
        what: "CMU Panoptic calibration and 3D bodies",
        file: "calibration.json",
        run: panoptic_json,
    },
    Target {
        name: "wildtrack_json",
        what: "Wildtrack/MultiviewX position annotations",
        file: "00000000.json",
        run: wildtrack_json,
    },
    Target { name: "troupe_toml", what: "the scene's troupe.toml", file: "troupe.toml", run: troupe_toml },
    Target { name: "poses_csv", what: "per-frame camera poses CSV", file: "cam01_poses.csv", run: poses_csv },
    Target { name: "npy", what: "NumPy .npy matrices (descriptors, embeddings)", file: "descriptors.npy", run: npy },
    Target { name: "identities_csv", what: "identities.csv", file: "identities.csv", run: identities_csv },
    Target { name: "tracklets_csv", what: "tracklets.csv", file: "tracklets.csv", run: tracklets_csv },
    Target { name: "skeletons_csv", what: "skeletons3d.csv", file: "skeletons3d.csv", run: skeletons_csv },
    Target { name: "sync_json", what: "sync.json / offsets.json", file: "sync.json", run: sync_json },
    Target {
        name: "manifest_json",
        what: "the output folder's manifest.json",
        file: "manifest.json",
        run: manifest_json,
    },
    Target { name: "edit_log", what: "edits.jsonl, replayed into a review", file: "edits.jsonl", run: edit_log },
    Target { name: "video", what: "video files (MP4 through FFmpeg)", file: "clip.mp4", run: video },
    Target { name: "shard_json", what: "a sharded run's chunk record", file: "shard.json", run: shard_json },
    Target { name: "votes_csv", what: "a chunk's pixel votes", file: "cam01.csv", run: votes_csv },
];

pub fn target(name: &str) -> Option<&'static Target> {
    TARGETS.iter().find(|t| t.name == name)
}

/// What one input did.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    Accepted,
    /// A clean refusal (the message).
    Rejected(String),
}

/// A defect one input exposed.
#[derive(Debug, Clone)]
pub struct Finding {
    pub target: &'static str,
    pub kind: &'static str,
    pub message: String,
    pub input: Vec<u8>,
}

impl Target {
    /// Runs one input in `dir` (the target's scratch folder, created if needed). `Err` is a defect
    /// other than a panic: a refusal that does not name the file, or a reader and writer that disagree.
    pub fn run_one(&self, dir: &Path, data: &[u8]) -> Result<Verdict, String> {
        let path = dir.join(self.file);
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        std::fs::write(&path, data).map_err(|e| format!("{}: {e}", path.display()))?;
        match (self.run)(&path, data) {
            Ok(()) => Ok(Verdict::Accepted),
            Err(m) if m.starts_with(DEFECT) => Err(m[DEFECT.len()..].to_string()),
            Err(m) if !m.contains(self.file) => Err(format!("refusal does not name the file: {m}")),
            Err(m) => Ok(Verdict::Rejected(m)),
        }
    }
}

/// Marks a target's error as a defect rather than a refusal.
const DEFECT: &str = "DEFECT: ";

fn defect(m: impl std::fmt::Display) -> String {
    format!("{DEFECT}{m}")
}

fn refuse(e: FormatError) -> String {
    e.to_string()
}

/// The libFuzzer entry: panics on a defect, so that libFuzzer records the input as a crash.
pub fn fuzz_one(name: &str, data: &[u8]) {
    let t = target(name).unwrap_or_else(|| panic!("no fuzz target `{name}`"));
    let dir = std::env::temp_dir().join(format!("troupe-fuzz-{}-{name}", std::process::id()));
    if let Err(m) = t.run_one(&dir, data) {
        panic!("{name}: {m}");
    }
}

// ---- the targets -------------------------------------------------------------------------------

fn openpose_json(p: &Path, _: &[u8]) -> Result<(), String> {
    use crate::io::openpose::{frame_json, read_frame};
    let (dets, layout) = read_frame(p, 0, None).map_err(refuse)?;
    // a scene whose layout is already known reads the same file against it
    let _ = read_frame(p, 0, Some(crate::scene::Layout::Body25));
    match layout {
        Some(l) => round_trip(p, &dets, |v| frame_json(v), |q| read_frame(q, 0, Some(l)).map(|r| r.0), Vec::len),
        None => Ok(()),
    }
}

fn calib_toml(p: &Path, _: &[u8]) -> Result<(), String> {
    use crate::io::calib_toml::{calibration_toml, read_calibration_toml};
    let cams = read_calibration_toml(p).map_err(refuse)?;
    round_trip(p, &cams, |v| calibration_toml(v), read_calibration_toml, Vec::len)
}

fn qualisys_xml(p: &Path, _: &[u8]) -> Result<(), String> {
    crate::io::qualisys::read_qualisys(p).map(drop).map_err(refuse)
}

fn opencv_xml(p: &Path, _: &[u8]) -> Result<(), String> {
    crate::io::opencv_xml::read_opencv_matrices(p).map_err(refuse)?;
    crate::io::opencv_xml::read_opencv_camera("C1", p, p, (1920, 1080), 0.025).map(drop).map_err(refuse)
}

fn panoptic_json(p: &Path, _: &[u8]) -> Result<(), String> {
    let calib = crate::io::panoptic::read_panoptic_calibration(p, &["hd", "vga", "kinect-color"]);
    let bodies = crate::io::panoptic::read_panoptic_bodies(p);
    match (calib, bodies) {
        (Err(e), Err(_)) => Err(refuse(e)),
        _ => Ok(()),
    }
}

fn wildtrack_json(p: &Path, _: &[u8]) -> Result<(), String> {
    crate::io::wildtrack::read_position_annotations(p).map(drop).map_err(refuse)
}

fn troupe_toml(p: &Path, _: &[u8]) -> Result<(), String> {
    crate::ingest::config::read_config(p.parent().expect("scratch file has a folder")).map(drop).map_err(refuse)
}

/// What was read, written the way Troupe writes it and read again, comes back as many records.
fn round_trip<T>(
    p: &Path,
    value: &T,
    write: impl Fn(&T) -> String,
    read: impl Fn(&Path) -> crate::io::Result<T>,
    records: impl Fn(&T) -> usize,
) -> Result<(), String> {
    let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("input");
    let again = p.with_file_name(format!("again-{name}"));
    std::fs::write(&again, write(value)).map_err(defect)?;
    let back = read(&again).map_err(|e| defect(format!("own output unreadable: {e}")))?;
    if records(&back) != records(value) {
        return Err(defect(format!("{} records written, {} read back", records(value), records(&back))));
    }
    Ok(())
}

fn poses_csv(p: &Path, _: &[u8]) -> Result<(), String> {
    use crate::io::poses_csv::{poses_csv, read_poses_csv};
    let poses = read_poses_csv(p).map_err(refuse)?;
    round_trip(p, &poses, |v| poses_csv(v), read_poses_csv, Vec::len)
}

fn npy(p: &Path, _: &[u8]) -> Result<(), String> {
    use crate::io::npy::{npy_bytes, parse_npy, read_npy};
    let m = read_npy(p).map_err(refuse)?;
    let back = parse_npy(p, &npy_bytes(&m)).map_err(|e| defect(format!("own output unreadable: {e}")))?;
    if (back.rows, back.cols, back.data.len()) != (m.rows, m.cols, m.data.len()) {
        return Err(defect("shape changed on the way back"));
    }
    Ok(())
}

fn fixture_cameras() -> Vec<String> {
    ["cam01", "cam02", "cam03"].map(String::from).to_vec()
}

fn identities_csv(p: &Path, _: &[u8]) -> Result<(), String> {
    use crate::io::truth_csv::{identities_csv, read_identities};
    let names = fixture_cameras();
    let rows = read_identities(p, &names).map_err(refuse)?;
    round_trip(p, &rows, |v| identities_csv(&names, v), |q| read_identities(q, &names), Vec::len)
}

fn tracklets_csv(p: &Path, _: &[u8]) -> Result<(), String> {
    use crate::io::truth_csv::{read_tracklets, tracklets_csv};
    let names = fixture_cameras();
    let t = read_tracklets(p, &names).map_err(refuse)?;
    round_trip(p, &t, |v| tracklets_csv(&names, v), |q| read_tracklets(q, &names), Vec::len)
}

fn skeletons_csv(p: &Path, _: &[u8]) -> Result<(), String> {
    use crate::io::truth_csv::{read_skeletons, skeletons_csv};
    let rows = read_skeletons(p).map_err(refuse)?;
    round_trip(p, &rows, |v| skeletons_csv(v), read_skeletons, Vec::len)
}

fn sync_json(p: &Path, data: &[u8]) -> Result<(), String> {
    let offsets = crate::io::truth_csv::read_offsets(p);
    // the pipeline reads its own sync.json back whole
    let full = serde_json::from_slice::<crate::sync::SyncResult>(data);
    match (offsets, full) {
        (Err(e), _) => Err(refuse(e)),
        _ => Ok(()),
    }
}

fn shard_json(p: &Path, _: &[u8]) -> Result<(), String> {
    let dir = p.parent().expect("scratch file has a folder");
    let r = crate::shard::read_record(dir).map_err(refuse)?;
    for c in &r.cameras {
        let own = r.own(c);
        if own.start > own.end {
            return Err(defect(format!("{c}: own frames {own:?} run backwards")));
        }
    }
    // what was read survives being written and read again
    let again = dir.join("again");
    std::fs::create_dir_all(&again).map_err(defect)?;
    std::fs::write(again.join("shard.json"), serde_json::to_vec(&r).map_err(defect)?).map_err(defect)?;
    // (serde_json reads a float to within an ulp, not always exactly: numbers compare that close)
    fn close(a: &serde_json::Value, b: &serde_json::Value) -> bool {
        use serde_json::Value::*;
        match (a, b) {
            (Number(x), Number(y)) => match (x.as_f64(), y.as_f64()) {
                (Some(x), Some(y)) if x.is_finite() => (x - y).abs() <= 4.0 * f64::EPSILON * x.abs().max(y.abs()),
                _ => x == y,
            },
            (Array(x), Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(p, q)| close(p, q)),
            (Object(x), Object(y)) => {
                x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| close(v, w)))
            }
            _ => a == b,
        }
    }
    let value = |r: &crate::shard::ShardRecord| serde_json::to_value(r).expect("a record serialises");
    match crate::shard::read_record(&again) {
        Ok(back) if close(&value(&back), &value(&r)) => Ok(()),
        Ok(_) => Err(defect("the record read back differs")),
        Err(e) => Err(defect(format!("own output unreadable: {e}"))),
    }
}

/// Votes read against a fixed shape of detections (5 frames of 0–3 people).
fn votes_csv(p: &Path, _: &[u8]) -> Result<(), String> {
    use crate::shard::compute::{read_votes_csv, votes_csv};
    use crate::track2d::Vote;
    let shape = [2usize, 0, 3, 1, 2];
    let blank = || -> Vec<Vec<[Vote; 3]>> { shape.iter().map(|&n| vec![[Vote::Abstain; 3]; n]).collect() };
    let mut v = blank();
    read_votes_csv(p, &mut v).map_err(refuse)?;
    let again = p.with_file_name("again-cam01.csv");
    std::fs::write(&again, votes_csv(&v, 0..shape.len())).map_err(defect)?;
    let mut back = blank();
    read_votes_csv(&again, &mut back).map_err(|e| defect(format!("own output unreadable: {e}")))?;
    if back != v {
        return Err(defect("the votes read back differ"));
    }
    Ok(())
}

fn manifest_json(p: &Path, _: &[u8]) -> Result<(), String> {
    let store = crate::store::Store::open(p.parent().expect("scratch file has a folder")).map_err(|e| e.to_string())?;
    for name in store.manifest().artifacts.keys() {
        let _ = store.existing(name);
        let _ = store.is_fresh(name, "0");
    }
    Ok(())
}

fn edit_log(p: &Path, _: &[u8]) -> Result<(), String> {
    let fx = seeds::review_fixture().map_err(defect)?;
    let out = p.parent().expect("scratch file has a folder");
    let mut r =
        crate::review::Review::new(&fx.scene, fx.tracklets.clone(), &fx.identities, Some(out)).map_err(refuse)?;
    let _ = r.people();
    let _ = r.identities();
    let log = r.edit_log().to_vec();
    let _ = crate::cluster::edits::constraints(&log);
    let _ = crate::cluster::edits::hand_offsets(&log);
    // the replayed state must take further edits (and undo them)
    if let Some(person) = r.people().first().map(|s| s.id) {
        r.rename(person, "fuzz").map_err(|e| defect(format!("an edit after replay failed: {e}")))?;
        r.undo().map_err(|e| defect(format!("undo after replay failed: {e}")))?;
    }
    Ok(())
}

fn video(p: &Path, _: &[u8]) -> Result<(), String> {
    use crate::io::video::VideoReader;
    let mut r = VideoReader::open(p, Some((32, 24))).map_err(refuse)?;
    for _ in 0..12 {
        match r.next_frame() {
            Ok(Some(f)) if f.data.len() != 32 * 24 * 3 => return Err(defect("frame of the wrong size")),
            Ok(Some(_)) => {}
            Ok(None) => break,
            Err(e) => return Err(refuse(e)),
        }
    }
    r.seek_frame(3).map(drop).map_err(refuse)
}

// ---- the stable harness ------------------------------------------------------------------------

/// What a campaign over one target did.
#[derive(Debug, Clone, Default)]
pub struct CampaignReport {
    pub target: &'static str,
    pub seeds: usize,
    pub executions: usize,
    pub accepted: usize,
    pub rejected: usize,
    pub slowest: Duration,
    pub elapsed: Duration,
    pub findings: Vec<Finding>,
}

/// Inputs slower than this count as hangs.
pub const HANG: Duration = Duration::from_secs(1);

/// Runs `executions` mutated inputs (seeded) against `target`, catching panics; every defect, panic
/// and hang is a finding (at most a few kept per kind). Accepted inputs join the corpus, so later
/// mutations start from inputs that got past the parser's first checks.
pub fn run_campaign(
    target: &'static Target,
    corpus: &[Vec<u8>],
    executions: usize,
    seed: u64,
    scratch: &Path,
) -> CampaignReport {
    let mut rng = mutate::Rng::new(seed ^ fnv(target.name));
    let mut pool: Vec<Vec<u8>> = corpus.to_vec();
    if pool.is_empty() {
        pool.push(Vec::new());
    }
    let max_len = pool.iter().map(Vec::len).max().unwrap_or(0).max(4096) * 2;
    let dir = scratch.join(target.name);
    let mut rep = CampaignReport { target: target.name, seeds: corpus.len(), ..Default::default() };
    let start = Instant::now();
    let _quiet = QuietPanics::install();
    let watchdog = Watchdog::start(target.name, scratch);
    for i in 0..executions {
        // the seeds themselves first, unmutated
        let input = if i < pool.len().min(corpus.len()) {
            pool[i].clone()
        } else {
            let a = rng.below(pool.len());
            let b = rng.below(pool.len());
            mutate::mutate(&mut rng, &pool[a], &pool[b], max_len)
        };
        watchdog.feed(&input);
        let t0 = Instant::now();
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| target.run_one(&dir, &input)));
        let took = t0.elapsed();
        rep.slowest = rep.slowest.max(took);
        rep.executions += 1;
        let mut finding = |kind: &'static str, message: String| {
            if rep.findings.iter().filter(|f| f.kind == kind).count() < 3 {
                rep.findings.push(Finding { target: target.name, kind, message, input: input.clone() });
            }
        };
        match outcome {
            Ok(Ok(Verdict::Accepted)) => {
                rep.accepted += 1;
                if pool.len() < 512 && rng.chance(0.05) {
                    pool.push(input.clone());
                }
            }
            Ok(Ok(Verdict::Rejected(_))) => rep.rejected += 1,
            Ok(Err(m)) => finding("defect", m),
            Err(panic) => finding("panic", panic_message(&panic)),
        }
        if took > HANG {
            finding("hang", format!("{:.2} s on one input", took.as_secs_f64()));
        }
    }
    rep.elapsed = start.elapsed();
    rep
}

fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    let m = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()));
    let at = LAST_PANIC.with(|l| l.borrow_mut().take()).unwrap_or_default();
    format!("{}{at}", m.unwrap_or_else(|| "panic".into()))
}

thread_local! {
    static LAST_PANIC: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
}

/// Replaces the panic hook during a campaign: records where a panic happened instead of printing
/// thousands of backtraces; the previous hook comes back on drop.
struct QuietPanics;

impl QuietPanics {
    fn install() -> QuietPanics {
        static HOOKED: std::sync::Once = std::sync::Once::new();
        HOOKED.call_once(|| {
            let previous = std::panic::take_hook();
            std::panic::set_hook(Box::new(move |info| {
                if IN_CAMPAIGN.with(|c| c.get()) {
                    let at = info.location().map(|l| format!(" (at {}:{})", l.file(), l.line())).unwrap_or_default();
                    LAST_PANIC.with(|l| *l.borrow_mut() = Some(at));
                } else {
                    previous(info)
                }
            }));
        });
        IN_CAMPAIGN.with(|c| c.set(true));
        QuietPanics
    }
}

impl Drop for QuietPanics {
    fn drop(&mut self) {
        IN_CAMPAIGN.with(|c| c.set(false));
    }
}

thread_local! {
    static IN_CAMPAIGN: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn fnv(s: &str) -> u64 {
    fnv_bytes(s.as_bytes())
}

fn fnv_bytes(s: &[u8]) -> u64 {
    s.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ *b as u64).wrapping_mul(0x100_0000_01b3))
}

/// An input that never returns cannot be caught like a panic: after [`WATCHDOG`] the watchdog
/// saves it beside the scratch folder, says so, and aborts the process.
struct Watchdog {
    current: std::sync::Arc<std::sync::Mutex<(Instant, Vec<u8>, bool)>>,
}

pub const WATCHDOG: Duration = Duration::from_secs(20);

impl Watchdog {
    fn start(target: &'static str, scratch: &Path) -> Watchdog {
        let current = std::sync::Arc::new(std::sync::Mutex::new((Instant::now(), Vec::new(), true)));
        let (c, dir) = (current.clone(), scratch.to_path_buf());
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(500));
            let g = c.lock().unwrap_or_else(|e| e.into_inner());
            if g.2 && std::sync::Arc::strong_count(&c) == 1 {
                return;
            }
            if g.0.elapsed() > WATCHDOG {
                let f = Finding { target, kind: "hang", message: String::new(), input: g.1.clone() };
                let saved = save_finding(&f, &dir.join("findings")).map(|p| p.display().to_string());
                eprintln!("fuzz target {target}: one input ran over {} s; saved as {saved:?}", WATCHDOG.as_secs());
                std::process::abort();
            }
        });
        Watchdog { current }
    }

    fn feed(&self, input: &[u8]) {
        let mut g = self.current.lock().unwrap_or_else(|e| e.into_inner());
        *g = (Instant::now(), input.to_vec(), false);
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        let mut g = self.current.lock().unwrap_or_else(|e| e.into_inner());
        g.2 = true;
    }
}

/// Writes a finding's input where it can be replayed (`<dir>/<target>-<kind>-<hash>`).
pub fn save_finding(f: &Finding, dir: &Path) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let name = format!("{}-{}-{:016x}", f.target, f.kind, fnv_bytes(&f.input));
    let p = dir.join(name);
    std::fs::write(&p, &f.input)?;
    Ok(p)
}
