//! The small scene the clustering tests build their cases from.

use crate::scene::Scene;
use crate::synth::SynthScene;

/// Two people seen by four synced cameras for 60 frames (seed 4): the scene as the pipeline reads
/// it, and the generator's scene (its truth says who each detection is).
pub(super) fn two_people_four_cameras() -> (tempfile::TempDir, Scene, SynthScene) {
    two_people_four_cameras_for(60)
}

/// The same two people over `frames` frames.
pub(super) fn two_people_four_cameras_for(frames: usize) -> (tempfile::TempDir, Scene, SynthScene) {
    let dir = tempfile::tempdir().unwrap();
    let p = crate::synth::SynthParams { seed: 4, people: 2, bystanders: 0, cameras: 4, frames, ..Default::default() };
    let synth = crate::synth::generate(&p);
    crate::synth::write_scene(&synth, dir.path()).unwrap();
    let mut scene = crate::ingest::open_scene(dir.path()).unwrap();
    scene.timeline.offsets = vec![Some(0.0); 4];
    (dir, scene, synth)
}

/// Person `person`'s detections in `cameras` over `frames`, from the truth, camera by camera.
pub(super) fn seen(
    synth: &SynthScene,
    person: i64,
    cameras: &[usize],
    frames: std::ops::Range<usize>,
) -> Vec<super::trajectory::Member> {
    let mut m = Vec::new();
    for &c in cameras {
        for f in frames.clone() {
            if let Some(d) = synth.truth[c][f].iter().position(|&q| q == person) {
                m.push((c, f, d));
            }
        }
    }
    m
}
