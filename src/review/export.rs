//! The Export menu: the association with the edits applied, in the formats other tools read.
//! Every file is written atomically (temp + fsync + rename).

use super::Review;
use crate::io::truth_csv::{identities_csv, Tracklet};
use crate::scene::Scene;
use crate::store::write_atomic;
use std::path::{Path, PathBuf};

/// `identities.csv` (`camera,frame,detection,person`) as the annotator sees it now.
pub fn export_identities(review: &Review, path: &Path) -> std::io::Result<()> {
    write_atomic(path, identities_csv(&review.cameras, &review.identities()).as_bytes())
}

/// MOTChallenge per camera, `<dir>/<camera>.txt`, ids = person + 1 (MOT ids start at 1); tracklets
/// of nobody are left out. Returns the files written.
pub fn export_mot(review: &Review, scene: &Scene, dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let a = review.association();
    let mut written = Vec::new();
    for (c, name) in review.cameras.iter().enumerate() {
        let mine: Vec<(usize, &Tracklet)> =
            review.tracklets.iter().enumerate().filter(|(k, t)| t.camera == c && a.tracklet_person[*k] >= 0).collect();
        let person: std::collections::HashMap<usize, i64> =
            mine.iter().map(|(k, t)| (t.id, a.tracklet_person[*k])).collect();
        let refs: Vec<&Tracklet> = mine.iter().map(|(_, t)| *t).collect();
        let text = crate::track2d::mot_lines(&refs, &scene.poses[c], &|t| person[&t.id] + 1);
        let path = dir.join(format!("{name}.txt"));
        write_atomic(&path, text.as_bytes())?;
        written.push(path);
    }
    Ok(written)
}

/// A copy of the edit log (JSON lines, undo/redo included).
pub fn export_edit_log(review: &Review, path: &Path) -> std::io::Result<()> {
    let mut text = String::new();
    for e in review.edit_log() {
        text.push_str(&serde_json::to_string(e).expect("edits serialise"));
        text.push('\n');
    }
    write_atomic(path, text.as_bytes())
}
