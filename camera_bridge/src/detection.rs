//! Detection datagrams (UDP, one per camera frame; documented in the README):
//!
//! ```json
//! {"frame": 1234, "capture_ns": 5678901234,
//!  "markers": [{"id": 17, "x": 0.42, "y": 0.81, "theta": 1.57, "quality": 0.9}]}
//! ```
//!
//! Positions in arena metres, θ in radians counter-clockwise from +x. `capture_ns` is the
//! `CLOCK_MONOTONIC` stamp of the exposure on this host (the bridge uses its receive time when it
//! is absent); `quality` defaults to 1.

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

/// One camera frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Detection {
    /// Frame number.
    pub frame: u64,
    /// Capture stamp (monotonic ns), if the sender knows it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capture_ns: Option<u64>,
    /// Markers seen.
    pub markers: Vec<Marker>,
}

impl Detection {
    /// Parses a datagram; the error says what is wrong.
    pub fn parse(bytes: &[u8]) -> Result<Detection, String> {
        let d: Detection = serde_json::from_slice(bytes).map_err(|e| e.to_string())?;
        if let Some(m) = d.markers.iter().find(|m| {
            !(m.x.is_finite() && m.y.is_finite() && m.theta.is_finite() && m.quality.is_finite())
        }) {
            return Err(format!("marker {} has a non-finite value", m.id));
        }
        Ok(d)
    }

    /// The datagram bytes.
    pub fn encode(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_rejects() {
        let d = Detection {
            frame: 3,
            capture_ns: Some(99),
            markers: vec![Marker {
                id: 1,
                x: 0.5,
                y: 0.25,
                theta: -1.0,
                quality: 1.0,
            }],
        };
        assert_eq!(Detection::parse(&d.encode()).unwrap(), d);
        let minimal = br#"{"frame": 1, "markers": [{"id": 2, "x": 1, "y": 2, "theta": 0}]}"#;
        assert_eq!(Detection::parse(minimal).unwrap().markers[0].quality, 1.0);
        assert!(
            Detection::parse(b"{\"frame\": 1}")
                .unwrap_err()
                .contains("missing field `markers`")
        );
        assert!(Detection::parse(b"\xff\xfe garbage").is_err());
        assert!(
            Detection::parse(
                br#"{"frame": 1, "markers": [{"id": 2, "x": 1e999, "y": 2, "theta": 0}]}"#
            )
            .is_err()
        );
    }
}
