//! The default pose model shipped with Troupe: MoveNet MultiPose Lightning (Google, Apache-2.0;
//! `assets/models/`, provenance in `assets/README.md`). The binary embeds the file; ONNX Runtime
//! loads models from files, so the first use writes it to the cache folder, and every use checks
//! both copies against the SHA-256 the file was shipped with.

use super::{Family, ModelCard};
use std::path::PathBuf;

/// The shipped file's SHA-256.
pub const MOVENET_SHA256: &str = "3fa0f24a622f47d7a7e55b636dbaebee2f48b57f5d6afd523e84eb751a17d3d8";
pub const MOVENET_NAME: &str = "MoveNet MultiPose Lightning (Apache-2.0, bundled)";

static MOVENET: &[u8] = include_bytes!("../../assets/models/movenet_multipose_lightning.onnx");

fn sha256(bytes: &[u8]) -> String {
    use sha2::Digest as _;
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Checks the embedded bytes against the shipped checksum (an altered `assets/models` file is
/// refused), then the cached copy (rewritten when missing or different); returns its path.
pub fn movenet_path() -> Result<PathBuf, String> {
    movenet_path_in(&crate::onnx::cache_dir())
}

fn movenet_path_in(cache: &std::path::Path) -> Result<PathBuf, String> {
    // the embedded bytes cannot change while the process runs: hashed once
    static EMBEDDED: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    let found = EMBEDDED.get_or_init(|| sha256(MOVENET));
    if found != MOVENET_SHA256 {
        return Err(format!(
            "the bundled pose model is not the file that was shipped (assets/models/movenet_multipose_lightning.onnx: \
             SHA-256 {found}, expected {MOVENET_SHA256}): restore it with `git checkout assets/models` and rebuild, \
             or give a model with --pose-model FILE"
        ));
    }
    let path = cache.join(format!("models/movenet_multipose_lightning-{}.onnx", &MOVENET_SHA256[..12]));
    let fresh = std::fs::read(&path).is_ok_and(|b| sha256(&b) == MOVENET_SHA256);
    if !fresh {
        crate::store::write_atomic(&path, MOVENET)
            .map_err(|e| format!("cannot write the bundled pose model to {}: {e}", path.display()))?;
    }
    Ok(path)
}

/// The card of the bundled model.
pub fn movenet_card() -> Result<ModelCard, String> {
    Ok(ModelCard { model: movenet_path()?, family: Some(Family::Movenet), ..Default::default() })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_bundled_model_is_the_shipped_one_and_a_damaged_cache_is_rewritten() {
        let dir = tempfile::tempdir().unwrap();
        let p = super::movenet_path_in(dir.path()).unwrap();
        assert!(p.starts_with(dir.path()));
        std::fs::write(&p, b"not a model").unwrap();
        let again = super::movenet_path_in(dir.path()).unwrap();
        assert_eq!(super::sha256(&std::fs::read(again).unwrap()), super::MOVENET_SHA256);
    }
}
