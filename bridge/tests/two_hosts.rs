//! Two "hosts" as two bus namespaces on this machine, each with its own `perimeter_bridge` over
//! loopback Zenoh: the control host (camera, planner, trackers) exports poses, the plan, the
//! commands and camera images; the driver host imports them. A plan published before the driver host's
//! bridge starts reaches it; samples cross bit for bit; garbage on the keys is refused and
//! never published; killing the control host's bridge makes the driver host's send every robot
//! it commanded a stop within half a second. The driver "host" runs on a clock 1000 s ahead
//! (`PERIMETER_CLOCK_OFFSET_NS`, as a machine booted earlier): the stamps that reach its bus
//! must be on its clock. A partition (the control host's bridge frozen past the deadline)
//! stops the driver host's robots and holds them — their commands not forwarded, their link
//! status not sent back — until the plan says something new of them.

mod common;

use bridge::wire;
use bridge::zenoh::{self, Wait};
use bus::image::ImageHeader;
use bus::{
    Assignment, Bus, LinkState, LinkStatus, Mode, PlanHeader, PlanSegment, PoseFrame, WheelCommand,
};
use std::io::BufRead;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A running bridge, killed if the test ends first (a failed assertion must not leave it).
struct Running(Option<Child>);

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// How far the driver host's clock is ahead of the control host's (ns).
const AHEAD_NS: u64 = 1_000_000_000_000;

/// A bridge with its clock `offset_ns` ahead and its stderr lines on a channel; returns once
/// it says it is ready.
fn bridge(args: &[&str], offset_ns: u64) -> (Running, Receiver<String>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_perimeter_bridge"))
        .args(args)
        .env(bus::clock::OFFSET_VAR, offset_ns.to_string())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            eprintln!("  {line}");
            let _ = tx.send(line);
        }
    });
    let running = Running(Some(child));
    wait_for(&rx, "ready", Duration::from_secs(20));
    (running, rx)
}

fn wait_for(rx: &Receiver<String>, text: &str, within: Duration) -> String {
    let end = Instant::now() + within;
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        match rx.recv_timeout(left) {
            Ok(line) if line.contains(text) => return line,
            Ok(_) => {}
            Err(_) => break,
        }
    }
    panic!("no line with {text:?} within {within:?}");
}

/// SIGTERM and its last line.
fn stop(mut running: Running, rx: &Receiver<String>) -> String {
    let mut child = running.0.take().unwrap();
    // SAFETY: plain kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let line = wait_for(rx, "stopped:", Duration::from_secs(10));
    assert!(child.wait().unwrap().success());
    line
}

/// Removes the namespaces when dropped: declared first, it goes after every port.
struct Namespaces(Vec<String>);

impl Drop for Namespaces {
    fn drop(&mut self) {
        for ns in &self.0 {
            let _ = bus::ports::remove_namespace(ns);
        }
    }
}

#[test]
fn two_hosts_forward_keep_the_plan_refuse_garbage_and_stop_on_a_lost_link() {
    let pid = std::process::id();
    let (control_ns, driver_ns, lab) = (
        format!("zctl{pid}"),
        format!("zdrv{pid}"),
        format!("lab{pid}"),
    );
    let _cleanup = Namespaces(vec![control_ns.clone(), driver_ns.clone()]);
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");

    // The control host: a plan on its bus before any bridge runs.
    let control = Bus::new(&control_ns, "control-test").unwrap();
    let plan_pub = control.plan_publisher().unwrap();
    let head = PlanHeader {
        plan_id: 77,
        start_ns: bus::now_ns() + 3_000_000_000,
        segment_count: 3,
        speed: 0.06,
        ..PlanHeader::default()
    };
    let segments: Vec<PlanSegment> = (0..3)
        .map(|i| PlanSegment {
            t0: i as f64 * 1.5,
            duration: 1.5,
            ..PlanSegment::default()
        })
        .collect();
    plan_pub.send(&head, &segments).unwrap();
    let poses_pub = control.publisher::<PoseFrame>(bus::Topic::Poses).unwrap();
    let command_pub = control
        .publisher::<WheelCommand>(bus::Topic::Command(0))
        .unwrap();
    let image_pub = control.image_publisher().unwrap();

    let (mut ctl_bridge, ctl_log) = bridge(
        &[
            "--namespace",
            &control_ns,
            "--name",
            "control",
            "--lab",
            &lab,
            "--export",
            "poses,plan,images,commands:0-1",
            "--listen",
            &endpoint,
            "--peer",
            "driver",
        ],
        0,
    );
    // The plan's publisher delivers its history to the bridge's subscriber as the planner's
    // loop does, then falls silent. The driver host joins a second later: it must still get
    // the plan.
    for _ in 0..100 {
        plan_pub.update_connections().unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let driver = Bus::new(&driver_ns, "driver-test").unwrap();
    let poses_sub = driver.subscriber::<PoseFrame>(bus::Topic::Poses).unwrap();
    let command_sub = driver
        .subscriber::<WheelCommand>(bus::Topic::Command(0))
        .unwrap();
    let plan_sub = driver.plan_subscriber().unwrap();
    let image_sub = driver.image_subscriber().unwrap();
    let (drv_bridge, drv_log) = bridge(
        &[
            "--namespace",
            &driver_ns,
            "--name",
            "driver",
            "--lab",
            &lab,
            "--import",
            "poses,plan,images,commands:0-1",
            "--connect",
            &endpoint,
            "--peer",
            "control",
        ],
        AHEAD_NS,
    );
    let joined = wait_for(&drv_log, "peer control joined", Duration::from_secs(10));
    // Within a few milliseconds of the offset.
    let offset = common::offset_after(&joined, "its clock ");
    assert!((offset + 1000.0).abs() < 0.005, "{joined}");
    wait_for(&ctl_log, "peer driver joined", Duration::from_secs(10));

    let end = Instant::now() + Duration::from_secs(5);
    let got_plan = loop {
        if let Some(p) = plan_sub.latest().unwrap() {
            break p;
        }
        assert!(Instant::now() < end, "the late joiner got no plan");
        std::thread::sleep(Duration::from_millis(10));
    };
    // The plan's start is on the driver host's clock, within what loopback's round trip
    // leaves; everything else is as sent.
    let start_error = got_plan.0.start_ns.abs_diff(head.start_ns + AHEAD_NS);
    assert!(start_error < 5_000_000, "start off by {start_error} ns");
    assert_eq!(
        PlanHeader {
            start_ns: head.start_ns,
            ..got_plan.0
        },
        head
    );
    assert_eq!(got_plan.1, segments);

    // Poses and commands cross bit for bit, in order (drained as they come: the bus keeps
    // the newest 8 poses for a subscriber, as for every consumer).
    let (mut sent, mut poses, mut commands) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..50u64 {
        let mut f = PoseFrame {
            sequence: k,
            capture_ns: bus::now_ns(),
            count: 1,
            ..PoseFrame::default()
        };
        f.robots[0].x = 0.01 * k as f64;
        f.robots[0].visible = 1;
        poses_pub.send(f).unwrap();
        sent.push(f);
        command_pub
            .send(WheelCommand {
                sequence: k,
                robot_id: 0,
                mode: Mode::Track.code(),
                v: 0.05,
                ..WheelCommand::default()
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(10));
        poses_sub.all(&mut poses).unwrap();
        command_sub.all(&mut commands).unwrap();
    }
    let end = Instant::now() + Duration::from_secs(5);
    while (poses.len() < sent.len() || commands.len() < 50) && Instant::now() < end {
        poses_sub.all(&mut poses).unwrap();
        command_sub.all(&mut commands).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    let sequences = |f: &[PoseFrame]| f.iter().map(|p| p.sequence).collect::<Vec<_>>();
    assert_eq!(sequences(&poses), sequences(&sent));
    for (got, sent) in poses.iter().zip(&sent) {
        let error = got.capture_ns.abs_diff(sent.capture_ns + AHEAD_NS);
        assert!(error < 5_000_000, "capture stamp off by {error} ns");
        let unstamped = PoseFrame {
            capture_ns: sent.capture_ns,
            ..*got
        };
        assert!(unstamped == *sent, "the frames differ in content");
    }
    assert_eq!(
        commands.iter().map(|c| c.sequence).collect::<Vec<_>>(),
        (0..50).collect::<Vec<_>>()
    );

    // Camera images (640 × 480, each its own pattern) cross pixel for pixel, their capture
    // stamps on the driver host's clock; a subscriber that keeps up gets every one.
    let image = |k: u64| -> (ImageHeader, Vec<u8>) {
        let head = ImageHeader {
            sequence: k,
            capture_ns: bus::now_ns(),
            width: 640,
            height: 480,
            ..ImageHeader::default()
        };
        let pixels = (0..640 * 480)
            .map(|i| (i as u64 * 7 + k * 13) as u8)
            .collect();
        (head, pixels)
    };
    let mut images: Vec<(ImageHeader, Vec<u8>)> = Vec::new();
    for k in 0..10u64 {
        let (head, pixels) = image(k);
        image_pub
            .send_drawn(head, |buf| buf.copy_from_slice(&pixels))
            .unwrap();
        let until = Instant::now() + Duration::from_millis(60);
        while Instant::now() < until {
            if let Some(got) = image_sub.latest_with(|h, px| (*h, px.to_vec())).unwrap() {
                images.push(got);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        let got = images.last().filter(|(h, _)| h.sequence == k);
        let (h, px) = got.unwrap_or_else(|| panic!("image {k} did not cross"));
        assert_eq!(px, &pixels, "image {k}'s pixels");
        let error = h.capture_ns.abs_diff(head.capture_ns + AHEAD_NS);
        assert!(error < 5_000_000, "image {k}'s stamp off by {error} ns");
        assert_eq!((h.width, h.height, h.format), (640, 480, 0));
    }
    assert_eq!(images.len(), 10, "an image came twice");

    // Garbage on the driver host's keys, from a stranger's session: another program's bytes,
    // a command under the poses key, a pose frame cut short, the wrong frame version, another
    // robot's command on robot 0's key; a good frame from a bridge nobody measured the clock
    // of (held back); a heartbeat that is not one. None is published.
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"").unwrap();
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    config
        .insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]"))
        .unwrap();
    let stranger = zenoh::open(config).wait().unwrap();
    let poses_key = format!("perimeter/{lab}/poses");
    let command_key = format!("perimeter/{lab}/robots/0/command");
    let frame = wire::encode(&sent[3], "control");
    let mut old_version = frame.clone();
    old_version[6] ^= 0x7f;
    let other_robot = wire::encode(
        &WheelCommand {
            robot_id: 1,
            mode: Mode::Track.code(),
            v: 0.1,
            ..WheelCommand::default()
        },
        "control",
    );
    let beat_key = format!("perimeter/{lab}/bridge/stranger");
    let images_key = format!("perimeter/{lab}/images");
    let lying = ImageHeader {
        width: 1920,
        height: 1080,
        ..ImageHeader::default()
    };
    let garbage: [(&str, Vec<u8>); 8] = [
        (&poses_key, b"GET / HTTP/1.1\r\n\r\n".to_vec()),
        (&images_key, wire::encode_image(&lying, &[0; 64], "control")),
        (&poses_key, wire::encode(&commands[0], "control")),
        (&poses_key, frame[..frame.len() - 9].to_vec()),
        (&poses_key, old_version),
        (&command_key, other_robot),
        (&poses_key, wire::encode(&sent[3], "stranger")),
        (&beat_key, b"\x01\x02".to_vec()),
    ];
    std::thread::sleep(Duration::from_millis(500));
    for (key, bytes) in &garbage {
        stranger.put(*key, bytes.clone()).wait().unwrap();
    }
    std::thread::sleep(Duration::from_millis(500));
    let (mut late_poses, mut late_commands) = (Vec::new(), Vec::new());
    poses_sub.all(&mut late_poses).unwrap();
    command_sub.all(&mut late_commands).unwrap();
    assert!(late_poses.is_empty(), "{late_poses:?}");
    assert!(image_sub.latest_with(|h, _| *h).unwrap().is_none());
    assert!(late_commands.is_empty(), "{late_commands:?}");
    drop(stranger);

    // The control host's bridge dies: within half a second robot 0 gets a stop (robot 1 was
    // never commanded through it, so it gets none).
    let mut ctl_child = ctl_bridge.0.take().unwrap();
    ctl_child.kill().unwrap();
    let killed = Instant::now();
    ctl_child.wait().unwrap();
    let stop_cmd = loop {
        if let Some(c) = command_sub.latest().unwrap() {
            break (c, killed.elapsed());
        }
        assert!(
            killed.elapsed() < Duration::from_secs(2),
            "no stop after the link died"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    assert_eq!(stop_cmd.0.mode, Mode::Stop.code());
    assert_eq!((stop_cmd.0.robot_id, stop_cmd.0.sequence), (0, 50));
    assert!(
        stop_cmd.1 < Duration::from_millis(500),
        "stopped after {:?}",
        stop_cmd.1
    );
    wait_for(
        &drv_log,
        "network stall: peer control",
        Duration::from_secs(1),
    );

    let last = stop(drv_bridge, &drv_log);
    assert!(
        last.contains(", 6 refused, 1 held back before their sender's clock was measured, 1 bad heartbeats, 1 network stalls"),
        "{last}"
    );
}

/// A plan header for robots 0 and 1, robot 0 lost at `lost_t` (0: escorting).
fn header_for_two(plan_id: u64, lost_t: f64) -> PlanHeader {
    let mut h = PlanHeader {
        plan_id,
        state: bus::PlanState::Running.code(),
        start_ns: bus::now_ns(),
        robot_count: 2,
        segment_count: 1,
        speed: 0.06,
        ..PlanHeader::default()
    };
    for r in 0..2u32 {
        h.assignments[r as usize] = Assignment {
            robot_id: r,
            s0: 0.5 * r as f64,
            ..Assignment::default()
        };
    }
    if lost_t > 0.0 {
        h.assignments[0].retired = 1;
        h.assignments[0].lost_t = lost_t;
    }
    h
}

#[test]
fn after_a_partition_a_stopped_robot_stays_stopped_until_the_plan_takes_note_of_it() {
    let pid = std::process::id();
    let (control_ns, driver_ns, lab) = (
        format!("hctl{pid}"),
        format!("hdrv{pid}"),
        format!("hold{pid}"),
    );
    let _cleanup = Namespaces(vec![control_ns.clone(), driver_ns.clone()]);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let control = Bus::new(&control_ns, "control-test").unwrap();
    let plan_pub = control.plan_publisher().unwrap();
    let segment = [PlanSegment {
        duration: 30.0,
        ..PlanSegment::default()
    }];
    let command_pub = control
        .publisher::<WheelCommand>(bus::Topic::Command(0))
        .unwrap();
    let link_sub = control.subscriber::<LinkStatus>(bus::Topic::Link).unwrap();
    let driver = Bus::new(&driver_ns, "driver-test").unwrap();
    let command_sub = driver
        .subscriber::<WheelCommand>(bus::Topic::Command(0))
        .unwrap();
    let link_pub = driver.publisher::<LinkStatus>(bus::Topic::Link).unwrap();
    let (ctl_bridge, ctl_log) = bridge(
        &[
            "--namespace",
            &control_ns,
            "--name",
            "control",
            "--lab",
            &lab,
            "--export",
            "plan,commands:0-1",
            "--import",
            "link",
            "--listen",
            &endpoint,
            "--peer",
            "driver",
        ],
        0,
    );
    let (drv_bridge, drv_log) = bridge(
        &[
            "--namespace",
            &driver_ns,
            "--name",
            "driver",
            "--lab",
            &lab,
            "--import",
            "plan,commands:0-1",
            "--export",
            "link",
            "--connect",
            &endpoint,
            "--peer",
            "control",
        ],
        0,
    );
    wait_for(&drv_log, "peer control joined", Duration::from_secs(10));
    wait_for(&ctl_log, "peer driver joined", Duration::from_secs(10));
    let first_plan = header_for_two(5, 0.0);
    plan_pub.send(&first_plan, &segment).unwrap();

    // For `for_ms`: robot 0 commanded from the control host (sequences from `seq`), both
    // robots' link status from the driver host; what came across each way.
    let mut seq = 0u64;
    let mut exchange = |for_ms: u64| {
        let (mut commands, mut links) = (Vec::new(), Vec::new());
        let end = Instant::now() + Duration::from_millis(for_ms);
        while Instant::now() < end {
            command_pub
                .send(WheelCommand {
                    sequence: seq,
                    robot_id: 0,
                    mode: Mode::Track.code(),
                    v: 0.05,
                    ..WheelCommand::default()
                })
                .unwrap();
            seq += 1;
            for r in 0..2 {
                link_pub
                    .send(LinkStatus {
                        robot_id: r,
                        state: LinkState::Active.code(),
                        ..LinkStatus::default()
                    })
                    .unwrap();
            }
            plan_pub.update_connections().unwrap();
            std::thread::sleep(Duration::from_millis(20));
            command_sub.all(&mut commands).unwrap();
            link_sub.all(&mut links).unwrap();
        }
        let linked = |r: u32| {
            links
                .iter()
                .filter(|l: &&LinkStatus| l.robot_id == r)
                .count()
        };
        (commands, linked(0), linked(1))
    };
    let (commands, link0, link1) = exchange(600);
    assert!(
        commands.len() > 10 && link0 > 10 && link1 > 10,
        "before: {} {link0} {link1}",
        commands.len()
    );

    // The control host's bridge freezes for 0.8 s: the driver host's bridge stops robot 0
    // and holds it.
    let frozen = ctl_bridge.0.as_ref().unwrap().id() as i32;
    // SAFETY: plain kill(2) on our own child.
    unsafe { libc::kill(frozen, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(800));
    let stop_cmd = command_sub
        .latest()
        .unwrap()
        .expect("a stop during the partition");
    assert_eq!(stop_cmd.mode, Mode::Stop.code());
    wait_for(&drv_log, "holding robots [0]", Duration::from_secs(1));
    // SAFETY: as above.
    unsafe { libc::kill(frozen, libc::SIGCONT) };
    wait_for(&drv_log, "peer control is back", Duration::from_secs(5));

    // Back, the same plan asked again and robot 1 re-spaced: robot 0's commands do not
    // cross, its link status does not come back; robot 1's does.
    let mut respaced = first_plan;
    respaced.respace_t0 = 4.0;
    respaced.respace_duration = 2.0;
    respaced.assignments[1].offset_to = 0.6;
    plan_pub.send(&respaced, &segment).unwrap();
    let (commands, link0, link1) = exchange(1000);
    assert!(
        commands.is_empty(),
        "{} commands crossed while held",
        commands.len()
    );
    assert_eq!(link0, 0, "robot 0's link status came back while held");
    assert!(link1 > 10, "robot 1's link status stopped: {link1}");

    // The planner loses robot 0: it is released, its commands and link status cross again.
    plan_pub.send(&header_for_two(5, 3.0), &segment).unwrap();
    wait_for(&drv_log, "robot 0 released", Duration::from_secs(5));
    let (commands, link0, link1) = exchange(600);
    assert!(
        commands.len() > 10 && link0 > 10 && link1 > 10,
        "after: {} {link0} {link1}",
        commands.len()
    );

    let last = stop(drv_bridge, &drv_log);
    assert!(last.contains(", 1 network stalls, "), "{last}");
    assert!(
        last.contains("commands of held robots not forwarded (still held: [])"),
        "{last}"
    );
    let held: u64 = last
        .split(", 1 network stalls, ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap();
    // About 50 commands in the second of holding, and the ones the frozen bridge sent late.
    assert!(held >= 30, "{held} commands held: {last}");
}
