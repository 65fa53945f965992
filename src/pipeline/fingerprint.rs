use crate::scene::Scene;
use crate::store::hash_parts;

/// A content hash of what the stages read from a scene: cameras (calibration, fps, size), the
/// timeline and every detection. Changing a pose file or the calibration changes it.
pub fn scene_fingerprint(scene: &Scene) -> String {
    let mut bytes: Vec<u8> = Vec::with_capacity(scene.detection_count() * 80);
    for (c, cam) in scene.cameras.iter().enumerate() {
        bytes.extend(
            format!("{}|{}x{}|{:?}|{:?}|{:?}|", cam.name, cam.width, cam.height, cam.k, cam.distortion, cam.extrinsics)
                .bytes(),
        );
        bytes.extend(format!("{:?}|{:?}|", scene.timeline.fps[c], scene.timeline.offsets[c]).bytes());
        for (f, dets) in scene.poses[c].frames.iter().enumerate() {
            bytes.extend((f as u32).to_le_bytes());
            for d in dets {
                for k in &d.keypoints {
                    bytes.extend(k.x.to_le_bytes());
                    bytes.extend(k.y.to_le_bytes());
                    bytes.extend(k.c.to_le_bytes());
                }
                bytes.push(b';');
            }
        }
    }
    hash_parts([bytes.as_slice()])
}
