//! One robot's link, in its own thread so a slow or dead robot never delays the others: connect
//! (with backoff), write the latest wanted speeds at once (older ones are never queued), read the
//! reply, keep the step counters, reconnect after any error. Shutting down writes a stop and
//! confirms it went out before the thread ends.

use crate::fleet::RobotEntry;
use crate::odometry::Unwrapper;
use crate::protocol;
use bus::{LinkStatus, WheelCommand, link_state};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Re-send the current speeds this often even without a new command (reads odometry, and
/// re-asserts a stop).
const KEEPALIVE: Duration = Duration::from_millis(100);

#[derive(Debug, Clone, Copy, Default)]
struct Wanted {
    left: i16,
    right: i16,
    /// The command these speeds come from, for the latency stamps.
    command: WheelCommand,
    received_ns: u64,
    version: u64,
    quit: bool,
}

struct Shared {
    wanted: Mutex<Wanted>,
    changed: Condvar,
}

/// Handle to a link thread.
pub struct Link {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<bool>>,
    /// Robot id.
    pub id: u32,
}

fn lock(shared: &Shared) -> std::sync::MutexGuard<'_, Wanted> {
    // A panicking link thread cannot leave the data inconsistent (plain copies), so a
    // poisoned lock is still usable.
    shared.wanted.lock().unwrap_or_else(|e| e.into_inner())
}

impl Link {
    /// Starts the link thread; it reports every write as a `LinkStatus` on `status`.
    pub fn spawn(entry: RobotEntry, status: Sender<LinkStatus>) -> Link {
        let shared = Arc::new(Shared {
            wanted: Mutex::new(Wanted::default()),
            changed: Condvar::new(),
        });
        let s = shared.clone();
        let id = entry.id;
        let thread = std::thread::Builder::new()
            .name(format!("link-{id}"))
            .spawn(move || run(entry, &s, &status))
            .expect("spawn link thread");
        Link {
            shared,
            thread: Some(thread),
            id,
        }
    }

    /// Sets the wheel speeds to write (only a change wakes the thread).
    pub fn set(&self, left: i16, right: i16, command: WheelCommand, received_ns: u64) {
        let mut w = lock(&self.shared);
        if w.left != left || w.right != right || w.command.sequence != command.sequence {
            *w = Wanted {
                left,
                right,
                command,
                received_ns,
                version: w.version + 1,
                quit: w.quit,
            };
            self.shared.changed.notify_one();
        }
    }

    /// Writes a stop, waits for it to go out, and ends the thread. Returns true if the stop was
    /// confirmed written.
    pub fn shutdown(mut self) -> bool {
        {
            let mut w = lock(&self.shared);
            w.left = 0;
            w.right = 0;
            w.quit = true;
            w.version += 1;
            self.shared.changed.notify_one();
        }
        self.thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or(false)
    }
}

fn run(entry: RobotEntry, shared: &Shared, status_tx: &Sender<LinkStatus>) -> bool {
    let mut status = LinkStatus {
        robot_id: entry.id,
        ..Default::default()
    };
    let (mut odo_l, mut odo_r) = (Unwrapper::default(), Unwrapper::default());
    let mut backoff = Duration::from_millis(100);
    let mut connected_once = false;
    loop {
        if lock(shared).quit && !connected_once {
            return false;
        }
        let opened = protocol::open(&entry).and_then(|mut port| {
            protocol::handshake(entry.protocol, port.as_mut()).map(|v| (port, v))
        });
        let mut port = match opened {
            Ok((port, version)) => {
                if let Some(v) = version {
                    bus::say!(
                        "robot_driver: robot {} ({}, {}): {v}",
                        entry.id,
                        entry.protocol.name(),
                        entry.endpoint()
                    );
                }
                port
            }
            Err(e) => {
                status.state = link_state::DISCONNECTED;
                status.errors += 1;
                bus::say!(
                    "robot_driver: robot {} at {}: {e}; retrying in {backoff:?}",
                    entry.id,
                    entry.endpoint()
                );
                let _ = status_tx.send(status);
                let w = lock(shared);
                if w.quit {
                    return false;
                }
                let _ = shared.changed.wait_timeout(w, backoff);
                backoff = (backoff * 2).min(Duration::from_secs(2));
                continue;
            }
        };
        if connected_once {
            status.reconnects += 1;
        }
        connected_once = true;
        backoff = Duration::from_millis(100);
        status.state = link_state::ACTIVE;
        let mut written_version = u64::MAX;
        let mut last_write = Instant::now() - KEEPALIVE;
        loop {
            let wanted = {
                let mut w = lock(shared);
                while w.version == written_version && last_write.elapsed() < KEEPALIVE {
                    let left = KEEPALIVE.saturating_sub(last_write.elapsed());
                    w = shared
                        .changed
                        .wait_timeout(w, left)
                        .map(|r| r.0)
                        .unwrap_or_else(|e| e.into_inner().0);
                }
                *w
            };
            match protocol::exchange(entry.protocol, port.as_mut(), wanted.left, wanted.right) {
                Ok(protocol::Exchange {
                    written_ns: written,
                    bytes,
                    sensors,
                }) => {
                    status.bytes += bytes as u64;
                    written_version = wanted.version;
                    last_write = Instant::now();
                    status.sent += 1;
                    let c = wanted.command;
                    status.sequence = c.sequence;
                    status.capture_ns = c.capture_ns;
                    status.bridge_publish_ns = c.bridge_publish_ns;
                    status.tracker_receive_ns = c.tracker_receive_ns;
                    status.tracker_publish_ns = c.tracker_publish_ns;
                    status.driver_receive_ns = wanted.received_ns;
                    status.wire_write_ns = written;
                    status.frame_sequence = c.frame_sequence;
                    status.left = wanted.left as i32;
                    status.right = wanted.right as i32;
                    if let Some(s) = sensors {
                        status.has_odometry = 1;
                        status.left_steps = odo_l.update(s.steps_left);
                        status.right_steps = odo_r.update(s.steps_right);
                    }
                    let _ = status_tx.send(status);
                    if wanted.quit && wanted.left == 0 && wanted.right == 0 {
                        return true;
                    }
                }
                Err(e) => {
                    status.errors += 1;
                    status.state = link_state::DISCONNECTED;
                    bus::say!(
                        "robot_driver: robot {}: link error: {e}; reconnecting",
                        entry.id
                    );
                    let _ = status_tx.send(status);
                    break;
                }
            }
        }
    }
}
