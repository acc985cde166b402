//! Streaming latency analysis of the three channels that carry the stamps: pose frames, wheel
//! commands and link status. Live and offline feed the same code, one message at a time, and
//! nothing here allocates after construction.
//!
//! Which message measures which hop:
//! - capture → bridge publish: every pose frame, once;
//! - bridge publish → tracker receive → tracker publish: every command that answers a frame the
//!   tracker had not answered yet (repeats sent on a pose deadline are not new samples);
//! - tracker publish → driver receive → wire write, and end to end: the first write of each such
//!   command (keep-alive re-writes are not new samples).

use super::hops::{END_TO_END, HopHistograms, HopSummary};
use bus::{LinkStatus, MAX_ROBOTS, PoseFrame, WheelCommand};
use serde::Serialize;

/// How many recent frame sequence numbers are remembered to tell superseded frames from frames
/// that were never published.
const WINDOW: usize = 4096;

#[derive(Debug, Clone, Copy, Default)]
struct RobotState {
    id: u32,
    /// Capture stamp of the last frame a command answered.
    last_capture: u64,
    last_frame: Option<u64>,
    /// Last command sequence written to the link.
    last_written: Option<u64>,
    last_written_capture: u64,
    answered: u64,
    repeats: u64,
    tracker_superseded: u64,
    written: u64,
}

/// One robot's counts.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RobotCounts {
    /// Robot id.
    pub robot: u32,
    /// Frames its tracker answered.
    pub frames_answered: u64,
    /// Frames its tracker skipped because a newer one was already waiting.
    pub frames_superseded: u64,
    /// Commands re-sent for a frame already answered (no new pose in time).
    pub repeated_commands: u64,
    /// Answers that reached the wire.
    pub written: u64,
    /// Answers the driver replaced by a newer one before writing.
    pub superseded_at_driver: u64,
}

/// The whole analysis.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    /// Per-hop figures, in [`super::HOPS`] order.
    pub hops: Vec<HopSummary>,
    /// Pose frames seen.
    pub frames: u64,
    /// Gaps in the frame sequence.
    pub frames_dropped: u64,
    /// Per robot.
    pub robots: Vec<RobotCounts>,
    /// Messages from robots beyond the first 32 seen (not analysed).
    pub ignored: u64,
}

/// Accumulates samples.
pub struct Analysis {
    hops: HopHistograms,
    frames: u64,
    frames_dropped: u64,
    last_frame: Option<u64>,
    published: Box<[u64; WINDOW]>,
    robots: [RobotState; MAX_ROBOTS],
    robot_count: usize,
    ignored: u64,
}

impl Default for Analysis {
    fn default() -> Self {
        Analysis {
            hops: HopHistograms::default(),
            frames: 0,
            frames_dropped: 0,
            last_frame: None,
            published: Box::new([u64::MAX; WINDOW]),
            robots: [RobotState::default(); MAX_ROBOTS],
            robot_count: 0,
            ignored: 0,
        }
    }
}

/// The stamps of one frame's way to one robot's link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chain {
    /// Robot id.
    pub robot: u32,
    /// Frame sequence.
    pub frame: u64,
    /// capture, bridge publish, tracker receive, tracker publish, driver receive, wire write.
    pub stamps: [u64; 6],
}

impl Analysis {
    /// The slot of robot `id`, taking a new one the first time.
    fn robot_index(&mut self, id: u32) -> Option<usize> {
        let n = self.robot_count;
        match self.robots[..n].iter().position(|r| r.id == id) {
            Some(i) => Some(i),
            None if n < MAX_ROBOTS => {
                self.robots[n] = RobotState {
                    id,
                    ..Default::default()
                };
                self.robot_count += 1;
                Some(n)
            }
            None => {
                self.ignored += 1;
                None
            }
        }
    }

    /// A pose frame as the bridge published it.
    pub fn frame(&mut self, f: &PoseFrame) {
        self.frames += 1;
        if let Some(last) = self.last_frame
            && f.sequence > last
        {
            self.frames_dropped += f.sequence - last - 1;
        }
        self.last_frame = Some(f.sequence);
        self.published[(f.sequence % WINDOW as u64) as usize] = f.sequence;
        self.hops.record(0, f.capture_ns, f.publish_ns);
    }

    /// A tracker's command. Returns true if it answers a new frame (a new sample).
    pub fn command(&mut self, cmd: &WheelCommand) -> bool {
        let c = &cmd.stamps;
        if c.capture_ns == 0 || c.tracker_receive_ns == 0 {
            return false; // answers no pose (e.g. the tracker's final stop)
        }
        let Some(i) = self.robot_index(cmd.robot_id) else {
            return false;
        };
        let published = &self.published;
        let r = &mut self.robots[i];
        if c.capture_ns == r.last_capture {
            r.repeats += 1;
            return false;
        }
        if let Some(last) = r.last_frame
            && c.frame_sequence > last + 1
        {
            // Frames published between the two answers were overtaken in the tracker's queue;
            // ones never published are the bridge's drops, counted there.
            let from = (last + 1).max(c.frame_sequence.saturating_sub(WINDOW as u64));
            r.tracker_superseded += (from..c.frame_sequence)
                .filter(|&s| published[(s % WINDOW as u64) as usize] == s)
                .count() as u64;
        }
        r.last_capture = c.capture_ns;
        r.last_frame = Some(c.frame_sequence);
        r.answered += 1;
        self.hops
            .record(1, c.bridge_publish_ns, c.tracker_receive_ns);
        self.hops
            .record(2, c.tracker_receive_ns, c.tracker_publish_ns);
        true
    }

    /// A link status from the driver. Returns the chain if it is the first write of a command
    /// answering a new frame.
    pub fn link(&mut self, l: &LinkStatus) -> Option<Chain> {
        if l.sent == 0 || l.stamps.capture_ns == 0 || l.stamps.tracker_receive_ns == 0 {
            return None; // nothing written yet, or a command that answers no pose
        }
        let i = self.robot_index(l.robot_id)?;
        let r = &mut self.robots[i];
        if r.last_written == Some(l.sequence) || r.last_written_capture == l.stamps.capture_ns {
            r.last_written = Some(l.sequence);
            return None; // a keep-alive re-write, or a repeat for the same frame
        }
        r.last_written = Some(l.sequence);
        r.last_written_capture = l.stamps.capture_ns;
        r.written += 1;
        self.hops
            .record(3, l.stamps.tracker_publish_ns, l.driver_receive_ns);
        self.hops.record(4, l.driver_receive_ns, l.wire_write_ns);
        self.hops
            .record(END_TO_END, l.stamps.capture_ns, l.wire_write_ns);
        Some(Chain {
            robot: l.robot_id,
            frame: l.stamps.frame_sequence,
            stamps: [
                l.stamps.capture_ns,
                l.stamps.bridge_publish_ns,
                l.stamps.tracker_receive_ns,
                l.stamps.tracker_publish_ns,
                l.driver_receive_ns,
                l.wire_write_ns,
            ],
        })
    }

    /// The histograms (for plots).
    pub fn histograms(&self) -> &HopHistograms {
        &self.hops
    }

    /// Figures so far.
    pub fn summary(&self) -> Summary {
        let robots: Vec<RobotCounts> = self.robots[..self.robot_count]
            .iter()
            .map(|r| RobotCounts {
                robot: r.id,
                frames_answered: r.answered,
                frames_superseded: r.tracker_superseded,
                repeated_commands: r.repeats,
                written: r.written,
                superseded_at_driver: r.answered.saturating_sub(r.written),
            })
            .collect();
        let tracker_superseded: u64 = robots.iter().map(|r| r.frames_superseded).sum();
        let driver_superseded: u64 = robots.iter().map(|r| r.superseded_at_driver).sum();
        let hops = (0..super::HOPS.len())
            .map(|h| match h {
                0 => self.hops.summary(h, self.frames_dropped, 0),
                1 => self.hops.summary(h, 0, tracker_superseded),
                3 => self.hops.summary(h, 0, driver_superseded),
                END_TO_END => self.hops.summary(
                    h,
                    self.frames_dropped,
                    tracker_superseded + driver_superseded,
                ),
                _ => self.hops.summary(h, 0, 0),
            })
            .collect();
        Summary {
            hops,
            frames: self.frames,
            frames_dropped: self.frames_dropped,
            robots,
            ignored: self.ignored,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::Stamps;

    fn frame(seq: u64) -> PoseFrame {
        PoseFrame {
            sequence: seq,
            capture_ns: seq * 1_000_000,
            publish_ns: seq * 1_000_000 + 100_000,
            ..Default::default()
        }
    }

    fn command(seq: u64, frame_seq: u64) -> WheelCommand {
        let f = frame(frame_seq);
        WheelCommand {
            sequence: seq,
            robot_id: 7,
            stamps: Stamps {
                capture_ns: f.capture_ns,
                bridge_publish_ns: f.publish_ns,
                tracker_receive_ns: f.publish_ns + 20_000,
                tracker_publish_ns: f.publish_ns + 50_000,
                frame_sequence: frame_seq,
            },
            ..Default::default()
        }
    }

    fn written(c: &WheelCommand, sent: u64) -> LinkStatus {
        LinkStatus {
            robot_id: c.robot_id,
            sequence: c.sequence,
            sent,
            stamps: c.stamps,
            driver_receive_ns: c.stamps.tracker_publish_ns + 30_000,
            wire_write_ns: c.stamps.tracker_publish_ns + 80_000,
            ..Default::default()
        }
    }

    #[test]
    fn counts_each_frame_once_and_tells_superseded_from_dropped() {
        let mut a = Analysis::default();
        // Frames 1-6 and 9 published; 7 and 8 never were.
        for s in [1, 2, 3, 4, 5, 6, 9] {
            a.frame(&frame(s));
        }
        // The tracker answers 1, 2, 5 (3 and 4 overtaken), repeats 5, then answers 9.
        let c: Vec<WheelCommand> = [(1, 1), (2, 2), (3, 5), (4, 5), (5, 9)]
            .iter()
            .map(|&(s, f)| command(s, f))
            .collect();
        let fresh: Vec<bool> = c.iter().map(|c| a.command(c)).collect();
        assert_eq!(fresh, [true, true, true, false, true]);
        // The driver writes 1 (twice: a keep-alive), skips 2 (superseded), writes 3, the repeat
        // 4 (same frame: not a new sample) and 5.
        let links = [
            written(&c[0], 1),
            written(&c[0], 2),
            written(&c[2], 3),
            written(&c[3], 4),
            written(&c[4], 5),
        ];
        let chains: Vec<Option<Chain>> = links.iter().map(|l| a.link(l)).collect();
        assert_eq!(
            chains.iter().map(Option::is_some).collect::<Vec<_>>(),
            [true, false, true, false, true]
        );
        assert_eq!(chains[2].unwrap().frame, 5);
        let s = a.summary();
        assert_eq!((s.frames, s.frames_dropped), (7, 2));
        let r = &s.robots[0];
        assert_eq!(
            (
                r.frames_answered,
                r.frames_superseded,
                r.repeated_commands,
                r.written
            ),
            (4, 3, 1, 3)
        );
        assert_eq!(r.superseded_at_driver, 1);
        assert_eq!(s.hops[0].count, 7);
        assert_eq!(s.hops[1].count, 4);
        assert_eq!(s.hops[END_TO_END].count, 3);
        // Capture → wire: 100 µs to publish, 50 µs to the command, 80 µs to the wire.
        assert!((s.hops[END_TO_END].p50_us - 230.0).abs() < 0.5);
        assert_eq!(s.hops[0].dropped, 2);
        assert_eq!(s.hops[1].superseded, 3);
        assert_eq!(s.hops[3].superseded, 1);
    }
}
