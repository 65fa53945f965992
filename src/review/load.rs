//! A review from what `troupe run` left in the output folder: tracklets, identities and the sync
//! offsets. Whatever is missing is said in a note and left out (before `troupe run` every
//! detection is unassigned); whatever is malformed is an error naming the file and line.

use super::Review;
use crate::io::truth_csv::{read_identities, read_offsets, read_tracklets};
use crate::scene::Scene;
use std::path::Path;

pub fn open_review(scene: &Scene, out: &Path) -> Result<(Review, Vec<String>), crate::io::error::FormatError> {
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let mut notes = Vec::new();
    let tracklets_path = out.join("tracklets.csv");
    let tracklets = if tracklets_path.exists() {
        read_tracklets(&tracklets_path, &names)?
    } else {
        notes.push("no tracklets yet: run the pipeline (Ctrl+R)".to_string());
        Vec::new()
    };
    let identities_path = out.join("identities.csv");
    let identities = if identities_path.exists() {
        read_identities(&identities_path, &names)?
    } else {
        notes.push("no identities yet: every detection is unassigned until clustering has run".to_string());
        Vec::new()
    };
    let mut review = Review::new(scene, tracklets, &identities, Some(out))?;
    let sync_path = out.join("sync.json");
    if sync_path.exists() {
        let offsets = read_offsets(&sync_path)?;
        // confidence and reasons: read leniently (older sync.json files lack the reasons)
        let extra: serde_json::Value = std::fs::read(&sync_path)
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok())
            .unwrap_or(serde_json::Value::Null);
        let synced: Vec<Option<f64>> = names
            .iter()
            .enumerate()
            .map(|(c, name)| offsets.get(name).copied().unwrap_or(scene.timeline.offsets[c]))
            .collect();
        let status = names
            .iter()
            .map(|name| {
                (extra["confidence"][name].as_f64(), extra["unsynchronised"][name].as_str().map(str::to_string))
            })
            .collect();
        review.set_sync(synced, status);
    }
    let unsynced: Vec<&str> = names
        .iter()
        .enumerate()
        .filter(|(c, _)| review.timeline.offsets[*c].is_none())
        .map(|(_, n)| n.as_str())
        .collect();
    if !unsynced.is_empty() {
        notes.push(format!("not synchronised (shown at offset 0): {}", unsynced.join(", ")));
    }
    Ok((review, notes))
}
