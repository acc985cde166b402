//! The second line of defence: stop every robot of a fleet directly, without a running driver.
//! The e-puck firmware executes its last speeds forever, so when `robot_driver run` dies
//! (SIGKILL, a crash) its robots keep moving; `robot_driver stop`, `lab estop --fleet` and
//! `lab run`'s supervisor call [`stop_fleet`]. Every robot is reached in its own thread, the
//! stop is confirmed by the robot's reply, and the whole thing is bounded by one budget.

use crate::fleet::{Fleet, RobotEntry};
use crate::protocol;
use std::io;
use std::time::{Duration, Instant};

/// Attempts per robot within the budget (a refused connection is retried this often at most).
pub const MAX_ATTEMPTS: u32 = 5;

/// Wait between attempts.
const RETRY: Duration = Duration::from_millis(50);

/// What stopping one robot did.
#[derive(Debug, Clone, PartialEq)]
pub struct StopOutcome {
    /// Robot id.
    pub id: u32,
    /// Attempts made.
    pub attempts: u32,
    /// Time from the start to the confirmation (or to giving up).
    pub elapsed: Duration,
    /// `None`: the stop was written and the robot's reply read; else the last error.
    pub error: Option<String>,
}

impl StopOutcome {
    /// True if the robot confirmed the stop.
    pub fn confirmed(&self) -> bool {
        self.error.is_none()
    }

    /// One line for the operator: robot, protocol, endpoint, result.
    pub fn line(&self, entry: &RobotEntry) -> String {
        let head = format!(
            "robot {:<3} {:<12} {:<24}",
            entry.id,
            entry.protocol.name(),
            entry.endpoint()
        );
        let ms = self.elapsed.as_secs_f64() * 1e3;
        match &self.error {
            None => format!(
                "{head} stopped (reply read, attempt {}, {ms:.0} ms)",
                self.attempts
            ),
            Some(e) => format!(
                "{head} NOT CONFIRMED: {e} ({} attempts in {ms:.0} ms)",
                self.attempts
            ),
        }
    }
}

fn attempt(entry: &RobotEntry, deadline: Instant) -> io::Result<()> {
    let left = || {
        let d = deadline.saturating_duration_since(Instant::now());
        if d.is_zero() {
            Err(io::Error::new(io::ErrorKind::TimedOut, "out of time"))
        } else {
            Ok(d)
        }
    };
    let mut port = protocol::open_within(entry, left()?)?;
    protocol::handshake(entry, port.as_mut())?;
    // The reply must come within the budget, and within the link's usual timeout.
    port.set_read_timeout(left()?.min(entry.io_timeout()))?;
    protocol::exchange(entry.protocol, port.as_mut(), 0, 0)?;
    Ok(())
}

fn stop_one(entry: &RobotEntry, start: Instant, deadline: Instant) -> StopOutcome {
    let mut attempts = 0;
    let mut error = String::new();
    while attempts < MAX_ATTEMPTS && Instant::now() < deadline {
        attempts += 1;
        match attempt(entry, deadline) {
            Ok(()) => {
                return StopOutcome {
                    id: entry.id,
                    attempts,
                    elapsed: start.elapsed(),
                    error: None,
                };
            }
            Err(e) => error = e.to_string(),
        }
        std::thread::sleep(RETRY.min(deadline.saturating_duration_since(Instant::now())));
    }
    StopOutcome {
        id: entry.id,
        attempts,
        elapsed: start.elapsed(),
        error: Some(if error.is_empty() {
            "no time for an attempt".into()
        } else {
            error
        }),
    }
}

/// [`stop_fleet`], printing one line per robot on stdout; an error naming the robots that could
/// not be confirmed stopped (what `robot_driver stop` and `lab estop --fleet` report).
pub fn stop_and_report(fleet: &Fleet, budget: Duration) -> anyhow::Result<()> {
    let outcomes = stop_fleet(fleet, budget);
    let mut failed = Vec::new();
    for (o, r) in outcomes.iter().zip(&fleet.robots) {
        println!("{}", o.line(r));
        if !o.confirmed() {
            failed.push(o.id);
        }
    }
    if !failed.is_empty() {
        anyhow::bail!("robots {failed:?} could not be confirmed stopped");
    }
    Ok(())
}

/// Sends every robot of `fleet` a stop, all in parallel, and confirms each by its reply; gives
/// up on a robot after [`MAX_ATTEMPTS`] or when `budget` has passed. Returns one outcome per
/// robot, in the fleet's order, within about `budget` (plus one bounded read: a thread still
/// busy then is reported unconfirmed and abandoned).
pub fn stop_fleet(fleet: &Fleet, budget: Duration) -> Vec<StopOutcome> {
    let start = Instant::now();
    let deadline = start + budget;
    let (tx, rx) = std::sync::mpsc::channel();
    let mut out: Vec<Option<StopOutcome>> = vec![None; fleet.robots.len()];
    for (i, entry) in fleet.robots.iter().enumerate() {
        let (tx, entry) = (tx.clone(), entry.clone());
        let spawned = std::thread::Builder::new()
            .name(format!("stop-{}", entry.id))
            .spawn(move || {
                let _ = tx.send((i, stop_one(&entry, start, deadline)));
            });
        if let Err(e) = spawned {
            out[i] = Some(StopOutcome {
                id: fleet.robots[i].id,
                attempts: 0,
                elapsed: Duration::ZERO,
                error: Some(format!("cannot start a thread: {e}")),
            });
        }
    }
    drop(tx);
    // A read under way at the deadline ends within its timeout; wait for that at most.
    let hard = deadline
        + fleet
            .robots
            .iter()
            .map(RobotEntry::io_timeout)
            .max()
            .unwrap_or_default();
    while out.iter().any(Option::is_none) {
        let left = hard.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok((i, o)) => out[i] = Some(o),
            Err(_) => break,
        }
    }
    out.into_iter()
        .zip(&fleet.robots)
        .map(|(o, r)| {
            o.unwrap_or_else(|| StopOutcome {
                id: r.id,
                attempts: 0,
                elapsed: start.elapsed(),
                error: Some("still trying when the time ran out".into()),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    #[test]
    fn confirms_a_robot_and_reports_an_unreachable_one_within_the_budget() {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let robot = std::thread::spawn(move || {
            let (mut s, _) = listener.accept().unwrap();
            let mut p = [0u8; crate::wifi::COMMAND_LEN];
            s.read_exact(&mut p).unwrap();
            let mut reply = vec![0x02];
            reply.extend_from_slice(&[0u8; crate::wifi::SENSORS_LEN]);
            s.write_all(&reply).unwrap();
            p
        });
        let fleet = Fleet::parse(&format!(
            "[[robot]]\nid = 0\nprotocol = \"epuck2-wifi\"\naddress = \"{addr}\"\n\
             [[robot]]\nid = 1\nprotocol = \"epuck2-wifi\"\naddress = \"127.0.0.1:1\"\n"
        ))
        .unwrap();
        let start = Instant::now();
        let out = stop_fleet(&fleet, Duration::from_millis(600));
        assert!(start.elapsed() < Duration::from_millis(1000));
        assert!(out[0].confirmed(), "{out:?}");
        let p = robot.join().unwrap();
        assert_eq!(
            (p[0], &p[3..7]),
            (0x80, &[0u8; 4][..]),
            "a 0x80 stop packet"
        );
        assert!(!out[1].confirmed());
        assert_eq!(out[1].attempts, MAX_ATTEMPTS, "refusals are retried");
        assert!(out[1].line(&fleet.robots[1]).contains("NOT CONFIRMED"));
    }
}
