//! One robot's link, in its own thread so a slow or dead robot never delays the others: connect,
//! write the latest wanted speeds at once (older ones are never queued), read the reply, keep the
//! step counters; after an error re-synchronise a serial protocol in place, or reconnect.
//!
//! Isolation is the point: every wait and every retry looks at the shutdown request, every
//! socket and serial read or write has a bounded timeout, and after any failure (connect,
//! handshake, or a bad or missing reply) the thread backs off exponentially before reconnecting
//! (a serial protocol's one in-place resync comes first, spaced by its own timeouts), so a robot that accepts and stalls, or an endpoint that answers garbage, costs its own thread a
//! few attempts per second and nothing else. Shutdown asks every link at once and waits for all
//! of them against one deadline ([`shutdown_all`]); a link still stuck at the deadline is
//! abandoned, not joined, so the process can exit while the healthy robots' stops are confirmed.

use crate::fleet::RobotEntry;
use crate::odometry::Unwrapper;
use crate::protocol;
use bus::{LinkStatus, WheelCommand, link_state};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Re-send the current speeds this often even without a new command (reads odometry, and
/// re-asserts a stop).
const KEEPALIVE: Duration = Duration::from_millis(100);

/// Retry spacing while shutting down: the robot may still be moving with our last command, so
/// the stop is retried quickly until the shutdown deadline rather than on the normal backoff.
const SHUTDOWN_RETRY: Duration = Duration::from_millis(50);

/// A repeated log line is printed once per this window, then summarised with its count.
pub const LOG_WINDOW: Duration = Duration::from_secs(5);

/// Exponential backoff after failures: 0.1 s doubling to 2 s, back to 0.1 s after a good
/// exchange (not after a mere connect: an endpoint that accepts and then answers garbage would
/// otherwise be retried at full rate forever).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    next: Duration,
}

impl Backoff {
    /// First delay.
    pub const MIN: Duration = Duration::from_millis(100);
    /// Largest delay.
    pub const MAX: Duration = Duration::from_secs(2);

    /// The delay to wait after one more failure.
    pub fn failed(&mut self) -> Duration {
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

/// Collapses a repeated log line: the first occurrence is printed, the repeats within
/// [`LOG_WINDOW`] are only counted, and the count is printed when the window has passed and the
/// line comes again, when another line comes, or when the link recovers ([`Repeats::flush`]).
#[derive(Debug)]
pub struct Repeats {
    window: Duration,
    last: Option<String>,
    since: Instant,
    count: u64,
}

impl Repeats {
    /// A limiter with the given window.
    pub fn new(window: Duration) -> Repeats {
        Repeats {
            window,
            last: None,
            since: Instant::now(),
            count: 0,
        }
    }

    /// Notes `line` at `now`; returns the lines to print now (none, the line, or the summary of
    /// the previous one's repeats and the line).
    pub fn note(&mut self, line: String, now: Instant) -> Vec<String> {
        if self.last.as_deref() == Some(line.as_str())
            && now.duration_since(self.since) < self.window
        {
            self.count += 1;
            return Vec::new();
        }
        let mut out: Vec<String> = self.flush(now).into_iter().collect();
        out.push(line.clone());
        self.last = Some(line);
        self.since = now;
        out
    }

    /// The summary of the suppressed repeats, if any; the next line is printed again.
    pub fn flush(&mut self, now: Instant) -> Option<String> {
        let last = self.last.take()?;
        let count = std::mem::take(&mut self.count);
        (count > 0).then(|| {
            format!(
                "{last} (repeated {count} time{} in the last {:.0} s)",
                if count == 1 { "" } else { "s" },
                now.duration_since(self.since).as_secs_f64().max(1.0)
            )
        })
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Wanted {
    left: i16,
    right: i16,
    /// The command these speeds come from, for the latency stamps.
    command: WheelCommand,
    received_ns: u64,
    version: u64,
    /// Shutting down: write a stop, confirm it, and end by this deadline.
    quit: Option<Instant>,
}

struct Shared {
    wanted: Mutex<Wanted>,
    changed: Condvar,
    /// The thread's result once it has ended: whether the last stop was confirmed.
    done: Mutex<Option<bool>>,
    finished: Condvar,
}

/// Handle to a link thread.
pub struct Link {
    shared: Arc<Shared>,
    /// Robot id.
    pub id: u32,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // The guarded data are plain copies a panic cannot leave half-written, so a poisoned lock is
    // still usable.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Reports the thread's result however it ends, a panic included, so shutdown never waits for a
/// thread that is gone.
struct Finish<'a>(&'a Shared, bool);

impl Drop for Finish<'_> {
    fn drop(&mut self) {
        *lock(&self.0.done) = Some(self.1);
        self.0.finished.notify_all();
    }
}

impl Link {
    /// Starts the link thread; it reports every write as a `LinkStatus` on `status`.
    pub fn spawn(entry: RobotEntry, status: Sender<LinkStatus>) -> std::io::Result<Link> {
        let shared = Arc::new(Shared {
            wanted: Mutex::new(Wanted::default()),
            changed: Condvar::new(),
            done: Mutex::new(None),
            finished: Condvar::new(),
        });
        let s = shared.clone();
        let id = entry.id;
        // Detached: shutdown waits for the result, not for the thread, so a thread stuck in a
        // bounded-but-slow call at the deadline does not hold the process.
        std::thread::Builder::new()
            .name(format!("link-{id}"))
            .spawn(move || {
                let mut finish = Finish(&s, false);
                finish.1 = run(&entry, &s, &status);
            })?;
        Ok(Link { shared, id })
    }

    /// Sets the wheel speeds to write (only a change wakes the thread). Ignored once shutting
    /// down: the last word is the stop.
    pub fn set(&self, left: i16, right: i16, command: WheelCommand, received_ns: u64) {
        let mut w = lock(&self.shared.wanted);
        if w.quit.is_none()
            && (w.left != left || w.right != right || w.command.sequence != command.sequence)
        {
            *w = Wanted {
                left,
                right,
                command,
                received_ns,
                version: w.version + 1,
                quit: None,
            };
            self.shared.changed.notify_one();
        }
    }

    /// Asks the thread to write a stop, confirm it and end by `deadline`; returns at once.
    pub fn request_stop(&self, deadline: Instant) {
        let mut w = lock(&self.shared.wanted);
        w.left = 0;
        w.right = 0;
        w.quit = Some(deadline);
        w.version += 1;
        self.shared.changed.notify_one();
    }

    /// Waits until the thread has ended or `deadline` passes: `Some(confirmed)` if it ended,
    /// `None` if it is still busy (it is then abandoned).
    pub fn wait_stopped(&self, deadline: Instant) -> Option<bool> {
        let mut done = lock(&self.shared.done);
        loop {
            if let Some(confirmed) = *done {
                return Some(confirmed);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            done = self
                .shared
                .finished
                .wait_timeout(done, left)
                .map(|r| r.0)
                .unwrap_or_else(|e| e.into_inner().0);
        }
    }
}

/// How one link's shutdown ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stopped {
    /// The stop was written and the robot's reply read.
    Confirmed,
    /// The link thread ended without confirming (never connected, or the robot did not answer
    /// before the deadline).
    Unconfirmed,
    /// Still busy at the deadline; abandoned.
    Abandoned,
}

/// How long after the shutdown deadline a link's result is still awaited: a link that retries
/// until the deadline needs a moment to report that it gave up.
pub const SHUTDOWN_GRACE: Duration = Duration::from_millis(50);

/// Stops every link in parallel: all are asked at once to stop by `deadline`, then each is
/// waited for until the deadline plus [`SHUTDOWN_GRACE`]. Returns (robot id, outcome) in the
/// links' order.
pub fn shutdown_all(links: &[Link], deadline: Instant) -> Vec<(u32, Stopped)> {
    for l in links {
        l.request_stop(deadline);
    }
    links
        .iter()
        .map(|l| {
            let outcome = match l.wait_stopped(deadline + SHUTDOWN_GRACE) {
                Some(true) => Stopped::Confirmed,
                Some(false) => Stopped::Unconfirmed,
                None => Stopped::Abandoned,
            };
            (l.id, outcome)
        })
        .collect()
}

/// Waits up to `pause` unless a shutdown is (or becomes) requested; then waits only
/// [`SHUTDOWN_RETRY`], and not past the shutdown deadline. Returns false once the deadline has
/// passed (give up).
fn pause(shared: &Shared, pause: Duration) -> bool {
    let start = Instant::now();
    let mut w = lock(&shared.wanted);
    loop {
        let until = match w.quit {
            Some(deadline) => (start + SHUTDOWN_RETRY).min(deadline),
            None => start + pause,
        };
        let now = Instant::now();
        if now >= until {
            return w.quit.is_none_or(|d| now < d);
        }
        w = shared
            .changed
            .wait_timeout(w, until - now)
            .map(|r| r.0)
            .unwrap_or_else(|e| e.into_inner().0);
    }
}

fn say(repeats: &mut Repeats, line: String) {
    for l in repeats.note(line, Instant::now()) {
        bus::say!("{l}");
    }
}

fn run(entry: &RobotEntry, shared: &Shared, status_tx: &Sender<LinkStatus>) -> bool {
    let mut repeats = Repeats::new(LOG_WINDOW);
    let confirmed = link(entry, shared, status_tx, &mut repeats);
    // The count of what was collapsed since the last line printed, so the log tells the whole
    // story.
    if let Some(l) = repeats.flush(Instant::now()) {
        bus::say!("{l}");
    }
    confirmed
}

fn link(
    entry: &RobotEntry,
    shared: &Shared,
    status_tx: &Sender<LinkStatus>,
    repeats: &mut Repeats,
) -> bool {
    let mut status = LinkStatus {
        robot_id: entry.id,
        ..Default::default()
    };
    let (mut odo_l, mut odo_r) = (Unwrapper::default(), Unwrapper::default());
    let mut backoff = Backoff::default();
    let mut connected_once = false;
    let mut last_version: Option<String> = None;
    let tag = format!("robot_driver: robot {}", entry.id);
    loop {
        if lock(&shared.wanted)
            .quit
            .is_some_and(|d| Instant::now() >= d)
        {
            return false;
        }
        let opened = protocol::open(entry)
            .and_then(|mut port| protocol::handshake(entry, port.as_mut()).map(|v| (port, v)));
        let mut port = match opened {
            Ok((port, version)) => {
                // Once per firmware seen, not per reconnect: a link that keeps failing after a
                // good handshake would otherwise interleave it with its error and defeat the
                // collapsing of repeats.
                if version.is_some() && version != last_version {
                    bus::say!(
                        "{tag} ({}, {}): {}",
                        entry.protocol.name(),
                        entry.endpoint(),
                        version.as_deref().unwrap_or_default()
                    );
                    last_version = version;
                }
                port
            }
            Err(e) => {
                status.state = link_state::DISCONNECTED;
                status.errors += 1;
                let _ = status_tx.send(status);
                say(
                    repeats,
                    format!("{tag} at {}: {e}; retrying with backoff", entry.endpoint()),
                );
                if !pause(shared, backoff.failed()) {
                    return false;
                }
                continue;
            }
        };
        if connected_once {
            status.reconnects += 1;
        }
        connected_once = true;
        status.state = link_state::ACTIVE;
        let mut written_version = u64::MAX;
        let mut last_write = Instant::now() - KEEPALIVE;
        loop {
            let wanted = {
                let mut w = lock(&shared.wanted);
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
                    if backoff != Backoff::default() {
                        backoff.reset();
                        if let Some(l) = repeats.flush(Instant::now()) {
                            bus::say!("{l}");
                        }
                        bus::say!("{tag}: link good again");
                    }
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
                    if wanted.quit.is_some() && wanted.left == 0 && wanted.right == 0 {
                        return true;
                    }
                }
                Err(e) => {
                    // A bad or missing reply: counted, logged (collapsed when it repeats), and
                    // the speeds wanted are unchanged — garbage from the robot never moves it.
                    status.errors += 1;
                    let what = protocol::describe(&e);
                    // A serial protocol finds its step again in place (drop the input,
                    // handshake): reopening a /dev/rfcommN would drop the radio link. Tried at
                    // once: its own timeouts (quiet window + reply timeout) space the attempts
                    // of a link that keeps failing further apart than the backoff would.
                    if entry.protocol != crate::fleet::Protocol::Epuck2Wifi {
                        match protocol::resync(entry, port.as_mut()) {
                            Ok(()) => {
                                status.reconnects += 1;
                                let _ = status_tx.send(status);
                                say(
                                    repeats,
                                    format!("{tag}: link error: {what}; re-synchronised in place"),
                                );
                                written_version = u64::MAX;
                                continue;
                            }
                            Err(r) => {
                                status.state = link_state::DISCONNECTED;
                                let _ = status_tx.send(status);
                                say(
                                    repeats,
                                    format!(
                                        "{tag}: link error: {what}; re-synchronising in place \
                                         failed ({}); reopening {}",
                                        protocol::describe(&r),
                                        entry.endpoint()
                                    ),
                                );
                                break;
                            }
                        }
                    }
                    status.state = link_state::DISCONNECTED;
                    let _ = status_tx.send(status);
                    say(repeats, format!("{tag}: link error: {what}; reconnecting"));
                    break;
                }
            }
        }
        drop(port);
        if !pause(shared, backoff.failed()) {
            return false;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_its_cap_and_resets() {
        let mut b = Backoff::default();
        let ms: Vec<u128> = (0..7).map(|_| b.failed().as_millis()).collect();
        assert_eq!(ms, [100, 200, 400, 800, 1600, 2000, 2000]);
        b.reset();
        assert_eq!(b.failed(), Backoff::MIN);
    }

    #[test]
    fn repeated_lines_are_collapsed_and_counted() {
        let t0 = Instant::now();
        let s = Duration::from_secs;
        let mut r = Repeats::new(LOG_WINDOW);
        assert_eq!(r.note("bad reply".into(), t0), ["bad reply"]);
        for k in 1..=57 {
            assert!(
                r.note("bad reply".into(), t0 + Duration::from_millis(k * 80))
                    .is_empty()
            );
        }
        // Past the window: the count, then the line again.
        assert_eq!(
            r.note("bad reply".into(), t0 + s(5)),
            [
                "bad reply (repeated 57 times in the last 5 s)".to_string(),
                "bad reply".into()
            ]
        );
        // Another line ends the run of repeats at once.
        assert!(r.note("bad reply".into(), t0 + s(6)).is_empty());
        assert_eq!(
            r.note("refused".into(), t0 + s(7)),
            [
                "bad reply (repeated 1 time in the last 2 s)".to_string(),
                "refused".into()
            ]
        );
        assert_eq!(r.flush(t0 + s(8)), None, "nothing repeated since");
    }

    fn unreachable() -> RobotEntry {
        // Port 1 on loopback: refused at once.
        crate::fleet::Fleet::parse(
            "[[robot]]\nid = 7\nprotocol = \"epuck2-wifi\"\naddress = \"127.0.0.1:1\"\n",
        )
        .unwrap()
        .robots
        .remove(0)
    }

    /// A WiFi robot on loopback: answers every packet when `answer`, else reads and stays
    /// silent; returns its fleet entry and the (left, right) of every packet received.
    fn robot(
        id: u32,
        answer: bool,
    ) -> (RobotEntry, std::sync::mpsc::Receiver<(Instant, i16, i16)>) {
        use std::io::{Read, Write};
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for mut s in listener.incoming().flatten() {
                let tx = tx.clone();
                std::thread::spawn(move || {
                    let mut p = [0u8; crate::wifi::COMMAND_LEN];
                    while s.read_exact(&mut p).is_ok() {
                        let c = crate::wifi::Command::decode(&p).unwrap_or_default();
                        let _ = tx.send((Instant::now(), c.left, c.right));
                        let mut reply = vec![0x02];
                        reply.extend_from_slice(&[0u8; crate::wifi::SENSORS_LEN]);
                        if answer && s.write_all(&reply).is_err() {
                            return;
                        }
                    }
                });
            }
        });
        let entry = crate::fleet::Fleet::parse(&format!(
            "[[robot]]\nid = {id}\nprotocol = \"epuck2-wifi\"\naddress = \"{addr}\"\n"
        ))
        .unwrap()
        .robots
        .remove(0);
        (entry, rx)
    }

    #[test]
    fn a_silent_robot_does_not_delay_a_healthy_ones_stop() {
        let (status, _statuses) = std::sync::mpsc::channel();
        let (good, good_rx) = robot(1, true);
        let (silent, _silent_rx) = robot(2, false);
        let links = [
            Link::spawn(good, status.clone()).unwrap(),
            Link::spawn(silent, status).unwrap(),
        ];
        for l in &links {
            l.set(300, 300, WheelCommand::default(), 0);
        }
        std::thread::sleep(Duration::from_millis(400));
        let start = Instant::now();
        let out = shutdown_all(&links, start + Duration::from_millis(300));
        let took = start.elapsed();
        assert_eq!(out[0], (1, Stopped::Confirmed));
        assert_ne!(out[1].1, Stopped::Confirmed);
        assert!(took < Duration::from_millis(400), "{took:?}");
        let got: Vec<_> = good_rx.try_iter().collect();
        assert!(got.iter().any(|p| (p.1, p.2) == (300, 300)));
        let last = got.last().unwrap();
        assert_eq!(
            (last.1, last.2),
            (0, 0),
            "the healthy robot's last packet moves it"
        );
        assert!(last.0.duration_since(start) < Duration::from_millis(50));
        // Once stopping, new speeds are ignored: the stop stays the last word.
        links[0].set(500, 500, WheelCommand::default(), 0);
        std::thread::sleep(Duration::from_millis(150));
        assert!(good_rx.try_iter().all(|p| (p.1, p.2) == (0, 0)));
    }

    #[test]
    fn a_link_that_never_connects_ends_by_the_shutdown_deadline() {
        let (tx, rx) = std::sync::mpsc::channel();
        let link = Link::spawn(unreachable(), tx).unwrap();
        std::thread::sleep(Duration::from_millis(350));
        // Backing off between attempts: a handful, not hundreds.
        let attempts = rx.try_iter().count();
        assert!((1..=4).contains(&attempts), "{attempts} attempts in 350 ms");
        let start = Instant::now();
        let out = shutdown_all(&[link], start + Duration::from_millis(300));
        assert_eq!(out, [(7, Stopped::Unconfirmed)]);
        assert!(start.elapsed() < Duration::from_millis(500));
    }
}
