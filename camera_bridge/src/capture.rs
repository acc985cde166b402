//! The capture path's core, as a state machine that tests drive in process without a bus:
//! a grayscale frame in, tags detected, floor tags kept apart to calibrate (or a fixed
//! calibration), robot tags turned into pixel detections for the `Bridge` (marker map,
//! homography, arena bounds, stamp checks), a `PoseFrame` out. Bad frames are counted and
//! dropped; a camera that is gone yields one frame with every robot not visible. With a lens
//! model the floor tags are undistorted before they are fitted, and the fit says where the
//! camera is, so that the bridge places each robot's tag at its own height (`floor_map`).

use crate::bridge::Bridge;
use crate::detection::{Detection, PixelMarker};
use crate::floor_map::FloorMap;
use crate::floor_tags::{self, FloorTags};
use crate::gray::GrayFrame;
use crate::lens::Lens;
use crate::tags::{Detector, Sighting};
use bus::{PoseFrame, StampSource};

/// Corrected bits a read may have by default: none. A bit that needed correcting was sampled
/// on the wrong side of the threshold, so the quad it was read through is off — its corners,
/// and the pose from them, are doubtful (measured: 4 mm and 7° off from a one-bit read that
/// the reference detector placed within 0.5 mm). The next frame comes 33 ms later.
pub const DEFAULT_MAX_CORRECTED_BITS: u8 = 0;

/// What the capture path counted, beyond the bridge's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CaptureCounters {
    /// Frames the detector ran on.
    pub images: u64,
    /// Frames dropped as unusable (wrong size, undecodable).
    pub bad_images: u64,
    /// Frames whose robot tags could not be placed: no calibration yet, or the camera moved.
    pub uncalibrated: u64,
    /// Robot tags seen, over all frames.
    pub robot_tags: u64,
    /// Tags read with more corrected bits than allowed: left out.
    pub doubtful_reads: u64,
}

impl CaptureCounters {
    /// `key=value` pairs for the status line.
    pub fn status(&self) -> String {
        format!(
            "images={} bad_images={} uncalibrated_images={} robot_tags={} doubtful_reads={}",
            self.images, self.bad_images, self.uncalibrated, self.robot_tags, self.doubtful_reads
        )
    }
}

/// The outcome of one frame.
#[derive(Debug, Default)]
pub struct Step {
    /// The frame to publish, if any.
    pub poses: Option<PoseFrame>,
    /// What to log (calibration fitted, camera moved, frame dropped and why).
    pub notes: Vec<String>,
}

/// Frames between two probes at full resolution while `--decimate auto` searches at 2 (about
/// 5 s at 30 Hz): a tag too small for decimation 2 is not found there, so only a search at 1
/// can tell that one came into view.
pub const PROBE_EVERY: u32 = 150;

/// `--decimate auto`: the decimation follows the smallest tag in view.
#[derive(Debug, Default)]
struct AutoDecimation {
    /// Frames since the last probe at full resolution.
    since_probe: u32,
    /// Tags read in the last frame searched at decimation 2.
    last_ids: Vec<u32>,
}

/// The capture path's state.
pub struct Capture {
    detector: Detector,
    auto: Option<AutoDecimation>,
    floor: Option<FloorTags>,
    lens: Option<Lens>,
    max_corrected_bits: u8,
    bridge: Bridge,
    /// Counters.
    pub counters: CaptureCounters,
}

impl Capture {
    /// With floor tags to calibrate from (`floor`), or the bridge's fixed calibration.
    pub fn new(detector: Detector, floor: Option<FloorTags>, bridge: Bridge) -> Capture {
        Capture {
            detector,
            auto: None,
            floor,
            lens: None,
            max_corrected_bits: DEFAULT_MAX_CORRECTED_BITS,
            bridge,
            counters: CaptureCounters::default(),
        }
    }

    /// Tags read with more than `bits` corrected bits are left out.
    pub fn with_max_corrected_bits(mut self, bits: u8) -> Capture {
        self.max_corrected_bits = bits;
        self
    }

    /// The decimation follows the tags (`--decimate auto`): it starts at 1 and goes to 2 while
    /// the smallest tag's bits are wide enough ([`tags::auto_decimation`]), with a probe at 1
    /// every [`PROBE_EVERY`] frames for tags decimation 2 cannot see.
    pub fn with_auto_decimation(mut self) -> Capture {
        self.detector.set_decimate(1);
        self.auto = Some(AutoDecimation::default());
        self
    }

    /// The decimation the next frame is searched at.
    pub fn decimation(&self) -> usize {
        self.detector.decimate()
    }

    /// Frames come through `lens` (they must have its size).
    pub fn with_lens(mut self, lens: Lens) -> Capture {
        self.lens = Some(lens);
        self
    }

    /// Floor tags as the floor fit takes them: through the lens, undistorted to normalised
    /// points with the centre where the straightened diagonals cross.
    fn straightened(&self, sightings: &[Sighting]) -> Vec<Sighting> {
        let Some(lens) = &self.lens else {
            return sightings.to_vec();
        };
        sightings
            .iter()
            .map(|s| {
                let corners = s.corners.map(|c| lens.undistort(c));
                Sighting {
                    corners,
                    centre: crate::tags::diagonal_crossing(&corners)
                        .unwrap_or_else(|| lens.undistort(s.centre)),
                    ..*s
                }
            })
            .collect()
    }

    /// The bridge (its counters, its calibration).
    pub fn bridge(&self) -> &Bridge {
        &self.bridge
    }

    /// The floor tags' state, when calibrating from them.
    pub fn floor(&self) -> Option<&FloorTags> {
        self.floor.as_ref()
    }

    /// The status line: the bridge's counters, then the capture path's.
    pub fn status(&self) -> String {
        let (fits, moves) = self.floor.as_ref().map_or((0, 0), |f| (f.fits, f.moves));
        format!(
            "{} {} floor_fits={fits} camera_moved={moves}",
            self.bridge.counters.status(),
            self.counters.status()
        )
    }

    /// Counts a frame the source could not deliver intact.
    pub fn bad_frame(&mut self, why: &str) -> Step {
        self.counters.bad_images += 1;
        Step {
            poses: None,
            notes: vec![format!(
                "dropped frame #{}: {why}",
                self.counters.bad_images
            )],
        }
    }

    /// `--decimate auto` after a frame: the next frame's decimation, and a note when it changes
    /// for good.
    fn follow_tags(&mut self, sightings: &[Sighting], probe: bool) -> Option<String> {
        let auto = self.auto.as_mut()?;
        let mut ids: Vec<u32> = sightings.iter().map(|s| s.id).collect();
        ids.sort_unstable();
        ids.dedup();
        if probe {
            auto.since_probe = 0;
            let missed: Vec<u32> = ids
                .iter()
                .copied()
                .filter(|id| !auto.last_ids.contains(id))
                .collect();
            if missed.is_empty() {
                self.detector.set_decimate(2);
                return None;
            }
            // Stays at 1 until the smallest tag is wide enough again.
            return Some(format!(
                "decimation 1: a search at full resolution found tag(s) {missed:?} that decimation 2 missed"
            ));
        }
        let before = self.detector.decimate();
        if before == 2 {
            auto.last_ids = ids;
        }
        let smallest = sightings
            .iter()
            .map(|s| self.detector.bit_px(s))
            .fold(f64::INFINITY, f64::min);
        if !smallest.is_finite() {
            return None;
        }
        let after = crate::tags::auto_decimation(before, smallest);
        if after == before {
            return None;
        }
        self.detector.set_decimate(after);
        if let Some(a) = self.auto.as_mut() {
            a.since_probe = 0;
            a.last_ids.clear();
        }
        Some(format!(
            "decimation {after}: the smallest tag's bits are {smallest:.1} px wide"
        ))
    }

    /// The camera is gone: every robot not visible, stamped `now_ns`.
    pub fn camera_gone(&mut self, now_ns: u64) -> PoseFrame {
        self.bridge.nobody_visible(now_ns)
    }

    /// The tags of one frame (for tools that look at detections without publishing).
    pub fn detect(&mut self, frame: &GrayFrame) -> Result<Vec<Sighting>, String> {
        self.detector.detect(frame)
    }

    /// One frame received at `received_ns`, to be published at `publish_ns`, its stamp the
    /// camera's own (`stamp_source::CAMERA`) or taken on arrival (`stamp_source::RECEIVE`).
    pub fn frame(
        &mut self,
        frame: &GrayFrame,
        received_ns: u64,
        publish_ns: u64,
        stamped_by: StampSource,
    ) -> Step {
        let mut step = Step::default();
        if let Some(l) = &self.lens
            && (frame.width as u32, frame.height as u32) != (l.width, l.height)
        {
            return self.bad_frame(&format!(
                "the frame is {}×{}, the lens was calibrated at {}×{}",
                frame.width, frame.height, l.width, l.height
            ));
        }
        let probe = self.auto.as_mut().is_some_and(|a| {
            a.since_probe += 1;
            a.since_probe >= PROBE_EVERY
        }) && self.detector.decimate() == 2;
        if probe {
            self.detector.set_decimate(1);
        }
        let mut sightings = match self.detector.detect(frame) {
            Ok(s) => s,
            Err(e) => return self.bad_frame(&e),
        };
        if let Some(note) = self.follow_tags(&sightings, probe) {
            step.notes.push(note);
        }
        self.counters.images += 1;
        let read = sightings.len();
        sightings.retain(|s| s.hamming <= self.max_corrected_bits);
        self.counters.doubtful_reads += (read - sightings.len()) as u64;
        let straight = self.straightened(&sightings);
        if let Some(floor) = self.floor.as_mut() {
            match floor.observe(&straight) {
                Some(floor_tags::Event::Calibrated {
                    rms_m,
                    tags,
                    ignored,
                }) => {
                    let worst = tags.iter().map(|t| t.1).fold(0.0, f64::max);
                    let each: Vec<String> = tags
                        .iter()
                        .map(|(id, e)| format!("{id}: {:.2} mm", e * 1e3))
                        .collect();
                    step.notes.push(format!(
                        "floor calibrated from {} tags: reprojection error rms {:.2} mm, worst {:.2} mm ({})",
                        tags.len(),
                        rms_m * 1e3,
                        worst * 1e3,
                        each.join(", ")
                    ));
                    match (self.lens, floor.homography().copied()) {
                        (_, None) => {}
                        (None, Some(h)) => self.bridge.set_calibration(FloorMap::flat(h)),
                        (Some(lens), Some(h)) => match FloorMap::through(lens, h) {
                            Some(map) => {
                                if let Some([x, y, z]) = map.camera() {
                                    step.notes.push(format!(
                                        "the camera's optical centre is {z:.3} m above the floor point ({x:.3}, {y:.3})"
                                    ));
                                }
                                self.bridge.set_calibration(map);
                            }
                            None => {
                                self.bridge.clear_calibration();
                                step.notes.push(
                                    "floor calibration refused: the fit puts no camera above the floor; check --lens and --floor-tags".into(),
                                );
                            }
                        },
                    }
                    for (id, e) in ignored {
                        step.notes.push(format!(
                            "warning: floor tag {id} does not fit the others ({:.1} mm off where they put it): its position in --floor-tags is wrong, or it was moved; it is ignored",
                            e * 1e3
                        ));
                    }
                }
                Some(floor_tags::Event::Failed(why)) => {
                    step.notes.push(format!("floor calibration failed: {why}"));
                }
                Some(floor_tags::Event::Refused(why)) => {
                    step.notes.push(format!(
                        "floor calibration refused: {why}; robots are not placed until a fit passes"
                    ));
                }
                Some(floor_tags::Event::TagOff { tag, error_m }) => {
                    step.notes.push(format!(
                        "warning: floor tag {tag} is {:.1} mm from where it belongs while the others stay put: it was moved; it is ignored from now on",
                        error_m * 1e3
                    ));
                }
                Some(floor_tags::Event::Moved { tag, error_m }) => {
                    self.bridge.clear_calibration();
                    step.notes.push(format!(
                        "the camera moved: floor tag {tag} is {:.1} mm from where it belongs; robots are not placed until the floor is calibrated again",
                        error_m * 1e3
                    ));
                }
                None => {}
            }
        }
        let robots: Vec<PixelMarker> = sightings
            .iter()
            .filter(|s| !self.floor.as_ref().is_some_and(|f| f.is_floor_tag(s.id)))
            .map(|s| PixelMarker {
                id: s.id,
                u: Some(s.centre[0]),
                v: Some(s.centre[1]),
                angle: None,
                corners: Some(s.corners),
                quality: s.quality(),
            })
            .collect();
        self.counters.robot_tags += robots.len() as u64;
        let calibrated = self.bridge.calibrated();
        if !calibrated {
            self.counters.uncalibrated += 1;
            if self.floor.is_none() {
                // No floor tags and no calibration file: nothing will ever place a robot.
                step.notes
                    .push("no calibration: robot tags cannot be placed on the floor".into());
            }
        }
        let detection = Detection {
            frame: frame.sequence,
            // One camera, one session: its frame numbers only go up.
            session: None,
            capture_ns: (stamped_by == StampSource::Camera).then_some(frame.capture_ns),
            markers: Vec::new(),
            // Uncalibrated: a frame with every robot not visible, so trackers hold.
            pixels: if calibrated { robots } else { Vec::new() },
        };
        match self
            .bridge
            .handle_detection(detection, None, received_ns, publish_ns, stamped_by)
        {
            Ok(poses) => step.poses = poses,
            Err(e) => step
                .notes
                .push(format!("frame {} dropped: {e}", frame.sequence)),
        }
        step.notes.extend(self.bridge.take_notes());
        step
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::homography::{Correspondence, Homography};
    use crate::tags::{Family, pattern};
    use nalgebra::Vector2;

    /// Cells of `PX` pixels: robot tags 0 and 1 side by side, tag 1 with one data square
    /// flipped, on white.
    const PX: usize = 12;

    fn frame_with_one_bad_bit() -> GrayFrame {
        frame_of(PX, &[(0, 40, false), (1, 240, true)])
    }

    /// Tags (id, left edge px, one data square flipped) drawn with cells of `px` pixels, 40 px
    /// from the top of a 400 × 200 frame.
    fn frame_of(px: usize, tags: &[(u32, usize, bool)]) -> GrayFrame {
        let (w, h) = (400, 200);
        let mut pixels = vec![230u8; w * h];
        for &(id, left, flip) in tags {
            let mut p = pattern(Family::Tag36h11, id).unwrap();
            if flip {
                // A square of the 6 × 6 data field, inside the border.
                let k = 4 * p.cells + 3;
                p.black[k] = !p.black[k];
            }
            for cy in 0..p.cells {
                for cx in 0..p.cells {
                    let v = if p.black[cy * p.cells + cx] { 25 } else { 230 };
                    for y in 0..px {
                        for x in 0..px {
                            pixels[(40 + cy * px + y) * w + left + cx * px + x] = v;
                        }
                    }
                }
            }
        }
        GrayFrame {
            sequence: 1,
            capture_ns: 1,
            width: w,
            height: h,
            pixels,
        }
    }

    fn capture(bits: Option<u8>) -> Capture {
        // 1 px = 1 mm on the floor.
        let points: Vec<Correspondence> = [(0.0, 0.0), (400.0, 0.0), (400.0, 200.0), (0.0, 200.0)]
            .iter()
            .map(|&(x, y)| Correspondence {
                image: Vector2::new(x, y),
                floor: Vector2::new(x / 1000.0, y / 1000.0),
            })
            .collect();
        let bridge = Bridge::new(
            vec![(0, 0), (1, 1)],
            Some(Homography::fit(&points).unwrap()),
            None,
        );
        let detector = Detector::new(Family::Tag36h11, 1, 1).unwrap();
        let c = Capture::new(detector, None, bridge);
        match bits {
            Some(b) => c.with_max_corrected_bits(b),
            None => c,
        }
    }

    /// The robots a step's pose frame shows, by id.
    fn visible(step: &Step) -> Vec<u32> {
        let f = step.poses.as_ref().expect("a pose frame");
        let mut ids: Vec<u32> = f.robots[..f.count as usize]
            .iter()
            .filter(|r| r.visible == 1)
            .map(|r| r.id)
            .collect();
        ids.sort_unstable();
        ids
    }

    #[test]
    fn auto_decimation_follows_the_smallest_tag_and_probes_at_full_resolution() {
        // Bits 12 px wide: up to 2 after the first frame, saying why.
        let big = frame_of(12, &[(0, 40, false), (1, 240, false)]);
        let mut c = capture(None).with_auto_decimation();
        assert_eq!(c.decimation(), 1);
        let step = c.frame(&big, 10, 10, StampSource::Receive);
        assert_eq!(visible(&step), vec![0, 1]);
        assert_eq!(c.decimation(), 2);
        assert!(
            step.notes
                .iter()
                .any(|n| n.contains("decimation 2: the smallest tag's bits are 12.0 px")),
            "{:?}",
            step.notes
        );
        // Every PROBE_EVERY frames one is searched at 1; finding nothing new, back to 2.
        let numbered = |k: u64| GrayFrame {
            sequence: 1 + k,
            ..big.clone()
        };
        for k in 1..PROBE_EVERY as u64 {
            c.frame(&numbered(k), 10 + k, 10 + k, StampSource::Receive);
            assert_eq!(c.decimation(), 2, "frame {k}");
        }
        let k = PROBE_EVERY as u64;
        let step = c.frame(&numbered(k), 10 + k, 10 + k, StampSource::Receive);
        assert_eq!(visible(&step), vec![0, 1]);
        assert_eq!(c.decimation(), 2);
        assert_eq!(c.counters.images, PROBE_EVERY as u64 + 1);

        // Bits 3 px wide: it stays at 1 and finds them.
        let small = frame_of(3, &[(0, 40, false), (1, 240, false)]);
        let mut c = capture(None).with_auto_decimation();
        let step = c.frame(&small, 10, 10, StampSource::Receive);
        assert_eq!(visible(&step), vec![0, 1]);
        assert_eq!(c.decimation(), 1);
    }

    #[test]
    fn a_read_with_a_corrected_bit_is_left_out_unless_allowed() {
        let frame = frame_with_one_bad_bit();
        let mut c = capture(None);
        let read = c.detect(&frame).unwrap();
        let hamming = |id: u32| read.iter().find(|s| s.id == id).map(|s| s.hamming);
        assert_eq!((hamming(0), hamming(1)), (Some(0), Some(1)), "{read:?}");

        // By default the one-bit read is doubtful: robot 1 is not seen, and it is counted.
        let step = c.frame(&frame, 10, 10, StampSource::Receive);
        assert_eq!(visible(&step), vec![0]);
        assert_eq!((c.counters.images, c.counters.doubtful_reads), (1, 1));

        // Allowed one corrected bit, both robots are seen, where they were drawn.
        let mut c = capture(Some(1));
        let step = c.frame(&frame, 10, 10, StampSource::Receive);
        assert_eq!(visible(&step), vec![0, 1]);
        assert_eq!(c.counters.doubtful_reads, 0);
        let f = step.poses.unwrap();
        let one = f.robots[..f.count as usize]
            .iter()
            .find(|r| r.id == 1)
            .unwrap();
        // Tag 1's centre: 240 + 5 cells across, 40 + 5 cells down, less half a pixel.
        let (x, y) = (
            (240.0 + 5.0 * PX as f64 - 0.5) / 1e3,
            (40.0 + 5.0 * PX as f64 - 0.5) / 1e3,
        );
        assert!(
            (one.x - x).abs() < 1e-3 && (one.y - y).abs() < 1e-3,
            "{one:?}"
        );
    }
}
