//! Several cameras, one pose stream: `camera_bridge merge` reads every camera's frames
//! (`cameras/N/poses`, each camera's own bridge, on this host or carried from another by
//! `perimeter_bridge`) and publishes one frame on `poses` with every robot some camera sees.
//!
//! Every pose in a frame shares its one capture stamp, and everything downstream checks a pose's
//! age by it, so a merged frame is stamped with the *oldest* capture it takes a pose from: no
//! pose is ever younger than its frame says. To keep that stamp close to every pose's own, the
//! merge pairs frames: it publishes once every live camera has a new frame, or `wait` after the
//! first of them came (a camera that dropped its frame). Cameras triggered together give one
//! capture instant; free-running ones at the same rate are at most half a period apart.
//!
//! A robot keeps the camera that sees it (hysteresis): where fields of view overlap, the pose
//! does not flip between two calibrations every frame; it changes hands only when its camera
//! loses it or that camera's frame is too old. Two cameras that both see a robot and disagree by
//! more than `disagree` are counted and said: their floor calibrations do not agree. A camera
//! silent for `silent` is no longer waited for (said and counted); its robots are then not
//! visible, as when one camera loses sight of them, so their trackers hold them.

use bus::waiter::CallbackProgression;
use bus::{Bus, BusError, MAX_ROBOTS, PoseFrame, RobotPose, StampSource, Topic, Waiter, now_ns};
use std::time::{Duration, Instant};

/// The merge's settings (ns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// After the first new frame, publish at the latest this much later.
    pub wait_ns: u64,
    /// A camera's frame older than the newest by more than this contributes nothing.
    pub max_skew_ns: u64,
    /// A camera not heard for this long is not waited for.
    pub silent_ns: u64,
    /// Two cameras' poses of one robot farther apart than this (m) disagree.
    pub disagree_m: f64,
}

impl Default for Settings {
    fn default() -> Settings {
        Settings {
            wait_ns: 20_000_000,
            max_skew_ns: 100_000_000,
            silent_ns: 300_000_000,
            disagree_m: 0.03,
        }
    }
}

/// What the merge did, for its log and status line.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Counters {
    /// Frames published.
    pub frames: u64,
    /// Frames taken in, per camera (in `--cameras` order).
    pub taken: Vec<u64>,
    /// Frames published before every live camera had a new one.
    pub partial: u64,
    /// Robots handed from one camera to another.
    pub handovers: u64,
    /// Frames in which two cameras disagreed on a robot by more than `disagree_m`.
    pub disagreements: u64,
    /// Times a camera fell silent.
    pub silences: u64,
    /// Frames of a camera older than that camera's last one (reordered), dropped.
    pub stale: u64,
    /// Poses with a non-finite value (a camera's frames come from another host: nothing
    /// checked them here), left out.
    pub bad_poses: u64,
}

impl Counters {
    /// `key=value` pairs for the log.
    pub fn status(&self, ids: &[u32]) -> String {
        let taken: Vec<String> = ids
            .iter()
            .zip(&self.taken)
            .map(|(id, n)| format!("camera{id}={n}"))
            .collect();
        format!(
            "frames={} {} partial={} handovers={} disagreements={} silences={} stale={} bad_poses={}",
            self.frames,
            taken.join(" "),
            self.partial,
            self.handovers,
            self.disagreements,
            self.silences,
            self.stale,
            self.bad_poses
        )
    }
}

/// What `run` says when it stops: this, then [`Counters::status`].
pub const STOPPED: &str = "camera_bridge merge: stopped: status ";

/// The counters of the last [`STOPPED`] line in a merge's log, by key (`frames`, `camera0`,
/// `handovers`, …); None without such a line or with a value that is not a number.
pub fn final_status(log: &str) -> Option<std::collections::HashMap<String, u64>> {
    let line = log.lines().rev().find_map(|l| l.strip_prefix(STOPPED))?;
    line.split_whitespace()
        .map(|kv| {
            let (k, v) = kv.split_once('=')?;
            Some((k.to_string(), v.parse().ok()?))
        })
        .collect()
}

/// Something worth a log line.
#[derive(Debug, Clone, PartialEq)]
pub enum Note {
    /// Camera (its number) has not been heard for `silent`.
    Silent(u32),
    /// Camera is heard again.
    Back(u32),
    /// Two cameras saw robot `robot` this far apart (m).
    Disagree {
        /// Robot id.
        robot: u32,
        /// The two cameras.
        cameras: (u32, u32),
        /// Distance (m).
        by: f64,
    },
}

#[derive(Debug, Clone)]
struct Camera {
    id: u32,
    latest: Option<PoseFrame>,
    heard_ns: u64,
    /// A frame came since the last publish.
    fresh_since: Option<u64>,
    silent: bool,
}

/// The merge's state.
#[derive(Debug, Clone)]
pub struct Merge {
    settings: Settings,
    cameras: Vec<Camera>,
    /// Which camera (index) each robot's pose came from last.
    owner: [Option<usize>; MAX_ROBOTS],
    sequence: u64,
    /// What it did.
    pub counters: Counters,
}

impl Merge {
    /// A merge of the cameras numbered `ids`.
    pub fn new(ids: &[u32], settings: Settings) -> Merge {
        Merge {
            settings,
            cameras: ids
                .iter()
                .map(|&id| Camera {
                    id,
                    latest: None,
                    heard_ns: 0,
                    fresh_since: None,
                    silent: false,
                })
                .collect(),
            owner: [None; MAX_ROBOTS],
            sequence: 0,
            counters: Counters {
                taken: vec![0; ids.len()],
                ..Counters::default()
            },
        }
    }

    /// Camera `index`'s frame, received at `now`.
    pub fn offer(&mut self, index: usize, frame: PoseFrame, now: u64) -> Vec<Note> {
        let mut notes = Vec::new();
        let Some(c) = self.cameras.get_mut(index) else {
            return notes;
        };
        if c.latest.is_some_and(|l| frame.capture_ns < l.capture_ns) {
            self.counters.stale += 1;
            return notes;
        }
        if c.silent {
            c.silent = false;
            notes.push(Note::Back(c.id));
        }
        let mut frame = frame;
        let n = frame.poses().len();
        for p in &mut frame.robots[..n] {
            if p.visible != 0 && ![p.x, p.y, p.theta, p.quality].iter().all(|v| v.is_finite()) {
                p.visible = 0;
                self.counters.bad_poses += 1;
            }
        }
        c.latest = Some(frame);
        c.heard_ns = now;
        c.fresh_since.get_or_insert(now);
        self.counters.taken[index] += 1;
        notes
    }

    /// Cameras that fell silent by `now`.
    pub fn check_silence(&mut self, now: u64) -> Vec<Note> {
        let silent_ns = self.settings.silent_ns;
        let mut notes = Vec::new();
        for c in &mut self.cameras {
            if !c.silent && c.latest.is_some() && now.saturating_sub(c.heard_ns) > silent_ns {
                c.silent = true;
                c.fresh_since = None;
                self.counters.silences += 1;
                notes.push(Note::Silent(c.id));
            }
        }
        notes
    }

    /// Whether a frame is due at `now`: every camera heard and not silent has a new frame, or
    /// the first new one has waited `wait`. A camera never heard is not waited for (a lab whose
    /// cameras are all on other hosts has none here; one that starts late joins when it comes).
    pub fn due(&self, now: u64) -> bool {
        let first = self.cameras.iter().filter_map(|c| c.fresh_since).min();
        let Some(first) = first else { return false };
        let all = self
            .cameras
            .iter()
            .filter(|c| !c.silent && c.latest.is_some())
            .all(|c| c.fresh_since.is_some());
        all || now.saturating_sub(first) >= self.settings.wait_ns
    }

    /// The merged frame (call when [`Merge::due`]); `now` is its publish stamp.
    pub fn compose(&mut self, now: u64) -> (PoseFrame, Vec<Note>) {
        let mut notes = Vec::new();
        if self
            .cameras
            .iter()
            .any(|c| !c.silent && c.latest.is_some() && c.fresh_since.is_none())
        {
            self.counters.partial += 1;
        }
        let newest = self
            .cameras
            .iter()
            .filter(|c| !c.silent)
            .filter_map(|c| c.latest.map(|f| f.capture_ns))
            .max()
            .unwrap_or(0);
        let usable: Vec<Option<&PoseFrame>> = self
            .cameras
            .iter()
            .map(|c| {
                c.latest
                    .as_ref()
                    .filter(|f| !c.silent && newest - f.capture_ns <= self.settings.max_skew_ns)
            })
            .collect();
        let mut out = PoseFrame::default();
        let mut used = vec![false; self.cameras.len()];
        // Every robot any usable camera lists, in id order.
        let mut ids: Vec<u32> = usable
            .iter()
            .flatten()
            .flat_map(|f| f.poses().iter().map(|p| p.id))
            .filter(|&id| (id as usize) < MAX_ROBOTS)
            .collect();
        ids.sort_unstable();
        ids.dedup();
        let mut disagreed = false;
        for &id in ids.iter().take(MAX_ROBOTS) {
            let seen: Vec<(usize, &PoseFrame, &RobotPose)> = usable
                .iter()
                .enumerate()
                .filter_map(|(k, f)| f.and_then(|f| f.visible(id).map(|p| (k, f, p))))
                .collect();
            let keep = self.owner[id as usize].and_then(|o| seen.iter().find(|s| s.0 == o));
            let chosen = keep.copied().or_else(|| {
                seen.iter().copied().max_by(|a, b| {
                    (a.1.capture_ns, a.2.quality)
                        .partial_cmp(&(b.1.capture_ns, b.2.quality))
                        .unwrap_or(std::cmp::Ordering::Equal)
                })
            });
            let slot = &mut out.robots[out.count as usize];
            out.count += 1;
            let Some((k, _, p)) = chosen else {
                *slot = RobotPose {
                    id,
                    ..RobotPose::default()
                };
                continue;
            };
            *slot = *p;
            used[k] = true;
            if self.owner[id as usize].is_some_and(|o| o != k) {
                self.counters.handovers += 1;
            }
            self.owner[id as usize] = Some(k);
            for &(j, _, q) in &seen {
                let by = ((q.x - p.x).powi(2) + (q.y - p.y).powi(2)).sqrt();
                if j != k && by > self.settings.disagree_m {
                    disagreed = true;
                    notes.push(Note::Disagree {
                        robot: id,
                        cameras: (self.cameras[k].id, self.cameras[j].id),
                        by,
                    });
                }
            }
        }
        if disagreed {
            self.counters.disagreements += 1;
        }
        // The oldest capture a pose was taken from (the newest when none was).
        let contributors = || usable.iter().zip(&used).filter(|(_, u)| **u);
        out.capture_ns = contributors()
            .filter_map(|(f, _)| f.map(|f| f.capture_ns))
            .min()
            .unwrap_or(newest);
        // Receive stamps are the weaker claim: if any pose's frame has one, so does the merge.
        out.stamp_source = if contributors()
            .filter_map(|(f, _)| *f)
            .any(|f| f.stamp_source() == Ok(StampSource::Receive))
        {
            StampSource::Receive.code()
        } else {
            usable
                .iter()
                .flatten()
                .map(|f| f.stamp_source)
                .next()
                .unwrap_or(StampSource::Detector.code())
        };
        self.sequence += 1;
        out.sequence = self.sequence;
        out.publish_ns = now;
        for c in &mut self.cameras {
            c.fresh_since = None;
        }
        self.counters.frames += 1;
        (out, notes)
    }
}

/// Parses `--cameras 0,1,2`: distinct camera numbers up to [`bus::MAX_CAMERA`], at least two.
pub fn parse_cameras(text: &str) -> Result<Vec<u32>, String> {
    let mut ids = Vec::new();
    for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let id: u32 = item
            .parse()
            .ok()
            .filter(|&n| n <= bus::MAX_CAMERA)
            .ok_or_else(|| {
                format!(
                    "{item:?}: expected a camera number, 0 to {}",
                    bus::MAX_CAMERA
                )
            })?;
        if ids.contains(&id) {
            return Err(format!("camera {id} is listed twice"));
        }
        ids.push(id);
    }
    if ids.len() < 2 {
        return Err("give at least two cameras to merge (e.g. 0,1)".into());
    }
    Ok(ids)
}

/// `camera_bridge merge`: merges cameras `ids` of namespace `bus` into its `poses` until
/// SIGINT/SIGTERM, logging what it notes and its counters once a second while they change.
pub fn run(bus: &Bus, ids: &[u32], settings: Settings) -> Result<(), BusError> {
    let inputs = ids
        .iter()
        .map(|&id| bus.subscriber::<PoseFrame>(Topic::CameraPoses(id)))
        .collect::<Result<Vec<_>, _>>()?;
    let publisher = bus.publisher::<PoseFrame>(Topic::Poses)?;
    let waiter = Waiter::new()?;
    let _guards = inputs
        .iter()
        .map(|s| waiter.on_event(s.listener()))
        .collect::<Result<Vec<_>, _>>()?;
    // Often enough to publish a frame whose partner is late within a few ms of `wait`.
    let _tick = waiter.every(Duration::from_millis(2))?;
    let mut merge = Merge::new(ids, settings);
    let mut frames = Vec::new();
    let (mut last_status, mut said) = (Instant::now(), merge.counters.clone());
    let mut failure = None;
    bus::say!(
        "camera_bridge merge: cameras {ids:?} into {}",
        Topic::Poses.name(bus.namespace())
    );
    waiter.run(|_| {
        let step = (|| -> Result<(), BusError> {
            let mut notes = Vec::new();
            for (k, input) in inputs.iter().enumerate() {
                frames.clear();
                input.all(&mut frames)?;
                for f in frames.drain(..) {
                    notes.extend(merge.offer(k, f, now_ns()));
                }
            }
            notes.extend(merge.check_silence(now_ns()));
            let now = now_ns();
            if merge.due(now) {
                let (frame, more) = merge.compose(now);
                notes.extend(more);
                publisher.send(frame)?;
            }
            for n in notes {
                match n {
                    Note::Silent(id) => bus::say!(
                        "camera_bridge merge: camera {id} silent for {} ms: its robots are not visible",
                        merge.settings.silent_ns / 1_000_000
                    ),
                    Note::Back(id) => bus::say!("camera_bridge merge: camera {id} is back"),
                    // Said the first time and every hundredth after: a standing mismatch would
                    // otherwise fill the log.
                    Note::Disagree { robot, cameras, by } => {
                        if merge.counters.disagreements % 100 == 1 {
                            bus::say!(
                                "camera_bridge merge: cameras {} and {} see robot {robot} {:.1} cm apart: their floor calibrations disagree ({} frames so far)",
                                cameras.0,
                                cameras.1,
                                by * 100.0,
                                merge.counters.disagreements
                            );
                        }
                    }
                }
            }
            if last_status.elapsed() >= Duration::from_secs(1) && merge.counters != said {
                bus::say!("camera_bridge merge: status {}", merge.counters.status(ids));
                (last_status, said) = (Instant::now(), merge.counters.clone());
            }
            Ok(())
        })();
        match step {
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                failure = Some(e);
                CallbackProgression::Stop
            }
        }
    })?;
    bus::say!("{STOPPED}{}", merge.counters.status(ids));
    failure.map_or(Ok(()), Err)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn frame(capture_ms: u64, robots: &[(u32, f64)]) -> PoseFrame {
        let mut f = PoseFrame {
            capture_ns: capture_ms * MS,
            count: robots.len() as u32,
            stamp_source: StampSource::Detector.code(),
            ..PoseFrame::default()
        };
        for (slot, &(id, x)) in f.robots.iter_mut().zip(robots) {
            *slot = RobotPose {
                id,
                visible: 1,
                x,
                y: 0.5,
                quality: 1.0,
                ..RobotPose::default()
            };
        }
        f
    }

    fn xs(f: &PoseFrame) -> Vec<(u32, Option<f64>)> {
        f.poses()
            .iter()
            .map(|p| (p.id, (p.visible != 0).then_some(p.x)))
            .collect()
    }

    #[test]
    fn two_cameras_frames_become_one_with_every_robot_stamped_by_the_older() {
        let mut m = Merge::new(&[0, 1], Settings::default());
        m.offer(0, frame(67, &[(0, 0.2), (1, 0.4)]), 77 * MS);
        m.offer(1, frame(65, &[(2, 1.6), (3, 1.8)]), 79 * MS);
        m.compose(79 * MS);
        m.offer(0, frame(100, &[(0, 0.2), (1, 0.4)]), 110 * MS);
        assert!(!m.due(115 * MS), "waits for camera 1");
        m.offer(1, frame(98, &[(2, 1.6), (3, 1.8)]), 112 * MS);
        assert!(m.due(112 * MS));
        let (f, notes) = m.compose(112 * MS);
        assert!(notes.is_empty());
        assert_eq!(
            xs(&f),
            [
                (0, Some(0.2)),
                (1, Some(0.4)),
                (2, Some(1.6)),
                (3, Some(1.8))
            ]
        );
        assert_eq!(f.capture_ns, 98 * MS, "no pose younger than its frame says");
        assert_eq!((f.sequence, f.publish_ns), (2, 112 * MS));
        assert!(!m.due(113 * MS), "nothing new since");
    }

    #[test]
    fn a_camera_never_heard_is_not_waited_for_and_one_that_comes_is() {
        let mut m = Merge::new(&[0, 1], Settings::default());
        m.offer(1, frame(0, &[(2, 1.6)]), MS);
        assert!(m.due(MS), "camera 0 was never heard");
        let (f, _) = m.compose(MS);
        assert_eq!(xs(&f), [(2, Some(1.6))]);
        assert_eq!(m.counters.partial, 0);
        m.offer(0, frame(33, &[(0, 0.2)]), 34 * MS);
        m.compose(34 * MS);
        m.offer(1, frame(66, &[(2, 1.6)]), 67 * MS);
        assert!(
            !m.due(68 * MS),
            "camera 0 is heard now: its frame is waited for"
        );
    }

    #[test]
    fn a_dropped_frame_is_waited_for_only_so_long_and_the_older_pose_is_kept() {
        let mut m = Merge::new(&[0, 1], Settings::default());
        m.offer(0, frame(0, &[(0, 0.2)]), 5 * MS);
        m.offer(1, frame(0, &[(2, 1.6)]), 5 * MS);
        m.compose(5 * MS);
        // Camera 1 drops its next frame: camera 0's is published after `wait`, robot 2 from
        // camera 1's last frame (33 ms older, within the skew), stamped by it.
        m.offer(0, frame(33, &[(0, 0.21)]), 38 * MS);
        assert!(!m.due(50 * MS) && m.due(58 * MS));
        let (f, _) = m.compose(58 * MS);
        assert_eq!(xs(&f), [(0, Some(0.21)), (2, Some(1.6))]);
        assert_eq!(f.capture_ns, 0);
        assert_eq!(m.counters.partial, 1);
        // Past the skew, camera 1's robots are not visible rather than old.
        m.offer(0, frame(133, &[(0, 0.25)]), 138 * MS);
        let (f, _) = m.compose(160 * MS);
        assert_eq!(xs(&f), [(0, Some(0.25))]);
        assert_eq!(f.capture_ns, 133 * MS);
    }

    #[test]
    fn a_robot_keeps_its_camera_in_the_overlap_and_changes_hands_when_it_leaves_it() {
        let mut m = Merge::new(&[0, 1], Settings::default());
        let mut t = 0;
        let mut step = |m: &mut Merge, a: &[(u32, f64)], b: &[(u32, f64)]| {
            t += 33;
            m.offer(0, frame(t, a), (t + 5) * MS);
            m.offer(1, frame(t, b), (t + 5) * MS);
            m.compose((t + 5) * MS)
        };
        // Seen by camera 0 only, then by both (1 cm apart: calibrations agree), then by 1 only.
        assert_eq!(xs(&step(&mut m, &[(0, 0.90)], &[]).0), [(0, Some(0.90))]);
        for _ in 0..3 {
            let (f, notes) = step(&mut m, &[(0, 0.95)], &[(0, 0.96)]);
            assert_eq!(xs(&f), [(0, Some(0.95))], "camera 0 keeps it");
            assert!(notes.is_empty());
        }
        assert_eq!(xs(&step(&mut m, &[], &[(0, 1.05)]).0), [(0, Some(1.05))]);
        assert_eq!(m.counters.handovers, 1);
        // Back into the overlap: camera 1 keeps it now.
        assert_eq!(
            xs(&step(&mut m, &[(0, 0.99)], &[(0, 1.0)]).0),
            [(0, Some(1.0))]
        );
        // Calibrations 5 cm apart are said.
        let (_, notes) = step(&mut m, &[(0, 0.95)], &[(0, 1.0)]);
        assert!(
            matches!(notes[..], [Note::Disagree { robot: 0, cameras: (1, 0), by }] if (by - 0.05).abs() < 1e-9),
            "{notes:?}"
        );
        assert_eq!(m.counters.disagreements, 1);
    }

    #[test]
    fn a_silent_camera_is_said_its_robots_go_unseen_and_it_is_welcomed_back() {
        let mut m = Merge::new(&[0, 3], Settings::default());
        m.offer(0, frame(0, &[(0, 0.2)]), 0);
        m.offer(1, frame(0, &[(0, 1.5), (1, 1.6)]), 0);
        m.compose(0);
        // Camera 3 goes quiet; camera 0 goes on.
        let mut said = Vec::new();
        for k in 1..=12u64 {
            m.offer(0, frame(33 * k, &[(0, 0.2)]), 33 * k * MS);
            said.extend(m.check_silence(33 * k * MS));
            if m.due((33 * k + 20) * MS) {
                m.compose((33 * k + 20) * MS);
            }
        }
        assert_eq!(said, [Note::Silent(3)]);
        assert_eq!(m.counters.silences, 1);
        // Not waited for: camera 0's frame is due at once, robot 1 listed as not visible.
        m.offer(0, frame(500, &[(0, 0.2)]), 500 * MS);
        assert!(m.due(500 * MS));
        let (f, _) = m.compose(500 * MS);
        assert_eq!(xs(&f), [(0, Some(0.2))], "camera 3's frame is not usable");
        assert_eq!(
            m.offer(1, frame(530, &[(1, 1.6)]), 530 * MS),
            [Note::Back(3)]
        );
    }

    #[test]
    fn reordered_frames_are_dropped_and_receive_stamps_are_passed_on() {
        let mut m = Merge::new(&[0, 1], Settings::default());
        m.offer(0, frame(100, &[(0, 0.2)]), 100 * MS);
        m.offer(0, frame(90, &[(0, 0.1)]), 101 * MS);
        assert_eq!(m.counters.stale, 1);
        let mut r = frame(100, &[(1, 1.2)]);
        r.stamp_source = StampSource::Receive.code();
        m.offer(1, r, 102 * MS);
        let (f, _) = m.compose(102 * MS);
        assert_eq!(f.stamp_source, StampSource::Receive.code());
        assert_eq!(xs(&f), [(0, Some(0.2)), (1, Some(1.2))]);
    }

    #[test]
    fn a_pose_that_is_not_a_number_is_left_out() {
        let mut m = Merge::new(&[0, 1], Settings::default());
        let mut f = frame(0, &[(0, 0.2), (1, 0.4)]);
        f.robots[1].theta = f64::NAN;
        m.offer(0, f, 0);
        let (out, _) = m.compose(0);
        assert_eq!(xs(&out), [(0, Some(0.2)), (1, None)]);
        assert_eq!(m.counters.bad_poses, 1);
    }

    #[test]
    fn the_final_status_reads_back() {
        let c = Counters {
            frames: 9,
            taken: vec![5, 4],
            handovers: 2,
            ..Counters::default()
        };
        let log = format!("noise\n{STOPPED}{}\nafter\n", c.status(&[0, 3]));
        let s = final_status(&log).unwrap();
        assert_eq!((s["frames"], s["camera0"], s["camera3"]), (9, 5, 4));
        assert_eq!((s["handovers"], s["bad_poses"]), (2, 0));
        assert!(final_status("no status").is_none());
        assert!(final_status(&format!("{STOPPED}frames=x")).is_none());
    }

    #[test]
    fn camera_lists_parse() {
        assert_eq!(parse_cameras("0, 2").unwrap(), [0, 2]);
        for bad in ["0", "0,0", "0,x", "0,16", ""] {
            assert!(parse_cameras(bad).is_err(), "{bad}");
        }
    }
}
