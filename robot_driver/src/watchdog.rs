//! What each robot should be doing, given the commands received, their stamps, the e-stop and
//! the clock: the driver's safety rules.
//!
//! - A command whose pose is older than `max_pose_age` is not executed: the robot stops.
//! - No fresh command for its timeout: the robot stops (a dead or stuck tracker, a dead camera
//!   bridge that starves the trackers). It moves again only on a newer command. The timeout is
//!   the fleet's `cmd_timeout`, or, when the robot's commands come slower than a third of that
//!   (a camera slower than planned: a tracker answers each frame), three of their median
//!   intervals, up to `max_cmd_timeout`: a slow camera does not stop every robot between two
//!   frames, and a dead tracker's robot still stops within the cap.
//! - While the e-stop is latched every robot stops and commands are ignored.
//! - A command whose mode is unknown is refused and counted: the robot stops until a valid one
//!   comes. A hold or a stop is executed as zero speeds whatever wheel speeds it carries.
//! - Speeds are clamped to the robot's limit, once, when the command arrives; clamped commands are
//!   counted.

use crate::driver::Limits;
use bus::{Invalid, Mode, WheelCommand};

/// Command intervals remembered for the median.
const INTERVALS: usize = 16;

/// Why a robot is stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Execute these wheel speeds.
    Drive(i16, i16),
    /// Stop: no command yet.
    NoCommand,
    /// Stop: commands stopped arriving.
    StaleCommand,
    /// Stop: the command answers an old pose.
    StalePose,
    /// Stop: e-stop latched.
    EStop,
    /// Stop: the last command was invalid.
    Refused,
}

impl Verdict {
    /// Wheel speeds to write.
    pub fn speeds(&self) -> (i16, i16) {
        match *self {
            Verdict::Drive(l, r) => (l, r),
            _ => (0, 0),
        }
    }

    /// A stop for stale input (counted as a stale stop when it ends driving).
    pub fn is_stale(&self) -> bool {
        matches!(self, Verdict::StaleCommand | Verdict::StalePose)
    }
}

/// The last command kept, with what the watchdog made of it on arrival.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Received {
    /// The command as the tracker sent it.
    pub command: WheelCommand,
    /// When the driver received it (monotonic ns).
    pub received_ns: u64,
    /// The wheel speeds it asks for, clamped; `None` if it was refused.
    pub wheels: Option<(i16, i16)>,
}

/// What recording a command did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Receipt {
    /// Kept, executed as sent.
    Accepted,
    /// Kept, its speeds clamped to the robot's limit.
    Clamped,
    /// Kept as a stop: its mode is unknown.
    Refused(Invalid),
    /// Ignored: older than the last one kept.
    Old,
}

/// One robot's watchdog.
#[derive(Debug, Clone, Default)]
pub struct Watchdog {
    last: Option<Received>,
    /// The latest intervals between commands kept (ns), oldest overwritten.
    intervals: [u64; INTERVALS],
    /// Intervals recorded so far.
    recorded: usize,
    /// Commands clamped to the speed limit.
    pub clamped: u64,
    /// Commands refused (unknown mode).
    pub refused: u64,
}

impl Watchdog {
    /// Records a command received at `now_ns` for a robot limited to `max_speed` steps/s
    /// (positive, as the fleet file guarantees).
    pub fn command(&mut self, cmd: WheelCommand, now_ns: u64, max_speed: i16) -> Receipt {
        if self.last.is_some_and(|l| {
            let c = l.command;
            cmd.sequence <= c.sequence
                && cmd.stamps.tracker_publish_ns <= c.stamps.tracker_publish_ns
        }) {
            return Receipt::Old;
        }
        let (wheels, receipt) = match cmd.mode() {
            Err(e) => {
                self.refused += 1;
                (None, Receipt::Refused(e))
            }
            Ok(Mode::Hold | Mode::Stop) => (Some((0, 0)), Receipt::Accepted),
            Ok(Mode::Track | Mode::Gather) => {
                let clamp = |x: i16| x.clamp(-max_speed, max_speed);
                let (l, r) = (clamp(cmd.left), clamp(cmd.right));
                if (l, r) == (cmd.left, cmd.right) {
                    (Some((l, r)), Receipt::Accepted)
                } else {
                    self.clamped += 1;
                    (Some((l, r)), Receipt::Clamped)
                }
            }
        };
        if let Some(l) = self.last {
            self.intervals[self.recorded % INTERVALS] = now_ns.saturating_sub(l.received_ns);
            self.recorded += 1;
        }
        self.last = Some(Received {
            command: cmd,
            received_ns: now_ns,
            wheels,
        });
        receipt
    }

    /// The command timeout in force (ns): the fleet's, or `limits.cmd_timeout_intervals` of the
    /// median of the last [`INTERVALS`] intervals between this robot's commands when that is
    /// longer, at most `limits.max_cmd_timeout_ns`. After its first command, before any
    /// interval is known, the most: a camera slower than planned would otherwise stop every
    /// robot once at the start.
    pub fn timeout_ns(&self, limits: &Limits) -> u64 {
        let n = self.recorded.min(INTERVALS);
        if limits.cmd_timeout_intervals == 0 {
            return limits.cmd_timeout_ns;
        }
        if n == 0 {
            return limits.max_cmd_timeout_ns;
        }
        let mut v = self.intervals;
        let (_, median, _) = v[..n].select_nth_unstable(n / 2);
        (*median * u64::from(limits.cmd_timeout_intervals))
            .clamp(limits.cmd_timeout_ns, limits.max_cmd_timeout_ns)
    }

    /// The last command kept.
    pub fn last(&self) -> Option<&Received> {
        self.last.as_ref()
    }

    /// The verdict at `now_ns`.
    pub fn verdict(
        &self,
        now_ns: u64,
        cmd_timeout_ns: u64,
        max_pose_age_ns: u64,
        estop: bool,
    ) -> Verdict {
        if estop {
            return Verdict::EStop;
        }
        let Some(last) = self.last else {
            return Verdict::NoCommand;
        };
        if now_ns.saturating_sub(last.received_ns) > cmd_timeout_ns {
            return Verdict::StaleCommand;
        }
        if last
            .received_ns
            .saturating_sub(last.command.stamps.capture_ns)
            > max_pose_age_ns
        {
            return Verdict::StalePose;
        }
        match last.wheels {
            Some((l, r)) => Verdict::Drive(l, r),
            None => Verdict::Refused,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::Stamps;

    const MS: u64 = 1_000_000;

    pub(crate) fn cmd(seq: u64, capture: u64, left: i16, right: i16) -> WheelCommand {
        WheelCommand {
            sequence: seq,
            left,
            right,
            stamps: Stamps {
                capture_ns: capture,
                tracker_publish_ns: capture + MS,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    #[test]
    fn stops_on_stale_commands_poses_and_estop() {
        let mut w = Watchdog::default();
        let t0 = 1_000 * MS;
        assert_eq!(w.verdict(t0, 200 * MS, 300 * MS, false), Verdict::NoCommand);
        w.command(cmd(1, t0 - 10 * MS, 300, 400), t0, 1000);
        assert_eq!(
            w.verdict(t0 + 100 * MS, 200 * MS, 300 * MS, false),
            Verdict::Drive(300, 400)
        );
        assert_eq!(
            w.verdict(t0 + 201 * MS, 200 * MS, 300 * MS, false),
            Verdict::StaleCommand
        );
        // A fresh command revives it; one answering a 400 ms old pose does not.
        w.command(cmd(2, t0 + 250 * MS, 100, 100), t0 + 260 * MS, 1000);
        assert_eq!(
            w.verdict(t0 + 270 * MS, 200 * MS, 300 * MS, false),
            Verdict::Drive(100, 100)
        );
        w.command(cmd(3, t0 - 140 * MS, 100, 100), t0 + 261 * MS, 1000);
        assert_eq!(
            w.verdict(t0 + 270 * MS, 200 * MS, 300 * MS, false),
            Verdict::StalePose
        );
        assert_eq!(
            w.verdict(t0 + 270 * MS, 200 * MS, 300 * MS, true),
            Verdict::EStop
        );
        // An older command arriving late (lower sequence, older stamp) is ignored.
        let mut late = cmd(1, t0 - MS, 999, 999);
        late.stamps.tracker_publish_ns = 0;
        assert_eq!(w.command(late, t0 + 262 * MS, 1000), Receipt::Old);
        assert_eq!(w.last().unwrap().command.sequence, 3);
    }

    #[test]
    fn clamps_once_per_command_and_counts() {
        let mut w = Watchdog::default();
        assert_eq!(w.command(cmd(1, 0, 1500, -2000), 0, 1000), Receipt::Clamped);
        for t in 0..5 {
            assert_eq!(
                w.verdict(t * MS, 200 * MS, 300 * MS, false),
                Verdict::Drive(1000, -1000)
            );
        }
        assert_eq!(w.clamped, 1, "counted per command, not per evaluation");
        assert_eq!(
            w.command(cmd(2, 0, 1000, -1000), 0, 1000),
            Receipt::Accepted
        );
        assert_eq!(w.clamped, 1);
    }

    #[test]
    fn an_unknown_mode_stops_and_hold_or_stop_never_move() {
        let mut w = Watchdog::default();
        let bad = WheelCommand {
            mode: 9,
            ..cmd(1, 0, 500, 500)
        };
        assert_eq!(
            w.command(bad, 0, 1000),
            Receipt::Refused(Invalid {
                field: "mode",
                value: 9
            })
        );
        assert_eq!(w.verdict(MS, 200 * MS, 300 * MS, false), Verdict::Refused);
        assert_eq!(w.refused, 1);
        // A valid command ends the refusal.
        w.command(cmd(2, 0, 500, 500), MS, 1000);
        assert_eq!(
            w.verdict(MS, 200 * MS, 300 * MS, false),
            Verdict::Drive(500, 500)
        );
        for (seq, mode) in [(3, Mode::Hold), (4, Mode::Stop)] {
            let c = WheelCommand {
                mode: mode.code(),
                ..cmd(seq, 0, 500, 500)
            };
            assert_eq!(w.command(c, MS, 1000), Receipt::Accepted);
            assert_eq!(
                w.verdict(MS, 200 * MS, 300 * MS, false),
                Verdict::Drive(0, 0)
            );
        }
    }

    /// Limits as the fleet's defaults give them.
    fn limits() -> Limits {
        Limits::from(&crate::fleet::DriverSettings::default())
    }

    /// Commands every `period` from `t0`, `n` of them.
    fn feed(w: &mut Watchdog, t0: u64, period: u64, n: u64) -> u64 {
        for k in 0..n {
            let t = t0 + k * period;
            w.command(cmd(k + 1, t - 5 * MS, 100, 100), t, 1000);
        }
        t0 + (n - 1) * period
    }

    #[test]
    fn the_timeout_follows_commands_that_come_slower_up_to_its_cap() {
        let l = limits();
        // After the first command, before any interval, the cap (500 ms). Then at 30 Hz the
        // fleet's 200 ms stands; at 10 Hz, three intervals (300 ms); at 2 Hz the cap.
        for (period, want) in [
            (33 * MS, 200 * MS),
            (100 * MS, 300 * MS),
            (500 * MS, 500 * MS),
        ] {
            let mut w = Watchdog::default();
            feed(&mut w, 1_000 * MS, period, 1);
            assert_eq!(w.timeout_ns(&l), 500 * MS);
            let last = feed(&mut w, 1_000 * MS, period, 20);
            assert_eq!(w.timeout_ns(&l), want, "period {period}");
            // Commands stop: driving until the timeout, stopped after it.
            assert_eq!(
                w.verdict(last + want, w.timeout_ns(&l), l.max_pose_age_ns, false),
                Verdict::Drive(100, 100)
            );
            assert_eq!(
                w.verdict(last + want + 1, w.timeout_ns(&l), l.max_pose_age_ns, false),
                Verdict::StaleCommand
            );
        }
        // One long gap among fast commands does not move the median (it did the first
        // interval: the cap, until the second); off, the fleet's.
        let mut w = Watchdog::default();
        let last = feed(&mut w, 1_000 * MS, 33 * MS, 12);
        w.command(cmd(100, last + 900 * MS, 0, 0), last + 905 * MS, 1000);
        assert_eq!(w.timeout_ns(&l), 200 * MS);
        let mut w = Watchdog::default();
        feed(&mut w, 1_000 * MS, 100 * MS, 20);
        let fixed = Limits {
            cmd_timeout_intervals: 0,
            ..l
        };
        assert_eq!(w.timeout_ns(&fixed), 200 * MS);
        // A fleet timeout above the cap is kept: the cap never lowers it.
        let slow = Limits::from(&crate::fleet::DriverSettings {
            cmd_timeout_ms: 600,
            ..Default::default()
        });
        assert_eq!(w.timeout_ns(&slow), 600 * MS);
    }
}
