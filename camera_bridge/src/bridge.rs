//! From one datagram to one `PoseFrame`: marker ids to robot ids, pixels to floor metres,
//! robots missing from the frame published as not visible, and everything suspicious dropped
//! and counted — non-finite values, poses outside the arena, duplicate or out-of-order frames.

use crate::detection::{Detection, PixelMarker};
use crate::homography::Homography;
use bus::{MAX_ROBOTS, PoseFrame, RobotPose, stamp_source};
use nalgebra::Vector2;

/// What was dropped or noted, for the log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Frames published.
    pub frames: u64,
    /// Datagrams that are not valid detections.
    pub malformed: u64,
    /// Frames with a number not above the last one.
    pub stale_frames: u64,
    /// Markers whose id maps to no robot.
    pub unknown_markers: u64,
    /// Markers with a non-finite or unmappable value.
    pub bad_markers: u64,
    /// Markers outside the arena.
    pub outside: u64,
    /// Pixel datagrams received without a calibration.
    pub uncalibrated: u64,
    /// Frames stamped with the detector's clock / with the receive time.
    pub stamps: (u64, u64),
}

/// The bridge's state.
pub struct Bridge {
    map: Vec<(u32, u32)>,
    calibration: Option<Homography>,
    arena: Option<[f64; 4]>,
    last_frame: Option<u64>,
    /// Counters.
    pub counters: Counters,
}

/// A detector stamp counts as our clock if it is in the past by less than this (ns).
const MAX_DETECTOR_AGE: u64 = 1_000_000_000;

impl Bridge {
    /// `map`: marker → robot (empty: identity); `arena`: [x0, y0, x1, y1] bounds, if known.
    pub fn new(
        map: Vec<(u32, u32)>,
        calibration: Option<Homography>,
        arena: Option<[f64; 4]>,
    ) -> Bridge {
        Bridge {
            map,
            calibration,
            arena,
            last_frame: None,
            counters: Counters::default(),
        }
    }

    fn robot(&self, marker: u32) -> Option<u32> {
        if self.map.is_empty() {
            Some(marker)
        } else {
            self.map.iter().find(|(m, _)| *m == marker).map(|(_, r)| *r)
        }
    }

    fn pixel_pose(&self, h: &Homography, p: &PixelMarker) -> Option<(f64, f64, f64)> {
        let corners = p.corners.map(|c| c.map(|[u, v]| Vector2::new(u, v)));
        let centre = match (p.u, p.v, corners) {
            (Some(u), Some(v), _) => Vector2::new(u, v),
            (_, _, Some(c)) => (c[0] + c[1] + c[2] + c[3]) / 4.0,
            _ => return None,
        };
        let floor = h.map(centre)?;
        let theta = match (corners, p.angle) {
            // The forward edge's midpoint, mapped to the floor, gives the heading exactly.
            (Some(c), _) => {
                let front = h.map((c[0] + c[1]) / 2.0)?;
                let d = front - h.map((c[0] + c[1] + c[2] + c[3]) / 4.0)?;
                d.y.atan2(d.x)
            }
            (None, Some(a)) => h.map_heading(centre, a)?,
            (None, None) => return None,
        };
        Some((floor.x, floor.y, theta))
    }

    /// Handles one datagram received at `received_ns`; `Ok(None)` when the frame is dropped.
    pub fn handle(
        &mut self,
        bytes: &[u8],
        received_ns: u64,
        publish_ns: u64,
    ) -> Result<Option<PoseFrame>, String> {
        let d = match Detection::parse(bytes) {
            Ok(d) => d,
            Err(e) => {
                self.counters.malformed += 1;
                return Err(e);
            }
        };
        if self.last_frame.is_some_and(|last| d.frame <= last) {
            self.counters.stale_frames += 1;
            return Ok(None);
        }
        if !d.pixels.is_empty() && self.calibration.is_none() {
            self.counters.uncalibrated += 1;
            return Err("pixel detections but no --calibration".into());
        }
        self.last_frame = Some(d.frame);
        let (capture_ns, source) = match d.capture_ns {
            Some(c) if c <= received_ns && received_ns - c < MAX_DETECTOR_AGE => {
                (c, stamp_source::DETECTOR)
            }
            _ => (received_ns, stamp_source::RECEIVE),
        };
        if source == stamp_source::DETECTOR {
            self.counters.stamps.0 += 1;
        } else {
            self.counters.stamps.1 += 1;
        }
        let mut seen: Vec<(u32, f64, f64, f64, f64)> = Vec::new();
        let metric = d
            .markers
            .iter()
            .map(|m| (m.id, Some((m.x, m.y, m.theta)), m.quality));
        let pixels: Vec<_> = d
            .pixels
            .iter()
            .map(|p| {
                (
                    p.id,
                    self.calibration
                        .as_ref()
                        .and_then(|h| self.pixel_pose(h, p)),
                    p.quality,
                )
            })
            .collect();
        for (marker, pose, quality) in metric.chain(pixels) {
            let Some(robot) = self.robot(marker) else {
                self.counters.unknown_markers += 1;
                continue;
            };
            let Some((x, y, theta)) =
                pose.filter(|(x, y, t)| x.is_finite() && y.is_finite() && t.is_finite())
            else {
                self.counters.bad_markers += 1;
                continue;
            };
            if self
                .arena
                .is_some_and(|[x0, y0, x1, y1]| x < x0 || x > x1 || y < y0 || y > y1)
            {
                self.counters.outside += 1;
                continue;
            }
            if !seen.iter().any(|s| s.0 == robot) && seen.len() < MAX_ROBOTS {
                seen.push((
                    robot,
                    x,
                    y,
                    theta,
                    if quality.is_finite() {
                        quality.clamp(0.0, 1.0)
                    } else {
                        0.0
                    },
                ));
            }
        }
        let mut f = PoseFrame {
            sequence: d.frame,
            capture_ns,
            publish_ns,
            stamp_source: source,
            ..Default::default()
        };
        for &(id, x, y, theta, quality) in &seen {
            f.robots[f.count as usize] = RobotPose {
                id,
                visible: 1,
                x,
                y,
                theta,
                quality,
            };
            f.count += 1;
        }
        // Every known robot appears: the ones not seen as not visible.
        for &(_, robot) in &self.map {
            if (f.count as usize) < MAX_ROBOTS && !seen.iter().any(|s| s.0 == robot) {
                f.robots[f.count as usize] = RobotPose {
                    id: robot,
                    visible: 0,
                    ..Default::default()
                };
                f.count += 1;
            }
        }
        self.counters.frames += 1;
        Ok(Some(f))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn h() -> Homography {
        Homography {
            h: [[0.002, 0.0, -0.1], [0.0, -0.002, 1.1], [0.0, 0.0001, 1.0]],
        }
    }

    #[test]
    fn pixels_become_floor_poses_and_missing_robots_invisible() {
        let mut b = Bridge::new(
            vec![(17, 0), (18, 1), (19, 2)],
            Some(h()),
            Some([0.0, 0.0, 1.5, 1.25]),
        );
        let text = br#"{"frame": 5, "capture_ns": 900, "pixels": [
            {"id": 17, "u": 300, "v": 200, "angle": 0.0},
            {"id": 18, "corners": [[400, 300], [420, 300], [420, 320], [400, 320]]},
            {"id": 99, "u": 1, "v": 1, "angle": 0}]}"#;
        let f = b.handle(text, 1_000, 1_001).unwrap().unwrap();
        assert_eq!(f.stamp_source, stamp_source::DETECTOR);
        assert_eq!(f.capture_ns, 900);
        let p0 = f.visible(0).unwrap();
        let want = h().map(Vector2::new(300.0, 200.0)).unwrap();
        assert!((p0.x - want.x).abs() < 1e-12 && (p0.y - want.y).abs() < 1e-12);
        // Corners: centre (410, 310), forward edge midpoint (410, 300), i.e. up in the image,
        // which this camera maps to +y on the floor... but shrunk by perspective.
        let p1 = f.visible(1).unwrap();
        let (c, front) = (
            h().map(Vector2::new(410.0, 310.0)).unwrap(),
            h().map(Vector2::new(410.0, 300.0)).unwrap(),
        );
        assert!((p1.theta - (front - c).y.atan2((front - c).x)).abs() < 1e-12);
        assert!(f.visible(2).is_none() && f.poses().iter().any(|p| p.id == 2 && p.visible == 0));
        assert_eq!(b.counters.unknown_markers, 1);
    }

    #[test]
    fn suspicious_input_is_dropped_and_counted() {
        let mut b = Bridge::new(vec![(1, 1)], None, Some([0.0, 0.0, 1.0, 1.0]));
        assert!(
            b.handle(
                br#"{"frame": 2, "markers": [{"id": 1, "x": 0.5, "y": 0.5, "theta": 0}]}"#,
                10,
                10
            )
            .unwrap()
            .is_some()
        );
        assert!(
            b.handle(br#"{"frame": 2, "markers": []}"#, 20, 20)
                .unwrap()
                .is_none(),
            "duplicate frame"
        );
        assert!(
            b.handle(br#"{"frame": 1, "markers": []}"#, 20, 20)
                .unwrap()
                .is_none(),
            "out of order"
        );
        assert_eq!(b.counters.stale_frames, 2);
        let f = b
            .handle(
                br#"{"frame": 3, "markers": [{"id": 1, "x": 2.5, "y": 0.5, "theta": 0}]}"#,
                30,
                30,
            )
            .unwrap()
            .unwrap();
        assert_eq!((b.counters.outside, f.visible(1).is_none()), (1, true));
        assert!(
            b.handle(
                br#"{"frame": 4, "pixels": [{"id": 1, "u": 1, "v": 1, "angle": 0}]}"#,
                40,
                40
            )
            .is_err()
        );
        assert!(b.handle(b"not json", 50, 50).is_err());
        assert_eq!((b.counters.uncalibrated, b.counters.malformed), (1, 1));
        // A stamp from another clock (in the future) is replaced by the receive time.
        let f = b
            .handle(
                br#"{"frame": 9, "capture_ns": 999999, "markers": []}"#,
                60,
                60,
            )
            .unwrap()
            .unwrap();
        assert_eq!((f.capture_ns, f.stamp_source), (60, stamp_source::RECEIVE));
    }

    /// No datagram makes the bridge panic: random bytes, and random edits of valid datagrams.
    #[test]
    fn arbitrary_datagrams_never_panic() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut b = Bridge::new(vec![(17, 0)], Some(h()), Some([0.0, 0.0, 1.5, 1.25]));
        let valid = br#"{"frame": 5, "capture_ns": 900, "pixels": [{"id": 17, "u": 300, "v": 200, "angle": 0.0}], "markers": [{"id": 17, "x": 1, "y": 1, "theta": 1}]}"#;
        for i in 0..20_000u64 {
            let mut bytes: Vec<u8> = if i % 2 == 0 {
                (0..rng.random_range(0..80usize))
                    .map(|_| rng.random_range(0..=255u8))
                    .collect()
            } else {
                valid.to_vec()
            };
            for _ in 0..rng.random_range(0..4usize) {
                if !bytes.is_empty() {
                    let k = rng.random_range(0..bytes.len());
                    bytes[k] = rng.random_range(0..=255u8);
                }
            }
            let _ = b.handle(&bytes, i, i);
        }
    }
}
