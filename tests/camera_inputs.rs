//! `camera_bridge run` against datagrams it must not believe, as a process: a stray far-ahead
//! frame number, a restarted detector, a source not allowed, a missing and a wrong HMAC tag, a
//! 1 m pose jump. In each case the genuine stream keeps flowing (its frames counted on the
//! bus), no wrong pose reaches a subscriber, and the status line says what was dropped.

use bus::{Bus, PoseFrame, Subscriber, Topic};
use camera_bridge::auth::Key;
use camera_bridge::bridge::Counters;
use camera_bridge::detection::{Detection, Marker};
use e2e::{bin, scratch};
use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Where the genuine detector sees robot 0 (x, m).
const TRUE_X: f64 = 0.5;
/// Where the datagrams not to be believed put it.
const WRONG_X: f64 = 1.5;

/// A bridge process on an isolated bus namespace, and a subscriber to its poses.
struct Rig {
    bridge: Child,
    addr: String,
    log: Arc<Mutex<Vec<String>>>,
    ns: String,
    poses: Subscriber<PoseFrame>,
    frames: Vec<PoseFrame>,
    _bus: Bus,
}

impl Rig {
    fn start(name: &str, extra: &[&str]) -> Rig {
        Rig::listening("127.0.0.1:0", name, extra)
    }

    fn listening(listen: &str, name: &str, extra: &[&str]) -> Rig {
        let ns = format!("e2e-{}-{name}", std::process::id());
        let mut bridge = Command::new(bin("camera_bridge"))
            .args(["run", "--listen", listen, "--markers", "0=0"])
            .args(extra)
            .args(["--namespace", &ns])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(bridge.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let addr = line
            .trim()
            .strip_prefix("listening ")
            .unwrap_or_else(|| panic!("no listening line: {line:?}"))
            // Bound to every interface: reached on loopback.
            .replace("0.0.0.0:", "127.0.0.1:");
        let log = Arc::new(Mutex::new(Vec::new()));
        let (stderr, lines) = (bridge.stderr.take().unwrap(), log.clone());
        std::thread::spawn(move || {
            for l in BufReader::new(stderr).lines().map_while(Result::ok) {
                lines.lock().unwrap().push(l);
            }
        });
        let bus = Bus::new(&ns, "test-camera-inputs").unwrap();
        let poses = bus.subscriber::<PoseFrame>(Topic::Poses).unwrap();
        // Let the bridge's publisher see the subscriber before the first frame.
        std::thread::sleep(Duration::from_millis(200));
        Rig {
            bridge,
            addr,
            log,
            ns,
            poses,
            frames: Vec::new(),
            _bus: bus,
        }
    }

    /// Sends one datagram from `socket`, and takes what the bridge published meanwhile.
    fn send(&mut self, socket: &UdpSocket, bytes: &[u8]) {
        socket.send_to(bytes, &self.addr).unwrap();
        // At camera-like pace: the bridge reads stamps against its clock.
        std::thread::sleep(Duration::from_millis(4));
        self.poses.all(&mut self.frames).unwrap();
    }

    /// Waits for `n` frames in all, stops the bridge and returns its last status.
    fn finish(mut self, n: usize) -> (Vec<PoseFrame>, Counters, Vec<String>) {
        let end = Instant::now() + Duration::from_secs(5);
        while self.frames.len() < n && Instant::now() < end {
            std::thread::sleep(Duration::from_millis(10));
            self.poses.all(&mut self.frames).unwrap();
        }
        // SAFETY: signalling our own child.
        unsafe { libc::kill(self.bridge.id() as i32, libc::SIGTERM) };
        assert!(self.bridge.wait().unwrap().success());
        // The stderr thread ends with the process; give it the last line.
        std::thread::sleep(Duration::from_millis(100));
        let log = self.log.lock().unwrap().clone();
        let counters = log
            .iter()
            .rev()
            .find_map(|l| l.split_once("camera_bridge: status ").map(|(_, s)| s))
            .and_then(Counters::parse_status)
            .unwrap_or_else(|| panic!("no status line: {log:#?}"));
        drop(self.poses);
        bus::ports::remove_namespace(&self.ns).unwrap();
        (self.frames, counters, log)
    }
}

/// A detection of robot 0 at (x, 0.5), stamped now.
fn detection(frame: u64, session: Option<u64>, x: f64) -> Detection {
    Detection {
        frame,
        session,
        capture_ns: Some(bus::now_ns()),
        markers: vec![Marker {
            id: 0,
            x,
            y: 0.5,
            theta: 0.0,
            quality: 1.0,
        }],
        pixels: Vec::new(),
    }
}

fn json(frame: u64, session: Option<u64>, x: f64) -> Vec<u8> {
    detection(frame, session, x).encode()
}

fn socket(ip: &str) -> UdpSocket {
    UdpSocket::bind((ip, 0)).unwrap_or_else(|e| panic!("bind {ip}: {e}"))
}

/// Every frame that shows robot 0 shows it where the genuine detector sees it; the number of
/// such frames; and sequence numbers only go up.
fn only_true_poses(frames: &[PoseFrame]) -> usize {
    assert!(
        frames.windows(2).all(|w| w[1].sequence > w[0].sequence),
        "sequences: {:?}",
        frames.iter().map(|f| f.sequence).collect::<Vec<_>>()
    );
    let seen: Vec<f64> = frames
        .iter()
        .filter_map(|f| f.visible(0).map(|p| p.x))
        .collect();
    assert!(
        seen.iter().all(|&x| x == TRUE_X),
        "a wrong pose reached the bus: {seen:?}"
    );
    seen.len()
}

#[test]
fn a_stray_far_ahead_frame_and_restarted_detectors_lose_no_genuine_frame() {
    let mut rig = Rig::start("stray", &[]);
    let detector = socket("127.0.0.1");
    let stray = socket("127.0.0.1");
    for k in 1..=30 {
        rig.send(&detector, &json(k, None, TRUE_X));
    }
    // Another socket, a frame number far ahead, the robot elsewhere.
    rig.send(&stray, &json(1_000_000_000_000, None, WRONG_X));
    for k in 31..=60 {
        rig.send(&detector, &json(k, None, TRUE_X));
    }
    // The detector restarts without a session: frames from 1 again, newer stamps.
    for k in 1..=30 {
        rig.send(&detector, &json(k, None, TRUE_X));
    }
    // It restarts with a session, from the same port, then from a new one (as
    // tools/aruco_detector.py does: a new socket and a new session every run).
    for k in 1..=30 {
        rig.send(&detector, &json(k, Some(99), TRUE_X));
    }
    let restarted = socket("127.0.0.1");
    for k in 1..=30 {
        rig.send(&restarted, &json(k, Some(100), TRUE_X));
    }
    let (frames, c, log) = rig.finish(151);
    assert_eq!(
        only_true_poses(&frames),
        150,
        "every genuine frame on the bus"
    );
    assert_eq!(frames.len(), 151, "and the stray's, without its pose");
    assert_eq!(
        (c.frames, c.stale_frames, c.jumps, c.restarts),
        (151, 0, 1, 2),
        "{log:#?}"
    );
    let said = |what: &str| log.iter().any(|l| l.contains(what));
    assert!(
        said("restarted: frame numbers went back from 60 to 1"),
        "{log:#?}"
    );
    assert!(said("restarted: session none → 99"), "{log:#?}");
    assert!(
        said("new source") && said("(session 100, frame 1)"),
        "{log:#?}"
    );
}

#[test]
fn only_the_allowed_source_with_the_key_is_heard() {
    let dir = scratch("camera-inputs-key");
    let key_file = dir.join("detector.key");
    std::fs::write(&key_file, "5f0c2e9a7b3d1f4e6a8c0b2d4f6e8a1c\n").unwrap();
    let key = Key::load(&key_file).unwrap();
    let mut rig = Rig::start(
        "trust",
        &[
            "--allow-from",
            "127.0.0.1",
            "--key-file",
            key_file.to_str().unwrap(),
        ],
    );
    let detector = socket("127.0.0.1");
    // Both forms, signed.
    let genuine = |k: u64| {
        let d = detection(k, Some(1), TRUE_X);
        if k.is_multiple_of(2) {
            key.sign(&d.encode())
        } else {
            key.sign(&camera_bridge::compact::encode(&d).unwrap())
        }
    };
    for k in 1..=10 {
        rig.send(&detector, &genuine(k));
    }
    // Another host (another loopback address), even with the right key: not allowed.
    let outsider = socket("127.0.0.2");
    rig.send(&outsider, &key.sign(&json(11, Some(1), WRONG_X)));
    for k in 11..=20 {
        rig.send(&detector, &genuine(k));
    }
    // An allowed address without the key: no tag, then a tag under another key.
    let forger = socket("127.0.0.1");
    rig.send(&forger, &json(21, Some(2), WRONG_X));
    let other = Key::new(b"not the detector's key, 32 bytes").unwrap();
    rig.send(&forger, &other.sign(&json(22, Some(2), WRONG_X)));
    for k in 21..=30 {
        rig.send(&detector, &genuine(k));
    }
    let (frames, c, log) = rig.finish(30);
    assert_eq!(
        only_true_poses(&frames),
        30,
        "every genuine frame on the bus"
    );
    assert_eq!(frames.len(), 30, "nothing else");
    assert_eq!(
        (c.frames, c.foreign, c.unauthenticated, c.malformed, c.jumps),
        (30, 1, 2, 0, 0),
        "{log:#?}"
    );
    let said = |what: &str| log.iter().any(|l| l.contains(what));
    assert!(said("hearing only 127.0.0.1/32"), "{log:#?}");
    assert!(
        said("from 127.0.0.2:") && said("not an allowed source"),
        "{log:#?}"
    );
    assert!(
        said("no HMAC tag") && said("HMAC tag does not match"),
        "{log:#?}"
    );

    // A key file too short, or missing: a clear error naming it, and exit status 1.
    std::fs::write(&key_file, "short").unwrap();
    for file in [key_file.clone(), dir.join("missing.key")] {
        let o = e2e::run(
            "camera_bridge",
            &[
                "run",
                "--listen",
                "127.0.0.1:0",
                "--key-file",
                file.to_str().unwrap(),
            ],
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(
            err.contains(&format!("--key-file {}", file.display())),
            "{err}"
        );
    }
    // `lab run` passes them on with real robots only: the simulated camera does not sign.
    let o = e2e::run(
        "lab",
        &[
            "run",
            "tests/data/short_lab.toml",
            "--namespace",
            &format!("e2e-{}-trust-sim", std::process::id()),
            "--out",
            dir.join("run").to_str().unwrap(),
            "--key-file",
            key_file.to_str().unwrap(),
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("for a real detector (with --fleet)"),
        "{err}"
    );
    let o = e2e::run(
        "camera_bridge",
        &["run", "--listen", "127.0.0.1:0", "--allow-from", "lab/33"],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("expected ADDR or ADDR/PREFIX"),
        "{err}"
    );
}

/// Listening beyond loopback without --allow-from: the first source whose datagram is taken is
/// the only one heard; a datagram refused before it (unsigned, with a key) does not count.
#[test]
fn the_first_source_heard_is_the_only_one_believed() {
    let dir = scratch("camera-inputs-first");
    let key_file = dir.join("detector.key");
    std::fs::write(&key_file, "0f1e2d3c4b5a69788796a5b4c3d2e1f0\n").unwrap();
    let key = Key::load(&key_file).unwrap();
    let mut rig = Rig::listening(
        "0.0.0.0:0",
        "first",
        &["--key-file", key_file.to_str().unwrap()],
    );
    let (detector, other) = (socket("127.0.0.1"), socket("127.0.0.2"));
    // An unsigned forgery arrives first: refused, and it shuts nobody out.
    rig.send(&other, &json(1, Some(3), WRONG_X));
    for k in 1..=10 {
        rig.send(&detector, &key.sign(&json(k, Some(4), TRUE_X)));
    }
    // From now on the other host is foreign, even signed.
    rig.send(&other, &key.sign(&json(11, Some(3), WRONG_X)));
    for k in 11..=20 {
        rig.send(&detector, &key.sign(&json(k, Some(4), TRUE_X)));
    }
    let (frames, c, log) = rig.finish(20);
    assert_eq!(only_true_poses(&frames), 20);
    assert_eq!(
        (c.frames, c.unauthenticated, c.foreign),
        (20, 1, 1),
        "{log:#?}"
    );
    assert!(
        log.iter()
            .any(|l| l.contains("hearing only 127.0.0.1 from now on (the first source heard)")),
        "{log:#?}"
    );
}

#[test]
fn a_one_metre_pose_jump_is_held_until_frames_confirm_it() {
    let mut rig = Rig::start("jump", &[]);
    let detector = socket("127.0.0.1");
    for k in 1..=20 {
        rig.send(&detector, &json(k, Some(5), TRUE_X));
    }
    // One frame 1 m away (a misread marker, a spoofed datagram): held.
    rig.send(&detector, &json(21, Some(5), TRUE_X + 1.0));
    for k in 22..=40 {
        rig.send(&detector, &json(k, Some(5), TRUE_X));
    }
    let (frames, c, log) = rig.finish(40);
    assert_eq!(
        frames.len(),
        40,
        "the held frame is published, without the robot"
    );
    assert!(frames[20].visible(0).is_none() && frames[20].count == 1);
    assert_eq!(only_true_poses(&frames), 39);
    assert_eq!((c.frames, c.jumps), (40, 1), "{log:#?}");

    // A robot really carried 1 m: published from the third frame that agrees.
    let mut rig = Rig::start("carried", &[]);
    for k in 1..=10 {
        rig.send(&detector, &json(k, Some(6), 0.2));
    }
    for k in 11..=20 {
        rig.send(&detector, &json(k, Some(6), 1.2));
    }
    let (frames, c, _) = rig.finish(20);
    let xs: Vec<Option<f64>> = frames.iter().map(|f| f.visible(0).map(|p| p.x)).collect();
    let mut want = vec![Some(0.2); 10];
    want.extend([None, None]);
    want.extend(vec![Some(1.2); 8]);
    assert_eq!(xs, want);
    assert_eq!(c.jumps, 2);
}

/// `lab run` passes the bridge's motion flags on, and its verdict's summary and metrics.json say
/// how many poses were held: here robots allowed 1 cm/s and no noise are held whenever they move.
#[test]
fn lab_run_passes_the_motion_flags_on_and_names_the_jumps() {
    let dir = scratch("camera-inputs-lab");
    let o = e2e::run(
        "lab",
        &[
            "run",
            "tests/data/short_lab.toml",
            "--duration",
            "4",
            "--camera-noise",
            "0",
            "--top-speed",
            "0.01",
            "--jump-allowance",
            "0",
            "--namespace",
            &format!("e2e-{}-lab-jumps", std::process::id()),
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("metrics.json")).unwrap()).unwrap();
    let jumps = metrics["camera_bridge"]["jumps"].as_u64().unwrap();
    assert!(jumps > 0, "{err}");
    assert!(
        err.contains(&format!("lab: camera bridge: {jumps} poses held as jumps")),
        "{err}"
    );
}
