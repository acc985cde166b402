//! `camera_bridge`: turns marker detections into `PoseFrame`s.

pub mod detection;
pub mod markers;
