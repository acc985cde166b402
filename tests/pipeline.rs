//! The pipeline end to end: `lab run` with the simulated arena, every process real and
//! separate, each test in its own bus namespace so they can run in parallel.

use e2e::{bin, scratch, workspace};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn namespace(test: &str) -> String {
    format!("e2e-{}-{test}", std::process::id())
}

/// `lab run` of the short scenario in namespace `ns`, writing to `dir`.
fn short_run(ns: &str, dir: &Path) -> Command {
    let mut cmd = Command::new(bin("lab"));
    cmd.current_dir(workspace())
        .args([
            "run",
            "tests/data/short_lab.toml",
            "--namespace",
            ns,
            "--out",
        ])
        .arg(dir);
    cmd
}

fn wire(dir: &Path) -> Vec<(u64, u32, i32, i32)> {
    e2e::wire_log(dir)
}

fn pids(dir: &Path) -> Vec<(String, i32)> {
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("pids.json")).unwrap()).unwrap();
    json.as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_i64().unwrap() as i32))
        .collect()
}

fn alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(pid, 0) == 0 }
}

fn assert_clean(dir: &Path, ns: &str) {
    for (name, pid) in pids(dir) {
        assert!(!alive(pid), "{name} (pid {pid}) is still running");
    }
    assert_eq!(
        bus::ports::namespace_files(ns),
        Vec::<String>::new(),
        "iceoryx2 files of {ns} remain"
    );
}

fn last_commands_are_stops(dir: &Path, robots: u32) {
    let log = wire(dir);
    for r in 0..robots {
        let last = log
            .iter()
            .rev()
            .find(|w| w.1 == r)
            .unwrap_or_else(|| panic!("robot {r} never got a command"));
        assert_eq!(
            (last.2, last.3),
            (0, 0),
            "robot {r}'s last command is not a stop"
        );
    }
}

/// `lab latency RUN.mcap` against an independent reading of the same recording: the first
/// write of each command that answers a new frame, capture → wire.
fn offline_latency_matches_the_recording(dir: &Path) {
    let mcap = dir.join("run.mcap");
    let (svg, trace) = (dir.join("latency.svg"), dir.join("trace.json"));
    let out = Command::new(bin("lab"))
        .args(["latency", mcap.to_str().unwrap(), "--json"])
        .args([
            "--svg",
            svg.to_str().unwrap(),
            "--trace",
            trace.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    let bytes = std::fs::read(&mcap).unwrap();
    let mut last: std::collections::HashMap<u64, (u64, u64)> = Default::default();
    let mut e2e = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != "/link" {
            continue;
        }
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let n = |k: &str| v[k].as_u64().unwrap();
        if n("sent") == 0 || n("capture_ns") == 0 || n("tracker_receive_ns") == 0 {
            continue;
        }
        let (seq, capture) = (n("sequence"), n("capture_ns"));
        let prev = last.insert(n("robot_id"), (seq, capture));
        if prev.is_some_and(|(s, c)| s == seq || c == capture) {
            continue;
        }
        e2e.push(n("wire_write_ns") - capture);
    }
    e2e.sort_unstable();
    let end = &got["hops"][5];
    assert_eq!(end["count"].as_u64().unwrap(), e2e.len() as u64, "{end}");
    let exact = |p: f64| e2e[((e2e.len() as f64 * p).ceil() as usize).max(1) - 1] as f64 * 1e-3;
    for (key, p) in [("p50_us", 0.5), ("p99_us", 0.99)] {
        let v = end[key].as_f64().unwrap();
        assert!(
            (v - exact(p)).abs() <= exact(p) * 1e-3 + 1e-3,
            "{key}: {v} vs {}",
            exact(p)
        );
    }
    assert!(std::fs::read_to_string(&svg).unwrap().starts_with("<svg"));
    let t: serde_json::Value = serde_json::from_slice(&std::fs::read(&trace).unwrap()).unwrap();
    let events = t["traceEvents"].as_array().unwrap();
    let flows_ended = events.iter().filter(|e| e["ph"] == "f").count();
    assert_eq!(flows_ended as u64, end["count"].as_u64().unwrap());
    let names: Vec<&str> = events
        .iter()
        .filter(|e| e["name"] == "process_name")
        .filter_map(|e| e["args"]["name"].as_str())
        .collect();
    for p in ["camera_bridge", "tracker 0", "tracker 3", "robot_driver"] {
        assert!(names.contains(&p), "no {p} track in {names:?}");
    }
}

#[test]
fn four_robots_gather_escort_and_stop() {
    let dir = scratch("pipeline-run");
    let ns = namespace("run");
    let run = short_run(&ns, &dir)
        .args(["--patrol", "3"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(4));
    // Ctrl-Z and `fg` on a process (SIGSTOP, SIGCONT) interrupts its wait; it must carry on, or
    // the run would end with it.
    for (name, pid) in pids(&dir) {
        if ["tracker-0", "robot_driver", "planner", "camera_bridge"].contains(&name.as_str()) {
            // SAFETY: signals to our own run's processes.
            unsafe { libc::kill(pid, libc::SIGSTOP) };
            std::thread::sleep(Duration::from_millis(30));
            unsafe { libc::kill(pid, libc::SIGCONT) };
        }
    }
    // Live latency, alongside the run once it is under way.
    let live = Command::new(bin("lab"))
        .args(["latency", "--namespace", &ns, "--duration", "3", "--json"])
        .output()
        .unwrap();
    let out = run.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "lab run failed:\n{stderr}");
    assert!(
        live.status.success(),
        "lab latency (live) failed: {}",
        String::from_utf8_lossy(&live.stderr)
    );
    let live: serde_json::Value = serde_json::from_slice(&live.stdout).unwrap();
    // Three seconds at 30 Hz, four robots: every hop measured, nearly every frame answered.
    let hops = live["hops"].as_array().unwrap();
    assert_eq!(hops.len(), 6);
    assert!(live["frames"].as_u64().unwrap() >= 60, "{live}");
    for h in hops {
        assert!(h["count"].as_u64().unwrap() >= 60, "{h}");
        assert!(h["p50_us"].as_f64().unwrap() <= h["p99_us"].as_f64().unwrap());
    }
    assert_eq!(live["robots"].as_array().unwrap().len(), 4);
    offline_latency_matches_the_recording(&dir);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    assert!(m["gather_time_s"].as_f64().unwrap() > 0.0, "{m}");
    // Every safety limit held (what breaks them: tests/verdict.rs).
    assert_eq!(
        m["verdict"]["passed"].as_bool(),
        Some(true),
        "{}",
        m["verdict"]
    );
    assert_eq!(m["verdict"]["poses"].as_str(), Some("truth"));
    assert!(
        m["plan_time_covered_s"].as_f64().unwrap() >= m["plan_duration_s"].as_f64().unwrap(),
        "{m}"
    );
    let (mean, max) = (
        m["mean_tracking_error_m"].as_f64().unwrap(),
        m["max_tracking_error_m"].as_f64().unwrap(),
    );
    assert!(
        mean <= 0.02 && max <= 0.05,
        "tracking error mean {mean} m, max {max} m"
    );
    for r in m["robots"].as_array().unwrap() {
        assert!(r["samples"].as_u64().unwrap() > 100, "{r}");
    }
    // Even spacing by default: the robots guarded the boundary evenly — every gap within the
    // verdict's limits once settled, and no boundary point waited much longer than its share.
    assert_eq!(m["spacing"].as_str(), Some("even"));
    let limits = &m["verdict"]["limits"]["gaps"];
    assert_eq!(
        (limits[0].as_f64(), limits[1].as_f64()),
        (Some(0.85), Some(1.15))
    );
    let judged = &m["verdict"]["measured"]["gaps"];
    let (small, large) = (judged[0].as_f64().unwrap(), judged[1].as_f64().unwrap());
    assert!(small >= 0.85 && large <= 1.15, "gaps {small} .. {large}");
    let ratio = m["guard"]["revisit_ratio"].as_f64().unwrap();
    assert!(ratio > 0.8 && ratio < 1.2, "revisit ratio {ratio}");
    assert!(m["guard"]["gap_range"].as_array().unwrap().len() > 50);
    assert!(
        m["min_obstacle_distance_m"].as_f64().unwrap() >= m["body_radius_m"].as_f64().unwrap(),
        "{m}"
    );
    assert!(m["latency"]["hops"][5]["count"].as_u64().unwrap() > 100);
    assert!(
        std::fs::read_to_string(dir.join("report.html"))
            .unwrap()
            .contains("<svg")
    );
    last_commands_are_stops(&dir, 4);
    assert_clean(&dir, &ns);

    // Every channel went into the MCAP recording, poses logged at their capture stamps.
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap();
    let mut topics = std::collections::BTreeSet::new();
    let mut sequences = Vec::new();
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        topics.insert(msg.channel.topic.clone());
        assert_eq!(msg.channel.message_encoding, "json");
        if msg.channel.topic == "/poses" {
            let v: serde_json::Value = serde_json::from_slice(&msg.data).unwrap();
            assert_eq!(v["capture_ns"].as_u64().unwrap(), msg.log_time);
            sequences.push(v["sequence"].as_u64().unwrap());
        }
    }
    for t in [
        "/poses",
        "/plan",
        "/robots/0/command",
        "/robots/3/command",
        "/link",
    ] {
        assert!(topics.contains(t), "{t} missing from {topics:?}");
    }
    assert_eq!(
        sequences.len() as u64,
        m["frames_received"].as_u64().unwrap()
    );
    assert!(sequences.windows(2).all(|w| w[1] > w[0]));
}

/// Starts `lab run` on the short scenario and waits until the plan is being escorted.
/// `lab run` of the short scenario with `extra` options, once it is escorting.
fn start_escorting(
    test: &str,
    extra: &[&str],
) -> (
    std::process::Child,
    std::path::PathBuf,
    String,
    std::sync::mpsc::Receiver<String>,
) {
    let dir = scratch(test);
    let ns = namespace(test);
    let mut child = short_run(&ns, &dir)
        .args(["--patrol", "30"])
        .args(extra)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        let line = rx
            .recv_timeout(Duration::from_secs(90))
            .expect("lab output");
        if line.contains("[escorting]") {
            break;
        }
        assert!(Instant::now() < deadline, "never reached escorting");
    }
    (child, dir, ns, rx)
}

fn first_stop_after(dir: &Path, robot: u32, t: u64) -> Option<u64> {
    wire(dir)
        .into_iter()
        .find(|w| w.1 == robot && w.0 >= t && w.2 == 0 && w.3 == 0)
        .map(|w| w.0)
}

/// One second into escorting, SIGKILLs the named process of the run; returns when (monotonic ns).
fn kill_soon(dir: &Path, name: &str) -> u64 {
    std::thread::sleep(Duration::from_secs(1));
    let (_, pid) = pids(dir).into_iter().find(|(n, _)| n == name).unwrap();
    let killed = bus::now_ns();
    // SAFETY: killing a process this test started (through lab).
    unsafe { libc::kill(pid, libc::SIGKILL) };
    killed
}

#[test]
fn a_killed_tracker_stops_its_robot_and_is_reported() {
    let (mut child, dir, ns, rx) = start_escorting("kill-tracker", &[]);
    let killed = kill_soon(&dir, "tracker-1");
    let status = child.wait().unwrap();
    let output: Vec<String> = rx.try_iter().collect();
    assert!(!status.success());
    assert!(
        output
            .iter()
            .any(|l| l.contains("tracker-1 exited unexpectedly") && l.contains("9")),
        "{output:#?}"
    );
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    assert!(
        m["verdict"]["violations"]
            .as_array()
            .unwrap()
            .iter()
            .any(|v| v["kind"] == "process" && v["process"] == "tracker-1"),
        "{}",
        m["verdict"]
    );
    let stop = first_stop_after(&dir, 1, killed).expect("robot 1 was never stopped");
    assert!(
        stop - killed <= 500_000_000,
        "robot 1 stopped {} ms after the kill",
        (stop - killed) / 1_000_000
    );
    last_commands_are_stops(&dir, 4);
    assert_clean(&dir, &ns);
}

/// With the real-time setup (the safety behaviour must not depend on scheduling).
#[test]
fn a_killed_camera_bridge_stops_every_robot() {
    let (mut child, dir, ns, _rx) = start_escorting("kill-camera", &["--realtime"]);
    let killed = kill_soon(&dir, "camera_bridge");
    let status = child.wait().unwrap();
    assert!(!status.success());
    for r in 0..4 {
        let stop = first_stop_after(&dir, r, killed)
            .unwrap_or_else(|| panic!("robot {r} was never stopped"));
        assert!(
            stop - killed <= 500_000_000,
            "robot {r} stopped {} ms after the kill",
            (stop - killed) / 1_000_000
        );
    }
    // Every hot-path process was started with its setup: the trackers pinned round-robin (which
    // needs no privilege), priorities in force or refused with a warning.
    let cpus = bus::rt::allowed_cpus();
    let log = |name: &str| std::fs::read_to_string(dir.join(format!("{name}.log"))).unwrap();
    for name in ["camera_bridge", "robot_driver"] {
        assert!(log(name).contains(": real-time: "), "{name}: {}", log(name));
    }
    for k in 0..4 {
        let text = log(&format!("tracker-{k}"));
        let line = text
            .lines()
            .find(|l| l.contains("real-time:"))
            .unwrap_or("");
        let cpu = format!("CPU {}", cpus[k % cpus.len()]);
        assert!(
            line.split(", ").any(|p| p.ends_with(&cpu)),
            "tracker-{k}: {text}"
        );
        assert!(
            line.contains("memory locked") || text.contains("warning: memory not locked"),
            "tracker-{k}: {text}"
        );
    }
    assert_clean(&dir, &ns);
}

/// A command's (mode, v, ω, left, right).
type Cmd = (u64, f64, f64, i64, i64);

/// (robot, frame sequence) → command, for every command in a recording.
fn commands_by_frame(path: &Path) -> std::collections::BTreeMap<(u64, u64), Cmd> {
    let bytes = std::fs::read(path).unwrap();
    let msgs: Vec<(String, serde_json::Value)> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .map(|m| {
            (
                m.channel.topic.clone(),
                serde_json::from_slice(&m.data).unwrap(),
            )
        })
        .collect();
    let frame_of: std::collections::HashMap<u64, u64> = msgs
        .iter()
        .filter(|(t, _)| t == "/poses")
        .map(|(_, v)| {
            (
                v["capture_ns"].as_u64().unwrap(),
                v["sequence"].as_u64().unwrap(),
            )
        })
        .collect();
    msgs.iter()
        .filter(|(t, _)| t.ends_with("/command"))
        .filter_map(|(_, v)| {
            let seq = *frame_of.get(&v["capture_ns"].as_u64()?)?;
            Some((
                (v["robot_id"].as_u64()?, seq),
                (
                    v["mode"].as_u64()?,
                    v["v"].as_f64()?,
                    v["omega"].as_f64()?,
                    v["left"].as_i64()?,
                    v["right"].as_i64()?,
                ),
            ))
        })
        .collect()
}

#[test]
fn a_replay_reproduces_the_trackers_commands() {
    let live = scratch("replay-live");
    let (ns_live, ns_replay) = (namespace("replay-live"), namespace("replay-again"));
    let run = |args: &[&str]| {
        let o = Command::new(bin("lab"))
            .current_dir(workspace())
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run(&[
        "run",
        "tests/data/short_lab.toml",
        "--namespace",
        &ns_live,
        "--patrol",
        "2",
        "--out",
        live.to_str().unwrap(),
    ]);
    let again = scratch("replay-again");
    let recording = live.join("run.mcap");
    run(&[
        "run",
        "tests/data/short_lab.toml",
        "--replay",
        recording.to_str().unwrap(),
        "--namespace",
        &ns_replay,
        "--out",
        again.to_str().unwrap(),
    ]);
    assert!(
        !again.join("wire.csv").exists(),
        "robots stay off in a replay"
    );
    let (a, b) = (
        commands_by_frame(&recording),
        commands_by_frame(&again.join("run.mcap")),
    );
    let mut compared = 0;
    for (key, x) in &a {
        let Some(y) = b.get(key) else { continue };
        if x.0 != 0 || y.0 != 0 {
            continue; // compare tracking commands
        }
        compared += 1;
        assert!(
            (x.1 - y.1).abs() < 1e-9 && (x.2 - y.2).abs() < 1e-9 && x.3 == y.3 && x.4 == y.4,
            "robot {} frame {}: {x:?} vs {y:?}",
            key.0,
            key.1
        );
    }
    assert!(
        compared > 400,
        "only {compared} tracking commands in common"
    );
    assert_clean(&again, &ns_replay);
}

#[test]
fn a_run_refuses_a_namespace_other_processes_use_and_clears_what_a_crashed_one_left() {
    let ns = namespace("in-use");
    let dir = scratch("in-use");
    let run = || short_run(&ns, &dir).output().unwrap();
    let mut tracker = Command::new(bin("tracker"));
    tracker.args(["run", "--robot", "0", "--namespace", &ns]);
    let (mut holder, _) = e2e::start_until(tracker, "waiting for a plan");
    let o = run();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "namespace {ns} is in use by tracker-0: stop those processes or pick another \
             --namespace"
        )),
        "{stderr}"
    );
    assert!(!dir.join("pids.json").exists(), "nothing was started");
    // Killed without a chance to clean up, it leaves its node and files behind; the next run
    // clears them and runs.
    holder.kill().unwrap();
    holder.wait().unwrap();
    assert!(!bus::ports::namespace_files(&ns).is_empty());
    let o = run();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_clean(&dir, &ns);
}

/// The driver's own shutdown cannot run after SIGKILL, and the firmware keeps the last speeds:
/// the supervisor stops every robot directly (`robot_driver stop`) as soon as it sees the death.
#[test]
fn a_killed_driver_is_backed_up_by_the_lab_stopping_every_robot_directly() {
    let (mut child, dir, ns, rx) = start_escorting("kill-driver", &[]);
    let killed = kill_soon(&dir, "robot_driver");
    let status = child.wait().unwrap();
    let output: Vec<String> = rx.try_iter().collect();
    assert!(!status.success());
    assert!(
        output
            .iter()
            .any(|l| l.contains("robot_driver exited unexpectedly")),
        "{output:#?}"
    );
    assert_eq!(
        output
            .iter()
            .filter(|l| l.contains(" stopped (reply read"))
            .count(),
        4,
        "{output:#?}"
    );
    for r in 0..4 {
        let stop = first_stop_after(&dir, r, killed)
            .unwrap_or_else(|| panic!("robot {r} was never stopped"));
        // Seen within the supervisor's 100 ms tick, stopped in well under a second.
        assert!(
            stop - killed <= 1_000_000_000,
            "robot {r} stopped {} ms after the kill",
            (stop - killed) / 1_000_000
        );
    }
    last_commands_are_stops(&dir, 4);
    assert_clean(&dir, &ns);
}
