//! Two cameras, one pose stream, as processes: two `camera_bridge run --camera N` (one per
//! camera, their fields overlapping on robot 1) and `camera_bridge merge --cameras 0,1` on one
//! bus namespace. Every merged frame carries every robot either camera sees, robot 1 always
//! from the same camera (never flipping between the two calibrations), stamped with the
//! cameras' capture; when camera 1's bridge dies, the merge says so within its silence limit,
//! the robot only camera 1 saw is no longer visible, and robot 1 is handed to camera 0.

use bus::{Bus, PoseFrame, Topic};
use camera_bridge::detection::{Detection, Marker};
use e2e::bin;
use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Robot 0 only camera 0 sees, robot 2 only camera 1; robot 1 both, 6 mm apart.
const CAMERA_0: [(u32, f64); 2] = [(0, 0.30), (1, 0.800)];
const CAMERA_1: [(u32, f64); 2] = [(1, 0.806), (2, 1.30)];

fn spawn(args: &[&str]) -> (Child, Arc<Mutex<Vec<String>>>) {
    let mut child = Command::new(bin("camera_bridge"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let log = Arc::new(Mutex::new(Vec::new()));
    let (stderr, lines) = (child.stderr.take().unwrap(), log.clone());
    std::thread::spawn(move || {
        for l in BufReader::new(stderr).lines().map_while(Result::ok) {
            lines.lock().unwrap().push(l);
        }
    });
    (child, log)
}

/// A camera's bridge: the process and the address it listens on.
fn camera(ns: &str, n: u32) -> (Child, String) {
    let (mut child, _) = spawn(&[
        "run",
        "--listen",
        "127.0.0.1:0",
        "--camera",
        &n.to_string(),
        "--namespace",
        ns,
    ]);
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening ")
        .unwrap_or_else(|| panic!("no listening line: {line:?}"))
        .to_string();
    (child, addr)
}

fn detection(frame: u64, capture_ns: u64, robots: &[(u32, f64)]) -> Vec<u8> {
    Detection {
        frame,
        session: None,
        capture_ns: Some(capture_ns),
        markers: robots
            .iter()
            .map(|&(id, x)| Marker {
                id,
                x,
                y: 0.5,
                theta: 0.0,
                quality: 1.0,
            })
            .collect(),
        pixels: Vec::new(),
    }
    .encode()
}

fn visible(f: &PoseFrame) -> Vec<(u32, f64)> {
    f.poses()
        .iter()
        .filter(|p| p.visible != 0)
        .map(|p| (p.id, p.x))
        .collect()
}

#[test]
fn two_cameras_merge_into_one_stream_and_a_dead_one_is_said() {
    let ns = format!("e2e-{}-merge", std::process::id());
    let (mut cam0, addr0) = camera(&ns, 0);
    let (mut cam1, addr1) = camera(&ns, 1);
    let (mut merge, merge_log) = spawn(&["merge", "--cameras", "0,1", "--namespace", &ns]);
    let bus = Bus::new(&ns, "test-camera-merge").unwrap();
    let poses = bus.subscriber::<PoseFrame>(Topic::Poses).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut frames = Vec::new();
    let mut captures = Vec::new();
    // 1.5 s of both cameras, triggered together at 30 frames a second.
    for k in 1..=45u64 {
        let now = bus::now_ns();
        captures.push(now);
        socket
            .send_to(&detection(k, now, &CAMERA_0), &addr0)
            .unwrap();
        socket
            .send_to(&detection(k, now, &CAMERA_1), &addr1)
            .unwrap();
        std::thread::sleep(Duration::from_millis(33));
        poses.all(&mut frames).unwrap();
    }
    // The merge's first frames may come before both cameras were heard; from then on each
    // merged frame pairs the two cameras' frames of one capture.
    let both: Vec<&PoseFrame> = frames.iter().filter(|f| visible(f).len() == 3).collect();
    assert!(
        both.len() >= 35,
        "{} of {} frames",
        both.len(),
        frames.len()
    );
    let keeper = visible(both[0])[1];
    for f in &both {
        let v = visible(f);
        assert_eq!((v[0], v[2]), ((0, 0.30), (2, 1.30)));
        assert_eq!(v[1], keeper, "robot 1 flipped between the cameras");
        assert!(captures.contains(&f.capture_ns), "a capture nobody made");
    }
    assert!([0.800, 0.806].contains(&keeper.1));
    // Frame numbers are the merge's own, one after another.
    assert!(
        frames
            .windows(2)
            .all(|w| w[1].sequence == w[0].sequence + 1)
    );

    // Camera 1's bridge dies; camera 0 goes on.
    cam1.kill().unwrap();
    cam1.wait().unwrap();
    let mut after = Vec::new();
    for k in 46..=75u64 {
        let now = bus::now_ns();
        socket
            .send_to(&detection(k, now, &CAMERA_0), &addr0)
            .unwrap();
        std::thread::sleep(Duration::from_millis(33));
        poses.all(&mut after).unwrap();
    }
    // Within the silence limit (300 ms, 10 frames here) and from then on: robots 0 and 1 from
    // camera 0, robot 2 not visible.
    assert!(after.len() >= 25, "{} frames after", after.len());
    for f in &after[12..] {
        assert_eq!(visible(f), [(0, 0.30), (1, 0.800)]);
    }
    // SAFETY: signalling our own children.
    unsafe { libc::kill(merge.id() as i32, libc::SIGTERM) };
    assert!(merge.wait().unwrap().success());
    unsafe { libc::kill(cam0.id() as i32, libc::SIGTERM) };
    assert!(cam0.wait().unwrap().success());
    std::thread::sleep(Duration::from_millis(100));
    let log = merge_log.lock().unwrap().join("\n");
    assert!(log.contains("camera 1 silent for 300 ms"), "{log}");
    let last = camera_bridge::merge::final_status(&log).unwrap_or_else(|| panic!("{log}"));
    let field = |k: &str| -> u64 { *last.get(k).unwrap_or_else(|| panic!("{k} in {last:?}")) };
    assert!(field("camera0") >= 70 && field("camera1") >= 40, "{last:?}");
    assert_eq!(field("silences"), 1, "{last:?}");
    assert_eq!(field("disagreements"), 0, "{last:?}");
    // Robot 1 changed cameras only if camera 1 had it.
    let handed = u64::from(keeper.1 == 0.806);
    assert_eq!(field("handovers"), handed, "{last:?}");
    drop(poses);
    drop(bus);
    bus::ports::remove_namespace(&ns).unwrap();
}
