//! A robot lost mid-run, end to end on the default scenario (every process real, the arena
//! injecting the cause about 17 s into the 27.6 s plan, where the region has moved on and the
//! lost body is in nobody's way: later its side robots stand on the final shape's boundary): a robot that powers off or whose
//! battery runs low, one the camera loses and one an operator retires are stopped, the others
//! re-space and the run goes on to a passing verdict that records the loss; a robot whose radio
//! dies while its wheels turn, and a fleet of two losing one, stop everything. A robot that comes
//! back (it reboots, an operator lets it back) rejoins at a largest gap and the four re-space.

use e2e::{bin, scratch, workspace};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn namespace(test: &str) -> String {
    format!("loss-{}-{test}", std::process::id())
}

fn lab_run(test: &str, args: &[&str]) -> (Output, PathBuf) {
    let dir = scratch(test);
    let out = Command::new(bin("lab"))
        .current_dir(workspace())
        .args(["run", "--namespace"])
        .arg(namespace(test))
        .arg("--out")
        .arg(&dir)
        .args(args)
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

/// (t_ns, x, y) of robot `id` in the arena's true poses.
fn truth(dir: &Path, id: u64) -> Vec<(u64, f64, f64)> {
    std::fs::read_to_string(dir.join("truth.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[1].parse::<u64>().ok()? == id).then(|| {
                (
                    f[0].parse().unwrap(),
                    f[2].parse().unwrap(),
                    f[3].parse().unwrap(),
                )
            })
        })
        .collect()
}

/// The run passed, recording one loss of `robot` for `cause`: the others re-spaced in a window
/// at speeds the robots have, their gaps even again, and the lost robot stood still from a
/// little after the loss to the end.
fn respaced(test: &str, out: &Output, dir: &Path, robot: u64, cause: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{test}: {err}");
    assert!(
        err.contains(&format!("robot {robot} lost ({cause})")) && err.contains("lab: degraded:"),
        "{err}"
    );
    let m = metrics(dir, out);
    let v = &m["verdict"];
    assert_eq!(v["passed"], true, "{v}");
    let d = v["degradations"].as_array().unwrap();
    assert_eq!(d.len(), 1, "{d:?}");
    let d = &d[0];
    assert_eq!(
        (d["robot"].as_u64(), d["cause"].as_str()),
        (Some(robot), Some(cause))
    );
    assert_eq!(d["robots_left"], 3);
    assert!(d["respace_duration_s"].as_f64().unwrap() > 0.0, "{d}");
    // Nobody was asked beyond the e-puck's top speed.
    assert!(d["max_speed_asked_mps"].as_f64().unwrap() < 0.1289, "{d}");
    let even = d["even_again_after_s"].as_f64().expect("gaps even again");
    assert!(even > 0.0 && even < 15.0, "{d}");
    // The gaps judged after the re-spacing are those of three robots, within the limits.
    let gaps = v["measured"]["gaps"].as_array().unwrap();
    assert!(gaps[0].as_f64().unwrap() >= 0.85 && gaps[1].as_f64().unwrap() <= 1.15);
    // Its body stood still from 2 s after the loss (the stop confirmed) to the end.
    let settled = d["lost_ns"].as_u64().unwrap() + 2_000_000_000;
    let rows = truth(dir, robot);
    let after: Vec<_> = rows.iter().filter(|r| r.0 >= settled).collect();
    assert!(after.len() > 30, "{} samples after the loss", after.len());
    let (x0, y0) = (after[0].1, after[0].2);
    let drift = after
        .iter()
        .map(|r| (r.1 - x0).hypot(r.2 - y0))
        .fold(0.0, f64::max);
    assert!(drift < 0.01, "robot {robot} moved {drift} m after its loss");
}

#[test]
fn a_robot_that_powers_off_is_stopped_and_the_others_respace() {
    let (out, dir) = lab_run("power_off", &["--fault", "1:power-off=@18"]);
    respaced("power_off", &out, &dir, 1, "link");
}

#[test]
fn a_robot_whose_battery_runs_low_is_retired_and_the_others_respace() {
    let (out, dir) = lab_run("battery", &["--fault", "1:battery=@18:2700"]);
    respaced("battery", &out, &dir, 1, "battery");
}

/// Seen again near the end of the run: rejoining is off, so the test does not depend on whether
/// the run still has the seconds a rejoin takes.
#[test]
fn a_robot_the_camera_loses_is_held_and_the_others_respace() {
    let (out, dir) = lab_run(
        "hide",
        &["--fault", "1:hide=@18:10000", "--rejoin-reach", "0"],
    );
    respaced("hide", &out, &dir, 1, "camera");
}

/// The run passed, `robot` lost for `cause` and back: it rejoined, drove onto its place, the
/// gaps of four were even again, and it circulated from then on.
fn rejoined(test: &str, out: &Output, dir: &Path, robot: u64, cause: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{test}: {err}");
    assert!(
        err.contains(&format!("robot {robot} is back and rejoins the escort")),
        "{err}"
    );
    let m = metrics(dir, out);
    let v = &m["verdict"];
    assert_eq!(v["passed"], true, "{v}");
    let d = &v["degradations"].as_array().unwrap()[0];
    assert_eq!(
        (d["robot"].as_u64(), d["cause"].as_str()),
        (Some(robot), Some(cause)),
        "{d}"
    );
    let back = d["rejoined_t_s"].as_f64().expect("rejoined");
    assert!(back > d["lost_t_s"].as_f64().unwrap() + 2.0, "{d}");
    let on_place = d["on_place_after_s"].as_f64().expect("on its place");
    assert!(on_place < 10.0, "{d}");
    assert!(d["even_after_rejoin_s"].as_f64().is_some(), "{d}");
    // The last gaps are a quarter each.
    let gaps = m["guard"]["gap_range"].as_array().unwrap();
    let last = gaps.last().unwrap();
    assert!(
        last[1].as_f64().unwrap() >= 0.85 && last[2].as_f64().unwrap() <= 1.15,
        "{last}"
    );
    // It moved again: over its last three seconds it travelled at least 10 cm.
    let rows = truth(dir, robot);
    let end = rows.last().unwrap().0;
    let tail: Vec<_> = rows.iter().filter(|r| r.0 + 3_000_000_000 >= end).collect();
    let travelled: f64 = tail
        .windows(2)
        .map(|w| (w[1].1 - w[0].1).hypot(w[1].2 - w[0].2))
        .sum();
    assert!(
        travelled > 0.1,
        "robot {robot} travelled {travelled} m at the end"
    );
}

#[test]
fn a_robot_back_from_a_reboot_rejoins_at_a_largest_gap() {
    let (out, dir) = lab_run("reboot", &["--fault", "1:power-off=@14:3000"]);
    rejoined("reboot", &out, &dir, 1, "link");
}

/// Reads `lab run`'s stderr into `log` until its progress says plan time `t`.
fn until_plan_time(stderr: &mut impl BufRead, log: &mut String, t: f64) {
    let mut line = String::new();
    while stderr.read_line(&mut line).unwrap() > 0 {
        log.push_str(&line);
        let at = line
            .split("plan time ")
            .nth(1)
            .and_then(|x| x.split_whitespace().next())
            .and_then(|x| x.parse::<f64>().ok());
        line.clear();
        if at.is_some_and(|at| at >= t) {
            return;
        }
    }
}

/// `lab retire` then `lab retire --rejoin`: the robot is retired, and back when allowed.
#[test]
fn an_operator_retires_a_robot_and_lets_it_back() {
    let test = "retire_rejoin";
    let dir = scratch(test);
    let mut run = Command::new(bin("lab"))
        .current_dir(workspace())
        .args(["run", "--namespace"])
        .arg(namespace(test))
        .arg("--out")
        .arg(&dir)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(run.stderr.take().unwrap());
    let mut log = String::new();
    let lab = |args: &[&str]| {
        Command::new(bin("lab"))
            .args(args)
            .args(["--robot", "1", "--namespace"])
            .arg(namespace(test))
            .output()
            .unwrap()
    };
    // Retired about 13 s into the plan, while the region passes the gap, it stands near enough
    // the boundary to rejoin later (at 15 s the region has left it 0.31 m behind).
    until_plan_time(&mut stderr, &mut log, 12.5);
    // Not retired by an operator yet: nothing to let back.
    let early = lab(&["retire", "--rejoin"]);
    assert!(!early.status.success());
    assert!(String::from_utf8_lossy(&early.stderr).contains("escorts: nothing to rejoin"));
    let retire = lab(&["retire"]);
    assert!(retire.status.success(), "{retire:?}");
    until_plan_time(&mut stderr, &mut log, 19.0);
    let back = lab(&["retire", "--rejoin", "--timeout", "15"]);
    let said = String::from_utf8_lossy(&back.stdout);
    assert!(
        back.status.success() && said.contains("robot 1 rejoined at plan time"),
        "{said}{}",
        String::from_utf8_lossy(&back.stderr)
    );
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).unwrap();
    log.push_str(&rest);
    let status = run.wait().unwrap();
    let out = Output {
        status,
        stdout: Vec::new(),
        stderr: log.into_bytes(),
    };
    rejoined(test, &out, &dir, 1, "operator");
}

/// `lab retire` while the plan runs: it answers once the planner has retired the robot.
#[test]
fn an_operator_retires_a_robot_and_the_others_respace() {
    let test = "retire";
    let dir = scratch(test);
    let mut run = Command::new(bin("lab"))
        .current_dir(workspace())
        .args(["run", "--namespace"])
        .arg(namespace(test))
        .arg("--out")
        .arg(&dir)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(run.stderr.take().unwrap());
    let mut log = String::new();
    // Retire robot 1 about 14 s into the plan: where it then stands, its body is in nobody's
    // way for the rest of the plan (later, near the goal, it can stand on the final shape's
    // boundary, and the planner stops every robot instead).
    until_plan_time(&mut stderr, &mut log, 14.0);
    let retire = Command::new(bin("lab"))
        .args(["retire", "--robot", "1", "--namespace"])
        .arg(namespace(test))
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&retire.stdout);
    assert!(
        retire.status.success() && said.contains("robot 1 retired at plan time"),
        "{said}{}",
        String::from_utf8_lossy(&retire.stderr)
    );
    // Retiring it again is refused: it no longer escorts.
    let again = Command::new(bin("lab"))
        .args(["retire", "--robot", "1", "--namespace"])
        .arg(namespace(test))
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("already left the escort"));
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).unwrap();
    log.push_str(&rest);
    let status = run.wait().unwrap();
    let out = Output {
        status,
        stdout: Vec::new(),
        stderr: log.into_bytes(),
    };
    respaced(test, &out, &dir, 1, "operator");
}

/// The radio dies while the wheels turn: the robot cannot be stopped nor confirmed stopped,
/// so the planner stops every other robot and the run fails, saying why. Lost at 10 s, on the
/// open floor, robot 0 runs on at about 6 cm/s; lost at 18 s, beside the gap, it creeps at under
/// 1 cm/s, which the camera cannot tell from standing still.
#[test]
fn a_robot_still_moving_after_its_link_died_stops_everyone() {
    let (out, dir) = lab_run("link_down", &["--fault", "0:link-down=@10"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains(
            "the planner stopped every robot: robot 0 (lost: link) is not confirmed stopped"
        ),
        "{err}"
    );
    let m = metrics(&dir, &out);
    let kinds: Vec<&str> = m["verdict"]["violations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["kind"].as_str().unwrap())
        .collect();
    assert!(kinds.contains(&"escort_stopped"), "{kinds:?}");
    // The others were told to stand still: the last commands written to them are zero (their
    // poses alone would not say: the runaway robot may push one of them).
    let wire = std::fs::read_to_string(dir.join("wire.csv")).unwrap();
    let rows: Vec<(u64, u64, i64, i64)> = wire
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
        .collect();
    // (The run ends soon after the stop: a slow machine writes only a few stops before it.)
    for id in 1..4 {
        let mine: Vec<_> = rows.iter().filter(|r| r.1 == id).collect();
        let tail = &mine[mine.len().saturating_sub(2)..];
        assert_eq!(tail.len(), 2, "robot {id}: {} commands", mine.len());
        assert!(
            tail.iter().all(|r| (r.2, r.3) == (0, 0)),
            "robot {id} was told to move at the end: {tail:?}"
        );
    }
}

/// Two robots, one powers off: one robot is no escort, everyone stops.
#[test]
fn a_fleet_of_two_losing_one_stops() {
    // Its own directory: lab_run's scratch directory is emptied first.
    let dir = scratch("two-scenario");
    let text = std::fs::read_to_string(workspace().join("tests/data/short_lab.toml")).unwrap();
    let scenario = dir.join("two.toml");
    std::fs::write(&scenario, text.replacen("count = 4", "count = 2", 1)).unwrap();
    let (out, _) = lab_run(
        "two",
        &[scenario.to_str().unwrap(), "--fault", "1:power-off=@8"],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("1 robot(s) left after losing robot 1: an escort needs at least 2"),
        "{err}"
    );
}
