//! Simulated e-pucks behind the serial protocols (advanced sercom, e-puck1 and e-puck2 over
//! Bluetooth), each on a pseudo-terminal: the driver opens the slave side like a bound
//! `/dev/rfcommN`, the robot answers on the master side, byte for byte as the firmware does.

use super::epuck::{SPEED_LIMIT, World};
use super::faults::Fault;
use bus::now_ns;
use robot_driver::sercom::{self, Op};
use robot_driver::wifi::{self, Sensors};
use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::os::fd::FromRawFd;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Which sercom dialect a simulated robot speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dialect {
    /// e-puck1: negated-letter commands only.
    Epuck1,
    /// e-puck2: also 0xF7 / 0xF8.
    Epuck2,
}

/// Opens a PTY pair in raw mode; returns the master and the slave's path.
fn pty() -> std::io::Result<(File, String)> {
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty writes two fds; the name/termios/winsize pointers may be null.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: slave is a valid tty fd; termios is plain data filled by tcgetattr.
    let name = unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        libc::tcgetattr(slave, &mut t);
        libc::cfmakeraw(&mut t);
        libc::tcsetattr(slave, libc::TCSANOW, &t);
        let p = libc::ttyname(slave);
        if p.is_null() {
            return Err(std::io::Error::last_os_error());
        }
        std::ffi::CStr::from_ptr(p).to_string_lossy().into_owned()
    };
    // The slave fd stays open for the arena's lifetime, so the master never sees a hang-up when
    // the driver closes and reopens the device.
    // SAFETY: master is a valid fd owned from here on.
    Ok((unsafe { File::from_raw_fd(master) }, name))
}

/// Serves robot `id` on a new PTY; returns the device path for the fleet file.
pub fn serve(
    id: usize,
    dialect: Dialect,
    fault: Fault,
    world: Arc<Mutex<World>>,
    wire: Arc<Mutex<BufWriter<File>>>,
) -> std::io::Result<String> {
    let (master, device) = pty()?;
    std::thread::spawn(move || {
        let _ = talk(id, dialect, fault, master, &world, &wire);
    });
    Ok(device)
}

fn lock(world: &Mutex<World>) -> std::sync::MutexGuard<'_, World> {
    world.lock().unwrap_or_else(|e| e.into_inner())
}

fn set_speed(
    id: usize,
    left: i16,
    right: i16,
    world: &Mutex<World>,
    wire: &Mutex<BufWriter<File>>,
) -> std::io::Result<()> {
    let (left, right) = (
        left.clamp(-SPEED_LIMIT, SPEED_LIMIT),
        right.clamp(-SPEED_LIMIT, SPEED_LIMIT),
    );
    {
        let mut w = lock(world);
        w.robots[id].left = left;
        w.robots[id].right = right;
    }
    let mut log = wire.lock().unwrap_or_else(|e| e.into_inner());
    writeln!(log, "{},{id},{left},{right}", now_ns())?;
    log.flush()
}

fn sensors(id: usize, world: &Mutex<World>) -> Sensors {
    let r = lock(world).robots[id];
    let wrap = |x: f64| (x.round() as i64 as u16) as i16;
    Sensors {
        steps_left: wrap(r.steps.0),
        steps_right: wrap(r.steps.1),
        battery_raw: r.battery_raw,
    }
}

fn ascii(
    id: usize,
    line: &str,
    world: &Mutex<World>,
    wire: &Mutex<BufWriter<File>>,
) -> std::io::Result<String> {
    let mut parts = line.trim().split(',');
    let cmd = parts.next().unwrap_or("").to_ascii_uppercase();
    Ok(match cmd.as_str() {
        "" => String::new(),
        "V" => "v,Version 1.2.2 (Perimeter simulated e-puck)\r\nHW version: 1.3\r\n".into(),
        "S" => {
            set_speed(id, 0, 0, world, wire)?;
            "s\r\n".into()
        }
        "D" => {
            let v: Vec<i16> = parts.filter_map(|x| x.trim().parse().ok()).collect();
            match v[..] {
                [l, r] => {
                    set_speed(id, l, r, world, wire)?;
                    "d\r\n".into()
                }
                _ => "z,Command not found\r\n".into(),
            }
        }
        "Q" => {
            let s = sensors(id, world);
            format!("q,{},{}\r\n", s.steps_left, s.steps_right)
        }
        _ => "z,Command not found\r\n".into(),
    })
}

fn talk(
    id: usize,
    dialect: Dialect,
    mut fault: Fault,
    mut port: File,
    world: &Mutex<World>,
    wire: &Mutex<BufWriter<File>>,
) -> std::io::Result<()> {
    port.write_all(b"\x0c\x07WELCOME to the SerCom protocol on e-Puck\r\nthe EPFL education robot type \"H\" for help\r\n")?;
    let mut buf: Vec<u8> = Vec::new();
    let mut chunk = [0u8; 512];
    loop {
        let n = port.read(&mut chunk)?;
        if n == 0 {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        }
        if !lock(world).robots[id].answers_at(now_ns()) {
            // Out of reach: whatever the driver sends is never heard.
            continue;
        }
        buf.extend_from_slice(&chunk[..n]);
        while let Some(&first) = buf.first() {
            if first == 0x00 {
                buf.remove(0);
            } else if first >= 0x80 {
                let Some((ops, used)) = sercom::parse_chain(&buf) else {
                    break;
                };
                buf.drain(..used);
                let mut reply = Vec::new();
                for op in ops {
                    match (op, dialect) {
                        (Op::SetSpeed(l, r), _) | (Op::SetActuators(l, r), Dialect::Epuck2) => {
                            set_speed(id, l, r, world, wire)?
                        }
                        (Op::GetSteps, _) => {
                            let s = sensors(id, world);
                            reply.extend_from_slice(&s.steps_left.to_le_bytes());
                            reply.extend_from_slice(&s.steps_right.to_le_bytes());
                        }
                        (Op::GetBattery, _) => {
                            reply.extend_from_slice(&sensors(id, world).battery_raw.to_le_bytes())
                        }
                        (Op::GetSensors, Dialect::Epuck2) => reply.extend_from_slice(
                            &wifi::encode_sensors(&sensors(id, world))[..sercom::EPUCK2_REPLY],
                        ),
                        _ => {}
                    }
                }
                let turning = {
                    let r = lock(world).robots[id];
                    (r.left, r.right) != (0, 0)
                };
                match fault.next_command(now_ns(), turning) {
                    super::faults::Action::None => port.write_all(&reply)?,
                    // A radio drop-out: the robot hears nothing for a while, answers nothing.
                    super::faults::Action::Drop => {
                        std::thread::sleep(Duration::from_millis(1500));
                        buf.clear();
                    }
                    super::faults::Action::Stall(ms) => {
                        std::thread::sleep(Duration::from_millis(ms));
                        port.write_all(&reply)?;
                    }
                    super::faults::Action::Block(ms) => {
                        super::epuck::block(world, id, ms);
                        port.write_all(&reply)?;
                    }
                    // One byte short: the driver times out mid-reply and must resynchronise.
                    super::faults::Action::Corrupt => {
                        port.write_all(&reply[..reply.len().saturating_sub(1)])?
                    }
                    a => {
                        if super::epuck::befall(world, id, a) {
                            buf.clear();
                            break;
                        }
                        port.write_all(&reply)?;
                    }
                }
            } else {
                let Some(end) = buf.iter().position(|&b| b == b'\r' || b == b'\n') else {
                    break;
                };
                let line: Vec<u8> = buf.drain(..=end).collect();
                let answer = ascii(
                    id,
                    &String::from_utf8_lossy(&line[..line.len() - 1]),
                    world,
                    wire,
                )?;
                port.write_all(answer.as_bytes())?;
            }
        }
    }
}
