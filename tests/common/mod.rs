#![allow(dead_code)]
//! Shared helpers of the integration tests.

use std::path::PathBuf;

/// The real data sets (`TROUPE_TEST_DATA`, set by `.ci/run`); `None` (and a note) when unset.
pub fn test_data(sub: &str) -> Option<PathBuf> {
    match std::env::var_os("TROUPE_TEST_DATA") {
        Some(d) => {
            let p = PathBuf::from(d).join(sub);
            assert!(p.exists(), "TROUPE_TEST_DATA is set but {} does not exist", p.display());
            Some(p)
        }
        None => {
            eprintln!("skipped: TROUPE_TEST_DATA is not set");
            None
        }
    }
}

/// The ONNX models (`TROUPE_MODELS`); `None` (and a note) when unset.
pub fn models(file: &str) -> Option<PathBuf> {
    match std::env::var_os("TROUPE_MODELS") {
        Some(d) => {
            let p = PathBuf::from(d).join(file);
            assert!(p.exists(), "TROUPE_MODELS is set but {} does not exist", p.display());
            Some(p)
        }
        None => {
            eprintln!("skipped: TROUPE_MODELS is not set");
            None
        }
    }
}

pub fn median(mut v: Vec<f64>) -> f64 {
    assert!(!v.is_empty(), "median of nothing");
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// A scene of the footage and calibration of a Pose2Sim-layout folder (no poses, no outputs).
pub fn copy_footage_scene(from: &std::path::Path, to: &std::path::Path) {
    for sub in ["calibration", "videos"] {
        std::fs::create_dir_all(to.join(sub)).unwrap();
        for e in std::fs::read_dir(from.join(sub)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), to.join(sub).join(e.file_name())).unwrap();
        }
    }
}

/// Whether the python3 on PATH has onnxruntime (what Troupe loads ONNX Runtime from); a note if not.
pub fn onnxruntime_installed() -> bool {
    let ok = std::process::Command::new("python3")
        .args(["-c", "import onnxruntime"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        eprintln!("skipped: python3 has no onnxruntime (scripts/setup installs it)");
    }
    ok
}

/// The Pose2Sim demo shipped in assets/.
pub fn shipped_demo() -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/pose2sim_demo")
}
