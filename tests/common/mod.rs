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
