//! Identical footage under two names (a file copied, or one camera exported twice) is not a second
//! view: every keypoint agrees with itself under any F that has the epipole off the image and at
//! offset 0 trivially. Such a pair would sync "perfectly" and give the later stages a camera that
//! adds nothing but false confidence. Found by hashing each frame's detections: when nearly every
//! frame of one camera with detections reappears, at one shift, in another, it is a duplicate.

use crate::scene::PoseTrack;
use std::collections::HashMap;
use std::hash::{Hash, Hasher};

fn frame_hash(dets: &[crate::scene::Detection]) -> Option<u64> {
    if dets.is_empty() {
        return None;
    }
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for d in dets {
        for k in &d.keypoints {
            k.x.to_bits().hash(&mut h);
            k.y.to_bits().hash(&mut h);
        }
    }
    Some(h.finish())
}

/// For each camera that duplicates an earlier one: (duplicate, original, frame shift).
pub fn duplicated_cameras(poses: &[PoseTrack]) -> Vec<(usize, usize, i64)> {
    let hashes: Vec<Vec<Option<u64>>> =
        poses.iter().map(|p| p.frames.iter().map(|d| frame_hash(d)).collect()).collect();
    let mut found = Vec::new();
    for b in 0..poses.len() {
        let frames_b: Vec<(usize, u64)> = hashes[b].iter().enumerate().filter_map(|(f, h)| Some((f, (*h)?))).collect();
        if frames_b.len() < 10 {
            continue;
        }
        for a in 0..b {
            if found.iter().any(|&(d, _, _)| d == a) {
                continue;
            }
            let at: HashMap<u64, usize> = hashes[a].iter().enumerate().filter_map(|(f, h)| Some(((*h)?, f))).collect();
            let mut shifts: HashMap<i64, usize> = HashMap::new();
            for &(f, h) in &frames_b {
                if let Some(&fa) = at.get(&h) {
                    *shifts.entry(fa as i64 - f as i64).or_insert(0) += 1;
                }
            }
            if let Some((&shift, &n)) = shifts.iter().max_by_key(|x| *x.1) {
                if n as f64 >= 0.8 * frames_b.len() as f64 {
                    found.push((b, a, shift));
                    break;
                }
            }
        }
    }
    found
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{generate, SynthParams};

    #[test]
    fn a_copied_camera_is_found_at_its_shift_and_distinct_cameras_are_not() {
        let s = generate(&SynthParams { seed: 3, people: 4, cameras: 3, frames: 60, ..Default::default() });
        let mut poses = s.detections.clone();
        assert!(duplicated_cameras(&poses).is_empty(), "three real views are not duplicates");
        // camera 3 is camera 1's file again, trimmed by 5 frames at the start
        let mut copy = poses[0].clone();
        copy.frames.drain(..5);
        poses.push(copy);
        assert_eq!(duplicated_cameras(&poses), vec![(3, 0, 5)]);
    }
}
