//! Tracklet quality: the paper's "tracklet noise" (share of tracklets that hold ≥ 2 people, Tab. 1),
//! fragmentation, and length.

use crate::io::truth_csv::Tracklet;
use serde::Serialize;
use std::collections::{HashMap, HashSet};

#[derive(Debug, Serialize)]
pub struct TrackletMetrics {
    pub tracklets: usize,
    /// Percentage of tracklets with detections of two or more people (spurious counts as one).
    pub noise_pct: f64,
    pub mean_length: f64,
    /// Tracklets per (camera, person) seen: 1 is perfect.
    pub fragmentation: f64,
}

/// `truth` gives the person of (camera, frame, detection).
pub fn tracklet_metrics(tracklets: &[Tracklet], truth: &HashMap<(usize, usize, usize), i64>) -> TrackletMetrics {
    let mut impure = 0;
    let mut per_track: HashMap<(usize, i64), HashSet<usize>> = HashMap::new();
    let mut total_len = 0;
    for (k, t) in tracklets.iter().enumerate() {
        let people: HashSet<i64> =
            t.members.iter().filter_map(|(f, d)| truth.get(&(t.camera, *f, *d)).copied()).collect();
        if people.len() >= 2 {
            impure += 1;
        }
        total_len += t.members.len();
        // a tracklet belongs to its majority person
        let mut counts: HashMap<i64, usize> = HashMap::new();
        for (f, d) in &t.members {
            if let Some(p) = truth.get(&(t.camera, *f, *d)) {
                *counts.entry(*p).or_default() += 1;
            }
        }
        if let Some((p, _)) = counts.into_iter().max_by_key(|(p, c)| (*c, -*p)) {
            if p >= 0 {
                per_track.entry((t.camera, p)).or_default().insert(k);
            }
        }
    }
    let n = tracklets.len().max(1) as f64;
    TrackletMetrics {
        tracklets: tracklets.len(),
        noise_pct: 100.0 * impure as f64 / n,
        mean_length: total_len as f64 / n,
        fragmentation: per_track.values().map(|s| s.len()).sum::<usize>() as f64 / per_track.len().max(1) as f64,
    }
}
