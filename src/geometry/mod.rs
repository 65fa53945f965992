//! Multi-view geometry: rotations, the OpenCV camera model, triangulation.

mod projection;
mod rotation;
mod triangulate;

pub use projection::{distort, project, project_pose, undistort, undistort_pixel};
pub use rotation::{matrix_to_rodrigues, rodrigues_to_matrix};
pub use triangulate::{reprojection_errors, triangulate_dlt, View};
