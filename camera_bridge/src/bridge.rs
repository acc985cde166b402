//! From one detection (a datagram, or the tags the capture path found in an image) to one
//! `PoseFrame`: marker ids to robot ids, pixels to floor metres,
//! robots missing from the frame published as not visible, and everything suspicious dropped
//! and counted — unauthenticated datagrams (`auth`), non-finite values, poses outside the arena,
//! repeated or out-of-order frames (`source`), poses that jump (`jump`).

use crate::auth::{self, Key};
use crate::datagram;
use crate::detection::{Detection, PixelMarker};
use crate::floor_map::FloorMap;
use crate::homography::Homography;
use crate::jump::{Jumps, MotionArgs};
use crate::source::{Event, Origin, Sources};
use bus::{MAX_ROBOTS, PoseFrame, RobotPose, StampSource};
use nalgebra::Vector2;

/// What was dropped or noted: for the log, and (read back from it) `lab run`'s metrics.json.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counters {
    /// Frames published.
    pub frames: u64,
    /// Frames dropped because the detector's capture stamp was older than the limit.
    pub too_old: u64,
    /// Frames dropped because the detector's capture stamp was in the future.
    pub future: u64,
    /// Datagrams that are not valid detections.
    pub malformed: u64,
    /// Frames with a number not above their source's last one in the same session (repeated or
    /// reordered datagrams).
    pub stale_frames: u64,
    /// Detector restarts recognised: a new session from a known source, or its frame numbers
    /// going back with a newer capture stamp.
    pub restarts: u64,
    /// Datagrams from a source `--allow-from` (or its default) does not hear.
    pub foreign: u64,
    /// Datagrams without the HMAC tag `--key-file` asks for, or with a wrong one.
    pub unauthenticated: u64,
    /// Poses held because the robot could not have moved there since its last pose (published
    /// as not visible until the next frames confirm the place).
    pub jumps: u64,
    /// Markers whose id maps to no robot.
    pub unknown_markers: u64,
    /// Markers with a non-finite or unmappable value.
    pub bad_markers: u64,
    /// Markers outside the arena.
    pub outside: u64,
    /// Pixel datagrams received without a calibration.
    pub uncalibrated: u64,
    /// Frames stamped at capture (by the detector or the camera).
    pub detector_stamps: u64,
    /// Frames stamped with the receive time (no capture stamp on this host's clock).
    pub receive_stamps: u64,
    /// Markers of robots beyond the 32 a pose frame carries, cut from their frame.
    pub cut_markers: u64,
}

impl Counters {
    /// The counters as `key=value` pairs, the form of the bridge's `status` log line (which
    /// `lab run` reads back with [`Counters::parse_status`]).
    pub fn status(&self) -> String {
        format!(
            "frames={} too_old={} future={} malformed={} stale_frames={} restarts={} foreign={} \
             unauthenticated={} jumps={} unknown_markers={} bad_markers={} outside={} \
             uncalibrated={} detector_stamps={} receive_stamps={} cut_markers={}",
            self.frames,
            self.too_old,
            self.future,
            self.malformed,
            self.stale_frames,
            self.restarts,
            self.foreign,
            self.unauthenticated,
            self.jumps,
            self.unknown_markers,
            self.bad_markers,
            self.outside,
            self.uncalibrated,
            self.detector_stamps,
            self.receive_stamps,
            self.cut_markers
        )
    }

    /// What the bridge refused or held for not trusting it, in words (None: nothing), for the
    /// verdict's summary: poses that jumped, foreign and unauthenticated datagrams, detector
    /// restarts and stale frames.
    pub fn distrusted(&self) -> Option<String> {
        let parts: Vec<String> = [
            (self.jumps, "poses held as jumps"),
            (self.foreign, "datagrams from sources not allowed"),
            (self.unauthenticated, "unauthenticated datagrams"),
            (self.stale_frames, "stale frames"),
            (self.restarts, "detector restarts"),
        ]
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} {what}"))
        .collect();
        (!parts.is_empty()).then(|| parts.join(", "))
    }

    /// Reads back a [`Counters::status`] text (the part after `status `); None unless every
    /// field is there and numeric.
    pub fn parse_status(text: &str) -> Option<Counters> {
        let mut c = Counters::default();
        let mut found = 0;
        for pair in text.split_whitespace() {
            let (key, value) = pair.split_once('=')?;
            let value: u64 = value.parse().ok()?;
            let slot = match key {
                "frames" => &mut c.frames,
                "too_old" => &mut c.too_old,
                "future" => &mut c.future,
                "malformed" => &mut c.malformed,
                "stale_frames" => &mut c.stale_frames,
                "restarts" => &mut c.restarts,
                "foreign" => &mut c.foreign,
                "unauthenticated" => &mut c.unauthenticated,
                "jumps" => &mut c.jumps,
                "unknown_markers" => &mut c.unknown_markers,
                "bad_markers" => &mut c.bad_markers,
                "outside" => &mut c.outside,
                "uncalibrated" => &mut c.uncalibrated,
                "detector_stamps" => &mut c.detector_stamps,
                "receive_stamps" => &mut c.receive_stamps,
                "cut_markers" => &mut c.cut_markers,
                _ => continue,
            };
            *slot = value;
            found += 1;
        }
        (found == 16).then_some(c)
    }
}

/// Parses `--arena x0,y0,x1,y1` (m).
pub fn parse_arena(text: &str) -> Result<[f64; 4], String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| "--arena: expected x0,y0,x1,y1".to_string())?;
    match v[..] {
        [x0, y0, x1, y1] if x1 > x0 && y1 > y0 => Ok([x0, y0, x1, y1]),
        _ => Err("--arena: expected x0,y0,x1,y1 with x1 > x0 and y1 > y0".into()),
    }
}

/// Default limit on the age of a detector's capture stamp (s). It must exceed the pose-age
/// checks downstream (the trackers' and the driver's 0.3 s): those decide to hold a robot on a
/// pose that is merely late; the bridge drops only what no consumer could use.
pub const DEFAULT_MAX_STAMP_AGE: f64 = 1.0;

/// How far in the future a detector's capture stamp may be (ns). The detector stamps on this
/// host's monotonic clock before it sends, so a later stamp is another clock; the tolerance only
/// absorbs rounding by a detector that converts its stamps.
pub const FUTURE_TOLERANCE_NS: u64 = 5_000_000;

/// The bridge's state.
pub struct Bridge {
    map: Vec<(u32, u32)>,
    calibration: Option<FloorMap>,
    /// Height of every marker's tag above the floor (m), and the markers that differ.
    tag_height: (f64, Vec<(u32, f64)>),
    arena: Option<[f64; 4]>,
    sources: Sources,
    key: Option<Key>,
    jumps: Option<Jumps>,
    notes: Vec<String>,
    max_stamp_age_ns: u64,
    /// Counters.
    pub counters: Counters,
}

impl Bridge {
    /// `map`: marker → robot (empty: identity); `arena`: [x0, y0, x1, y1] bounds, if known.
    pub fn new(
        map: Vec<(u32, u32)>,
        calibration: Option<Homography>,
        arena: Option<[f64; 4]>,
    ) -> Bridge {
        Bridge {
            map,
            calibration: calibration.map(FloorMap::flat),
            tag_height: (0.0, Vec::new()),
            arena,
            sources: Sources::default(),
            key: None,
            jumps: None,
            notes: Vec::new(),
            max_stamp_age_ns: (DEFAULT_MAX_STAMP_AGE * 1e9) as u64,
            counters: Counters::default(),
        }
    }

    /// Frames whose detector capture stamp is older than `seconds` are dropped (and counted in
    /// `too_old`) instead of published.
    pub fn with_max_stamp_age(mut self, seconds: f64) -> Bridge {
        self.max_stamp_age_ns = (seconds * 1e9) as u64;
        self
    }

    /// Only datagrams signed with `key` are taken (the rest counted as `unauthenticated`).
    pub fn with_key(mut self, key: Key) -> Bridge {
        self.key = Some(key);
        self
    }

    /// Poses that jump farther than `motion` allows are held until confirmed (`jumps`).
    pub fn with_motion(mut self, motion: MotionArgs) -> Bridge {
        self.jumps = Some(Jumps::new(motion));
        self
    }

    /// What happened to the sources since the last call (a new source, a restart), for the log.
    pub fn take_notes(&mut self) -> Vec<String> {
        std::mem::take(&mut self.notes)
    }

    /// Tags are `height` above the floor (m), those in `each` (marker, height) at their own:
    /// placed there when the floor map knows where the camera is.
    pub fn with_tag_heights(mut self, height: f64, each: Vec<(u32, f64)>) -> Bridge {
        self.tag_height = (height, each);
        self
    }

    fn height(&self, marker: u32) -> f64 {
        self.tag_height
            .1
            .iter()
            .find(|(m, _)| *m == marker)
            .map_or(self.tag_height.0, |(_, h)| *h)
    }

    /// Replaces the image → floor calibration (the capture path refits it from floor tags).
    pub fn set_calibration(&mut self, map: FloorMap) {
        self.calibration = Some(map);
    }

    /// Drops the calibration (the camera moved): pixel detections are refused until the next.
    pub fn clear_calibration(&mut self) {
        self.calibration = None;
    }

    /// Whether pixel detections can be placed on the floor.
    pub fn calibrated(&self) -> bool {
        self.calibration.is_some()
    }

    /// A frame after the last that lists every known robot as not visible, stamped `now_ns`
    /// (receive time): what the bridge publishes when its camera is gone, so that every
    /// tracker holds its robot at once instead of waiting for its pose to age.
    pub fn nobody_visible(&mut self, now_ns: u64) -> PoseFrame {
        let sequence = self.sources.next_own();
        let mut f = PoseFrame {
            sequence,
            capture_ns: now_ns,
            publish_ns: now_ns,
            stamp_source: StampSource::Receive.code(),
            ..Default::default()
        };
        for (_, robot) in self.map.iter().take(MAX_ROBOTS) {
            f.robots[f.count as usize] = RobotPose {
                id: *robot,
                visible: 0,
                ..Default::default()
            };
            f.count += 1;
        }
        f
    }

    /// The robots every frame lists (visible or not), from the marker map.
    pub fn robots(&self) -> impl Iterator<Item = u32> + '_ {
        self.map.iter().map(|(_, r)| *r)
    }

    fn robot(&self, marker: u32) -> Option<u32> {
        if self.map.is_empty() {
            Some(marker)
        } else {
            self.map.iter().find(|(m, _)| *m == marker).map(|(_, r)| *r)
        }
    }

    fn pixel_pose(&self, h: &FloorMap, p: &PixelMarker) -> Option<(f64, f64, f64)> {
        let given = match (p.u, p.v) {
            (Some(u), Some(v)) => Some([u, v]),
            _ => None,
        };
        let height = self.height(p.id);
        match (p.corners, p.angle) {
            // The corners mapped to the tag's plane are exact points of the printed square: its
            // centre and the heading from its back edge's midpoint to its front edge's follow
            // without the bias of averaging in the image, where perspective shrinks far edges.
            (Some(c), _) => {
                let mut on = [[0.0; 2]; 4];
                for (k, px) in c.into_iter().enumerate() {
                    let q = h.map(px, height)?;
                    on[k] = [q.x, q.y];
                }
                let centre = match given {
                    // Through a lens the given centre pixel is where the distorted diagonals
                    // cross, not the square's centre: the mapped corners say where that is.
                    Some(px) if !h.has_lens() => h.map(px, height)?,
                    _ => {
                        on.iter()
                            .map(|&[x, y]| Vector2::new(x, y))
                            .sum::<Vector2<f64>>()
                            / 4.0
                    }
                };
                let d = [
                    on[0][0] + on[1][0] - on[2][0] - on[3][0],
                    on[0][1] + on[1][1] - on[2][1] - on[3][1],
                ];
                Some((centre.x, centre.y, d[1].atan2(d[0])))
            }
            (None, Some(a)) => {
                let px = given?;
                let floor = h.map(px, height)?;
                Some((floor.x, floor.y, h.map_heading(px, a)?))
            }
            (None, None) => None,
        }
    }

    /// Handles one datagram from `from` received at `received_ns`; `Ok(None)` when the frame is
    /// dropped.
    pub fn handle(
        &mut self,
        bytes: &[u8],
        from: Origin,
        received_ns: u64,
        publish_ns: u64,
    ) -> Result<Option<PoseFrame>, String> {
        let parsed = match &self.key {
            Some(key) => match key.verify(bytes) {
                Ok(body) => datagram::parse(body),
                Err(why) => {
                    self.counters.unauthenticated += 1;
                    return Err(why.to_string());
                }
            },
            // Without a key a tag cannot be checked: the body is taken as if unsigned.
            None => datagram::parse(bytes).or_else(|e| match auth::split(bytes) {
                Some((body, _)) => datagram::parse(body),
                None => Err(e),
            }),
        };
        let d = match parsed {
            Ok(d) => d,
            Err(e) => {
                self.counters.malformed += 1;
                return Err(e);
            }
        };
        self.handle_detection(d, from, received_ns, publish_ns, StampSource::Detector)
    }

    /// Handles one parsed detection from `from` received at `received_ns`; its capture stamp,
    /// if it has one, is published as `stamped_by` (`StampSource::Detector` for a datagram's,
    /// `stamp_source::CAMERA` for a frame's own). `Ok(None)` when the frame is dropped.
    pub fn handle_detection(
        &mut self,
        d: Detection,
        from: Origin,
        received_ns: u64,
        publish_ns: u64,
        stamped_by: StampSource,
    ) -> Result<Option<PoseFrame>, String> {
        if !d.pixels.is_empty() && self.calibration.is_none() {
            self.counters.uncalibrated += 1;
            return Err("pixel detections but no --calibration".into());
        }
        // A detector stamp is kept or the frame dropped, never restamped: a receive time on a
        // late frame would make a pose seconds old look fresh to every pose-age check downstream.
        let (capture_ns, source) = match d.capture_ns {
            None => (received_ns, StampSource::Receive),
            Some(c) if c > received_ns.saturating_add(FUTURE_TOLERANCE_NS) => {
                self.counters.future += 1;
                return Err(format!(
                    "capture stamp {:.3} s in the future (not this host's monotonic clock?)",
                    (c - received_ns) as f64 * 1e-9
                ));
            }
            Some(c) if received_ns.saturating_sub(c) > self.max_stamp_age_ns => {
                self.counters.too_old += 1;
                return Err(format!(
                    "capture stamp {:.3} s old (limit {:.3} s)",
                    (received_ns - c) as f64 * 1e-9,
                    self.max_stamp_age_ns as f64 * 1e-9
                ));
            }
            Some(c) => (c, stamped_by),
        };
        // Order is judged after the stamp checks: a frame dropped for its stamp must not move
        // its source's order (a far-ahead number with a future stamp would hold back the
        // genuine frames that follow).
        let Some(admitted) = self.sources.admit(from, d.session, d.frame, d.capture_ns) else {
            self.counters.stale_frames += 1;
            return Ok(None);
        };
        if let Some(event) = admitted.event {
            if event.is_restart() {
                self.counters.restarts += 1;
            }
            self.notes.push(describe(event, from, &d));
        }
        if source != StampSource::Receive {
            self.counters.detector_stamps += 1;
        } else {
            self.counters.receive_stamps += 1;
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
            if seen.iter().any(|s| s.0 == robot) {
                continue;
            }
            // A frame carries 32 robots; the rest are cut, and counted.
            if seen.len() >= MAX_ROBOTS {
                self.counters.cut_markers += 1;
                continue;
            }
            let quality = if quality.is_finite() {
                quality.clamp(0.0, 1.0)
            } else {
                0.0
            };
            // Held until the next frames confirm it: the robot is not visible in this frame.
            if let Some(jumps) = self.jumps.as_mut()
                && !jumps.check(robot, x, y, capture_ns)
            {
                self.counters.jumps += 1;
                continue;
            }
            seen.push((robot, x, y, theta, quality));
        }
        let mut f = PoseFrame {
            sequence: admitted.sequence,
            capture_ns,
            publish_ns,
            stamp_source: source.code(),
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

/// The log line of a source event.
fn describe(event: Event, from: Origin, d: &Detection) -> String {
    let who = from.map_or_else(|| "the camera".to_string(), |a| a.to_string());
    let session = |s: Option<u64>| s.map_or_else(|| "none".to_string(), |s| s.to_string());
    match event {
        Event::NewSource if from.is_none() => format!("the camera's first frame: {}", d.frame),
        Event::NewSource => format!(
            "new source {who} (session {}, frame {})",
            session(d.session),
            d.frame
        ),
        Event::NewSession { from } => format!(
            "{who} restarted: session {} → {}, numbering from frame {}",
            session(from),
            session(d.session),
            d.frame
        ),
        Event::Renumbered { last } => format!(
            "{who} restarted: frame numbers went back from {last} to {}",
            d.frame
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    impl Bridge {
        /// A datagram from the one test detector.
        fn handle_at(
            &mut self,
            bytes: &[u8],
            received_ns: u64,
            publish_ns: u64,
        ) -> Result<Option<PoseFrame>, String> {
            let from = Some(std::net::SocketAddr::from(([127, 0, 0, 1], 4000)));
            self.handle(bytes, from, received_ns, publish_ns)
        }
    }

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
        let f = b.handle_at(text, 1_000, 1_001).unwrap().unwrap();
        assert_eq!(f.stamp_source(), Ok(StampSource::Detector));
        assert_eq!(f.capture_ns, 900);
        let p0 = f.visible(0).unwrap();
        let want = h().map(Vector2::new(300.0, 200.0)).unwrap();
        assert!((p0.x - want.x).abs() < 1e-12 && (p0.y - want.y).abs() < 1e-12);
        // Corners: the forward edge is up in the image. The heading runs from the back edge's
        // floor midpoint to the front edge's; the centre is the floor corners' mean.
        let p1 = f.visible(1).unwrap();
        let m = |u: f64, v: f64| h().map(Vector2::new(u, v)).unwrap();
        let corners = [
            m(400.0, 300.0),
            m(420.0, 300.0),
            m(420.0, 320.0),
            m(400.0, 320.0),
        ];
        let d = (corners[0] + corners[1]) - (corners[2] + corners[3]);
        assert!((p1.theta - d.y.atan2(d.x)).abs() < 1e-12);
        let c = (corners[0] + corners[1] + corners[2] + corners[3]) / 4.0;
        assert!((p1.x - c.x).abs() < 1e-12 && (p1.y - c.y).abs() < 1e-12);
        assert!(f.visible(2).is_none() && f.poses().iter().any(|p| p.id == 2 && p.visible == 0));
        assert_eq!(b.counters.unknown_markers, 1);
    }

    #[test]
    fn markers_beyond_a_frames_32_robots_are_cut_and_counted() {
        let mut b = Bridge::new(Vec::new(), None, None);
        let markers: Vec<String> = (0..40)
            .map(|i| format!(r#"{{"id": {i}, "x": 0.5, "y": 0.5, "theta": 0}}"#))
            .collect();
        let datagram = format!(r#"{{"frame": 1, "markers": [{}]}}"#, markers.join(", "));
        let f = b.handle_at(datagram.as_bytes(), 10, 10).unwrap().unwrap();
        assert_eq!(f.count as usize, MAX_ROBOTS);
        assert_eq!(b.counters.cut_markers, 8);
        let status = Counters::parse_status(&b.counters.status()).unwrap();
        assert_eq!(status.cut_markers, 8);
    }

    #[test]
    fn suspicious_input_is_dropped_and_counted() {
        let mut b = Bridge::new(vec![(1, 1)], None, Some([0.0, 0.0, 1.0, 1.0]));
        assert!(
            b.handle_at(
                br#"{"frame": 2, "markers": [{"id": 1, "x": 0.5, "y": 0.5, "theta": 0}]}"#,
                10,
                10
            )
            .unwrap()
            .is_some()
        );
        assert!(
            b.handle_at(br#"{"frame": 2, "markers": []}"#, 20, 20)
                .unwrap()
                .is_none(),
            "duplicate frame"
        );
        assert!(
            b.handle_at(br#"{"frame": 1, "markers": []}"#, 20, 20)
                .unwrap()
                .is_none(),
            "out of order"
        );
        assert_eq!(b.counters.stale_frames, 2);
        let f = b
            .handle_at(
                br#"{"frame": 3, "markers": [{"id": 1, "x": 2.5, "y": 0.5, "theta": 0}]}"#,
                30,
                30,
            )
            .unwrap()
            .unwrap();
        assert_eq!((b.counters.outside, f.visible(1).is_none()), (1, true));
        assert!(
            b.handle_at(
                br#"{"frame": 4, "pixels": [{"id": 1, "u": 1, "v": 1, "angle": 0}]}"#,
                40,
                40
            )
            .is_err()
        );
        assert!(b.handle_at(b"not json", 50, 50).is_err());
        assert_eq!((b.counters.uncalibrated, b.counters.malformed), (1, 1));
        // No stamp at all: the receive time, marked as such.
        let f = b
            .handle_at(br#"{"frame": 8, "markers": []}"#, 55, 55)
            .unwrap()
            .unwrap();
        assert_eq!(
            (f.capture_ns, f.stamp_source()),
            (55, Ok(StampSource::Receive))
        );
    }

    #[test]
    fn stale_and_future_stamps_are_dropped_and_counted_never_restamped() {
        const S: u64 = 1_000_000_000;
        let mut b = Bridge::new(vec![(1, 1)], None, None).with_max_stamp_age(1.0);
        let frame = |n: u64, capture: u64| {
            format!(r#"{{"frame": {n}, "capture_ns": {capture}, "markers": []}}"#).into_bytes()
        };
        let now = 100 * S;
        // 1.5 s old: dropped, however plausible the rest.
        let e = b
            .handle_at(&frame(1, now - 3 * S / 2), now, now)
            .unwrap_err();
        assert!(e.contains("1.500 s old (limit 1.000 s)"), "{e}");
        // Within the limit: kept with the detector's stamp.
        let f = b
            .handle_at(&frame(2, now - S / 2), now, now)
            .unwrap()
            .unwrap();
        assert_eq!(
            (f.capture_ns, f.stamp_source()),
            (now - S / 2, Ok(StampSource::Detector))
        );
        // In the future beyond the tolerance: dropped; within it: kept as sent.
        assert!(b.handle_at(&frame(3, now + S), now, now).is_err());
        let f = b
            .handle_at(&frame(4, now + FUTURE_TOLERANCE_NS / 2), now, now)
            .unwrap()
            .unwrap();
        assert_eq!(f.capture_ns, now + FUTURE_TOLERANCE_NS / 2);
        assert_eq!(
            (b.counters.too_old, b.counters.future, b.counters.frames),
            (1, 1, 2)
        );
        assert_eq!(
            (b.counters.detector_stamps, b.counters.receive_stamps),
            (2, 0)
        );
        // The status line reads back.
        assert_eq!(
            Counters::parse_status(&b.counters.status()),
            Some(b.counters)
        );
        assert_eq!(Counters::parse_status("frames=1 too_old=x"), None);
    }

    /// The run that used to blind the bridge: frames 1–30, one far-ahead datagram from another
    /// socket with the robot elsewhere, frames 31–60, then the detector restarted (frames from 1
    /// again).
    #[test]
    fn a_stray_far_ahead_datagram_and_a_restart_lose_no_genuine_frame() {
        const MS: u64 = 1_000_000;
        let motion = MotionArgs {
            top_speed: crate::jump::EPUCK_TOP_SPEED,
            jump_allowance: crate::jump::DEFAULT_ALLOWANCE,
        };
        let mut b = Bridge::new(vec![(0, 0)], None, None).with_motion(motion);
        let genuine = Some(std::net::SocketAddr::from(([127, 0, 0, 1], 4000)));
        let stray = Some(std::net::SocketAddr::from(([127, 0, 0, 1], 4999)));
        let at = |frame: u64, t: u64, x: f64| {
            format!(
                r#"{{"frame": {frame}, "capture_ns": {t}, "markers": [{{"id": 0, "x": {x}, "y": 0.5, "theta": 0}}]}}"#
            )
            .into_bytes()
        };
        let mut t = 1000 * MS;
        let mut sequences = Vec::new();
        let mut send = |b: &mut Bridge, from, frame, x| {
            t += 33 * MS;
            let f = b.handle(&at(frame, t, x), from, t, t).unwrap().unwrap();
            sequences.push(f.sequence);
            f
        };
        for k in 1..=30 {
            assert!(send(&mut b, genuine, k, 0.5).visible(0).is_some());
        }
        let f = send(&mut b, stray, 1_000_000_000_000, 1.2);
        assert!(f.visible(0).is_none(), "the stray pose is held");
        for k in 31..=60 {
            assert_eq!(send(&mut b, genuine, k, 0.5).visible(0).unwrap().x, 0.5);
        }
        for k in 1..=30 {
            assert!(
                send(&mut b, genuine, k, 0.5).visible(0).is_some(),
                "restarted {k}"
            );
        }
        assert!(sequences.windows(2).all(|w| w[1] > w[0]), "{sequences:?}");
        let c = b.counters;
        assert_eq!(
            (c.frames, c.stale_frames, c.jumps, c.restarts),
            (91, 0, 1, 1)
        );
        let notes = b.take_notes();
        assert_eq!(notes.len(), 3, "{notes:?}");
        assert!(
            notes[1].starts_with("new source 127.0.0.1:4999"),
            "{notes:?}"
        );
        assert!(
            notes[2].contains("127.0.0.1:4000 restarted: frame numbers went back from 60 to 1"),
            "{notes:?}"
        );
    }

    #[test]
    fn with_a_key_only_signed_datagrams_are_taken() {
        let key = Key::new(b"0123456789abcdef0123456789abcdef").unwrap();
        let body = br#"{"frame": 1, "markers": [{"id": 1, "x": 0.5, "y": 0.5, "theta": 0}]}"#;
        let mut b = Bridge::new(vec![(1, 1)], None, None).with_key(key.clone());
        let e = b.handle_at(body, 10, 10).unwrap_err();
        assert!(e.contains("no HMAC tag"), "{e}");
        let mut bad = key.sign(body);
        let last = bad.len() - 1;
        bad[last] ^= 0x80;
        let e = b.handle_at(&bad, 10, 10).unwrap_err();
        assert!(e.contains("does not match"), "{e}");
        let other = Key::new(b"another key of 16 bytes at least").unwrap();
        assert!(b.handle_at(&other.sign(body), 10, 10).is_err());
        assert_eq!((b.counters.unauthenticated, b.counters.frames), (3, 0));
        let f = b.handle_at(&key.sign(body), 10, 10).unwrap().unwrap();
        assert!(f.visible(1).is_some());
        // A signed compact datagram too.
        let d = Detection::from_json(br#"{"frame": 2, "session": 5, "markers": []}"#).unwrap();
        let compact = crate::compact::encode(&d).unwrap();
        assert!(b.handle_at(&key.sign(&compact), 20, 20).unwrap().is_some());
        assert_eq!(b.counters.frames, 2);
        // Without a key, signed and unsigned datagrams are both taken (nothing to check with).
        let mut open = Bridge::new(vec![(1, 1)], None, None);
        assert!(open.handle_at(&key.sign(body), 10, 10).unwrap().is_some());
        assert!(
            open.handle_at(&key.sign(&compact), 20, 20)
                .unwrap()
                .is_some()
        );
        let unsigned = Detection::from_json(br#"{"frame": 3, "markers": []}"#).unwrap();
        assert!(
            open.handle_at(&crate::compact::encode(&unsigned).unwrap(), 30, 30)
                .unwrap()
                .is_some()
        );
        assert_eq!(open.counters.malformed, 0);
    }

    #[test]
    fn what_was_distrusted_reads_back_and_reaches_metrics_in_words() {
        let c = Counters {
            frames: 90,
            jumps: 3,
            foreign: 1,
            unauthenticated: 2,
            restarts: 1,
            ..Default::default()
        };
        assert_eq!(Counters::parse_status(&c.status()), Some(c));
        assert_eq!(
            c.distrusted().unwrap(),
            "3 poses held as jumps, 1 datagrams from sources not allowed, 2 unauthenticated \
             datagrams, 1 detector restarts"
        );
        assert_eq!(Counters::default().distrusted(), None);
        // metrics.json carries them by name.
        let json = serde_json::to_value(c).unwrap();
        for (key, n) in [
            ("jumps", 3),
            ("foreign", 1),
            ("unauthenticated", 2),
            ("restarts", 1),
        ] {
            assert_eq!(json[key], n, "{key}");
        }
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
            let _ = b.handle_at(&bytes, i, i);
        }
    }
}
