//! Readers and writers of outside formats. Every reader names the file and the record on error.

pub mod calib_toml;
pub mod error;
pub mod frames;
pub mod images;
pub mod npy;
pub mod opencv_xml;
pub mod openpose;
pub mod panoptic;
pub mod poses_csv;
pub mod qualisys;
pub mod truth_csv;
pub mod video;
pub mod video_writer;
pub mod wildtrack;

pub use error::{FormatError, Result};
