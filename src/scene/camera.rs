use nalgebra::{Matrix3, Vector3};

/// OpenCV lens distortion. For the pinhole (radial-tangential) model the coefficients are
/// `k1 k2 p1 p2 k3`; for the fisheye model (`cv::fisheye`) they are `k1 k2 k3 k4` and the fifth is unused.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    pub coeffs: [f64; 5],
    pub fisheye: bool,
}

impl Distortion {
    pub fn none() -> Self {
        Self::default()
    }
    pub fn is_zero(&self) -> bool {
        self.coeffs.iter().all(|c| *c == 0.0)
    }
}

/// A rigid world→camera transform: `x_cam = R · x_world + t` (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
}

impl Pose {
    pub fn identity() -> Self {
        Pose { r: Matrix3::identity(), t: Vector3::zeros() }
    }
    /// Camera centre in world coordinates: `C = −Rᵀ t`.
    pub fn centre(&self) -> Vector3<f64> {
        -(self.r.transpose() * self.t)
    }
    /// Unit viewing direction (the camera's +z axis) in world coordinates.
    pub fn view_dir(&self) -> Vector3<f64> {
        self.r.row(2).transpose()
    }
}

/// Static cameras have one pose; moving (hand-held) cameras one per camera frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Extrinsics {
    Static(Pose),
    PerFrame(Vec<Pose>),
}

/// A calibrated camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// Frames per second of this camera's footage, when known.
    pub fps: Option<f64>,
    /// Intrinsic matrix K (pixels).
    pub k: Matrix3<f64>,
    pub distortion: Distortion,
    pub extrinsics: Extrinsics,
    /// False when no calibration was found: K is then a guess from the image size and the pose is
    /// the identity, so only uncalibrated geometry (estimated F) applies.
    pub calibrated: bool,
}

impl Camera {
    /// The world→camera pose at this camera frame (moving cameras clamp to their recorded range).
    pub fn pose(&self, frame: usize) -> &Pose {
        match &self.extrinsics {
            Extrinsics::Static(p) => p,
            Extrinsics::PerFrame(v) => &v[frame.min(v.len().saturating_sub(1))],
        }
    }
    pub fn is_moving(&self) -> bool {
        matches!(self.extrinsics, Extrinsics::PerFrame(_))
    }
}
