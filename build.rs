//! Puts a hash of the source code into the build (`TROUPE_SOURCE_HASH`), so that the pipeline's
//! cache keys change when the code that computes an artifact changes, not only with the version.
//! The GUI's code computes no artifact and is left out (a GUI change keeps the caches).

use std::path::{Path, PathBuf};

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            if p.file_name().is_some_and(|n| n != "gui") {
                files(&p, out);
            }
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

fn main() {
    println!("cargo:rerun-if-changed=src");
    let mut list = Vec::new();
    files(Path::new("src"), &mut list);
    list.sort();
    // FNV-1a, 64 bit: change detection, not security
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for p in &list {
        for b in p.to_string_lossy().bytes().chain(std::fs::read(p).unwrap_or_default()) {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    println!("cargo:rustc-env=TROUPE_SOURCE_HASH={h:016x}");
}
