//! `camera_bridge`: turns marker detections into `PoseFrame`s.

pub mod bridge;
pub mod calibration;
pub mod compact;
pub mod detection;
pub mod homography;
pub mod markers;
pub mod recording;
pub mod replay;
