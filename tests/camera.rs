//! `camera_bridge` as a process: floor calibration from measured points, then pixel detections
//! in and metric poses on the bus out; bad datagrams never stop it.

use bus::{Bus, PoseFrame, Topic};
use e2e::{bin, run, scratch};
use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The camera of the test: a perspective map image → floor.
fn truth(u: f64, v: f64) -> (f64, f64) {
    let h = [
        [0.0021, 0.0003, -0.35],
        [-0.0001, -0.0024, 1.55],
        [0.00002, 0.00011, 1.0],
    ];
    let w = h[2][0] * u + h[2][1] * v + h[2][2];
    (
        (h[0][0] * u + h[0][1] * v + h[0][2]) / w,
        (h[1][0] * u + h[1][1] * v + h[1][2]) / w,
    )
}

/// `camera_bridge run` on a free loopback port with `args`: the process and the address it
/// listens on.
fn start_bridge(args: &[&str]) -> (std::process::Child, String) {
    let mut bridge = Command::new(bin("camera_bridge"))
        .args(["run", "--listen", "127.0.0.1:0"])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(bridge.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line.trim().strip_prefix("listening ").unwrap().to_string();
    (bridge, addr)
}

#[test]
fn calibrated_pixel_detections_become_floor_poses() {
    let dir = scratch("camera");
    // Measured points, with ±0.5 mm tape-measure error.
    let mut points = String::from("u,v,x,y\n");
    for (k, (u, v)) in [
        (80.0, 60.0),
        (560.0, 70.0),
        (600.0, 420.0),
        (90.0, 400.0),
        (330.0, 240.0),
        (200.0, 150.0),
    ]
    .iter()
    .enumerate()
    {
        let (x, y) = truth(*u, *v);
        let e = if k % 2 == 0 { 0.0005 } else { -0.0005 };
        points.push_str(&format!("{u}, {v}, {}, {}\n", x + e, y - e));
    }
    std::fs::write(dir.join("points.csv"), &points).unwrap();
    let cal = dir.join("cal.toml");
    let o = run(
        "camera_bridge",
        &[
            "calibrate",
            "--points",
            dir.join("points.csv").to_str().unwrap(),
            "--out",
            cal.to_str().unwrap(),
        ],
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && out.contains("rms") && out.matches("error").count() == 6,
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // Three points are refused.
    std::fs::write(
        dir.join("three.csv"),
        points.lines().take(4).collect::<Vec<_>>().join("\n"),
    )
    .unwrap();
    let o = run(
        "camera_bridge",
        &[
            "calibrate",
            "--points",
            dir.join("three.csv").to_str().unwrap(),
            "--out",
            dir.join("x.toml").to_str().unwrap(),
        ],
    );
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("at least 4"));

    let ns = format!("e2e-{}-camera", std::process::id());
    let (mut bridge, addr) = start_bridge(&[
        "--calibration",
        cal.to_str().unwrap(),
        "--markers",
        "17=0,18=1",
        "--arena",
        "0,0,1.5,1.25",
        // This test places the marker wherever it checks the mapping next, faster than any
        // robot could move: no pose may be held as a jump (tests/camera_inputs.rs has those).
        "--top-speed",
        "1000",
        "--namespace",
        &ns,
    ]);
    let bus = Bus::new(&ns, "test-camera").unwrap();
    let poses = bus.subscriber::<PoseFrame>(Topic::Poses).unwrap();
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let wait = |want: u64| -> PoseFrame {
        let end = Instant::now() + Duration::from_secs(5);
        loop {
            if let Some(f) = poses.latest().unwrap()
                && f.sequence == want
            {
                return f;
            }
            assert!(Instant::now() < end, "frame {want} never arrived");
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    std::thread::sleep(Duration::from_millis(200));
    socket
        .send_to(b"\x00\x01 definitely not json", &addr)
        .unwrap();
    socket
        .send_to(
            br#"{"frame": 1, "pixels": [{"id": 17, "u": 330, "v": 240, "angle": 1.0}]}"#,
            &addr,
        )
        .unwrap();
    let f = wait(1);
    let p = f.visible(0).expect("robot 0 visible");
    let (x, y) = truth(330.0, 240.0);
    assert!(
        (p.x - x).abs() < 0.002 && (p.y - y).abs() < 0.002,
        "({}, {}) vs ({x}, {y})",
        p.x,
        p.y
    );
    assert!(f.visible(1).is_none() && f.poses().iter().any(|r| r.id == 1 && r.visible == 0));
    // Outside the arena: dropped from the frame.
    socket
        .send_to(
            br#"{"frame": 2, "markers": [{"id": 17, "x": 3.0, "y": 0.5, "theta": 0}]}"#,
            &addr,
        )
        .unwrap();
    assert!(wait(2).visible(0).is_none());

    // `lab record` keeps every frame of a 100 Hz stream.
    let mcap_path = dir.join("rec.mcap");
    let recorder = Command::new(bin("lab"))
        .args([
            "record",
            "--namespace",
            &ns,
            "--out",
            mcap_path.to_str().unwrap(),
            "--robots",
            "2",
            "--duration",
            "3",
        ])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    for k in 0..150u64 {
        let d = format!(
            r#"{{"frame": {}, "markers": [{{"id": 17, "x": 0.5, "y": {}, "theta": 0}}]}}"#,
            3 + k,
            0.1 + 0.001 * k as f64
        );
        socket.send_to(d.as_bytes(), &addr).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = recorder.wait_with_output().unwrap();
    assert!(out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("(0 sequence gaps)"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let bytes = std::fs::read(&mcap_path).unwrap();
    let seqs: Vec<u64> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/poses")
        .map(|m| {
            serde_json::from_slice::<serde_json::Value>(&m.data).unwrap()["sequence"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(
        seqs,
        (2..153).collect::<Vec<u64>>(),
        "every frame recorded once, in order (frame 2 from the history)"
    );

    // Compact binary datagrams, built by hand from the layout in docs/camera.md: pixel corners (kind 2)
    // with a capture stamp, then metric markers (kind 0).
    let header = |kind: u8, flags: u8, count: u16, frame: u64, capture: u64| {
        let mut b = b"PMD1".to_vec();
        b.extend([kind, flags]);
        b.extend(count.to_le_bytes());
        b.extend(frame.to_le_bytes());
        b.extend(capture.to_le_bytes());
        b
    };
    let f32s = |b: &mut Vec<u8>, v: &[f32]| v.iter().for_each(|x| b.extend(x.to_le_bytes()));
    let capture = bus::now_ns() - 2_000_000;
    let mut b = header(2, 1, 1, 300, capture);
    b.extend(17u32.to_le_bytes());
    // A 20 px marker centred on (330, 240), facing +u.
    f32s(
        &mut b,
        &[340., 230., 340., 250., 320., 250., 320., 230., 0.9],
    );
    socket.send_to(&b, &addr).unwrap();
    let f = wait(300);
    let p = f.visible(0).expect("robot 0 visible (compact pixels)");
    let (x, y) = truth(330.0, 240.0);
    assert!(
        (p.x - x).abs() < 0.002 && (p.y - y).abs() < 0.002,
        "({}, {})",
        p.x,
        p.y
    );
    assert_eq!(f.capture_ns, capture, "the detector's stamp is kept");
    assert_eq!(f.stamp_source(), Ok(bus::StampSource::Detector));
    assert!((p.quality - 0.9).abs() < 1e-6);
    let mut b = header(0, 0, 2, 301, 0);
    b.extend(17u32.to_le_bytes());
    f32s(&mut b, &[0.75, 0.5, 1.25, 1.0]);
    b.extend(18u32.to_le_bytes());
    f32s(&mut b, &[0.25, 1.0, -0.5, 1.0]);
    socket.send_to(&b, &addr).unwrap();
    let f = wait(301);
    let (a, c) = (f.visible(0).unwrap(), f.visible(1).unwrap());
    assert_eq!((a.x, a.y, a.theta), (0.75, 0.5, 1.25));
    assert_eq!((c.x, c.y, c.theta), (0.25, 1.0, -0.5));
    assert_eq!(f.stamp_source(), Ok(bus::StampSource::Receive));
    // One byte short: dropped, and the next good frame still arrives.
    socket.send_to(&b[..b.len() - 1], &addr).unwrap();
    socket.send_to(&header(0, 0, 0, 302, 0), &addr).unwrap();
    assert!(wait(302).visible(0).is_none());

    // SAFETY: signalling our own child.
    unsafe { libc::kill(bridge.id() as i32, libc::SIGTERM) };
    assert!(bridge.wait().unwrap().success());
    drop((poses, bus));
    bus::ports::remove_namespace(&ns).unwrap();
}

/// The reference detector's encoders (tools/aruco_detector.py) against the bridge's parser: both
/// datagram forms of a fixed detection mean the same markers. Needs python3 (not OpenCV); where
/// there is none, there is no script to check.
#[test]
fn reference_detector_datagrams_parse_as_documented() {
    let Ok(out) = Command::new("python3")
        .arg(e2e::workspace().join("tools/aruco_detector.py"))
        .arg("--self-test")
        .output()
    else {
        eprintln!("no python3: the reference detector cannot run here");
        return;
    };
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let datagrams: Vec<Vec<u8>> = text
        .lines()
        .map(|l| {
            (0..l.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&l[i..i + 2], 16).unwrap())
                .collect()
        })
        .collect();
    assert_eq!(datagrams.len(), 2, "one JSON and one compact datagram");
    let [json, compact] =
        [&datagrams[0], &datagrams[1]].map(|d| camera_bridge::datagram::parse(d).unwrap());
    assert!(datagrams[1].starts_with(b"PMD1") && datagrams[0].starts_with(b"{"));
    for d in [&json, &compact] {
        assert_eq!((d.frame, d.session), (42, Some(7)));
        assert_eq!(d.capture_ns, Some(123_456_789));
        assert_eq!(d.pixels.len(), 2);
        assert_eq!(d.pixels[0].id, 17);
        assert_eq!(
            d.pixels[1].corners.unwrap(),
            [[100.5, 80.0], [120.0, 80.0], [120.0, 99.25], [100.5, 99.25]]
        );
    }
    assert_eq!(json.pixels[0].corners, compact.pixels[0].corners);

    // Signed with a key file (python's hmac module): the bridge's check accepts both, and they
    // are the unsigned datagrams with the trailer.
    let dir = scratch("detector-key");
    let key_file = dir.join("detector.key");
    std::fs::write(&key_file, "a7f3c9e1b2d4f6a8c0e2b4d6f8a0c2e4\n").unwrap();
    let out = Command::new("python3")
        .arg(e2e::workspace().join("tools/aruco_detector.py"))
        .args(["--self-test", "--key-file", key_file.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let key = camera_bridge::auth::Key::load(&key_file).unwrap();
    let signed: Vec<Vec<u8>> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| {
            (0..l.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&l[i..i + 2], 16).unwrap())
                .collect()
        })
        .collect();
    assert_eq!(signed.len(), 2);
    for (s, plain) in signed.iter().zip(&datagrams) {
        assert_eq!(key.verify(s), Ok(&plain[..]));
    }
    // A key file too short is refused, naming the file.
    std::fs::write(&key_file, "short\n").unwrap();
    let out = Command::new("python3")
        .arg(e2e::workspace().join("tools/aruco_detector.py"))
        .args(["--self-test", "--key-file", key_file.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("detector.key: 5 bytes"),
        "{err}"
    );
}

/// The pixel where a camera 2 m above (0.75, 0.6), looking straight down (1280 × 720, f = 700 px,
/// radial distortion k1 = −0.05), shows the point (x, y, z): written out here, not taken from
/// the bridge's lens model.
fn lens_pixel(x: f64, y: f64, z: f64) -> (f64, f64) {
    let (nx, ny) = ((x - 0.75) / (2.0 - z), -(y - 0.6) / (2.0 - z));
    let radial = 1.0 - 0.05 * (nx * nx + ny * ny);
    (700.0 * nx * radial + 639.5, 700.0 * ny * radial + 359.5)
}

#[test]
fn a_calibration_through_the_lens_places_pixel_detections_at_their_tags_height() {
    let dir = scratch("camera-lens");
    let lens = dir.join("lens.toml");
    std::fs::write(
        &lens,
        "width = 1280\nheight = 720\nfx = 700.0\nfy = 700.0\ncx = 639.5\ncy = 359.5\nk1 = -0.05\n",
    )
    .unwrap();
    let mut points = String::from("u,v,x,y\n");
    for (x, y) in [
        (0.05, 0.05),
        (1.45, 0.05),
        (1.45, 1.2),
        (0.05, 1.2),
        (0.75, 0.1),
        (0.1, 0.7),
    ] {
        let (u, v) = lens_pixel(x, y, 0.0);
        points.push_str(&format!("{u}, {v}, {x}, {y}\n"));
    }
    std::fs::write(dir.join("points.csv"), &points).unwrap();
    let cal = dir.join("cal.toml");
    let points_file = dir.join("points.csv");
    let o = run(
        "camera_bridge",
        &[
            "calibrate",
            "--points",
            points_file.to_str().unwrap(),
            "--out",
            cal.to_str().unwrap(),
            "--lens",
            lens.to_str().unwrap(),
        ],
    );
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success()
            && said.contains("optical centre 2.000 m above the floor point (0.750, 0.600)"),
        "{said}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // Without the lens the calibration is refused, saying why; nothing listens.
    let refused = run(
        "camera_bridge",
        &[
            "run",
            "--listen",
            "127.0.0.1:0",
            "--calibration",
            cal.to_str().unwrap(),
        ],
    );
    assert!(
        !refused.status.success()
            && String::from_utf8_lossy(&refused.stderr).contains("give the same --lens"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );

    let ns = format!("e2e-{}-camera-lens", std::process::id());
    let (mut bridge, addr) = start_bridge(&[
        "--calibration",
        cal.to_str().unwrap(),
        "--lens",
        lens.to_str().unwrap(),
        "--markers",
        "17=0,18=1@0.1",
        "--top-speed",
        "1000",
        "--namespace",
        &ns,
    ]);
    let bus = Bus::new(&ns, "test-camera-lens").unwrap();
    let poses = bus.subscriber::<PoseFrame>(Topic::Poses).unwrap();
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    std::thread::sleep(Duration::from_millis(200));
    // Robot 0's tag at the default 5 cm, robot 1's at 10 cm, both far from under the camera.
    let (u0, v0) = lens_pixel(1.4, 0.4, 0.05);
    let (u1, v1) = lens_pixel(0.1, 1.1, 0.1);
    let d = format!(
        r#"{{"frame": 1, "pixels": [{{"id": 17, "u": {u0}, "v": {v0}, "angle": 0.0}}, {{"id": 18, "u": {u1}, "v": {v1}, "angle": 0.0}}]}}"#
    );
    socket.send_to(d.as_bytes(), &addr).unwrap();
    let end = Instant::now() + Duration::from_secs(5);
    let f = loop {
        if let Some(f) = poses.latest().unwrap()
            && f.sequence == 1
        {
            break f;
        }
        assert!(Instant::now() < end, "no pose frame");
        std::thread::sleep(Duration::from_millis(5));
    };
    for (id, (x, y)) in [(0, (1.4, 0.4)), (1, (0.1, 1.1))] {
        let p = f
            .visible(id)
            .unwrap_or_else(|| panic!("robot {id} visible"));
        assert!(
            (p.x - x).abs() < 0.001 && (p.y - y).abs() < 0.001,
            "robot {id}: ({}, {}) against ({x}, {y})",
            p.x,
            p.y
        );
    }
    bridge.kill().unwrap();
    let _ = bridge.wait();
}
