//! `camera_bridge`: robot poses on the bus from an overhead camera. Detections come either
//! from an external detector over UDP (`udp`, `bridge`; whom it hears: `allow`, `auth`; frame
//! order per source and session: `source`; poses that jump: `jump`) or from images the bridge sees itself
//! (`capture`: a V4L2 device, a video file or the simulated lab's rendered camera, tags found
//! by `tags`, the floor calibrated by `floor_tags`, through the `lens` to each tag's height by
//! `floor_map`); recorded pose frames replay (`replay`).

pub mod allow;
pub mod auth;
pub mod bridge;
pub mod calibration;
pub mod capture;
pub mod capture_loop;
pub mod compact;
pub mod datagram;
pub mod detection;
pub mod floor_map;
pub mod floor_tags;
pub mod frame_source;
pub mod gray;
pub mod homography;
pub mod jump;
pub mod lens;
pub mod lens_calibration;
pub mod markers;
pub mod merge;
pub mod pixel_format;
pub mod recording;
pub mod replay;
pub mod shm_images;
pub mod source;
pub mod tag_sheet;
pub mod tags;
pub mod udp;
pub mod v4l2;
pub mod video_file;
