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
        for (c, name) in names.iter().enumerate() {
            if let Some(o) = offsets.get(name) {
                review.timeline.offsets[c] = *o;
            }
        }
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
