//! `camera_bridge`: detection datagrams over UDP in, `PoseFrame`s on the bus out.

use anyhow::{Context, Result};
use bus::{Bus, PoseFrame, Topic, now_ns};
use camera_bridge::detection::Detection;
use camera_bridge::markers;
use clap::{Parser, Subcommand};
use std::net::UdpSocket;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(
    name = "camera_bridge",
    version,
    about = "Publishes robot poses from a marker detector's UDP datagrams (Perimeter)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Receive detection datagrams (JSON, see README "Detection datagrams") and publish one
    /// PoseFrame per datagram. Malformed datagrams are counted and logged, never fatal.
    Run {
        /// UDP address to listen on, e.g. 127.0.0.1:5600 (port 0 picks one and prints it).
        #[arg(long)]
        listen: String,
        /// Marker to robot map, e.g. 17=0,18=1 (default: marker id = robot id).
        #[arg(long, default_value = "")]
        markers: String,
        /// Bus namespace.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
    },
}

fn run(listen: String, marker_map: String, namespace: String) -> Result<()> {
    let map = markers::parse_map(&marker_map).map_err(|e| anyhow::anyhow!("--markers: {e}"))?;
    let bus = Bus::new(&namespace, "camera_bridge")?;
    let publisher = bus.publisher::<PoseFrame>(Topic::Poses)?;
    let socket = UdpSocket::bind(&listen).with_context(|| format!("cannot listen on {listen}"))?;
    socket.set_read_timeout(Some(Duration::from_millis(50)))?;
    println!("listening {}", socket.local_addr()?);
    let mut buf = vec![0u8; 65_536];
    let (mut frames, mut malformed, mut unknown_markers) = (0u64, 0u64, 0u64);
    let mut last_log = Instant::now();
    loop {
        // Also installs iceoryx2's SIGINT/SIGTERM handling on the first call.
        if bus.node().wait(Duration::ZERO).is_err() {
            break;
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
        match Detection::parse(&buf[..n]) {
            Ok(d) => {
                let capture = d.capture_ns.filter(|&c| c <= received).unwrap_or(received);
                let (frame, unknown) = markers::frame(&d, &map, capture, now_ns());
                unknown_markers += unknown as u64;
                publisher.send(frame)?;
                frames += 1;
            }
            Err(e) => {
                malformed += 1;
                if malformed <= 10 || last_log.elapsed() > Duration::from_secs(5) {
                    eprintln!(
                        "camera_bridge: malformed datagram #{malformed} from {from} ({n} bytes): {e}"
                    );
                    last_log = Instant::now();
                }
            }
        }
    }
    eprintln!(
        "camera_bridge: {frames} frames published, {malformed} malformed datagrams, {unknown_markers} unknown markers"
    );
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            listen,
            markers,
            namespace,
        } => run(listen, markers, namespace),
    };
    if let Err(e) = result {
        eprintln!("camera_bridge: error: {e:#}");
        std::process::exit(1);
    }
}
