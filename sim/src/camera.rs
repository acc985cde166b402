//! The overhead camera emulator: true poses + Gaussian noise, delayed, sometimes dropped, sent
//! as detection datagrams.

use super::ArenaSettings;
use super::epuck::World;
use anyhow::{Context, Result};
use bus::now_ns;
use camera_bridge::detection::{Detection, Marker};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::io::Write;
use std::net::UdpSocket;
use std::sync::Mutex;
use std::time::Duration;

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller.
    let (u1, u2): (f64, f64) = (
        rng.random_range(f64::EPSILON..1.0),
        rng.random_range(0.0..1.0),
    );
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Sends frames until SIGINT/SIGTERM.
pub fn run(settings: &ArenaSettings, to: &str, world: &Mutex<World>) -> Result<()> {
    let socket = UdpSocket::bind("127.0.0.1:0").context("camera socket")?;
    let mut truth = std::io::BufWriter::new(
        std::fs::File::create(settings.log_dir.join("truth.csv")).context("create truth.csv")?,
    );
    writeln!(truth, "t_ns,robot,x,y,theta")?;
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let period = Duration::from_secs_f64(1.0 / settings.rate);
    let latency = (settings.latency * 1e9) as u64;
    let mut pending: VecDeque<(u64, Vec<u8>)> = VecDeque::new();
    let mut frame = 0u64;
    let mut next = now_ns();
    while !bus::signals::requested() {
        let now = now_ns();
        if now >= next {
            next += period.as_nanos() as u64;
            frame += 1;
            let robots: Vec<_> = world
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .robots
                .clone();
            let mut markers = Vec::with_capacity(robots.len());
            for (id, r) in robots.iter().enumerate() {
                writeln!(truth, "{now},{id},{},{},{}", r.x, r.y, r.theta)?;
                if !r.visible_at(now) {
                    continue;
                }
                markers.push(Marker {
                    id: id as u32,
                    x: r.x + settings.noise * gaussian(&mut rng),
                    y: r.y + settings.noise * gaussian(&mut rng),
                    theta: r.theta + settings.heading_noise * gaussian(&mut rng),
                    quality: 1.0,
                });
            }
            if !rng.random_bool(settings.drop.clamp(0.0, 1.0)) {
                pending.push_back((
                    now + latency,
                    Detection {
                        frame,
                        session: None,
                        capture_ns: settings.capture_stamps.then_some(now),
                        markers,
                        pixels: Vec::new(),
                    }
                    .encode(),
                ));
            }
        }
        while pending.front().is_some_and(|(due, _)| *due <= now) {
            if let Some((_, bytes)) = pending.pop_front() {
                // The bridge may not be up yet or may have died: a camera keeps sending anyway.
                let _ = socket.send_to(&bytes, to);
            }
        }
        let wake = pending.front().map(|(d, _)| *d).unwrap_or(next).min(next);
        let now = now_ns();
        if wake > now {
            std::thread::sleep(Duration::from_nanos((wake - now).min(20_000_000)));
        }
    }
    truth.flush()?;
    Ok(())
}
