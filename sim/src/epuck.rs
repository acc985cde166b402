//! Simulated e-puck2 robots behind the WiFi protocol.

use super::faults::{Action, Fault};
use bus::now_ns;
use robot_driver::wifi::{self, Command, REQUEST_SENSORS, Sensors};
use std::io::{BufWriter, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tracker::control::DiffDrive;

/// The e-puck's speed limit (steps/s); faster commands are clamped, as the firmware does.
pub const SPEED_LIMIT: i16 = 1000;

/// One robot's true state.
#[derive(Debug, Clone, Copy)]
pub struct Robot {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad).
    pub theta: f64,
    /// Wheel speeds being executed (steps/s).
    pub left: i16,
    /// Wheel speeds being executed (steps/s).
    pub right: i16,
    /// Step counters (fractional, wrapped to i16 on the wire).
    pub steps: (f64, f64),
    /// The wheels do not turn before this monotonic time (ns): the `block` fault.
    pub blocked_until_ns: u64,
    /// The camera does not see it before this monotonic time (ns): the `hide` fault.
    pub hidden_until_ns: u64,
    /// Its radio answers nothing any more: the `power-off` and `link-down` faults...
    pub radio_dead: bool,
    /// ... or until this monotonic time (ns): a `power-off` with a duration (a reboot).
    pub radio_back_ns: Option<u64>,
    /// Battery reading, raw (the e-puck2's scale: about 819 per volt, 3300 ≈ 4.0 V).
    pub battery_raw: u16,
}

/// A full battery on the e-puck2's raw scale.
pub const FULL_BATTERY: u16 = 3300;
/// The low-battery threshold `lab run` writes into the simulated fleet's file: about 3.48 V,
/// a little above the 3.4 V at which an e-puck's battery is flat.
pub const LOW_BATTERY: u16 = 2850;

impl Robot {
    /// Whether the camera sees it at monotonic `now`.
    pub fn visible_at(&self, now: u64) -> bool {
        now >= self.hidden_until_ns
    }

    /// Whether its radio answers at monotonic `now`.
    pub fn answers_at(&self, now: u64) -> bool {
        !self.radio_dead || self.radio_back_ns.is_some_and(|b| now >= b)
    }
}

/// The e-puck's body radius (m): two robots closer than twice this touch.
pub const BODY_RADIUS: f64 = 0.035;

/// Robots pushing into each other, as the arena resolves them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Contacts {
    /// Times two robots came into contact (a pair already touching is not counted again).
    pub events: u64,
    /// Deepest overlap of two bodies before it was resolved (m).
    pub deepest: f64,
}

/// Every robot of the arena.
#[derive(Debug)]
pub struct World {
    /// Robots by id.
    pub robots: Vec<Robot>,
    /// Their wheels: the e-puck's, or another differential drive's in the e-puck's units.
    pub drive: DiffDrive,
    /// Their body radius (m; the e-puck's unless the scenario's robots are others).
    pub body_radius: f64,
    /// Robot–robot contacts so far.
    pub contacts: Contacts,
    /// Pairs (i < j) touching after the last step.
    touching: Vec<(usize, usize)>,
}

impl World {
    /// Robots at rest at the given poses, on wheels `drive`.
    pub fn new(poses: &[[f64; 3]], drive: DiffDrive) -> World {
        World {
            drive,
            body_radius: BODY_RADIUS,
            robots: poses
                .iter()
                .map(|&[x, y, theta]| Robot {
                    x,
                    y,
                    theta,
                    left: 0,
                    right: 0,
                    steps: (0.0, 0.0),
                    blocked_until_ns: 0,
                    hidden_until_ns: 0,
                    radio_dead: false,
                    radio_back_ns: None,
                    battery_raw: FULL_BATTERY,
                })
                .collect(),
            contacts: Contacts::default(),
            touching: Vec::new(),
        }
    }

    /// Advances every robot by `dt` seconds of differential-drive motion (exact arcs), ending
    /// at monotonic time `now_ns`; blocked robots stay where they are.
    pub fn step(&mut self, dt: f64, now_ns: u64) {
        let (mps, axle) = (self.drive.metres_per_step(), self.drive.axle);
        for r in self
            .robots
            .iter_mut()
            .filter(|r| now_ns >= r.blocked_until_ns)
        {
            let (vl, vr) = (r.left as f64 * mps, r.right as f64 * mps);
            let (v, w) = ((vl + vr) / 2.0, (vr - vl) / axle);
            if w.abs() < 1e-12 {
                r.x += v * dt * r.theta.cos();
                r.y += v * dt * r.theta.sin();
            } else {
                let th = r.theta + w * dt;
                r.x += v / w * (th.sin() - r.theta.sin());
                r.y -= v / w * (th.cos() - r.theta.cos());
                r.theta = th;
            }
            r.theta = r.theta.rem_euclid(std::f64::consts::TAU);
            r.steps.0 += r.left as f64 * dt;
            r.steps.1 += r.right as f64 * dt;
        }
        self.collide(now_ns);
    }

    /// Bodies are rigid: two robots that overlap are pushed apart equally along the line
    /// between their centres (their wheels slip: the step counters do not see it), and each
    /// new contact is counted. A blocked robot is stuck against something: it does not give
    /// way, the other takes the whole push.
    fn collide(&mut self, now_ns: u64) {
        let mut touching = Vec::new();
        let n = self.robots.len();
        for i in 0..n {
            for j in i + 1..n {
                let (a, b) = (self.robots[i], self.robots[j]);
                let (dx, dy) = (b.x - a.x, b.y - a.y);
                let d = dx.hypot(dy);
                let overlap = 2.0 * self.body_radius - d;
                if overlap < 0.0 {
                    continue;
                }
                touching.push((i, j));
                if !self.touching.contains(&(i, j)) {
                    self.contacts.events += 1;
                }
                self.contacts.deepest = self.contacts.deepest.max(overlap);
                // Coincident centres separate along x.
                let (ux, uy) = if d > 1e-12 {
                    (dx / d, dy / d)
                } else {
                    (1.0, 0.0)
                };
                let stuck = |r: &Robot| now_ns < r.blocked_until_ns;
                let (si, sj) = (stuck(&a), stuck(&b));
                let (pi, pj) = match (si, sj) {
                    (true, false) => (0.0, overlap),
                    (false, true) => (overlap, 0.0),
                    _ => (overlap / 2.0, overlap / 2.0),
                };
                self.robots[i].x -= ux * pi;
                self.robots[i].y -= uy * pi;
                self.robots[j].x += ux * pj;
                self.robots[j].y += uy * pj;
            }
        }
        self.touching = touching;
    }
}

fn lock(world: &Mutex<World>) -> std::sync::MutexGuard<'_, World> {
    world.lock().unwrap_or_else(|e| e.into_inner())
}

/// Blocks robot `id`'s wheels for `ms` from now (the `block` fault).
pub fn block(world: &Mutex<World>, id: usize, ms: u64) {
    if let Some(r) = lock(world).robots.get_mut(id) {
        r.blocked_until_ns = now_ns() + ms * 1_000_000;
    }
}

/// Applies a fault that changes the robot rather than one exchange (power, radio, camera,
/// battery); true when the robot answers no more.
pub fn befall(world: &Mutex<World>, id: usize, action: Action) -> bool {
    let mut w = lock(world);
    let Some(r) = w.robots.get_mut(id) else {
        return false;
    };
    match action {
        Action::PowerOff(ms) => {
            (r.left, r.right) = (0, 0);
            r.radio_dead = true;
            r.radio_back_ns = ms.map(|ms| now_ns() + ms * 1_000_000);
        }
        Action::LinkDown => {
            r.radio_dead = true;
            r.radio_back_ns = None;
        }
        Action::Hide(ms) => r.hidden_until_ns = now_ns() + ms * 1_000_000,
        Action::Battery(raw) => r.battery_raw = raw,
        _ => {}
    }
    r.radio_dead
}

fn radio_dead(world: &Mutex<World>, id: usize) -> bool {
    lock(world)
        .robots
        .get(id)
        .is_some_and(|r| !r.answers_at(now_ns()))
}

/// Physics at 200 Hz in its own thread.
pub fn spawn_physics(world: Arc<Mutex<World>>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut last = now_ns();
        while !bus::signals::requested() {
            std::thread::sleep(Duration::from_millis(5));
            let now = now_ns();
            lock(&world).step((now - last) as f64 * 1e-9, now);
            last = now;
        }
    })
}

/// Serves robot `id` on an ephemeral loopback port; returns "127.0.0.1:port".
pub fn serve(
    id: usize,
    fault: Fault,
    world: Arc<Mutex<World>>,
    wire: Arc<Mutex<BufWriter<std::fs::File>>>,
) -> std::io::Result<String> {
    let listener = TcpListener::bind("127.0.0.1:0")?;
    let address = listener.local_addr()?.to_string();
    std::thread::spawn(move || {
        let mut fault = fault;
        for stream in listener.incoming().flatten() {
            // A dead radio accepts nothing: the connection is dropped at once.
            if radio_dead(&world, id) {
                continue;
            }
            // One client at a time, like the robot's TCP server.
            let _ = talk(id, stream, &mut fault, &world, &wire);
        }
    });
    Ok(address)
}

fn talk(
    id: usize,
    mut stream: TcpStream,
    fault: &mut Fault,
    world: &Mutex<World>,
    wire: &Mutex<BufWriter<std::fs::File>>,
) -> std::io::Result<()> {
    stream.set_nodelay(true)?;
    let mut packet = [0u8; wifi::COMMAND_LEN];
    loop {
        stream.read_exact(&mut packet)?;
        let Some(cmd) = Command::decode(&packet) else {
            // Not a 0x80 packet: the stream is out of step; the firmware would misread it too.
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                "not a 0x80 packet",
            ));
        };
        let (left, right) = (
            cmd.left.clamp(-SPEED_LIMIT, SPEED_LIMIT),
            cmd.right.clamp(-SPEED_LIMIT, SPEED_LIMIT),
        );
        let (steps, battery_raw) = {
            let mut w = lock(world);
            let r = &mut w.robots[id];
            r.left = left;
            r.right = right;
            (r.steps, r.battery_raw)
        };
        {
            let mut log = wire.lock().unwrap_or_else(|e| e.into_inner());
            writeln!(log, "{},{id},{left},{right}", now_ns())?;
            log.flush()?;
        }
        match fault.next_command(now_ns(), (left, right) != (0, 0)) {
            Action::None => {}
            // The robot goes away: connection closed, the driver must reconnect.
            Action::Drop => return Ok(()),
            Action::Stall(ms) => std::thread::sleep(Duration::from_millis(ms)),
            Action::Block(ms) => block(world, id, ms),
            a @ (Action::PowerOff(_) | Action::LinkDown | Action::Hide(_) | Action::Battery(_)) => {
                if befall(world, id, a) {
                    return Ok(());
                }
            }
            // A header no reply has: the driver must notice it is out of step.
            Action::Corrupt => {
                stream.write_all(&[0x7F])?;
                continue;
            }
        }
        if cmd.request & REQUEST_SENSORS != 0 {
            let wrap = |x: f64| (x.round() as i64 as u16) as i16;
            let s = Sensors {
                steps_left: wrap(steps.0),
                steps_right: wrap(steps.1),
                battery_raw,
            };
            let mut reply = vec![0x02];
            reply.extend_from_slice(&wifi::encode_sensors(&s));
            stream.write_all(&reply)?;
        } else {
            stream.write_all(&[0x03])?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tracker::control::EPUCK;

    #[test]
    fn robots_driving_into_each_other_touch_but_never_overlap() {
        // Head on, 20 cm apart, both at 500 steps/s (~6.4 cm/s).
        let mut w = World::new(&[[0.0, 0.0, 0.0], [0.2, 0.0, std::f64::consts::PI]], EPUCK);
        for r in &mut w.robots {
            (r.left, r.right) = (500, 500);
        }
        for _ in 0..1000 {
            w.step(0.005, 0);
            let d = (w.robots[1].x - w.robots[0].x).hypot(w.robots[1].y - w.robots[0].y);
            assert!(d >= 2.0 * BODY_RADIUS - 1e-9, "{d}");
        }
        // They met once and stayed in contact; each push is one step's travel at most.
        assert_eq!(w.contacts.events, 1);
        assert!(w.contacts.deepest > 0.0 && w.contacts.deepest < 2.0 * 0.07 * 0.005);
        // The wheels slipped: odometry still counts every commanded step.
        assert!((w.robots[0].steps.0 - 500.0 * 5.0).abs() < 1e-6);
    }

    #[test]
    fn a_blocked_robot_does_not_give_way() {
        let mut w = World::new(&[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]], EPUCK);
        w.robots[1].blocked_until_ns = u64::MAX;
        (w.robots[0].left, w.robots[0].right) = (500, 500);
        for k in 0..1000 {
            w.step(0.005, k);
        }
        assert_eq!((w.robots[1].x, w.robots[1].y), (0.1, 0.0));
        assert!((w.robots[1].x - w.robots[0].x - 2.0 * BODY_RADIUS).abs() < 1e-9);
    }
}
