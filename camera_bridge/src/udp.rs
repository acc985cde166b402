//! The UDP input (`camera_bridge run`): detection datagrams from an external detector, one
//! `PoseFrame` published per datagram through the `Bridge`. Only the sources `--allow-from`
//! admits are heard (`crate::allow`); malformed, foreign and unauthenticated datagrams are
//! counted and logged, never fatal.

use crate::allow::{Allow, Net};
use crate::bridge::Bridge;
use anyhow::{Context, Result};
use bus::rt::Realtime;
use bus::{Bus, PoseFrame, StampSource, Topic, now_ns};
use clap::Args;
use std::io::Write as _;
use std::net::UdpSocket;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// `--allow-from`, `--key-file`: whom `camera_bridge run` believes (docs/camera.md "Whom the
/// bridge hears").
#[derive(Args, Debug, Clone, Default)]
pub struct TrustArgs {
    /// Hear only detectors at this address or network, ADDR[/PREFIX] (e.g. 192.168.1.20 or
    /// 192.168.1.0/24); repeatable. Default: any loopback address when listening on loopback,
    /// else the first source whose datagram is taken (valid, and signed with --key-file).
    /// Datagrams from elsewhere are dropped (`foreign`).
    #[arg(long, value_name = "ADDR[/PREFIX]", value_parser = Net::parse)]
    pub allow_from: Vec<Net>,
    /// Shared key file (at least 16 bytes, e.g. `openssl rand -hex 32 > FILE`): only datagrams
    /// carrying its HMAC-SHA256 tag are taken (the rest dropped as `unauthenticated`);
    /// tools/aruco_detector.py --key-file signs with the same file.
    #[arg(long, value_name = "FILE")]
    pub key_file: Option<PathBuf>,
}

impl TrustArgs {
    /// As command-line arguments (for `lab run`, which passes them on).
    pub fn to_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        for n in &self.allow_from {
            args.extend(["--allow-from".to_string(), n.to_string()]);
        }
        if let Some(k) = &self.key_file {
            args.extend(["--key-file".to_string(), k.to_string_lossy().into_owned()]);
        }
        args
    }
}

/// At most ten lines, then one every five seconds: a flood of bad datagrams must not flood the
/// log (the counters in the status line say how many).
struct Quiet {
    count: u64,
    last: Instant,
}

impl Quiet {
    fn new() -> Quiet {
        Quiet {
            count: 0,
            last: Instant::now(),
        }
    }

    /// Whether the `count`-th line is logged.
    fn say(&mut self) -> bool {
        self.count += 1;
        let say = self.count <= 10 || self.last.elapsed() > Duration::from_secs(5);
        if say {
            self.last = Instant::now();
        }
        say
    }
}

/// Receives on `listen`, hearing only the sources `allow_from` admits (empty: the default),
/// and publishes on `topic` until SIGINT/SIGTERM.
pub fn run(
    mut bridge: Bridge,
    listen: &str,
    allow_from: Vec<Net>,
    bus: &Bus,
    topic: Topic,
    rt: &Realtime,
) -> Result<()> {
    let publisher = bus.publisher::<PoseFrame>(topic)?;
    rt.setup("camera_bridge")?;
    let socket = UdpSocket::bind(listen).with_context(|| format!("cannot listen on {listen}"))?;
    socket.set_read_timeout(Some(Duration::from_millis(50)))?;
    let local = socket.local_addr()?;
    let mut allow = Allow::new(allow_from, local);
    // On the bus a closed stdout must not panic the bridge (the line is for whoever started it).
    let _ = writeln!(std::io::stdout(), "listening {local}");
    bus::say!("camera_bridge: {}", allow.describe());
    let mut buf = vec![0u8; 65_536];
    let (mut dropped, mut foreign, mut sources) = (Quiet::new(), Quiet::new(), Quiet::new());
    let mut announced = None;
    // The counters once a second while they change: drops (stale stamps above all) must be
    // visible while they happen, and `lab run` reads the last line back for its report.
    let (mut last_status, mut reported) = (Instant::now(), bridge.counters);
    loop {
        // Also installs iceoryx2's SIGINT/SIGTERM handling on the first call.
        if bus.node().wait(Duration::ZERO).is_err() {
            break;
        }
        if last_status.elapsed() >= Duration::from_secs(1) && bridge.counters != reported {
            bus::say!("camera_bridge: status {}", bridge.counters.status());
            (last_status, reported) = (Instant::now(), bridge.counters);
        }
        let (n, from) = match socket.recv_from(&mut buf) {
            Ok(x) => x,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                continue;
            }
            Err(e) => return Err(e).context("receive datagram"),
        };
        let received = now_ns();
        if !allow.admits(from) {
            bridge.counters.foreign += 1;
            if foreign.say() {
                bus::say!(
                    "camera_bridge: dropped datagram #{} from {from}: not an allowed source",
                    bridge.counters.foreign
                );
            }
            continue;
        }
        let result = bridge.handle(&buf[..n], Some(from), received, now_ns());
        if result.is_ok() && allow.heard(from) {
            bus::say!(
                "camera_bridge: hearing only {} from now on (the first source heard)",
                from.ip()
            );
        }
        for note in bridge.take_notes() {
            if sources.say() {
                bus::say!("camera_bridge: {note}");
            }
        }
        match result {
            Ok(Some(frame)) => {
                if announced != Some(frame.stamp_source) {
                    announced = Some(frame.stamp_source);
                    let which = if frame.stamp_source() == Ok(StampSource::Detector) {
                        "the detector's capture stamps"
                    } else {
                        "receive times (no detector stamp on this clock)"
                    };
                    bus::say!("camera_bridge: stamping frames with {which}");
                }
                publisher.send(frame)?;
            }
            Ok(None) => {}
            Err(e) => {
                if dropped.say() {
                    bus::say!(
                        "camera_bridge: dropped datagram #{} from {from} ({n} bytes): {e}",
                        dropped.count
                    );
                }
            }
        }
    }
    bus::say!("camera_bridge: status {}", bridge.counters.status());
    Ok(())
}
