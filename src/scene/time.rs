/// The scene's reference timeline (the first camera's frames) and where each camera sits on it.
///
/// `offsets[c]` maps reference frame `t` to camera frame `t − offsets[c]` (DESIGN.md "Time"). When a
/// camera runs at another frame rate than the reference, the offset is still counted in reference
/// frames and the camera frame is scaled by the rate ratio.
#[derive(Debug, Clone, PartialEq)]
pub struct Timeline {
    /// Frames per second of the reference camera.
    pub reference_fps: f64,
    /// Per camera: its offset in reference frames, `None` while unknown.
    pub offsets: Vec<Option<f64>>,
    /// Per camera: its own frame rate.
    pub fps: Vec<f64>,
}

impl Timeline {
    /// All cameras at the same rate and offset 0 (assumed synchronised).
    pub fn synchronised(n: usize, fps: f64) -> Self {
        Timeline { reference_fps: fps, offsets: vec![Some(0.0); n], fps: vec![fps; n] }
    }

    /// The camera frame (possibly fractional) shown at reference frame `t`.
    pub fn camera_frame(&self, cam: usize, t: f64) -> Option<f64> {
        let off = self.offsets[cam]?;
        Some((t - off) * self.fps[cam] / self.reference_fps)
    }

    /// The reference frame (possibly fractional) of camera frame `f`.
    pub fn reference_frame(&self, cam: usize, f: f64) -> Option<f64> {
        let off = self.offsets[cam]?;
        Some(f * self.reference_fps / self.fps[cam] + off)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_map_both_ways() {
        let mut tl = Timeline::synchronised(2, 30.0);
        tl.offsets[1] = Some(12.0);
        assert_eq!(tl.camera_frame(1, 40.0), Some(28.0));
        assert_eq!(tl.reference_frame(1, 28.0), Some(40.0));
        tl.fps[1] = 60.0;
        assert_eq!(tl.camera_frame(1, 40.0), Some(56.0));
        assert_eq!(tl.reference_frame(1, 56.0), Some(40.0));
        tl.offsets[1] = None;
        assert_eq!(tl.camera_frame(1, 40.0), None);
    }
}
