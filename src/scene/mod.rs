//! The scene data model: cameras, skeleton layouts, detections and the time base.
//! Plain data; the readers that fill it live in `io`, the folder discovery in `ingest`.

mod camera;
mod detection;
mod layout;
mod time;

pub use camera::{Camera, Distortion, Extrinsics, Pose};
pub use detection::{BBox, Detection, Keypoint, PoseTrack};
pub use layout::{Layout, LayoutSpec};
pub use time::Timeline;

use std::path::PathBuf;

/// Where a camera's pixels come from.
#[derive(Debug, Clone, PartialEq)]
pub enum MediaSource {
    Video(PathBuf),
    /// An image sequence, frames in file-name order.
    Images(Vec<PathBuf>),
}

/// One opened scene: everything the pipeline stages read.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The scene folder.
    pub root: PathBuf,
    pub cameras: Vec<Camera>,
    /// Pixels per camera (parallel to `cameras`), if any.
    pub media: Vec<Option<MediaSource>>,
    /// Number of frames of each camera (from its footage, else its pose files).
    pub frames: Vec<usize>,
    /// 2D detections per camera (parallel to `cameras`).
    pub poses: Vec<PoseTrack>,
    /// Skeleton layout of the detections, when there are any.
    pub layout: Option<Layout>,
    /// Wall-clock start of each camera's recording (Unix seconds), when its footage says.
    pub start_times: Vec<Option<f64>>,
    /// Offsets of each camera on the reference timeline (unknown until sync, or given).
    pub timeline: Timeline,
    /// The calibration file the cameras came from.
    pub calibration_source: Option<PathBuf>,
    /// Things a user should know that did not stop the scene from opening.
    pub warnings: Vec<String>,
}

impl Scene {
    /// Index of the camera with this name.
    pub fn camera_index(&self, name: &str) -> Option<usize> {
        self.cameras.iter().position(|c| c.name == name)
    }

    /// Number of detections over all cameras.
    pub fn detection_count(&self) -> usize {
        self.poses.iter().map(|p| p.detection_count()).sum()
    }
}
