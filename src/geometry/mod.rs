//! Multi-view geometry: rotations, the OpenCV camera model, two-view (epipolar) geometry,
//! triangulation.

mod epipolar;
mod fundamental;
mod projection;
mod rotation;
mod similarity;
mod triangulate;

pub use epipolar::{
    epipolar_distance, fundamental_from_poses, sampson_distance, undistort_frames, undistort_track, UndistortedTrack,
};
pub use fundamental::{eight_point, ransac_fundamental, refine_sampson};
pub use projection::{distort, project, project_pose, project_with_jacobian, undistort, undistort_pixel};
pub use rotation::{look_at, matrix_to_rodrigues, rodrigues_checked, rodrigues_to_matrix};
pub use similarity::similarity_fit;
pub use triangulate::{reprojection_errors, triangulate_dlt, triangulate_ransac, View};
