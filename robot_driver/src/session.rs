//! One robot link's decisions as a state machine, free of I/O: connect, write the latest order at
//! once (older ones are never queued) and again every [`KEEPALIVE`], after an error
//! re-synchronise a serial protocol in place or back off and reconnect, and on shutdown write a
//! stop and confirm it by the deadline. Its inputs are the driver's orders, the clock and the
//! results of the I/O it asked for; its outputs are the next [`Step`] (the wire bytes to write
//! among them), complete [`LinkStatus`] messages and log lines. The link thread ([`crate::link`])
//! performs the steps; tests drive it with fake time.

use crate::driver::Order;
use crate::fleet::{Protocol, RobotEntry};
use crate::odometry::Unwrapper;
use crate::protocol::{self, Exchange, Frame};
use bus::{LinkState, LinkStatus};
use std::io;

const MS: u64 = 1_000_000;

/// Re-send the current speeds this often even without a new order (reads odometry, and
/// re-asserts a stop; ns).
pub const KEEPALIVE: u64 = 100 * MS;

/// Retry spacing while shutting down: the robot may still be moving with our last command, so
/// the stop is retried quickly until the shutdown deadline rather than on the normal backoff (ns).
pub const SHUTDOWN_RETRY: u64 = 50 * MS;

/// Exponential backoff after failures: 0.1 s doubling to 2 s, back to 0.1 s after a good
/// exchange (not after a mere connect: an endpoint that accepts and then answers garbage would
/// otherwise be retried at full rate forever).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    next: u64,
}

impl Backoff {
    /// First delay (ns).
    pub const MIN: u64 = 100 * MS;
    /// Largest delay (ns).
    pub const MAX: u64 = 2_000 * MS;

    /// The delay to wait after one more failure (ns).
    pub fn failed(&mut self) -> u64 {
        let d = self.next;
        self.next = (self.next * 2).min(Self::MAX);
        d
    }

    /// A good exchange: the next failure waits the shortest delay again.
    pub fn reset(&mut self) {
        self.next = Self::MIN;
    }
}

impl Default for Backoff {
    fn default() -> Self {
        Backoff { next: Self::MIN }
    }
}

/// What the driver wants of the link: the latest order, a version that changes whenever it must
/// be written at once, and the shutdown deadline once stopping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wanted {
    /// The order.
    pub order: Order,
    /// Increases when the order must be written at once (new speeds or a new command).
    pub version: u64,
    /// Shutting down: write a stop, confirm it, and end by this deadline (monotonic ns).
    pub quit: Option<u64>,
}

impl Default for Wanted {
    fn default() -> Self {
        Wanted {
            order: Order::IDLE,
            version: 0,
            quit: None,
        }
    }
}

/// What the link is to do next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Open the transport and handshake; report with [`Session::connected`].
    Connect,
    /// Write these bytes and read the reply; report with [`Session::exchanged`].
    Write(Frame),
    /// Re-synchronise the open serial stream in place; report with [`Session::resynced`].
    Resync,
    /// Nothing until this time (monotonic ns), or until the wanted order's version changes.
    Wait(u64),
    /// Done: the stop was confirmed (`true`) or the shutdown deadline passed without it.
    End(bool),
}

/// A line for the log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Note {
    /// A firmware seen for the first time on this link.
    Firmware(String),
    /// A failure; repeats of one line are collapsed by the caller.
    Trouble(String),
    /// A good exchange after failures.
    Recovered(String),
}

/// What an event produced.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Outcome {
    /// The status to publish.
    pub status: Option<LinkStatus>,
    /// The line to log.
    pub note: Option<Note>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Connecting,
    Up {
        /// Version of the order last written.
        written: Option<u64>,
        /// When it was written.
        last_write: Option<u64>,
    },
    /// The exchange failed; the serial stream is to be re-synchronised.
    Resyncing,
    Backoff {
        since: u64,
        delay: u64,
    },
    Done(bool),
}

/// One link's state.
pub struct Session {
    protocol: Protocol,
    tag: String,
    endpoint: String,
    wanted: Wanted,
    /// The order being written, between [`Step::Write`] and [`Session::exchanged`].
    in_flight: Wanted,
    phase: Phase,
    /// Link-side fields; the driver's are filled in from the order when a status goes out.
    status: LinkStatus,
    up: bool,
    backoff: Backoff,
    connected_once: bool,
    last_version: Option<String>,
    /// The error that sent a serial link into resynchronisation, for the log.
    failed: String,
    odometry: (Unwrapper, Unwrapper),
    /// Low-battery threshold (raw; 0: not checked), readings below it in a row, and readings
    /// at least [`BATTERY_GOOD_MARGIN`] above it in a row.
    battery_min: u16,
    low_reads: u32,
    good_reads: u32,
}

/// Readings below the threshold in a row that make a battery low: one reading can be a load
/// spike (the motors starting) or a bad sample. As many above the threshold plus
/// [`BATTERY_GOOD_MARGIN`] make it good again (a battery swapped): the margin keeps a battery at
/// the threshold from flickering.
pub const BATTERY_LOW_READS: u32 = 5;
/// Fraction of the threshold a reading must exceed it by to count as good again (2 %: about
/// 70 mV on an e-puck2 at 2850).
pub const BATTERY_GOOD_MARGIN: f64 = 0.02;

impl Session {
    /// A disconnected link to `entry`.
    pub fn new(entry: &RobotEntry) -> Session {
        Session {
            protocol: entry.protocol,
            tag: format!("robot_driver: robot {}", entry.id),
            endpoint: entry.endpoint().to_string(),
            wanted: Wanted::default(),
            in_flight: Wanted::default(),
            phase: Phase::Connecting,
            status: LinkStatus {
                robot_id: entry.id,
                ..LinkStatus::default()
            },
            up: false,
            backoff: Backoff::default(),
            connected_once: false,
            last_version: None,
            failed: String::new(),
            odometry: Default::default(),
            battery_min: entry.battery_min(),
            low_reads: 0,
            good_reads: 0,
        }
    }

    /// The driver's latest wish.
    pub fn want(&mut self, wanted: Wanted) {
        self.wanted = wanted;
    }

    /// Whether the transport is open (the caller closes it when not).
    pub fn is_up(&self) -> bool {
        self.up
    }

    /// The status as it would go out now: the link's own fields and the driver's from the latest
    /// order.
    pub fn status(&self) -> LinkStatus {
        let o = &self.wanted.order;
        LinkStatus {
            state: if self.up {
                o.state.code()
            } else {
                LinkState::Disconnected.code()
            },
            stale_stops: o.stale_stops,
            clamped: o.clamped,
            refused: o.refused,
            ..self.status
        }
    }

    fn past_deadline(&self, now: u64) -> bool {
        self.wanted.quit.is_some_and(|d| now >= d)
    }

    /// What to do at `now`.
    pub fn next(&mut self, now: u64) -> Step {
        match self.phase {
            Phase::Done(confirmed) => Step::End(confirmed),
            Phase::Connecting if self.past_deadline(now) => {
                self.phase = Phase::Done(false);
                Step::End(false)
            }
            Phase::Connecting => Step::Connect,
            Phase::Resyncing => Step::Resync,
            Phase::Backoff { since, delay } => {
                let until = match self.wanted.quit {
                    Some(deadline) => (since + SHUTDOWN_RETRY).min(deadline),
                    None => since + delay,
                };
                if now < until {
                    Step::Wait(until)
                } else if self.past_deadline(now) {
                    self.phase = Phase::Done(false);
                    Step::End(false)
                } else {
                    self.phase = Phase::Connecting;
                    Step::Connect
                }
            }
            Phase::Up {
                written,
                last_write,
            } => {
                let due = last_write.map(|t| t + KEEPALIVE);
                if written != Some(self.wanted.version) || due.is_none_or(|d| now >= d) {
                    self.in_flight = self.wanted;
                    let o = &self.wanted.order;
                    Step::Write(protocol::encode(self.protocol, o.left, o.right))
                } else {
                    Step::Wait(due.unwrap_or(now))
                }
            }
        }
    }

    fn back_off(&mut self, now: u64) {
        self.up = false;
        self.phase = Phase::Backoff {
            since: now,
            delay: self.backoff.failed(),
        };
    }

    /// The transport was opened and handshaken (`Ok(firmware version)`, if the protocol has
    /// one), or not.
    pub fn connected(&mut self, now: u64, result: io::Result<Option<String>>) -> Outcome {
        match result {
            Ok(version) => {
                // Once per firmware seen, not per reconnect: a link that keeps failing after a
                // good handshake would otherwise interleave it with its error and defeat the
                // collapsing of repeats.
                let mut note = None;
                if let Some(v) = version.as_deref()
                    && self.last_version.as_deref() != Some(v)
                {
                    note = Some(Note::Firmware(format!(
                        "{} ({}, {}): {v}",
                        self.tag,
                        self.protocol.name(),
                        self.endpoint
                    )));
                    self.last_version = version;
                }
                if self.connected_once {
                    self.status.reconnects += 1;
                }
                self.connected_once = true;
                self.up = true;
                self.phase = Phase::Up {
                    written: None,
                    last_write: None,
                };
                Outcome { status: None, note }
            }
            Err(e) => {
                self.status.errors += 1;
                self.back_off(now);
                Outcome {
                    status: Some(self.status()),
                    note: Some(Note::Trouble(format!(
                        "{} at {}: {e}; retrying with backoff",
                        self.tag, self.endpoint
                    ))),
                }
            }
        }
    }

    /// The exchange of the last [`Step::Write`] ended, at `now`.
    pub fn exchanged(&mut self, now: u64, result: io::Result<Exchange>) -> Outcome {
        let Phase::Up { .. } = self.phase else {
            return Outcome::default();
        };
        match result {
            Ok(x) => {
                let mut note = None;
                if self.backoff != Backoff::default() {
                    self.backoff.reset();
                    note = Some(Note::Recovered(format!("{}: link good again", self.tag)));
                }
                let w = self.in_flight;
                self.phase = Phase::Up {
                    written: Some(w.version),
                    last_write: Some(now),
                };
                let s = &mut self.status;
                s.bytes += x.bytes as u64;
                s.sent += 1;
                s.sequence = w.order.sequence;
                s.stamps = w.order.stamps;
                s.driver_receive_ns = w.order.driver_receive_ns;
                s.wire_write_ns = x.written_ns;
                s.left = w.order.left;
                s.right = w.order.right;
                if let Some(sensors) = x.sensors {
                    s.has_odometry = 1;
                    s.left_steps = self.odometry.0.update(sensors.steps_left);
                    s.right_steps = self.odometry.1.update(sensors.steps_right);
                    s.battery_raw = u32::from(sensors.battery_raw);
                    let raw = sensors.battery_raw;
                    let good = f64::from(self.battery_min) * (1.0 + BATTERY_GOOD_MARGIN);
                    let checked = self.battery_min > 0;
                    (self.low_reads, self.good_reads) = if checked && raw < self.battery_min {
                        (self.low_reads + 1, 0)
                    } else if checked && f64::from(raw) >= good {
                        (0, self.good_reads + 1)
                    } else {
                        (0, 0)
                    };
                    if self.low_reads >= BATTERY_LOW_READS && s.battery_low == 0 {
                        s.battery_low = 1;
                        note = Some(Note::Trouble(format!(
                            "{}: battery low: {} readings in a row below {} (last {raw})",
                            self.tag, BATTERY_LOW_READS, self.battery_min
                        )));
                    }
                    if self.good_reads >= BATTERY_LOW_READS && s.battery_low != 0 {
                        s.battery_low = 0;
                        note = Some(Note::Recovered(format!(
                            "{}: battery good again: {} readings in a row at {good:.0} or more (last {raw})",
                            self.tag, BATTERY_LOW_READS
                        )));
                    }
                }
                if w.quit.is_some() && (w.order.left, w.order.right) == (0, 0) {
                    self.phase = Phase::Done(true);
                }
                Outcome {
                    status: Some(self.status()),
                    note,
                }
            }
            Err(e) => {
                // A bad or missing reply: counted, logged, and the order is unchanged — garbage
                // from the robot never moves it.
                self.status.errors += 1;
                let what = protocol::describe(&e);
                // A serial protocol finds its step again in place (drop the input, handshake):
                // reopening a /dev/rfcommN would drop the radio link. Tried at once: its own
                // timeouts (quiet window + reply timeout) space the attempts of a link that
                // keeps failing further apart than the backoff would.
                if self.protocol != Protocol::Epuck2Wifi {
                    self.failed = what;
                    self.phase = Phase::Resyncing;
                    return Outcome::default();
                }
                self.back_off(now);
                Outcome {
                    status: Some(self.status()),
                    note: Some(Note::Trouble(format!(
                        "{}: link error: {what}; reconnecting",
                        self.tag
                    ))),
                }
            }
        }
    }

    /// The in-place resynchronisation ended, at `now`.
    pub fn resynced(&mut self, now: u64, result: io::Result<()>) -> Outcome {
        if self.phase != Phase::Resyncing {
            return Outcome::default();
        }
        let what = std::mem::take(&mut self.failed);
        match result {
            Ok(()) => {
                self.status.reconnects += 1;
                self.phase = Phase::Up {
                    written: None,
                    last_write: None,
                };
                Outcome {
                    status: Some(self.status()),
                    note: Some(Note::Trouble(format!(
                        "{}: link error: {what}; re-synchronised in place",
                        self.tag
                    ))),
                }
            }
            Err(r) => {
                self.back_off(now);
                Outcome {
                    status: Some(self.status()),
                    note: Some(Note::Trouble(format!(
                        "{}: link error: {what}; re-synchronising in place failed ({}); \
                         reopening {}",
                        self.tag,
                        protocol::describe(&r),
                        self.endpoint
                    ))),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fleet::Fleet;
    use crate::sercom;
    use crate::wifi::Sensors;
    use bus::Stamps;

    fn entry(protocol: &str) -> RobotEntry {
        let at = if protocol == "epuck2-wifi" {
            "address = \"127.0.0.1:1000\""
        } else {
            "device = \"/dev/rfcomm0\""
        };
        Fleet::parse(&format!(
            "[[robot]]\nid = 3\nprotocol = \"{protocol}\"\n{at}\n"
        ))
        .unwrap()
        .robots
        .remove(0)
    }

    fn order(left: i16, right: i16, sequence: u64) -> Order {
        Order {
            left,
            right,
            sequence,
            stamps: Stamps {
                capture_ns: 7,
                frame_sequence: sequence,
                ..Stamps::default()
            },
            driver_receive_ns: 9,
            ..Order::IDLE
        }
    }

    fn reply(written_ns: u64) -> io::Result<Exchange> {
        Ok(Exchange {
            written_ns,
            bytes: 8,
            sensors: Some(Sensors {
                steps_left: 10,
                steps_right: -10,
                ..Sensors::default()
            }),
        })
    }

    fn timeout() -> io::Result<Exchange> {
        Err(io::ErrorKind::TimedOut.into())
    }

    fn up(protocol: &str) -> Session {
        let mut s = Session::new(&entry(protocol));
        assert_eq!(s.next(0), Step::Connect);
        s.connected(0, Ok(None));
        s
    }

    /// Five readings in a row below the fleet's threshold mark the battery low (and say so
    /// once); a single low one among good ones does not, five well above it make it good again
    /// (a battery swapped), and without a threshold nothing does.
    #[test]
    fn a_battery_reads_low_after_five_low_readings_in_a_row() {
        let with = |battery: u16| -> io::Result<Exchange> {
            Ok(Exchange {
                written_ns: 0,
                bytes: 8,
                sensors: Some(Sensors {
                    battery_raw: battery,
                    ..Sensors::default()
                }),
            })
        };
        let fleet = Fleet::parse(
            "[driver]\nbattery_min_raw = 3000\n[[robot]]\nid = 3\nprotocol = \"epuck2-wifi\"\naddress = \"127.0.0.1:1\"\n",
        )
        .unwrap();
        let mut s = Session::new(&fleet.robots[0]);
        s.next(0);
        s.connected(0, Ok(None));
        let mut notes = 0;
        // Low at the fifth low reading in a row (k = 7); 3050 is above 3000 but within the 2 %
        // margin, so it stays low; good again at the fifth 3100 in a row (k = 18).
        let mut readings = vec![3300, 2900, 3300, 2900, 2900, 2900, 2900, 2900];
        readings.extend([3050; 6]);
        readings.extend([3100; 6]);
        for (k, raw) in readings.into_iter().enumerate() {
            s.want(Wanted {
                order: order(100, 100, k as u64 + 1),
                version: k as u64 + 1,
                quit: None,
            });
            assert!(matches!(s.next(k as u64 * MS), Step::Write(_)));
            let out = s.exchanged(k as u64 * MS, with(raw));
            notes += usize::from(
                matches!(out.note, Some(Note::Trouble(ref l)) if l.contains("battery low")),
            ) + usize::from(
                matches!(out.note, Some(Note::Recovered(ref l)) if l.contains("battery good again")),
            );
            let st = out.status.unwrap();
            assert_eq!(st.battery_raw, u32::from(raw));
            assert_eq!(
                st.battery_low,
                u32::from((7..18).contains(&k)),
                "reading {k}"
            );
        }
        assert_eq!(notes, 2);
        // No threshold: never low.
        let mut s = up("epuck2-wifi");
        for k in 0..10u64 {
            s.want(Wanted {
                order: order(100, 100, k + 1),
                version: k + 1,
                quit: None,
            });
            s.next(k * MS);
            assert_eq!(s.exchanged(k * MS, with(1)).status.unwrap().battery_low, 0);
        }
    }

    #[test]
    fn backoff_doubles_to_its_cap_and_resets() {
        let mut b = Backoff::default();
        let ms: Vec<u64> = (0..7).map(|_| b.failed() / MS).collect();
        assert_eq!(ms, [100, 200, 400, 800, 1600, 2000, 2000]);
        b.reset();
        assert_eq!(b.failed(), Backoff::MIN);
    }

    #[test]
    fn writes_a_new_order_at_once_then_keeps_it_alive() {
        let mut s = up("epuck1-bt");
        s.want(Wanted {
            order: order(300, -300, 1),
            version: 1,
            quit: None,
        });
        assert_eq!(
            s.next(MS),
            Step::Write(protocol::encode(Protocol::Epuck1Bt, 300, -300))
        );
        assert_eq!(
            protocol::encode(Protocol::Epuck1Bt, 300, -300).as_bytes(),
            sercom::epuck1_frame(300, -300)
        );
        let st = s.exchanged(2 * MS, reply(2 * MS)).status.unwrap();
        assert_eq!((st.sent, st.sequence, st.left, st.right), (1, 1, 300, -300));
        assert_eq!((st.stamps.capture_ns, st.driver_receive_ns), (7, 9));
        assert_eq!(
            (st.wire_write_ns, st.state),
            (2 * MS, LinkState::Active.code())
        );
        assert_eq!(
            (st.has_odometry, st.left_steps, st.right_steps),
            (1, 10, -10)
        );
        // Nothing new: the next write is the keep-alive.
        assert_eq!(s.next(3 * MS), Step::Wait(2 * MS + KEEPALIVE));
        assert!(matches!(s.next(2 * MS + KEEPALIVE), Step::Write(_)));
    }

    #[test]
    fn a_failed_tcp_reply_backs_off_exponentially_and_never_changes_the_order() {
        let mut s = up("epuck2-wifi");
        s.want(Wanted {
            order: order(200, 200, 1),
            version: 1,
            quit: None,
        });
        let mut t = 0;
        let mut waits = Vec::new();
        for _ in 0..4 {
            let Step::Write(f) = s.next(t) else {
                panic!("expected a write")
            };
            assert_eq!(f, protocol::encode(Protocol::Epuck2Wifi, 200, 200));
            let out = s.exchanged(t, timeout());
            let st = out.status.unwrap();
            assert_eq!(st.state, LinkState::Disconnected.code());
            assert!(
                matches!(out.note, Some(Note::Trouble(ref l)) if l.ends_with("no reply in time; reconnecting"))
            );
            assert!(!s.is_up());
            let Step::Wait(until) = s.next(t) else {
                panic!("expected a wait")
            };
            waits.push((until - t) / MS);
            t = until;
            assert_eq!(s.next(t), Step::Connect);
            s.connected(t, Ok(None));
        }
        assert_eq!(waits, [100, 200, 400, 800]);
        assert_eq!(s.status().errors, 4);
        assert_eq!(s.status().reconnects, 4);
        // A good exchange resets the backoff and says so.
        assert!(matches!(s.next(t), Step::Write(_)));
        let out = s.exchanged(t, reply(t));
        assert!(matches!(out.note, Some(Note::Recovered(_))));
        assert_eq!(s.backoff, Backoff::default());
    }

    #[test]
    fn a_serial_link_resynchronises_in_place_first() {
        let mut s = up("epuck2-bt");
        s.want(Wanted {
            order: order(100, 100, 1),
            version: 1,
            quit: None,
        });
        assert!(matches!(s.next(0), Step::Write(_)));
        assert_eq!(s.exchanged(0, timeout()), Outcome::default());
        assert_eq!(s.next(MS), Step::Resync);
        let out = s.resynced(MS, Ok(()));
        assert!(
            matches!(out.note, Some(Note::Trouble(ref l)) if l.ends_with("no reply in time; re-synchronised in place"))
        );
        assert!(s.is_up());
        // Written again at once.
        assert!(matches!(s.next(MS), Step::Write(_)));
        s.exchanged(MS, timeout());
        let out = s.resynced(2 * MS, Err(io::ErrorKind::TimedOut.into()));
        assert!(
            matches!(out.note, Some(Note::Trouble(ref l)) if l.contains("reopening /dev/rfcomm0"))
        );
        assert!(!s.is_up());
        assert_eq!(s.next(2 * MS), Step::Wait(2 * MS + Backoff::MIN));
    }

    #[test]
    fn shutdown_writes_a_stop_and_ends_when_it_is_confirmed() {
        let mut s = up("epuck2-wifi");
        s.want(Wanted {
            order: order(300, 300, 1),
            version: 1,
            quit: None,
        });
        s.next(0);
        s.exchanged(0, reply(0));
        s.want(Wanted {
            order: Order {
                left: 0,
                right: 0,
                ..order(300, 300, 1)
            },
            version: 2,
            quit: Some(500 * MS),
        });
        let stop = protocol::encode(Protocol::Epuck2Wifi, 0, 0);
        assert_eq!(s.next(MS), Step::Write(stop));
        assert_eq!(stop.as_bytes()[3..7], [0, 0, 0, 0]);
        s.exchanged(2 * MS, reply(2 * MS));
        assert_eq!(s.next(3 * MS), Step::End(true));
    }

    #[test]
    fn an_unreachable_link_gives_up_at_the_shutdown_deadline() {
        let mut s = Session::new(&entry("epuck2-wifi"));
        assert_eq!(s.next(0), Step::Connect);
        let out = s.connected(0, Err(io::ErrorKind::ConnectionRefused.into()));
        assert_eq!(out.status.unwrap().errors, 1);
        s.want(Wanted {
            quit: Some(120 * MS),
            ..Wanted::default()
        });
        // Retried quickly while stopping, not on the backoff, and not past the deadline.
        assert_eq!(s.next(MS), Step::Wait(SHUTDOWN_RETRY));
        assert_eq!(s.next(SHUTDOWN_RETRY), Step::Connect);
        s.connected(SHUTDOWN_RETRY, Err(io::ErrorKind::ConnectionRefused.into()));
        assert_eq!(s.next(60 * MS), Step::Wait(2 * SHUTDOWN_RETRY));
        s.next(2 * SHUTDOWN_RETRY);
        s.connected(110 * MS, Err(io::ErrorKind::ConnectionRefused.into()));
        assert_eq!(s.next(120 * MS), Step::End(false));
    }
}
