//! What each robot should be doing, given the commands received, their stamps, the e-stop and
//! the clock: the driver's safety rules.
//!
//! - A command whose pose is older than `max_pose_age` is not executed: the robot stops.
//! - No fresh command for `cmd_timeout`: the robot stops (a dead or stuck tracker, a dead camera
//!   bridge that starves the trackers). It moves again only on a newer command.
//! - While the e-stop is latched every robot stops and commands are ignored.
//! - Speeds are clamped to the robot's limit; clamped commands are counted.

use bus::WheelCommand;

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
}

impl Verdict {
    /// Wheel speeds to write.
    pub fn speeds(&self) -> (i16, i16) {
        match *self {
            Verdict::Drive(l, r) => (l, r),
            _ => (0, 0),
        }
    }
}

/// One robot's watchdog.
#[derive(Debug, Clone, Default)]
pub struct Watchdog {
    last: Option<(WheelCommand, u64)>,
    /// Commands clamped to the speed limit.
    pub clamped: u64,
}

impl Watchdog {
    /// Records a command received at `now_ns`.
    pub fn command(&mut self, cmd: WheelCommand, now_ns: u64) {
        if self.last.is_none_or(|(c, _)| {
            cmd.sequence > c.sequence || cmd.tracker_publish_ns > c.tracker_publish_ns
        }) {
            self.last = Some((cmd, now_ns));
        }
    }

    /// The last command and when it was received.
    pub fn last(&self) -> Option<&(WheelCommand, u64)> {
        self.last.as_ref()
    }

    /// The verdict at `now_ns`.
    pub fn verdict(
        &mut self,
        now_ns: u64,
        cmd_timeout_ns: u64,
        max_pose_age_ns: u64,
        estop: bool,
        max_speed: i16,
    ) -> Verdict {
        if estop {
            return Verdict::EStop;
        }
        let Some((cmd, received)) = self.last else {
            return Verdict::NoCommand;
        };
        if now_ns.saturating_sub(received) > cmd_timeout_ns {
            return Verdict::StaleCommand;
        }
        if received.saturating_sub(cmd.capture_ns) > max_pose_age_ns {
            return Verdict::StalePose;
        }
        let clamp = |x: i32| x.clamp(-(max_speed as i32), max_speed as i32) as i16;
        let (l, r) = (clamp(cmd.left), clamp(cmd.right));
        if l as i32 != cmd.left || r as i32 != cmd.right {
            self.clamped += 1;
        }
        Verdict::Drive(l, r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn cmd(seq: u64, capture: u64, left: i32, right: i32) -> WheelCommand {
        WheelCommand {
            sequence: seq,
            left,
            right,
            capture_ns: capture,
            tracker_publish_ns: capture + MS,
            ..Default::default()
        }
    }

    #[test]
    fn stops_on_stale_commands_poses_and_estop() {
        let mut w = Watchdog::default();
        let t0 = 1_000 * MS;
        assert_eq!(
            w.verdict(t0, 200 * MS, 300 * MS, false, 1000),
            Verdict::NoCommand
        );
        w.command(cmd(1, t0 - 10 * MS, 300, 400), t0);
        assert_eq!(
            w.verdict(t0 + 100 * MS, 200 * MS, 300 * MS, false, 1000),
            Verdict::Drive(300, 400)
        );
        assert_eq!(
            w.verdict(t0 + 201 * MS, 200 * MS, 300 * MS, false, 1000),
            Verdict::StaleCommand
        );
        // A fresh command revives it; one answering a 400 ms old pose does not.
        w.command(cmd(2, t0 + 250 * MS, 100, 100), t0 + 260 * MS);
        assert_eq!(
            w.verdict(t0 + 270 * MS, 200 * MS, 300 * MS, false, 1000),
            Verdict::Drive(100, 100)
        );
        w.command(cmd(3, t0 - 140 * MS, 100, 100), t0 + 261 * MS);
        assert_eq!(
            w.verdict(t0 + 270 * MS, 200 * MS, 300 * MS, false, 1000),
            Verdict::StalePose
        );
        assert_eq!(
            w.verdict(t0 + 270 * MS, 200 * MS, 300 * MS, true, 1000),
            Verdict::EStop
        );
        // An older command arriving late (lower sequence, older stamp) is ignored.
        w.command(
            WheelCommand {
                tracker_publish_ns: 0,
                ..cmd(1, t0 - MS, 999, 999)
            },
            t0 + 262 * MS,
        );
        assert_eq!(w.last().unwrap().0.sequence, 3);
    }

    #[test]
    fn clamps_and_counts() {
        let mut w = Watchdog::default();
        w.command(cmd(1, 0, 1500, -2000), 0);
        assert_eq!(
            w.verdict(0, 200 * MS, 300 * MS, false, 1000),
            Verdict::Drive(1000, -1000)
        );
        assert_eq!(w.clamped, 1);
    }
}
