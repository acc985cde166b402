//! `lab run`'s verdict and the bridge's honest stamps end to end: faults injected into the real
//! processes — a camera whose frames arrive 1.5 s late, a robot whose wheels block, a 5 Hz
//! camera — and what the exit code, `metrics.json`, the true poses and the wire say.

use e2e::{bin, scratch, workspace};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn namespace(test: &str) -> String {
    format!("e2e-{}-{test}", std::process::id())
}

/// `lab run` of the short scenario with `extra` options: its output and report directory.
fn lab_run(test: &str, extra: &[&str]) -> (Output, PathBuf) {
    let dir = scratch(test);
    let out = Command::new(bin("lab"))
        .current_dir(workspace())
        .args(["run", "tests/data/short_lab.toml", "--namespace"])
        .arg(namespace(test))
        .arg("--out")
        .arg(&dir)
        .args(extra)
        .output()
        .expect("start lab run");
    (out, dir)
}

fn metrics(dir: &Path, out: &Output) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("metrics.json")).unwrap_or_else(|_| {
        panic!(
            "no metrics.json; stderr:\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    serde_json::from_str(&text).unwrap()
}

/// (t_ns, robot, x, y) rows of the arena's true poses.
fn truth(dir: &Path) -> Vec<(u64, u64, f64, f64)> {
    std::fs::read_to_string(dir.join("truth.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].parse().unwrap(),
                f[1].parse().unwrap(),
                f[2].parse().unwrap(),
                f[3].parse().unwrap(),
            )
        })
        .collect()
}

fn kinds(m: &serde_json::Value) -> Vec<(String, Vec<u64>)> {
    m["verdict"]["violations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| {
            (
                v["kind"].as_str().unwrap().to_string(),
                v["robots"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|r| r.as_u64().unwrap())
                    .collect(),
            )
        })
        .collect()
}

/// The camera's frames arrive 1.5 s after capture: the bridge drops every one (it used to
/// restamp them with the receive time, and the trackers steered on 1.5 s old poses out of the
/// arena), the trackers and the driver hold the robots, and the verdict says why.
#[test]
fn a_stale_camera_is_dropped_and_counted_and_the_robots_are_held() {
    let (out, dir) = lab_run(
        "stale-camera",
        &["--camera-latency", "1.5", "--duration", "6"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let m = metrics(&dir, &out);
    let bridge = &m["camera_bridge"];
    assert!(bridge["too_old"].as_u64().unwrap() >= 60, "{bridge}");
    assert_eq!(bridge["frames"].as_u64(), Some(0), "{bridge}");
    assert_eq!(m["frames_received"].as_u64(), Some(0));
    // The bridge's own log says so while it happens.
    let log = std::fs::read_to_string(dir.join("camera_bridge.log")).unwrap();
    assert!(log.contains("s old (limit 1.000 s)"), "{log}");
    assert!(
        log.contains("camera_bridge: status frames=0 too_old="),
        "{log}"
    );
    // The progress line explains the stall.
    assert!(
        stderr.contains("no pose frame in") && stderr.contains("with capture stamps too old"),
        "{stderr}"
    );
    let v = &m["verdict"];
    assert_eq!(v["passed"].as_bool(), Some(false));
    let k = kinds(&m);
    for r in 0..4 {
        assert!(k.contains(&("no_fresh_pose".into(), vec![r])), "{k:?}");
    }
    for x in v["violations"].as_array().unwrap() {
        assert!(x["value"].as_f64().unwrap() > 3.0, "{x}");
        assert_eq!(x["limit"].as_f64(), Some(1.0));
    }
    assert!(stderr.contains("[no_fresh_pose] robot 0"), "{stderr}");
    // Held: every command on the wire is a stop, and no robot moved a millimetre.
    let wire = e2e::wire_log(&dir);
    assert!(!wire.is_empty());
    assert!(
        wire.iter().all(|w| w.2 == 0 && w.3 == 0),
        "a robot was driven"
    );
    let t = truth(&dir);
    assert!(t.len() >= 4 * 100, "{} true poses", t.len());
    for r in 0..4 {
        let mine: Vec<_> = t.iter().filter(|p| p.1 == r).collect();
        let (first, last) = (mine[0], mine[mine.len() - 1]);
        let moved = ((last.2 - first.2).powi(2) + (last.3 - first.3).powi(2)).sqrt();
        assert!(moved < 1e-3, "robot {r} moved {moved} m");
        assert!(
            mine.iter()
                .all(|p| (0.0..=1.2).contains(&p.2) && (0.0..=1.0).contains(&p.3)),
            "robot {r} left the arena"
        );
    }
    assert!(
        std::fs::read_to_string(dir.join("report.html"))
            .unwrap()
            .contains("Verdict: FAILED")
    );
}

/// Robot 1's wheels block for 3 s in the middle of the plan: the link is fine, the robot falls
/// far behind S_1(t); the run fails on its tracking error, with the number and the time, and on
/// the spacing it broke (and a neighbour held up behind it may fail on its own tracking error
/// and on touching it).
#[test]
fn a_blocked_robot_fails_the_verdict_on_its_tracking_error() {
    // 600 packets at the 30 Hz camera's pace is ~20 s after the driver connects: inside the
    // escort (a 9 s plan and 25 s of patrolling the final boundary, which the tracking limit
    // covers too), however long planning and gathering take here.
    let (out, dir) = lab_run(
        "blocked-robot",
        &["--fault", "1:block=600:3000", "--patrol", "25"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let m = metrics(&dir, &out);
    assert!(
        m["ending"]
            .as_str()
            .unwrap()
            .starts_with("completed the plan"),
        "{}",
        m["ending"]
    );
    let violations = m["verdict"]["violations"].as_array().unwrap();
    // Robot 1 fails on its tracking error. Bodies are rigid in the arena: a neighbour that
    // runs into the blocked robot is held up by it and may fail too, touching it.
    let tracking: Vec<_> = violations
        .iter()
        .filter(|v| v["kind"] == "tracking_error")
        .collect();
    let mine: Vec<_> = tracking
        .iter()
        .filter(|v| v["robots"] == serde_json::json!([1]))
        .collect();
    assert_eq!(mine.len(), 1, "{violations:#?}");
    assert!(
        violations
            .iter()
            .all(|v| ["tracking_error", "robot_distance", "spacing"]
                .contains(&v["kind"].as_str().unwrap())),
        "{violations:#?}"
    );
    // The boundary was not guarded evenly meanwhile: the blocked robot's gap ahead opened, the
    // one behind it closed.
    let spacing: Vec<_> = violations
        .iter()
        .filter(|v| v["kind"] == "spacing")
        .collect();
    assert!(!spacing.is_empty(), "{violations:#?}");
    assert!(
        spacing
            .iter()
            .all(|v| v["t_s"].as_f64().unwrap() > 5.0 && v["value"].as_f64().is_some()),
        "{spacing:#?}"
    );
    let x = mine[0];
    let limit = x["limit"].as_f64().unwrap();
    // The scenario's tracking allowance (1.5 cm) + the gather tolerance (3 cm).
    assert!((limit - 0.045).abs() < 1e-9, "{x}");
    // 3 s at 0.1 m/s behind, less what the controller catches up on the way.
    assert!(x["value"].as_f64().unwrap() > 0.1, "{x}");
    assert!(x["t_s"].as_f64().unwrap() > 5.0, "{x}");
    assert!(x["duration_s"].as_f64().unwrap() > 1.0, "{x}");
    assert!(
        (m["robots"][1]["max_tracking_error_m"].as_f64().unwrap() - x["value"].as_f64().unwrap())
            .abs()
            < 1e-9
    );
    // The link kept answering: no link violation.
    assert!(
        violations.iter().all(|v| v["kind"] != "link"),
        "{violations:#?}"
    );
    assert!(
        stderr.contains("[tracking_error] robot 1: tracking error"),
        "{stderr}"
    );
    // The arena really held robot 1 still for the 3 s.
    let mine: Vec<_> = truth(&dir).into_iter().filter(|p| p.1 == 1).collect();
    let mut still = 0u64;
    let mut longest = 0u64;
    for w in mine.windows(2) {
        if w[0].2 == w[1].2 && w[0].3 == w[1].3 {
            still += w[1].0 - w[0].0;
            longest = longest.max(still);
        } else {
            still = 0;
        }
    }
    assert!(
        longest >= 2_500_000_000,
        "robot 1 stood still {longest} ns at most"
    );
}

/// A 5 Hz camera answers every 200 ms, the driver's default command timeout: the simulated
/// fleet gets three frame periods instead, so no robot stops and goes. A camera so slow that a
/// pose outlives the trackers' 0.3 s before the next frame is refused before anything starts.
#[test]
fn a_5_hz_camera_runs_without_stop_and_go_and_a_slower_one_is_refused() {
    let (out, dir) = lab_run("camera-5hz", &["--camera-rate", "5", "--patrol", "15"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let fleet = std::fs::read_to_string(dir.join("fleet.toml")).unwrap();
    assert!(fleet.contains("\ncmd_timeout_ms = 600\n"), "{fleet}");
    let m = metrics(&dir, &out);
    let v = &m["verdict"];
    assert_eq!(v["passed"].as_bool(), Some(true), "{v}");
    assert_eq!(v["measured"]["stale_stops"].as_u64(), Some(0), "{v}");
    for r in m["robots"].as_array().unwrap() {
        assert_eq!(r["stale_stops"].as_u64(), Some(0), "{r}");
        // 5 Hz over a 9 s plan and 15 s of patrolling.
        assert!(r["samples"].as_u64().unwrap() > 100, "{r}");
    }
    assert!(stderr.contains("lab: verdict: passed"), "{stderr}");

    let (out, dir) = lab_run("camera-3hz", &["--camera-rate", "3"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("every robot would stop and go between frames")
            && stderr.contains("use --camera-rate 4 Hz or more"),
        "{stderr}"
    );
    assert!(!dir.join("pids.json").exists(), "nothing was started");
}

/// Poses 0.5 s late get through the bridge (under its 1 s limit) but not the trackers' 0.3 s
/// check: the robots never move, the lab sits in gathering, and now it says why.
#[test]
fn late_poses_hold_the_robots_and_the_lab_says_why() {
    let (out, dir) = lab_run(
        "late-poses",
        &["--camera-latency", "0.5", "--duration", "7"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.lines().any(|l| l.contains("[gathering]")
            && l.contains("robot 2: poses 5")
            && l.contains("ms old, driver holding")),
        "{stderr}"
    );
    let m = metrics(&dir, &out);
    assert_eq!(m["camera_bridge"]["too_old"].as_u64(), Some(0));
    let violations = m["verdict"]["violations"].as_array().unwrap();
    for r in 0..4u64 {
        let v = violations
            .iter()
            .find(|v| v["kind"] == "no_fresh_pose" && v["robots"] == serde_json::json!([r]))
            .unwrap_or_else(|| panic!("robot {r}: {violations:#?}"));
        assert!(
            v["message"]
                .as_str()
                .unwrap()
                .contains("beyond the trackers' 300 ms"),
            "{v}"
        );
    }
    assert!(e2e::wire_log(&dir).iter().all(|w| w.2 == 0 && w.3 == 0));
}

/// A detector without capture stamps: frames carry the receive time (stamp source RECEIVE) and
/// `lab run` warns that pose ages then leave out the detector's own latency.
#[test]
fn a_detector_without_stamps_is_marked_and_warned_about() {
    let (out, dir) = lab_run("no-stamps", &["--camera-no-stamps", "--duration", "4"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("lab: warning: the detector sends no capture stamps")
            && stderr.contains("excludes the detector's own latency"),
        "{stderr}"
    );
    let bridge = &metrics(&dir, &out)["camera_bridge"];
    assert_eq!(bridge["detector_stamps"].as_u64(), Some(0), "{bridge}");
    assert!(bridge["receive_stamps"].as_u64().unwrap() > 60, "{bridge}");
}

/// `lab run --fleet` of the short scenario for 9 s against `lab arena` (started here, standing
/// in for the real robots and camera) with a 5 Hz camera and the fleet's `[driver]` table
/// `driver`: lab's stderr, the run's directory and its exit status.
fn run_with_a_5hz_camera(name: &str, driver: &str) -> (String, PathBuf, std::process::Output) {
    let dir = scratch(name);
    let arena_dir = dir.join("arena");
    std::fs::create_dir_all(&arena_dir).unwrap();
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let listen = format!("127.0.0.1:{port}");
    // Around the short scenario's start region, as `lab run` would place them.
    let poses = "0.536,0.636,2.356;0.264,0.636,3.927;0.264,0.364,5.498;0.536,0.364,7.069";
    let (arena, robots) = e2e::arena(&[
        "--robots".into(),
        poses.into(),
        "--camera-to".into(),
        listen.clone(),
        "--rate".into(),
        "5".into(),
        "--log-dir".into(),
        arena_dir.to_string_lossy().into_owned(),
    ]);
    let mut fleet = format!("[driver]\n{driver}");
    for r in robots["robots"].as_array().unwrap() {
        fleet.push_str(&format!(
            "\n[[robot]]\nid = {}\nprotocol = \"epuck2-wifi\"\naddress = \"{}\"\n",
            r["id"],
            r["address"].as_str().unwrap()
        ));
    }
    let fleet_path = dir.join("fleet.toml");
    std::fs::write(&fleet_path, fleet).unwrap();
    let out_dir = dir.join("run");
    let out = Command::new(bin("lab"))
        .current_dir(workspace())
        .args(["run", "tests/data/short_lab.toml", "--namespace"])
        .arg(namespace(name))
        .arg("--fleet")
        .arg(&fleet_path)
        .args(["--listen", &listen, "--duration", "9", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    e2e::terminate(arena);
    (
        String::from_utf8_lossy(&out.stderr).into_owned(),
        out_dir,
        out,
    )
}

/// With a fleet file the camera's rate is known only once frames come: a 5 Hz camera against a
/// fixed 200 ms command timeout is warned about, the driver stops the robots between frames as
/// predicted, and the distances are judged on the camera's poses.
#[test]
fn a_fleet_too_quick_to_time_out_for_its_camera_is_warned_about() {
    let (stderr, out_dir, out) = run_with_a_5hz_camera(
        "fleet-5hz",
        "cmd_timeout_ms = 200\ncmd_timeout_intervals = 0\n",
    );
    assert!(
        stderr.contains(
            "lab: warning: the camera sends a frame every 200 ms but the driver stops a robot \
             after 200 ms without a command"
        ) && stderr.contains("set [driver] cmd_timeout_ms = 600"),
        "{stderr}"
    );
    // And what the warning predicts happens: the driver stops the robots between frames,
    // which the verdict reports (at 200 ms per frame, a stale stop every second or two).
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let m = metrics(&out_dir, &out);
    assert!(
        kinds(&m).iter().any(|k| k.0 == "stop_and_go"),
        "{}",
        m["verdict"]
    );
    assert!(m["verdict"]["measured"]["stale_stops"].as_u64().unwrap() > 0);
    assert_eq!(
        m["verdict"]["poses"].as_str(),
        Some("camera"),
        "{}",
        m["verdict"]
    );
    assert!(m["camera_bridge"]["frames"].as_u64().unwrap() >= 30);
}

/// The same camera with the fleet's default timeout, which follows the rate commands really
/// come at: the driver lengthens each robot's timeout to its cap (three 200 ms intervals, at
/// most 500 ms), says so, nothing is warned about and no robot stops and goes.
#[test]
fn the_drivers_timeout_follows_a_camera_slower_than_planned() {
    let (stderr, out_dir, out) =
        run_with_a_5hz_camera("fleet-5hz-follow", "cmd_timeout_ms = 200\n");
    assert!(
        !stderr.contains("the camera sends a frame every"),
        "{stderr}"
    );
    let driver = std::fs::read_to_string(out_dir.join("robot_driver.log")).unwrap_or_default();
    assert!(
        (0..4).all(|id| driver.contains(&format!(
            "robot_driver: robot {id}: commands stop it after 500 ms without one"
        ))),
        "{driver}"
    );
    let m = metrics(&out_dir, &out);
    assert!(
        !kinds(&m).iter().any(|k| k.0 == "stop_and_go"),
        "{}",
        m["verdict"]
    );
    assert_eq!(
        m["verdict"]["measured"]["stale_stops"].as_u64(),
        Some(0),
        "{}",
        m["verdict"]
    );
}
