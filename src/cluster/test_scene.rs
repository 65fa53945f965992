//! The small scene the clustering tests build their cases from.

use crate::scene::Scene;
use crate::synth::SynthScene;

/// Two people seen by four synced cameras for 60 frames (seed 4): the scene as the pipeline reads
/// it, and the generator's scene (its truth says who each detection is).
pub(super) fn two_people_four_cameras() -> (tempfile::TempDir, Scene, SynthScene) {
    let dir = tempfile::tempdir().unwrap();
    let p =
        crate::synth::SynthParams { seed: 4, people: 2, bystanders: 0, cameras: 4, frames: 60, ..Default::default() };
    let synth = crate::synth::generate(&p);
    crate::synth::write_scene(&synth, dir.path()).unwrap();
    let mut scene = crate::ingest::open_scene(dir.path()).unwrap();
    scene.timeline.offsets = vec![Some(0.0); 4];
    (dir, scene, synth)
}
