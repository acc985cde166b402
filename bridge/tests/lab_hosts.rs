//! The default scenario split over "hosts" on this machine: `lab run --hosts` keeps the
//! camera, the planner, the trackers and the driver of robots 0 and 1 on the control host, and
//! rehearses a second host (its own bus namespace, its clock 1000 s ahead) whose `lab node`
//! drives robots 2 and 3 through its own bridge, and in one run a third with a second camera
//! (250 s behind) whose frames the control host merges with its own. The run must pass its
//! verdict — every robot tracked, its link reported, no stale stops, which a stamp left on the
//! wrong clock would cause — with no network stall, and the latency figures must be those of
//! one host. When the far host's bridge is killed mid-escort, its robots stop within half a
//! second and the verdict fails on the network stall; when the camera host's is, the robots
//! only its camera saw. When the far host freezes for longer than the deadline instead, or the
//! network between the hosts is cut as long, its robots stay stopped after it wakes until the
//! planner has lost them.

mod common;

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The workspace's binaries, built with this test's profile (the bridge's own is built with
/// the feature by this test's build).
fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(Path::parent).unwrap().to_path_buf();
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let mut build = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    build
        .current_dir(workspace)
        .args(["build", "--workspace", "--bins", "--quiet"]);
    if dir.file_name().is_some_and(|n| n == "release") {
        build.arg("--release");
    }
    assert!(
        build.status().unwrap().success(),
        "cargo build --bins failed"
    );
    // And the bridge as `lab run` builds it (`cargo build -p bridge --features zenoh`, no
    // dev-dependencies), so that the runs' own builds find it up to date: done inside a run,
    // on a fresh clone, it would eat into the time the escort has to get going.
    let mut bridge = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    bridge.current_dir(workspace).args([
        "build",
        "-p",
        "bridge",
        "--features",
        "zenoh",
        "--bins",
        "--quiet",
    ]);
    if dir.file_name().is_some_and(|n| n == "release") {
        bridge.arg("--release");
    }
    assert!(
        bridge.status().unwrap().success(),
        "cargo build -p bridge --features zenoh failed"
    );
    dir
}

/// A free loopback port (TCP or UDP).
fn free_port(udp: bool) -> u16 {
    if udp {
        std::net::UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    } else {
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    }
}

/// A scratch directory and a hosts file putting robots 2 and 3 on a rehearsed host 1000 s
/// ahead, its bridge reaching ours on a free loopback port; with `camera`, also a second camera
/// on a third rehearsed host 250 s behind, seeing the floor right of x = 0.65 m (ours: left of
/// 0.85 m).
fn setup(name: &str, camera: bool) -> (PathBuf, PathBuf) {
    let pid = std::process::id();
    let out = std::env::temp_dir().join(format!("perimeter-lab-hosts-{name}-{pid}"));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let port = free_port(false);
    let mut text = format!(
        "lab = \"{name}{pid}\"\nlisten = \"tcp/127.0.0.1:{port}\"\n\n[[host]]\nname = \"arena-b\"\nrobots = [2, 3]\nconnect = \"tcp/127.0.0.1:{port}\"\nrehearse = true\nclock_offset_s = 1000.0\n"
    );
    if camera {
        let udp = free_port(true);
        text = text.replacen(
            "\n\n[[host]]",
            "\nsees = [0.0, 0.0, 0.85, 1.25]\n\n[[host]]",
            1,
        ) + &format!(
            "\n[[host]]\nname = \"camera-c\"\nconnect = \"tcp/127.0.0.1:{port}\"\nrehearse = true\nclock_offset_s = -250.0\ncamera = {{ number = 1, args = [\"run\", \"--listen\", \"127.0.0.1:{udp}\", \"--arena\", \"0,0,1.5,1.25\"], sees = [0.65, 0.0, 1.5, 1.25] }}\n"
        );
    }
    let hosts = out.join("hosts.toml");
    std::fs::write(&hosts, text).unwrap();
    (out, hosts)
}

fn lab_run(bins: &Path, hosts: &Path, run: &Path, namespace: &str) -> Command {
    let mut c = Command::new(bins.join("lab"));
    c.args(["run", "--hosts"])
        .arg(hosts)
        .arg("--out")
        .arg(run)
        .args(["--namespace", namespace]);
    c
}

fn metrics(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("metrics.json")).unwrap()).unwrap()
}

/// Three hosts: robots 2 and 3 driven from one, a second camera on another. The verdict passes
/// as on one host; the merge took frames from both cameras, and every robot changed cameras
/// once as the region crossed the floor.
#[test]
fn the_default_scenario_passes_with_robots_and_a_camera_on_other_hosts() {
    let bins = bin_dir();
    let (out, hosts) = setup("pass", true);
    let run = out.join("run");
    let result = lab_run(&bins, &hosts, &run, &format!("pass{}", std::process::id()))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    eprintln!("{stderr}");
    assert!(result.status.success(), "lab run failed");
    assert!(stderr.contains("lab: every host is up: arena-b (robots 2,3), camera-c (camera 1)"));

    let metrics = metrics(&run);
    assert_eq!(metrics["verdict"]["passed"], true, "{}", metrics["verdict"]);
    assert_eq!(metrics["network_stalls"], 0);
    assert!(
        metrics["camera"]
            .as_str()
            .unwrap()
            .starts_with("2 cameras, merged")
    );
    // Each host's driver drove its own two robots.
    let log = |p: &str| std::fs::read_to_string(run.join(p)).unwrap_or_default();
    assert!(log("robot_driver.log").contains("robot_driver: 2 robots"));
    assert!(log("arena-b/robot_driver.log").contains("robot_driver: 2 robots"));
    // The rehearsed hosts measured the control host's clock 1000 s behind and 250 s ahead.
    let far = log("arena-b/perimeter_bridge.log");
    let offset = common::offset_after(&far, "peer control joined (its clock ");
    assert!((offset + 1000.0).abs() < 0.005, "{far}");
    let cam = log("camera-c/perimeter_bridge.log");
    let offset = common::offset_after(&cam, "peer control joined (its clock ");
    assert!((offset - 250.0).abs() < 0.005, "{cam}");
    // Camera 1's bridge took the detections stamped on its own clock, none too old.
    let c1 = log("camera-c/camera_bridge.log");
    let status = c1
        .lines()
        .rev()
        .find_map(|l| l.strip_prefix("camera_bridge: status "))
        .unwrap_or_else(|| panic!("{c1}"));
    let c1 = camera_bridge::bridge::Counters::parse_status(status).unwrap();
    assert!(
        c1.frames > 100 && c1.detector_stamps == c1.frames,
        "{status}"
    );
    assert_eq!((c1.too_old, c1.future), (0, 0), "{status}");
    // The merge's last word: both cameras' frames taken, each robot handed over once (from the
    // left camera to the right), no disagreement between the two (noise of 2 mm against 3 cm).
    let merge = log("camera_merge.log");
    let last = camera_bridge::merge::final_status(&merge).unwrap_or_else(|| panic!("{merge}"));
    let field = |k: &str| -> u64 { *last.get(k).unwrap_or_else(|| panic!("{k} in {last:?}")) };
    assert!(field("camera0") > 300 && field("camera1") > 300, "{last:?}");
    assert_eq!(field("handovers"), 4, "{last:?}");
    assert_eq!(field("disagreements"), 0, "{last:?}");
    // Capture to wire, with the wire stamp from the far host's clock moved onto this one:
    // milliseconds, as on one host (a stamp left on its own clock would be 1000 s off).
    let p99_ms = metrics["latency"]["hops"]
        .as_array()
        .unwrap()
        .last()
        .unwrap()["p99_us"]
        .as_f64()
        .unwrap()
        * 1e-3;
    assert!(
        (0.0..200.0).contains(&p99_ms),
        "capture→wire p99 {p99_ms} ms"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// The pid of the running bridge of bus namespace `namespace`, from /proc.
fn bridge_of(namespace: &str) -> Option<i32> {
    std::fs::read_dir("/proc").ok()?.find_map(|e| {
        let e = e.ok()?;
        let pid: i32 = e.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
        let args: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
        let is_bridge = args
            .first()
            .is_some_and(|a| a.ends_with(b"perimeter_bridge"));
        let on_ns = args
            .windows(2)
            .any(|w| w[0] == b"--namespace" && w[1] == namespace.as_bytes());
        (is_bridge && on_ns).then_some(pid)
    })
}

/// A run of `lab run --hosts` under way: the scratch directory, the run's directory, the
/// running `lab` (its stderr read and echoed), the pid of the far host's bridge, and the proxy
/// its bridge connects through, if asked.
struct Running {
    out: PathBuf,
    run: PathBuf,
    lab: std::process::Child,
    far: i32,
    proxy: Option<std::process::Child>,
}

/// Starts a run named `name` (with a camera host: `camera`; `arena-b` connecting through a
/// `bridge_bench delay-proxy`: `proxy`) and returns `plan_s` seconds into its escort; `far`
/// names the host whose bridge is wanted.
fn run_until_escorting(name: &str, camera: bool, proxy: bool, plan_s: u32, far: &str) -> Running {
    let bins = bin_dir();
    let (out, hosts) = setup(name, camera);
    let proxy = proxy.then(|| {
        let text = std::fs::read_to_string(&hosts).unwrap();
        let control = text
            .lines()
            .find_map(|l| l.strip_prefix("listen = \"tcp/"))
            .and_then(|l| l.strip_suffix('"'))
            .unwrap()
            .to_string();
        let port = free_port(false);
        let child = Command::new(bins.join("bridge_bench"))
            .args(["delay-proxy", "--listen", &format!("127.0.0.1:{port}")])
            .args(["--to", &control, "--delay-ms", "0", "--cut-ms", "800"])
            .spawn()
            .unwrap();
        let text = text.replacen(
            &format!("connect = \"tcp/{control}\""),
            &format!("connect = \"tcp/127.0.0.1:{port}\""),
            1,
        );
        std::fs::write(&hosts, text).unwrap();
        // Listening before the far bridge connects.
        std::thread::sleep(Duration::from_millis(300));
        child
    });
    let run = out.join("run");
    let namespace = format!("{name}{}", std::process::id());
    let mut lab = lab_run(&bins, &hosts, &run, &namespace)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = lab.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            eprintln!("{line}");
            let _ = tx.send(line);
        }
    });
    // Generous: several runs share two cores.
    let escorting = Instant::now() + Duration::from_secs(300);
    let mark = format!("[escorting] plan time {plan_s}.");
    loop {
        let line = rx
            .recv_timeout(escorting.saturating_duration_since(Instant::now()))
            .expect("the escort did not get going");
        if line.contains(&mark) {
            break;
        }
    }
    // The rest of its lines are echoed by the thread, unread.
    drop(rx);
    let far = bridge_of(&format!("{namespace}-{far}")).expect("the far host's bridge");
    Running {
        out,
        run,
        lab,
        far,
        proxy,
    }
}

/// The run failed on the network stall it counted.
fn failed_on_the_network(run: &Path) {
    let m = metrics(run);
    assert_eq!(m["verdict"]["passed"], false);
    assert!(
        m["network_stalls"].as_u64().unwrap() >= 1,
        "{}",
        m["network_stalls"]
    );
    let kinds: Vec<&str> = m["verdict"]["violations"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|v| v["kind"].as_str())
        .collect();
    assert!(kinds.contains(&"network"), "{kinds:?}");
}

/// Robot `robot`'s wheel speeds on the wire: (t ns on the control host's clock, left, right).
fn wire_rows(run: &Path, robot: u32) -> Vec<(u64, i64, i64)> {
    let wire = std::fs::read_to_string(run.join("wire.csv")).unwrap();
    wire.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f.get(1)?.parse::<u32>().ok()? == robot).then_some((
                f[0].parse().ok()?,
                f.get(2)?.parse().ok()?,
                f.get(3)?.parse().ok()?,
            ))
        })
        .collect()
}

/// Moving before `at_ns`, a zero command on the wire within 0.5 s after; returns it.
fn stopped_within_half_a_second(rows: &[(u64, i64, i64)], at_ns: u64, robot: u32) -> u64 {
    assert!(
        rows.iter().any(|&(t, l, r)| t < at_ns && (l, r) != (0, 0)),
        "robot {robot} never moved"
    );
    let stop = rows
        .iter()
        .find(|&&(t, l, r)| t >= at_ns && (l, r) == (0, 0))
        .unwrap_or_else(|| panic!("robot {robot} got no stop"));
    let after = (stop.0 - at_ns) as f64 * 1e-9;
    assert!(after < 0.5, "robot {robot} stopped {after:.3} s after");
    stop.0
}

/// The far host's bridge dies mid-escort: its robots are stopped on the wire within half a
/// second, the run ends failed, and the verdict counts the network stall.
#[test]
fn a_host_lost_mid_run_stops_its_robots_and_fails_the_verdict() {
    let Running {
        out,
        run,
        mut lab,
        far,
        ..
    } = run_until_escorting("lost", false, false, 3, "arena-b");
    let killed_ns = bus::now_ns();
    // SAFETY: kill(2) on a process this test's run started.
    unsafe { libc::kill(far, libc::SIGKILL) };
    let status = lab.wait().unwrap();
    assert!(!status.success(), "the run should fail when a host is lost");
    failed_on_the_network(&run);
    // Robots 2 and 3: moving before the kill, a zero command on the wire within 0.5 s after,
    // and nothing but zeros after it.
    for robot in [2u32, 3] {
        let rows = wire_rows(&run, robot);
        let stop = stopped_within_half_a_second(&rows, killed_ns, robot);
        assert!(
            rows.iter()
                .filter(|&&(t, _, _)| t > stop)
                .all(|&(_, l, r)| (l, r) == (0, 0)),
            "robot {robot} moved again"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// After a stall of robots 2 and 3's host: the run failed on it, the far bridge said
/// `stall` ("stood still" or "silent"), held both robots and released both, the planner lost
/// both, and neither moved within 3 s of `at_ns`, a stop coming within 0.5 s.
fn held_until_lost(run: &Path, at_ns: u64, stall: &str) {
    failed_on_the_network(run);
    let log = |p: &str| std::fs::read_to_string(run.join(p)).unwrap_or_default();
    let far_log = log("arena-b/perimeter_bridge.log");
    assert!(
        far_log.contains(&format!("network stall: peer control {stall}"))
            && far_log.contains("holding robots [2, 3]")
            && far_log.contains("robot 2 released")
            && far_log.contains("robot 3 released")
            && far_log.contains("(still held: [])"),
        "{far_log}"
    );
    let planner = log("planner.log");
    assert!(
        planner.contains("robot 2 lost at") && planner.contains("robot 3 lost at"),
        "{planner}"
    );
    for robot in [2u32, 3] {
        let rows = wire_rows(run, robot);
        let stop = stopped_within_half_a_second(&rows, at_ns, robot);
        let still_until = at_ns + 3_000_000_000;
        assert!(
            rows.iter()
                .filter(|&&(t, _, _)| t > stop && t < still_until)
                .all(|&(_, l, r)| (l, r) == (0, 0)),
            "robot {robot} moved within 3 s of the stall"
        );
    }
}

/// The far host's bridge freezes for 0.8 s mid-escort (SIGSTOP: a hung process, and to the
/// control host a partition): its robots stop within half a second (the driver's command
/// timeout, then the bridge's stop once it runs again) and stay stopped when it wakes, though
/// the control host's trackers never stopped commanding them: the bridge holds them, their
/// link status withheld, until the planner has lost them and re-spaced without them. Robots
/// lost by link wait 2 s healthy before they rejoin, so none moves for 3 s from the freeze.
#[test]
fn a_frozen_host_holds_its_robots_until_the_planner_has_lost_them() {
    let Running {
        out,
        run,
        mut lab,
        far,
        ..
    } = run_until_escorting("freeze", false, false, 3, "arena-b");
    let frozen_ns = bus::now_ns();
    // SAFETY: kill(2) on a process this test's run started.
    unsafe { libc::kill(far, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(800));
    // SAFETY: as above.
    unsafe { libc::kill(far, libc::SIGCONT) };
    let status = lab.wait().unwrap();
    assert!(!status.success(), "the run should fail on the stall");
    held_until_lost(&run, frozen_ns, "unheard while this bridge stood still");
    let _ = std::fs::remove_dir_all(&out);
}

/// The network between the hosts is cut for 0.8 s mid-escort, both bridges running: a proxy
/// between them holds every byte both ways, and delivers them all when the cut ends, as TCP
/// does over a cable pulled and plugged back. The far bridge hears the control host fall
/// silent, stops its robots and holds them; the commands queued in the cut arrive in a burst
/// and are not forwarded; the robots stay stopped until the planner has lost them.
#[test]
fn a_network_cut_holds_the_far_robots_until_the_planner_has_lost_them() {
    let Running {
        out,
        run,
        mut lab,
        proxy,
        ..
    } = run_until_escorting("cut", false, true, 3, "arena-b");
    let mut proxy = proxy.unwrap();
    let cut_ns = bus::now_ns();
    // SAFETY: kill(2) on a process this test started.
    unsafe { libc::kill(proxy.id() as i32, libc::SIGUSR1) };
    let status = lab.wait().unwrap();
    let _ = proxy.kill();
    let _ = proxy.wait();
    assert!(!status.success(), "the run should fail on the stall");
    held_until_lost(&run, cut_ns, "silent for 300 ms");
    let _ = std::fs::remove_dir_all(&out);
}

/// Robot `robot`'s true x (m) at `at_ns` (the arena's truth.csv, on the control host's clock).
fn true_x(run: &Path, robot: u32, at_ns: u64) -> f64 {
    let truth = std::fs::read_to_string(run.join("truth.csv")).unwrap();
    truth
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let t: u64 = f.first()?.parse().ok()?;
            (f.get(1)?.parse::<u32>().ok()? == robot && t <= at_ns)
                .then_some(f.get(2)?.parse::<f64>().ok()?)
        })
        .last()
        .unwrap()
}

/// The second camera's host dies late in the escort, when the region has crossed into the part
/// of the floor only that camera sees: the merge says the camera is silent, the robots there
/// are not visible any more, their trackers hold them — a zero on the wire within half a second
/// and nothing else after — and the run fails on the network stall.
#[test]
fn a_camera_host_lost_mid_run_stops_the_robots_only_it_saw() {
    let Running {
        out,
        run,
        mut lab,
        far,
        ..
    } = run_until_escorting("camera", true, false, 22, "camera-c");
    let killed_ns = bus::now_ns();
    // SAFETY: kill(2) on a process this test's run started.
    unsafe { libc::kill(far, libc::SIGKILL) };
    let status = lab.wait().unwrap();
    assert!(
        !status.success(),
        "the run should fail when a camera's host is lost"
    );
    failed_on_the_network(&run);
    let merge = std::fs::read_to_string(run.join("camera_merge.log")).unwrap();
    assert!(merge.contains("camera 1 silent for 300 ms"), "{merge}");
    let mut only_camera_1 = 0;
    for robot in 0..4u32 {
        if true_x(&run, robot, killed_ns) <= 0.85 + 0.05 {
            continue;
        }
        only_camera_1 += 1;
        let rows = wire_rows(&run, robot);
        let stop = stopped_within_half_a_second(&rows, killed_ns, robot);
        assert!(
            rows.iter()
                .filter(|&&(t, _, _)| t > stop)
                .all(|&(_, l, r)| (l, r) == (0, 0)),
            "robot {robot} moved again"
        );
    }
    assert!(only_camera_1 >= 2, "the region had not crossed over");
    let _ = std::fs::remove_dir_all(&out);
}
