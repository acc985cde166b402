//! The driver's loop as a state machine, free of I/O: its inputs are the trackers' commands, the
//! e-stop and the clock; its output is one [`Order`] per robot — what that robot's link is to
//! write now, with the driver's side of the link's status. `robot_driver run` wires it to the bus
//! and the link threads; tests drive it directly with fake time.
//!
//! The rules themselves are the [`Watchdog`]'s: every evaluation ([`Driver::on_tick`]) stops a
//! robot whose commands went stale, whose command answers an old pose or was refused, and every
//! robot while the e-stop is latched.

use crate::fleet::{DriverSettings, Fleet};
use crate::watchdog::{Receipt, Verdict, Watchdog};
use bus::{LinkState, Stamps, WheelCommand};

/// The driver's limits in nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// A robot whose last command is older than its timeout stops: this long at least...
    pub cmd_timeout_ns: u64,
    /// ... or this many of its median command intervals...
    pub cmd_timeout_intervals: u32,
    /// ... at most this long.
    pub max_cmd_timeout_ns: u64,
    /// A robot whose command answers a pose older than this (at receipt) stops.
    pub max_pose_age_ns: u64,
}

impl From<&DriverSettings> for Limits {
    fn from(s: &DriverSettings) -> Limits {
        Limits {
            cmd_timeout_ns: s.cmd_timeout_ms * 1_000_000,
            cmd_timeout_intervals: s.cmd_timeout_intervals,
            max_cmd_timeout_ns: s.max_cmd_timeout_ms.max(s.cmd_timeout_ms) * 1_000_000,
            max_pose_age_ns: s.max_pose_age_ms * 1_000_000,
        }
    }
}

/// What one robot's link is to do: the wheel speeds to write, the command they come from (for
/// the latency stamps), and the driver's half of the link status.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Order {
    /// Left wheel (steps/s), clamped.
    pub left: i16,
    /// Right wheel (steps/s), clamped.
    pub right: i16,
    /// Sequence of the command the speeds come from (0: none yet).
    pub sequence: u64,
    /// That command's stamps.
    pub stamps: Stamps,
    /// When the driver received it.
    pub driver_receive_ns: u64,
    /// The state to report while the link is up: active, or why the robot is stopped.
    pub state: LinkState,
    /// Stops for stale commands or poses so far.
    pub stale_stops: u64,
    /// Commands clamped so far.
    pub clamped: u64,
    /// Commands refused so far.
    pub refused: u64,
    /// The command timeout in force for it (ns): the fleet's, or longer for commands that
    /// come slower.
    pub cmd_timeout_ns: u64,
}

impl Order {
    /// Stand still; nothing received yet.
    pub const IDLE: Order = Order {
        left: 0,
        right: 0,
        sequence: 0,
        stamps: Stamps {
            capture_ns: 0,
            bridge_publish_ns: 0,
            tracker_receive_ns: 0,
            tracker_publish_ns: 0,
            frame_sequence: 0,
        },
        driver_receive_ns: 0,
        state: LinkState::Active,
        stale_stops: 0,
        clamped: 0,
        refused: 0,
        cmd_timeout_ns: 0,
    };
}

/// One robot's evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// What its link is to write.
    pub order: Order,
    /// Why it is stopped or moving.
    pub verdict: Verdict,
    /// Set when this evaluation ended its driving because its input went stale (logged; counted
    /// in `stale_stops`).
    pub stale_stop: bool,
}

/// What a command on a robot's channel did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heard {
    /// The watchdog's receipt.
    Receipt(Receipt),
    /// It names another robot: ignored and counted as refused.
    OtherRobot(u32),
}

struct Robot {
    id: u32,
    max_speed: i16,
    watchdog: Watchdog,
    verdict: Verdict,
    stale_stops: u64,
    other_robot: u64,
}

/// The driver's state: every robot's watchdog, the e-stop latch, and the last decisions.
pub struct Driver {
    limits: Limits,
    estop: bool,
    robots: Vec<Robot>,
    decisions: Vec<Decision>,
}

impl Driver {
    /// A driver for `fleet`'s robots, in the fleet's order (the index of every call below).
    pub fn new(fleet: &Fleet) -> Driver {
        let robots: Vec<Robot> = fleet
            .robots
            .iter()
            .map(|r| Robot {
                id: r.id,
                max_speed: r.max_speed,
                watchdog: Watchdog::default(),
                verdict: Verdict::NoCommand,
                stale_stops: 0,
                other_robot: 0,
            })
            .collect();
        let decisions = vec![
            Decision {
                order: Order::IDLE,
                verdict: Verdict::NoCommand,
                stale_stop: false,
            };
            robots.len()
        ];
        Driver {
            limits: Limits::from(&fleet.driver),
            estop: false,
            robots,
            decisions,
        }
    }

    /// Robot `index`'s id.
    pub fn id(&self, index: usize) -> u32 {
        self.robots[index].id
    }

    /// The e-stop was set (`true`) or cleared.
    pub fn on_estop(&mut self, latched: bool) {
        self.estop = latched;
    }

    /// A command arrived on robot `index`'s channel at `now_ns`.
    pub fn on_command(&mut self, index: usize, cmd: WheelCommand, now_ns: u64) -> Heard {
        let r = &mut self.robots[index];
        if cmd.robot_id != r.id {
            r.other_robot += 1;
            return Heard::OtherRobot(cmd.robot_id);
        }
        Heard::Receipt(r.watchdog.command(cmd, now_ns, r.max_speed))
    }

    /// Evaluates every robot at `now_ns`: the decisions, in the fleet's order. Called on every
    /// wake-up of the loop (a command, the e-stop, or the watchdog tick).
    pub fn on_tick(&mut self, now_ns: u64) -> &[Decision] {
        let limits = self.limits;
        for (r, d) in self.robots.iter_mut().zip(self.decisions.iter_mut()) {
            let cmd_timeout_ns = r.watchdog.timeout_ns(&limits);
            let verdict =
                r.watchdog
                    .verdict(now_ns, cmd_timeout_ns, limits.max_pose_age_ns, self.estop);
            let stale_stop = verdict.is_stale() && matches!(r.verdict, Verdict::Drive(..));
            if stale_stop {
                r.stale_stops += 1;
            }
            r.verdict = verdict;
            let (left, right) = verdict.speeds();
            let last = r.watchdog.last();
            *d = Decision {
                order: Order {
                    left,
                    right,
                    sequence: last.map(|l| l.command.sequence).unwrap_or(0),
                    stamps: last.map(|l| l.command.stamps).unwrap_or_default(),
                    driver_receive_ns: last.map(|l| l.received_ns).unwrap_or(0),
                    state: match verdict {
                        Verdict::Drive(..) | Verdict::NoCommand => LinkState::Active,
                        Verdict::EStop => LinkState::Estopped,
                        Verdict::Refused => LinkState::Refused,
                        Verdict::StaleCommand | Verdict::StalePose => LinkState::StaleStop,
                    },
                    stale_stops: r.stale_stops,
                    clamped: r.watchdog.clamped,
                    refused: r.watchdog.refused + r.other_robot,
                    cmd_timeout_ns,
                },
                verdict,
                stale_stop,
            };
        }
        &self.decisions
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fleet::Fleet;
    use bus::Mode;

    const MS: u64 = 1_000_000;

    fn fleet() -> Fleet {
        Fleet::parse(
            "[driver]\ncmd_timeout_ms = 200\ncmd_timeout_intervals = 0\nmax_pose_age_ms = 300\n\
             [[robot]]\nid = 4\nprotocol = \"epuck2-wifi\"\naddress = \"127.0.0.1:1\"\n\
             [[robot]]\nid = 5\nprotocol = \"epuck1-bt\"\ndevice = \"/dev/null\"\nmax_speed = 600\n",
        )
        .unwrap()
    }

    fn cmd(robot: u32, seq: u64, at: u64, left: i16, right: i16) -> WheelCommand {
        WheelCommand {
            sequence: seq,
            robot_id: robot,
            mode: Mode::Track.code(),
            left,
            right,
            stamps: Stamps {
                capture_ns: at - 10 * MS,
                tracker_publish_ns: at - MS,
                frame_sequence: seq,
                ..Stamps::default()
            },
            ..WheelCommand::default()
        }
    }

    fn speeds(d: &[Decision]) -> Vec<(i16, i16)> {
        d.iter().map(|d| (d.order.left, d.order.right)).collect()
    }

    #[test]
    fn a_command_drives_its_robot_with_its_stamps_and_clamped_to_its_limit() {
        let mut drv = Driver::new(&fleet());
        let t = 1_000 * MS;
        assert_eq!(speeds(drv.on_tick(t)), [(0, 0), (0, 0)]);
        let c = cmd(4, 1, t, 300, -300);
        assert_eq!(drv.on_command(0, c, t), Heard::Receipt(Receipt::Accepted));
        assert_eq!(
            drv.on_command(1, cmd(5, 1, t, 900, 100), t),
            Heard::Receipt(Receipt::Clamped)
        );
        let d = drv.on_tick(t + MS);
        assert_eq!(speeds(d), [(300, -300), (600, 100)]);
        assert_eq!(d[0].order.stamps, c.stamps);
        assert_eq!(d[0].order.driver_receive_ns, t);
        assert_eq!(
            (d[0].order.sequence, d[0].order.state),
            (1, LinkState::Active)
        );
        assert_eq!((d[0].order.clamped, d[1].order.clamped), (0, 1));
        // Evaluating again counts nothing twice.
        assert_eq!(drv.on_tick(t + 2 * MS)[1].order.clamped, 1);
    }

    #[test]
    fn stale_commands_stop_the_robot_once_counted_until_a_new_one() {
        let mut drv = Driver::new(&fleet());
        let t = 1_000 * MS;
        drv.on_command(0, cmd(4, 1, t, 300, 300), t);
        assert_eq!(drv.on_tick(t + 200 * MS)[0].order.left, 300);
        let d = drv.on_tick(t + 201 * MS)[0];
        assert_eq!((d.order.left, d.order.right), (0, 0));
        assert_eq!(d.verdict, Verdict::StaleCommand);
        assert!(d.stale_stop);
        assert_eq!(
            (d.order.state, d.order.stale_stops),
            (LinkState::StaleStop, 1)
        );
        let d = drv.on_tick(t + 300 * MS)[0];
        assert!(!d.stale_stop, "one stop, not one per tick");
        assert_eq!(d.order.stale_stops, 1);
        drv.on_command(0, cmd(4, 2, t + 310 * MS, 200, 200), t + 310 * MS);
        assert_eq!(drv.on_tick(t + 311 * MS)[0].order.left, 200);
    }

    #[test]
    fn the_estop_stops_every_robot_and_holds_them_until_cleared() {
        let mut drv = Driver::new(&fleet());
        let t = 1_000 * MS;
        drv.on_command(0, cmd(4, 1, t, 300, 300), t);
        drv.on_command(1, cmd(5, 1, t, 300, 300), t);
        drv.on_estop(true);
        for k in 1..10 {
            let now = t + k * 10 * MS;
            drv.on_command(0, cmd(4, 1 + k, now, 500, 500), now);
            let d = drv.on_tick(now);
            assert_eq!(speeds(d), [(0, 0), (0, 0)]);
            assert!(d.iter().all(|d| d.order.state == LinkState::Estopped));
            assert!(d.iter().all(|d| !d.stale_stop));
        }
        drv.on_estop(false);
        assert_eq!(speeds(drv.on_tick(t + 95 * MS))[0], (500, 500));
    }

    #[test]
    fn an_invalid_mode_or_another_robots_command_never_moves_a_robot() {
        let mut drv = Driver::new(&fleet());
        let t = 1_000 * MS;
        drv.on_command(0, cmd(4, 1, t, 300, 300), t);
        let bad = WheelCommand {
            mode: 77,
            ..cmd(4, 2, t, 400, 400)
        };
        assert!(matches!(
            drv.on_command(0, bad, t),
            Heard::Receipt(Receipt::Refused(_))
        ));
        let d = drv.on_tick(t + MS)[0];
        assert_eq!((d.order.left, d.order.right), (0, 0));
        assert_eq!((d.order.state, d.order.refused), (LinkState::Refused, 1));
        assert_eq!(
            drv.on_command(1, cmd(4, 3, t, 400, 400), t),
            Heard::OtherRobot(4)
        );
        let d = drv.on_tick(t + MS)[1];
        assert_eq!((d.order.left, d.order.right, d.order.refused), (0, 0, 1));
    }

    #[test]
    fn a_command_answering_an_old_pose_stops_the_robot() {
        let mut drv = Driver::new(&fleet());
        let t = 1_000 * MS;
        let mut c = cmd(4, 1, t, 300, 300);
        c.stamps.capture_ns = t - 301 * MS;
        drv.on_command(0, c, t);
        let d = drv.on_tick(t)[0];
        assert_eq!((d.order.left, d.verdict), (0, Verdict::StalePose));
        assert_eq!(d.order.state, LinkState::StaleStop);
    }

    /// The driver's orders through a link's session, with fake time: what goes on the wire.
    struct Wire {
        drv: Driver,
        link: crate::session::Session,
        version: u64,
        last: Order,
    }

    impl Wire {
        fn new() -> Wire {
            let fleet = fleet();
            let mut link = crate::session::Session::new(&fleet.robots[0]);
            link.next(0);
            link.connected(0, Ok(None));
            Wire {
                drv: Driver::new(&fleet),
                link,
                version: 0,
                last: Order::IDLE,
            }
        }

        /// Evaluates at `now` and returns the bytes the link writes then, if any.
        fn tick(&mut self, now: u64) -> Option<Vec<u8>> {
            let order = self.drv.on_tick(now)[0].order;
            if (order.left, order.right, order.sequence)
                != (self.last.left, self.last.right, self.last.sequence)
            {
                self.version += 1;
            }
            self.last = order;
            self.link.want(crate::session::Wanted {
                order,
                version: self.version,
                quit: None,
            });
            match self.link.next(now) {
                crate::session::Step::Write(frame) => {
                    self.link.exchanged(
                        now,
                        Ok(crate::protocol::Exchange {
                            written_ns: now,
                            bytes: frame.as_bytes().len(),
                            sensors: None,
                        }),
                    );
                    Some(frame.as_bytes().to_vec())
                }
                _ => None,
            }
        }
    }

    fn packet(left: i16, right: i16) -> Vec<u8> {
        crate::wifi::Command {
            request: crate::wifi::REQUEST_SENSORS,
            left,
            right,
            ..Default::default()
        }
        .encode()
        .to_vec()
    }

    #[test]
    fn a_stale_command_puts_stop_bytes_on_the_wire_within_one_tick() {
        let mut w = Wire::new();
        let t = 1_000 * MS;
        w.drv.on_command(0, cmd(4, 1, t, 300, 300), t);
        assert_eq!(w.tick(t), Some(packet(300, 300)));
        // Within the timeout only keep-alives of the same speeds.
        assert_eq!(w.tick(t + 150 * MS), Some(packet(300, 300)));
        assert_eq!(w.tick(t + 190 * MS), None);
        // The first tick past cmd_timeout writes the stop at once, and only stops follow.
        assert_eq!(w.tick(t + 210 * MS), Some(packet(0, 0)));
        for k in 1..10 {
            if let Some(b) = w.tick(t + 210 * MS + k * 50 * MS) {
                assert_eq!(b, packet(0, 0));
            }
        }
    }

    #[test]
    fn the_estop_puts_stop_bytes_on_the_wire_and_no_motion_follows() {
        let mut w = Wire::new();
        let t = 1_000 * MS;
        w.drv.on_command(0, cmd(4, 1, t, 300, -300), t);
        assert_eq!(w.tick(t), Some(packet(300, -300)));
        w.drv.on_estop(true);
        assert_eq!(w.tick(t + MS), Some(packet(0, 0)));
        let mut writes = 0;
        for k in 2..100 {
            let now = t + k * 10 * MS;
            w.drv.on_command(0, cmd(4, k, now, 500, 500), now);
            if let Some(b) = w.tick(now) {
                assert_eq!(b, packet(0, 0), "no motion while latched");
                writes += 1;
            }
        }
        assert!(writes > 0, "the stop is re-asserted");
        assert_eq!(
            w.link.status().state,
            LinkState::Estopped.code(),
            "the status says why"
        );
    }
}
