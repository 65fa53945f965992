//! The on-disk project: artifacts under `<scene>/troupe/` (or `--out DIR`), a manifest recording each
//! artifact's schema, inputs hash and parameters, atomic writes, and append-only logs.

mod atomic;
mod lock;
mod manifest;

pub use atomic::{append_line, simulate_full_disk, write_atomic};
pub use lock::{Holder, LockError, OutputLock, LOCK_FILE};
pub use manifest::{ArtifactRecord, Manifest, MANIFEST_FILE, SCHEMA_VERSION};

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// Default output folder of a scene.
pub fn default_out_dir(scene_root: &Path) -> PathBuf {
    scene_root.join("troupe")
}

/// An opened output folder.
#[derive(Debug)]
pub struct Store {
    dir: PathBuf,
    manifest: Manifest,
}

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: corrupt manifest: {message}")]
    Manifest { path: PathBuf, message: String },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io { path: path.to_path_buf(), source }
}

impl Store {
    /// Opens (creating if needed) an output folder and reads its manifest.
    pub fn open(dir: &Path) -> Result<Store, StoreError> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        remove_stale_temps(dir);
        let manifest = Manifest::read(&dir.join(MANIFEST_FILE))?;
        Ok(Store { dir: dir.to_path_buf(), manifest })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn path(&self, rel: &str) -> PathBuf {
        self.dir.join(rel)
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The record of an artifact, when it was written by this schema and all its files exist.
    pub fn existing(&self, name: &str) -> Option<&ArtifactRecord> {
        let r = self.manifest.artifacts.get(name)?;
        (r.schema == SCHEMA_VERSION && r.files.iter().all(|f| self.dir.join(f).exists())).then_some(r)
    }

    /// True when the artifact exists and was made from the same inputs and parameters.
    pub fn is_fresh(&self, name: &str, inputs_hash: &str) -> bool {
        self.existing(name).is_some_and(|r| r.inputs_hash == inputs_hash)
    }

    /// Writes one file of an artifact atomically (temp + fsync + rename).
    pub fn write_file(&self, rel: &str, bytes: &[u8]) -> Result<PathBuf, StoreError> {
        let p = self.dir.join(rel);
        write_atomic(&p, bytes).map_err(io_err(&p))?;
        Ok(p)
    }

    pub fn read_file(&self, rel: &str) -> Result<Vec<u8>, StoreError> {
        let p = self.dir.join(rel);
        std::fs::read(&p).map_err(io_err(&p))
    }

    /// Records an artifact in the manifest (written atomically after the artifact's own files).
    pub fn record(&mut self, name: &str, mut record: ArtifactRecord) -> Result<(), StoreError> {
        for f in &record.files {
            let p = self.dir.join(f);
            if p.is_dir() {
                continue; // (a folder of per-frame files, as detection's pose folders: not hashed)
            }
            let bytes = std::fs::read(&p).map_err(io_err(&p))?;
            record.hashes.insert(f.clone(), hash_parts([bytes.as_slice()]));
        }
        self.manifest.artifacts.insert(name.to_string(), record);
        let p = self.dir.join(MANIFEST_FILE);
        let text = serde_json::to_vec_pretty(&self.manifest).expect("manifest serialises");
        write_atomic(&p, &text).map_err(io_err(&p))
    }
}

impl Store {
    /// Drops an artifact's record (its files stay): what is about to be rewritten by other means
    /// than its stage must not look up to date while it is half written.
    pub fn forget(&mut self, name: &str) -> Result<(), StoreError> {
        if self.manifest.artifacts.remove(name).is_some() {
            let p = self.dir.join(MANIFEST_FILE);
            let text = serde_json::to_vec_pretty(&self.manifest).expect("manifest serialises");
            write_atomic(&p, &text).map_err(io_err(&p))?;
        }
        Ok(())
    }

    /// Every recorded file that is missing or no longer has its recorded hash, as "artifact: file (why)".
    pub fn verify(&self) -> Vec<String> {
        let mut problems = Vec::new();
        for (name, r) in &self.manifest.artifacts {
            for (f, h) in &r.hashes {
                match std::fs::read(self.dir.join(f)) {
                    Ok(b) if hash_parts([b.as_slice()]) == *h => {}
                    Ok(_) => problems.push(format!("{name}: {f} (changed since recorded)")),
                    Err(e) => problems.push(format!("{name}: {f} ({e})")),
                }
            }
        }
        problems
    }
}

/// Temp files of atomic writes whose process died before the rename (`.<name>.tmp-<pid>`), in the
/// folder and its subfolders: a kill leaves them; they are never part of an artifact.
fn remove_stale_temps(dir: &Path) {
    let mut stack = vec![(dir.to_path_buf(), 0)];
    while let Some((d, depth)) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().to_string();
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                if depth < 2 {
                    stack.push((p, depth + 1));
                }
                continue;
            }
            let pid = name.strip_prefix('.').and_then(|n| n.rsplit_once(".tmp-")).and_then(|(_, pid)| {
                // video temps end in .mp4 after the pid
                pid.split('.').next()?.parse::<u32>().ok()
            });
            if let Some(pid) = pid {
                if pid != std::process::id() && !lock::process_running(pid) {
                    let _ = std::fs::remove_file(&p);
                }
            }
        }
    }
}

/// Hex SHA-256 over a sequence of byte strings (each length-prefixed, so boundaries count).
pub fn hash_parts<'a>(parts: impl IntoIterator<Item = &'a [u8]>) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_survive_reopening_and_staleness_follows_inputs() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(dir.path()).unwrap();
        s.write_file("sync.json", b"{}").unwrap();
        let h = hash_parts([b"a".as_slice(), b"b".as_slice()]);
        s.record("sync", ArtifactRecord::new(vec!["sync.json".into()], h.clone(), serde_json::json!({"tau": 8})))
            .unwrap();
        let s2 = Store::open(dir.path()).unwrap();
        assert!(s2.is_fresh("sync", &h));
        assert!(!s2.is_fresh("sync", &hash_parts([b"ab".as_slice()])));
        std::fs::remove_file(dir.path().join("sync.json")).unwrap();
        assert!(s2.existing("sync").is_none(), "a record whose file is gone is not an artifact");
    }

    #[test]
    fn corrupt_manifest_is_an_error_not_a_reset() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(MANIFEST_FILE), b"{ not json").unwrap();
        let e = Store::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("manifest.json") && e.contains("corrupt"), "{e}");
    }
}
