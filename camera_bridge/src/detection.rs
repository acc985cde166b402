//! Detection datagrams (UDP, one per camera frame; documented in docs/camera.md), in two forms:
//!
//! ```json
//! {"frame": 1234, "session": 81985529216486895, "capture_ns": 5678901234,
//!  "markers": [{"id": 17, "x": 0.42, "y": 0.81, "theta": 1.57, "quality": 0.9}]}
//! {"frame": 1235,
//!  "pixels": [{"id": 17, "u": 412.5, "v": 230.0, "angle": -0.3},
//!             {"id": 18, "corners": [[400, 220], [420, 221], [421, 241], [401, 240]]}]}
//! ```
//!
//! `markers`: positions in arena metres, θ in radians counter-clockwise from +x. `pixels`: image
//! coordinates, mapped to the floor with the calibration homography; the heading is either
//! `angle` (radians in image axes, mapped through the homography's Jacobian) or the marker's four
//! `corners` (ArUco order: the first two span its forward edge), and the centre `u`, `v` may be
//! left out when corners are given. `session` (optional) is a number the detector draws at start,
//! so that a restart is recognised (`crate::source`). `capture_ns` is the `CLOCK_MONOTONIC` stamp of the exposure
//! on this host (else the bridge uses its receive time); `quality` defaults to 1. The same content
//! also comes as a compact binary datagram (`crate::compact`); `crate::datagram` tells them apart.

use serde::{Deserialize, Serialize};

/// One detected marker.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Marker {
    /// Marker id.
    pub id: u32,
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad).
    pub theta: f64,
    /// Detector confidence in [0, 1].
    #[serde(default = "one")]
    pub quality: f64,
}

fn one() -> f64 {
    1.0
}

/// One marker detected in image pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PixelMarker {
    /// Marker id.
    pub id: u32,
    /// Centre column (px); optional with corners.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u: Option<f64>,
    /// Centre row (px); optional with corners.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub v: Option<f64>,
    /// Heading in image axes (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle: Option<f64>,
    /// The four corners (px), ArUco order.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corners: Option<[[f64; 2]; 4]>,
    /// Detector confidence in [0, 1].
    #[serde(default = "one")]
    pub quality: f64,
}

/// One camera frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Detection {
    /// Frame number.
    pub frame: u64,
    /// The detector's session: drawn at its start, so that a restart (frames numbered from 1
    /// again) is told from stale frames. None from detectors that send none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub session: Option<u64>,
    /// Capture stamp (monotonic ns), if the sender knows it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capture_ns: Option<u64>,
    /// Markers seen, in arena metres.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub markers: Vec<Marker>,
    /// Markers seen, in image pixels.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pixels: Vec<PixelMarker>,
}

impl Detection {
    /// Checks what serde cannot: every metric value is finite.
    pub fn check(self) -> Result<Detection, String> {
        if let Some(m) = self.markers.iter().find(|m| {
            !(m.x.is_finite() && m.y.is_finite() && m.theta.is_finite() && m.quality.is_finite())
        }) {
            return Err(format!("marker {} has a non-finite value", m.id));
        }
        Ok(self)
    }

    /// Parses a JSON datagram; the error says what is wrong.
    pub fn from_json(bytes: &[u8]) -> Result<Detection, String> {
        serde_json::from_slice::<Detection>(bytes)
            .map_err(|e| e.to_string())?
            .check()
    }

    /// The JSON datagram bytes.
    pub fn encode(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_rejects() {
        let marker = Marker {
            id: 1,
            x: 0.5,
            y: 0.25,
            theta: -1.0,
            quality: 1.0,
        };
        let d = Detection {
            frame: 3,
            session: Some(u64::MAX),
            capture_ns: Some(99),
            markers: vec![marker],
            pixels: vec![],
        };
        assert_eq!(Detection::from_json(&d.encode()).unwrap(), d);
        let minimal = br#"{"frame": 1, "markers": [{"id": 2, "x": 1, "y": 2, "theta": 0}]}"#;
        assert_eq!(
            Detection::from_json(minimal).unwrap().markers[0].quality,
            1.0
        );
        assert!(
            Detection::from_json(b"{\"markers\": []}")
                .unwrap_err()
                .contains("missing field `frame`")
        );
        assert!(Detection::from_json(b"\xff\xfe garbage").is_err());
        assert!(
            Detection::from_json(b"PMD1").is_err(),
            "compact bytes are not JSON"
        );
        assert!(
            Detection::from_json(
                br#"{"frame": 1, "markers": [{"id": 2, "x": 1e999, "y": 2, "theta": 0}]}"#
            )
            .is_err()
        );
        let px =
            br#"{"frame": 2, "pixels": [{"id": 4, "corners": [[0, 0], [1, 0], [1, 1], [0, 1]]}]}"#;
        assert_eq!(
            Detection::from_json(px).unwrap().pixels[0].corners.unwrap()[2],
            [1.0, 1.0]
        );
    }
}
