//! OpenSim `.trc` marker files, as Pose2Sim writes them, so Troupe's skeletons go straight into
//! OpenSim: tab-separated, metres, Y up — Troupe's world is Z up, so (X, Y, Z) = (y, z, x) as
//! Pose2Sim's `zup2yup` does.

use super::Track3d;
use crate::scene::Layout;
use std::fmt::Write as _;

pub fn trc_text(name: &str, track: &Track3d, layout: Layout, fps: f64) -> String {
    let joints = layout.spec().joints;
    let (first, last) = (track.keys().next().copied().unwrap_or(0), track.keys().last().copied().unwrap_or(0));
    let frames = (last - first + 1).max(0) as usize;
    let mut s = String::new();
    let _ = writeln!(s, "PathFileType\t4\t(X/Y/Z)\t{name}");
    let _ = writeln!(
        s,
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames"
    );
    let _ = writeln!(s, "{fps}\t{fps}\t{frames}\t{}\tm\t{fps}\t1\t{frames}", joints.len());
    let _ = write!(s, "Frame#\tTime");
    for j in joints {
        let _ = write!(s, "\t{j}\t\t");
    }
    let _ = write!(s, "\n\t");
    for i in 1..=joints.len() {
        let _ = write!(s, "\tX{i}\tY{i}\tZ{i}");
    }
    s.push_str("\n\n");
    for (k, t) in (first..=last).enumerate() {
        let _ = write!(s, "{}\t{:.6}", k + 1, k as f64 / fps);
        for j in 0..joints.len() {
            match track.get(&t).and_then(|v| v[j]) {
                Some(x) => {
                    let _ = write!(s, "\t{:.6}\t{:.6}\t{:.6}", x.y, x.z, x.x);
                }
                // a missing marker is an empty cell, as OpenSim reads it
                None => s.push_str("\t\t\t"),
            }
        }
        s.push('\n');
    }
    s
}
