use super::StoreError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

pub const MANIFEST_FILE: &str = "manifest.json";
/// Bumped when an artifact's on-disk format changes; older records then count as missing.
pub const SCHEMA_VERSION: u32 = 1;

/// What is in an output folder and how each artifact was made.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub schema_version: u32,
    pub artifacts: BTreeMap<String, ArtifactRecord>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ArtifactRecord {
    /// Files of the artifact, relative to the output folder.
    pub files: Vec<String>,
    pub schema: u32,
    /// Hash of the inputs and parameters the artifact was made from.
    pub inputs_hash: String,
    pub params: serde_json::Value,
    /// Seconds since the Unix epoch.
    pub written_at: u64,
    /// SHA-256 of each file as it was recorded (absent in manifests from before they were kept):
    /// a file that no longer matches was replaced after the record, or damaged.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub hashes: BTreeMap<String, String>,
}

impl ArtifactRecord {
    pub fn new(files: Vec<String>, inputs_hash: String, params: serde_json::Value) -> Self {
        let written_at =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
        ArtifactRecord { files, schema: SCHEMA_VERSION, inputs_hash, params, written_at, hashes: BTreeMap::new() }
    }
}

impl Manifest {
    /// Reads a manifest; a missing file is an empty manifest, an unreadable one an error.
    pub fn read(path: &Path) -> Result<Manifest, StoreError> {
        match std::fs::read(path) {
            Ok(bytes) => serde_json::from_slice(&bytes)
                .map_err(|e| StoreError::Manifest { path: path.to_path_buf(), message: e.to_string() }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                Ok(Manifest { schema_version: SCHEMA_VERSION, artifacts: BTreeMap::new() })
            }
            Err(source) => Err(StoreError::Io { path: path.to_path_buf(), source }),
        }
    }
}
