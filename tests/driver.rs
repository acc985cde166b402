//! `robot_driver` against the simulated robots of `lab arena`, every protocol: the test plays
//! the trackers on the bus and reads what reached each robot from the arena's wire log.

use bus::{Bus, LinkStatus, Topic, WheelCommand, now_ns};
use e2e::{bin, scratch};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const MS: u64 = 1_000_000;

struct Rig {
    arena: Child,
    driver: Child,
    dir: PathBuf,
    bus: Bus,
    commands: Vec<bus::Publisher<WheelCommand>>,
    sequence: u64,
    namespace: String,
}

impl Rig {
    /// Arena with robots 0 = e-puck1 BT, 1 = e-puck2 BT (both on PTYs), 2 = e-puck2 WiFi, the
    /// given faults, and a driver on its fleet, logging to `driver.log`.
    fn start(test: &str, faults: &[&str]) -> Rig {
        Rig::start_with(test, faults, |dir| {
            std::fs::File::create(dir.join("driver.log"))
                .unwrap()
                .into()
        })
    }

    /// The same, with the driver's stderr made by `stderr` from the scratch directory.
    fn start_with(test: &str, faults: &[&str], stderr: impl FnOnce(&Path) -> Stdio) -> Rig {
        let dir = scratch(test);
        let ns = format!("e2e-{}-{test}", std::process::id());
        let mut args = vec![
            "arena".to_string(),
            "--robots".into(),
            "0.2,0.2,0;0.5,0.2,0;0.8,0.2,0".into(),
            "--camera-to".into(),
            "127.0.0.1:9".into(),
            "--protocols".into(),
            "0=epuck1-bt,1=epuck2-bt".into(),
            "--log-dir".into(),
            dir.to_string_lossy().into_owned(),
        ];
        for f in faults {
            args.extend(["--fault".to_string(), f.to_string()]);
        }
        let (arena, json) = e2e::arena(&args[1..]);
        let mut fleet = String::new();
        for r in json["robots"].as_array().unwrap() {
            let (key, value) = match r["device"].as_str() {
                Some(d) => ("device", d.to_string()),
                None => ("address", r["address"].as_str().unwrap().to_string()),
            };
            fleet.push_str(&format!(
                "[[robot]]\nid = {}\nprotocol = {}\n{key} = \"{value}\"\n",
                r["id"], r["protocol"]
            ));
        }
        std::fs::write(dir.join("fleet.toml"), fleet).unwrap();
        let driver = Command::new(bin("robot_driver"))
            .args([
                "run",
                "--fleet",
                dir.join("fleet.toml").to_str().unwrap(),
                "--namespace",
                &ns,
            ])
            .stderr(stderr(&dir))
            .spawn()
            .unwrap();
        let bus = Bus::new(&ns, "test-trackers").unwrap();
        let commands = (0..3)
            .map(|id| bus.publisher::<WheelCommand>(Topic::Command(id)).unwrap())
            .collect();
        Rig {
            arena,
            driver,
            dir,
            bus,
            commands,
            sequence: 0,
            namespace: ns,
        }
    }

    /// Publishes (left, right) to every robot, with fresh stamps, at 30 Hz for `seconds`.
    fn drive(&mut self, left: i32, right: i32, seconds: f64) -> u64 {
        let end = Instant::now() + Duration::from_secs_f64(seconds);
        let mut last = 0;
        while Instant::now() < end {
            self.sequence += 1;
            let now = now_ns();
            for (id, p) in self.commands.iter().enumerate() {
                let c = WheelCommand {
                    sequence: self.sequence,
                    robot_id: id as u32,
                    left,
                    right,
                    capture_ns: now,
                    tracker_receive_ns: now,
                    tracker_publish_ns: now,
                    ..Default::default()
                };
                p.send(c).unwrap();
            }
            last = now;
            std::thread::sleep(Duration::from_millis(33));
        }
        last
    }

    fn wire(&self) -> Vec<(u64, u32, i32, i32)> {
        wire(&self.dir)
    }

    fn stop(self) -> (PathBuf, std::process::ExitStatus) {
        let Rig {
            mut arena,
            mut driver,
            dir,
            bus,
            commands,
            namespace,
            ..
        } = self;
        // SAFETY: signalling our own child.
        unsafe { libc::kill(driver.id() as i32, libc::SIGTERM) };
        let status = driver.wait().unwrap();
        std::thread::sleep(Duration::from_millis(100));
        let _ = arena.kill();
        let _ = arena.wait();
        drop((commands, bus));
        bus::ports::remove_namespace(&namespace).unwrap();
        (dir, status)
    }
}

fn wire(dir: &Path) -> Vec<(u64, u32, i32, i32)> {
    e2e::wire_log(dir)
}

#[test]
fn every_protocol_carries_commands_and_shutdown_leaves_stops() {
    let mut rig = Rig::start("driver-protocols", &[]);
    rig.drive(300, -200, 2.0);
    let log = rig.wire();
    for r in 0..3 {
        assert!(
            log.iter().any(|w| w.1 == r && w.2 == 300 && w.3 == -200),
            "robot {r} never got (300, -200): {:?}",
            log.iter().rfind(|w| w.1 == r)
        );
    }
    let (dir, status) = rig.stop();
    assert!(status.success());
    for r in 0..3 {
        let last = wire(&dir).into_iter().rev().find(|w| w.1 == r).unwrap();
        assert_eq!(
            (last.2, last.3),
            (0, 0),
            "robot {r}'s last command is not a stop"
        );
    }
    // The serial robots were handshaken (version query) before any command.
    let log = std::fs::read_to_string(dir.join("driver.log")).unwrap();
    assert_eq!(
        log.matches("Perimeter simulated e-puck").count(),
        2,
        "{log}"
    );
}

#[test]
fn stale_commands_stop_the_robots_within_cmd_timeout() {
    let mut rig = Rig::start("driver-stale", &[]);
    let last = rig.drive(400, 400, 1.5);
    std::thread::sleep(Duration::from_millis(600));
    let log = rig.wire();
    for r in 0..3 {
        let stop = log
            .iter()
            .find(|w| w.1 == r && w.0 > last && w.2 == 0 && w.3 == 0)
            .map(|w| w.0);
        let stop = stop.unwrap_or_else(|| panic!("robot {r} was not stopped"));
        // cmd_timeout 200 ms, + 50 ms allowance (watchdog tick, write).
        assert!(
            stop - last <= 250 * MS,
            "robot {r} stopped {} ms after the last command",
            (stop - last) / MS
        );
        assert!(
            stop - last >= 190 * MS,
            "robot {r} stopped too early ({} ms)",
            (stop - last) / MS
        );
    }
    rig.stop();
}

#[test]
fn a_closed_stderr_neither_ends_the_driver_nor_leaves_robots_moving() {
    // stderr is a pipe nobody reads: every line the driver logs (handshakes, stale stops)
    // fails with EPIPE, which must not panic it (serial robots would keep driving).
    let mut rig = Rig::start_with("driver-closed-stderr", &[], |_| Stdio::piped());
    drop(rig.driver.stderr.take());
    let last = rig.drive(300, -200, 1.5);
    std::thread::sleep(Duration::from_millis(600));
    assert!(
        rig.driver.try_wait().unwrap().is_none(),
        "the driver exited"
    );
    let log = rig.wire();
    for r in 0..3 {
        assert!(
            log.iter().any(|w| w.1 == r && w.2 == 300 && w.3 == -200),
            "robot {r} never got (300, -200)"
        );
        assert!(
            log.iter()
                .any(|w| w.1 == r && w.0 > last && (w.2, w.3) == (0, 0)),
            "robot {r} was not stopped after the commands went stale"
        );
    }
    let (_, status) = rig.stop();
    assert!(status.success(), "{status:?}");
}

#[test]
fn dropped_links_reconnect_within_two_seconds() {
    // Robot 2 (TCP) closes its connection after 30 commands; robot 0 (serial) goes silent for
    // 1.5 s after 30; robot 1 answers one reply short at command 30.
    let mut rig = Rig::start(
        "driver-reconnect",
        &["2:drop-after=30", "0:drop-after=30", "1:corrupt=30"],
    );
    let links = rig.bus.subscriber::<LinkStatus>(Topic::Link).unwrap();
    let mut alternate = 0;
    let end = Instant::now() + Duration::from_secs(6);
    while Instant::now() < end {
        alternate += 1;
        let v = if alternate % 2 == 0 { 250 } else { 260 };
        rig.drive(v, v, 0.1);
    }
    let log = rig.wire();
    for r in 0..3 {
        let times: Vec<u64> = log.iter().filter(|w| w.1 == r).map(|w| w.0).collect();
        assert!(times.len() > 60, "robot {r}: only {} packets", times.len());
        let gap = times.windows(2).map(|w| w[1] - w[0]).max().unwrap();
        assert!(
            gap <= 2_000 * MS,
            "robot {r}: link down for {} ms",
            gap / MS
        );
        assert!(
            *times.last().unwrap() > now_ns() - 500 * MS,
            "robot {r} no longer receives commands"
        );
    }
    let mut statuses = Vec::new();
    links.all(&mut statuses).unwrap();
    for r in [0u32, 1, 2] {
        let s = statuses.iter().rev().find(|s| s.robot_id == r).unwrap();
        assert!(s.reconnects >= 1 && s.errors >= 1, "robot {r}: {s:?}");
    }
    rig.stop();
}

#[test]
fn the_estop_latches_until_cleared() {
    let mut rig = Rig::start("driver-estop", &[]);
    rig.drive(300, 300, 1.0);
    // The operator's command, as a separate process.
    let ns = rig.namespace.clone();
    let estop = |clear: bool| {
        let mut cmd = Command::new(bin("lab"));
        cmd.args(["estop", "--namespace", &ns]);
        if clear {
            cmd.arg("--clear");
        }
        cmd.spawn().unwrap()
    };
    let latched = now_ns();
    let mut latch = estop(false);
    rig.drive(300, 300, 1.5);
    assert!(latch.wait().unwrap().success());
    let log = rig.wire();
    for r in 0..3 {
        let after: Vec<_> = log
            .iter()
            .filter(|w| w.1 == r && w.0 > latched + 150 * MS)
            .collect();
        assert!(
            !after.is_empty() && after.iter().all(|w| w.2 == 0 && w.3 == 0),
            "robot {r} moved during the e-stop"
        );
    }
    let cleared = now_ns();
    let mut clear = estop(true);
    rig.drive(300, 300, 1.0);
    assert!(clear.wait().unwrap().success());
    let log = rig.wire();
    for r in 0..3 {
        assert!(
            log.iter().any(|w| w.1 == r && w.0 > cleared && w.2 == 300),
            "robot {r} did not resume after the clear"
        );
    }
    rig.stop();
}

#[test]
fn an_estop_with_no_driver_running_says_it_stopped_nothing() {
    let ns = format!("e2e-{}-estop-nobody", std::process::id());
    let out = Command::new(bin("lab"))
        .args(["estop", "--namespace", &ns])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "no robot_driver runs in namespace {ns}: the e-stop reached no robot"
        )),
        "{stderr}"
    );
    assert!(!String::from_utf8_lossy(&out.stdout).contains("LATCHED"));
    bus::ports::remove_namespace(&ns).unwrap();
}

#[test]
fn probe_reports_every_robot_and_fails_on_an_unreachable_one() {
    let rig = Rig::start("driver-probe", &[]);
    let fleet = rig.dir.join("fleet.toml");
    // The running driver holds the links; probe a copy of the fleet against the same robots
    // once it is gone.
    let (dir, _) = rig.stop();
    let args: Vec<String> = [
        "--robots",
        "0.2,0.2,0;0.5,0.2,0",
        "--camera-to",
        "127.0.0.1:9",
        "--protocols",
        "0=epuck1-bt",
        "--log-dir",
        dir.to_str().unwrap(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let (mut arena, json) = e2e::arena(&args);
    let r = &json["robots"];
    let text = format!(
        "[[robot]]\nid = 0\nprotocol = \"epuck1-bt\"\ndevice = \"{}\"\n[[robot]]\nid = 1\nprotocol = \"epuck2-wifi\"\naddress = \"{}\"\n",
        r[0]["device"].as_str().unwrap(),
        r[1]["address"].as_str().unwrap()
    );
    std::fs::write(&fleet, &text).unwrap();
    let out = Command::new(bin("robot_driver"))
        .args(["probe", "--fleet", fleet.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("Version 1.2.2")
            && stdout.contains("battery raw 3300")
            && stdout.contains("rtt"),
        "{stdout}"
    );
    // A robot nobody listens for.
    std::fs::write(
        &fleet,
        format!("{text}[[robot]]\nid = 2\nprotocol = \"epuck2-wifi\"\naddress = \"127.0.0.1:1\"\n"),
    )
    .unwrap();
    let out = Command::new(bin("robot_driver"))
        .args(["probe", "--fleet", fleet.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stdout).contains("UNREACHABLE"));
    let _ = arena.kill();
    let _ = arena.wait();
}
