//! The overhead camera emulator: true poses + Gaussian noise, delayed, sometimes dropped, sent
//! as detection datagrams. Several cameras (views) can share the floor: triggered together, each
//! sees the robots inside its part of the floor, measures them with noise of its own, drops its
//! own frames and sends to its own bridge.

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

/// One camera of the metric emulator.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    /// The UDP address its detections go to.
    pub to: String,
    /// The part of the floor it sees, x0,y0,x1,y1 (m); None: all of it.
    pub sees: Option<[f64; 4]>,
    /// Its host's clock runs this far ahead of the arena's (ns): its capture stamps are on
    /// that clock, as a detector on another machine stamps with its own.
    pub clock_offset_ns: i64,
    /// Its frames come this fraction of a period after the arena's frame times, in [0, 1):
    /// free-running cameras are not triggered together.
    pub phase: f64,
}

impl View {
    /// Parses `ADDR[@x0,y0,x1,y1][;clock=S][;phase=F]`: the camera's address, the part of the
    /// floor it sees (m), its host's clock ahead of the arena's (s, within ±10⁶), its frames'
    /// phase (a fraction of a period).
    pub fn parse(text: &str) -> Result<View, String> {
        let mut options = text.split(';');
        let head = options.next().unwrap_or_default();
        let (to, rect) = match head.split_once('@') {
            Some((to, rect)) => (to.trim(), Some(rect)),
            None => (head.trim(), None),
        };
        if to.is_empty() {
            return Err(format!("{text:?}: no address"));
        }
        let sees = match rect {
            Some(rect) => {
                let v: Vec<f64> = rect
                    .split(',')
                    .map(|x| x.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| format!("{text:?}: expected ADDR@x0,y0,x1,y1 (metres)"))?;
                match v[..] {
                    [x0, y0, x1, y1] if v.iter().all(|x| x.is_finite()) && x0 < x1 && y0 < y1 => {
                        Some([x0, y0, x1, y1])
                    }
                    _ => {
                        return Err(format!(
                            "{text:?}: the field of view must be x0,y0,x1,y1 with x0 < x1 and y0 < y1"
                        ));
                    }
                }
            }
            None => None,
        };
        let mut view = View {
            to: to.to_string(),
            sees,
            clock_offset_ns: 0,
            phase: 0.0,
        };
        for option in options {
            let (key, value) = option.split_once('=').unwrap_or((option, ""));
            let value: Option<f64> = value.trim().parse().ok().filter(|v: &f64| v.is_finite());
            match (key.trim(), value) {
                ("clock", Some(v)) if v.abs() <= 1e6 => {
                    view.clock_offset_ns = (v * 1e9).round() as i64
                }
                ("phase", Some(v)) if (0.0..1.0).contains(&v) => view.phase = v,
                _ => {
                    return Err(format!(
                        "{text:?}: unknown option {option:?} (clock=S within ±1000000, phase=F in [0, 1))"
                    ));
                }
            }
        }
        Ok(view)
    }

    /// Whether it sees the point (x, y).
    pub fn sees(&self, x: f64, y: f64) -> bool {
        self.sees
            .is_none_or(|[x0, y0, x1, y1]| (x0..=x1).contains(&x) && (y0..=y1).contains(&y))
    }

    /// The arena's time `ns` on this camera's clock.
    fn stamp(&self, ns: u64) -> u64 {
        ns.saturating_add_signed(self.clock_offset_ns)
    }
}

/// Sends frames until SIGINT/SIGTERM.
pub fn run(settings: &ArenaSettings, views: &[View], world: &Mutex<World>) -> Result<()> {
    let socket = UdpSocket::bind("127.0.0.1:0").context("camera socket")?;
    let mut truth = std::io::BufWriter::new(
        std::fs::File::create(settings.log_dir.join("truth.csv")).context("create truth.csv")?,
    );
    writeln!(truth, "t_ns,robot,x,y,theta")?;
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let period = Duration::from_secs_f64(1.0 / settings.rate);
    let latency = (settings.latency * 1e9) as u64;
    let period_ns = period.as_nanos() as u64;
    // One queue per camera; each keeps its own order, frame numbers and capture instants.
    let mut pending: Vec<VecDeque<(u64, Vec<u8>)>> = vec![VecDeque::new(); views.len()];
    let mut frames = vec![0u64; views.len()];
    let start = now_ns();
    let mut next_truth = start;
    let mut next: Vec<u64> = views
        .iter()
        .map(|v| start + (v.phase * period_ns as f64) as u64)
        .collect();
    while !bus::signals::requested() {
        let now = now_ns();
        let due = now >= next_truth || next.iter().any(|&n| now >= n);
        let robots: Vec<_> = if due {
            world
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .robots
                .clone()
        } else {
            Vec::new()
        };
        if now >= next_truth {
            next_truth += period_ns;
            for (id, r) in robots.iter().enumerate() {
                writeln!(truth, "{now},{id},{},{},{}", r.x, r.y, r.theta)?;
            }
        }
        for (k, view) in views.iter().enumerate() {
            if now < next[k] {
                continue;
            }
            next[k] += period_ns;
            frames[k] += 1;
            let mut markers = Vec::with_capacity(robots.len());
            for (id, r) in robots.iter().enumerate() {
                if !r.visible_at(now) || !view.sees(r.x, r.y) {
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
                pending[k].push_back((
                    now + latency,
                    Detection {
                        frame: frames[k],
                        session: None,
                        capture_ns: settings.capture_stamps.then_some(view.stamp(now)),
                        markers,
                        pixels: Vec::new(),
                    }
                    .encode(),
                ));
            }
        }
        for (view, queue) in views.iter().zip(&mut pending) {
            while queue.front().is_some_and(|(due, _)| *due <= now) {
                if let Some((_, bytes)) = queue.pop_front() {
                    // The bridge may not be up yet or may have died: a camera keeps sending.
                    let _ = socket.send_to(&bytes, &view.to);
                }
            }
        }
        let wake = pending
            .iter()
            .filter_map(|q| q.front().map(|(d, _)| *d))
            .chain(next.iter().copied())
            .chain([next_truth])
            .min()
            .unwrap_or(next_truth);
        let now = now_ns();
        if wake > now {
            std::thread::sleep(Duration::from_nanos((wake - now).min(20_000_000)));
        }
    }
    truth.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_parse_and_see_their_part_of_the_floor() {
        let all = View::parse("127.0.0.1:5600").unwrap();
        assert!(all.sees(-5.0, 99.0));
        let right = View::parse("127.0.0.1:5601@0.7,0,1.5,1.25").unwrap();
        assert_eq!(
            (right.to.as_str(), right.clock_offset_ns),
            ("127.0.0.1:5601", 0)
        );
        let ahead = View::parse("127.0.0.1:5601@0.7,0,1.5,1.25;clock=-2.5;phase=0.5").unwrap();
        assert_eq!((ahead.clock_offset_ns, ahead.phase), (-2_500_000_000, 0.5));
        assert_eq!(ahead.stamp(3_000_000_000), 500_000_000);
        assert_eq!(View::parse("a;phase=0.25").unwrap().sees, None);
        for bad in [
            "",
            "@0,0,1,1",
            "a@0,0,1",
            "a@1,0,0,1",
            "a@0,0,1,x",
            "a@0,0,NaN,1",
            "a@0,0,1,1;clock=x",
            "a@0,0,1,1;clock=1e9",
            "a;phase=1",
            "a;phase=-0.1",
            "a;colour=red",
        ] {
            assert!(View::parse(bad).is_err(), "{bad}");
        }
    }
}
