//! MOTChallenge text (`frame,id,left,top,width,height,conf,-1,-1,-1`, 1-based frames).

use crate::io::truth_csv::Tracklet;
use crate::scene::PoseTrack;
use std::fmt::Write as _;

/// MOT lines of one camera's tracklets; `label` gives the id written for a tracklet (its own id, or
/// the person it was assigned to).
pub fn mot_lines(tracklets: &[&Tracklet], track: &PoseTrack, label: &dyn Fn(&Tracklet) -> i64) -> String {
    let mut rows: Vec<(usize, i64, String)> = Vec::new();
    for t in tracklets {
        let id = label(t);
        for &(f, d) in &t.members {
            let det = &track.at(f)[d];
            let Some(b) = det.bbox() else { continue };
            let conf = det.keypoints.iter().filter(|k| k.visible()).map(|k| k.c).sum::<f32>()
                / det.visible_count().max(1) as f32;
            rows.push((
                f,
                id,
                format!(
                    "{},{},{:.2},{:.2},{:.2},{:.2},{:.3},-1,-1,-1",
                    f + 1,
                    id,
                    b.left,
                    b.top,
                    b.width(),
                    b.height(),
                    conf
                ),
            ));
        }
    }
    rows.sort_by_key(|r| (r.0, r.1));
    let mut s = String::new();
    for r in rows {
        let _ = writeln!(s, "{}", r.2);
    }
    s
}
