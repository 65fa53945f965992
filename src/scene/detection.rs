/// One 2D keypoint in pixels; `c == 0` means the joint was not detected.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Keypoint {
    pub x: f32,
    pub y: f32,
    pub c: f32,
}

impl Keypoint {
    pub fn visible(&self) -> bool {
        self.c > 0.0 && self.x.is_finite() && self.y.is_finite()
    }
}

/// Axis-aligned box in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BBox {
    pub left: f32,
    pub top: f32,
    pub right: f32,
    pub bottom: f32,
}

impl BBox {
    pub fn width(&self) -> f32 {
        self.right - self.left
    }
    pub fn height(&self) -> f32 {
        self.bottom - self.top
    }
    pub fn contains(&self, x: f32, y: f32) -> bool {
        x >= self.left && x <= self.right && y >= self.top && y <= self.bottom
    }
    /// The area the two boxes share (0 when apart).
    pub fn intersection(&self, o: &BBox) -> f32 {
        let w = (self.right.min(o.right) - self.left.max(o.left)).max(0.0);
        let h = (self.bottom.min(o.bottom) - self.top.max(o.top)).max(0.0);
        w * h
    }
}

/// One person detected in one frame of one camera (OpenPose gives no identity).
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// Camera-local frame index.
    pub frame: usize,
    /// Index of this person in the frame's pose file.
    pub index: usize,
    pub keypoints: Vec<Keypoint>,
}

impl Detection {
    /// Number of detected joints.
    pub fn visible_count(&self) -> usize {
        self.keypoints.iter().filter(|k| k.visible()).count()
    }

    /// Tight box around the visible joints, or `None` with fewer than two.
    pub fn bbox(&self) -> Option<BBox> {
        let mut it = self.keypoints.iter().filter(|k| k.visible());
        let first = it.next()?;
        let mut b = BBox { left: first.x, top: first.y, right: first.x, bottom: first.y };
        let mut n = 1;
        for k in it {
            b.left = b.left.min(k.x);
            b.top = b.top.min(k.y);
            b.right = b.right.max(k.x);
            b.bottom = b.bottom.max(k.y);
            n += 1;
        }
        (n >= 2).then_some(b)
    }
}

/// All detections of one camera, indexed by camera frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PoseTrack {
    pub frames: Vec<Vec<Detection>>,
}

impl PoseTrack {
    pub fn detection_count(&self) -> usize {
        self.frames.iter().map(Vec::len).sum()
    }
    /// The detections of a frame (empty past the end).
    pub fn at(&self, frame: usize) -> &[Detection] {
        self.frames.get(frame).map(Vec::as_slice).unwrap_or(&[])
    }
    /// Puts a detection in its frame, growing the track as needed.
    pub fn push(&mut self, det: Detection) {
        if self.frames.len() <= det.frame {
            self.frames.resize_with(det.frame + 1, Vec::new);
        }
        self.frames[det.frame].push(det);
    }
    pub fn iter(&self) -> impl Iterator<Item = &Detection> {
        self.frames.iter().flatten()
    }
}
