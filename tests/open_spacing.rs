//! Open spacing end to end: `lab run` of the corridor scenario, every process real and separate,
//! the guard profile crossing the bus from the planner to the trackers and the recorder.

use e2e::{bin, scratch, workspace};
use std::process::Command;

#[test]
fn the_corridor_in_open_spacing_passes_and_its_open_points_wait_less_than_in_even_spacing() {
    let dir = scratch("open-corridor");
    let ns = format!("e2e-{}-open", std::process::id());
    let out = Command::new(bin("lab"))
        .current_dir(workspace())
        .args([
            "run",
            "scenarios/epuck_corridor.toml",
            "--namespace",
            &ns,
            "--patrol",
            "2",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "lab run failed:\n{stderr}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["spacing"].as_str(), Some("open"));
    assert_eq!(
        m["verdict"]["passed"].as_bool(),
        Some(true),
        "{}",
        m["verdict"]
    );
    // Every tracker followed the open-spacing plan (it holds one without its profile).
    for robot in 0..4 {
        let log = std::fs::read_to_string(dir.join(format!("tracker-{robot}.log"))).unwrap();
        assert!(
            log.contains("segments, open spacing)"),
            "tracker {robot}:\n{log}"
        );
    }
    // The robots kept their shares of the weighted length, as even spacing keeps its own.
    let judged = &m["verdict"]["measured"]["gaps"];
    let (small, large) = (judged[0].as_f64().unwrap(), judged[1].as_f64().unwrap());
    assert!(small >= 0.85 && large <= 1.15, "gaps {small} .. {large}");
    // The walls guard most of the boundary: an open point waited clearly less than with ideal
    // even spacing on the same plan (about 0.75 ×; the measured run's own tracking adds a
    // little).
    let g = &m["guard"];
    let (open, even) = (
        g["open_revisit_time_s"].as_f64().unwrap(),
        g["even_open_revisit_time_s"].as_f64().unwrap(),
    );
    assert!(even > 0.0 && open > 0.0, "{g}");
    let ratio = g["open_revisit_vs_even"].as_f64().unwrap();
    assert!((ratio - open / even).abs() < 1e-9);
    assert!(ratio < 0.85, "open points waited {open} s against {even} s");
    // The profile went into the recording.
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap();
    let guard = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .find(|m| m.channel.topic == "/guard")
        .expect("a /guard message");
    let v: serde_json::Value = serde_json::from_slice(&guard.data).unwrap();
    assert!((v["speedup"].as_f64().unwrap() - 1.8).abs() < 1e-9, "{v}");
    assert_eq!(v["cells"].as_u64(), Some(64));
}

/// A tracker in open spacing holds its robot until the plan's own guard profile is there, and
/// garbage on the guard channel — values outside [0, 1], NaN, a speed-up below 1, a negative
/// step, a good profile of another plan — never releases it: each bad one is refused and said,
/// the commands stay `hold`. The plan's good profile then starts it. (A header whose count
/// disagrees with its values cannot be sent through the bus: its publisher writes the count.)
#[test]
fn a_tracker_holds_on_garbage_guard_profiles_and_follows_the_plans_own() {
    use bus::{Assignment, Bus, GuardHeader, Mode, PlanHeader, PlanState, PoseFrame, SpacingKind};
    use std::io::BufRead;
    use std::time::{Duration, Instant};

    let ns = format!("e2e-{}-guard-garbage", std::process::id());
    let plan = region::plan_file::Plan::load(
        &workspace().join("scenarios/ellipse_translate_rotate_shrink.plan.json"),
    )
    .unwrap();
    let bus = Bus::new(&ns, "guard-test").unwrap();
    let plan_pub = bus.plan_publisher().unwrap();
    let guard_pub = bus.guard_publisher().unwrap();
    let poses = bus.publisher::<PoseFrame>(bus::Topic::Poses).unwrap();
    let commands = bus
        .subscriber::<bus::WheelCommand>(bus::Topic::Command(0))
        .unwrap();
    /// The tracker, killed if the test fails first.
    struct Running(Option<std::process::Child>);
    impl Drop for Running {
        fn drop(&mut self) {
            if let Some(mut c) = self.0.take() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
    let mut tracker = Running(Some(
        Command::new(bin("tracker"))
            .args(["run", "--robot", "0", "--namespace", &ns])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
    ));
    let (tx, log) = std::sync::mpsc::channel::<String>();
    let stderr = tracker.0.as_mut().unwrap().stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            eprintln!("  {line}");
            let _ = tx.send(line);
        }
    });

    // Its subscriptions exist once it waits for a plan.
    let waiting = log.recv_timeout(Duration::from_secs(20)).unwrap();
    assert!(waiting.contains("waiting for a plan"), "{waiting}");

    // The plan, running from now, robot 0 on its start point.
    let (model, area) = region::wire::model_code(plan.boundary.model());
    let mut header = PlanHeader {
        plan_id: 41,
        start_ns: bus::now_ns(),
        state: PlanState::Running.code(),
        model,
        area,
        speed: 0.05,
        k: 2.0,
        d: 0.02,
        top_speed: 0.13,
        wheel_base: 0.053,
        spacing: SpacingKind::Open.code(),
        robot_count: 1,
        ..PlanHeader::default()
    };
    header.assignments[0] = Assignment {
        robot_id: 0,
        ..Assignment::default()
    };
    let boundary = &plan.boundary;
    let start = boundary.point(boundary.t_start(), 0.0);
    let good = region::guard::GuardProfile {
        speedup: 2.0,
        t0: 0.0,
        dt: 1.0,
        cells: 8,
        values: (0..17 * 8)
            .map(|i| if i % 8 < 3 { 0.6 } else { 0.0 })
            .collect(),
    };
    let (good_head, good_values) = region::wire::guard_to_wire(&good, 41);
    let mut sequence = 0;
    // Poses at 30 Hz for `secs`, returning the modes commanded meanwhile.
    let mut feed = |secs: f64| -> Vec<u32> {
        let mut modes = Vec::new();
        let end = Instant::now() + Duration::from_secs_f64(secs);
        while Instant::now() < end {
            sequence += 1;
            let mut f = PoseFrame {
                sequence,
                capture_ns: bus::now_ns(),
                publish_ns: bus::now_ns(),
                count: 1,
                ..PoseFrame::default()
            };
            f.robots[0] = bus::RobotPose {
                id: 0,
                visible: 1,
                x: start.x,
                y: start.y,
                theta: 0.0,
                quality: 1.0,
            };
            poses.send(f).unwrap();
            // As the planner's loop does: the plan's history reaches a subscriber that came
            // after it was sent.
            plan_pub.update_connections().unwrap();
            std::thread::sleep(Duration::from_millis(33));
            let mut got = Vec::new();
            commands.all(&mut got).unwrap();
            modes.extend(got.iter().map(|c| c.mode));
        }
        modes
    };
    plan_pub
        .send(&header, &region::wire::to_wire(boundary))
        .unwrap();
    let mut held = feed(1.0);

    let out_of_range: Vec<f32> = good_values
        .iter()
        .enumerate()
        .map(|(i, &v)| if i == 5 { 1.5 } else { v })
        .collect();
    let mut with_nan = good_values.clone();
    with_nan[9] = f32::NAN;
    let garbage: [(GuardHeader, Vec<f32>); 5] = [
        (good_head, out_of_range),
        (good_head, with_nan),
        (
            GuardHeader {
                speedup: 0.5,
                ..good_head
            },
            good_values.clone(),
        ),
        (
            GuardHeader {
                dt: -1.0,
                ..good_head
            },
            good_values.clone(),
        ),
        // A good profile, but another plan's: the tracker must not take it for this one.
        (
            GuardHeader {
                plan_id: 40,
                ..good_head
            },
            good_values.clone(),
        ),
    ];
    for (h, values) in &garbage {
        guard_pub.send(h, values).unwrap();
        held.extend(feed(0.4));
    }
    assert!(held.len() > 50, "only {} commands while held", held.len());
    assert!(
        held.iter().all(|&m| m == Mode::Hold.code()),
        "the robot was released by garbage: {held:?}"
    );
    let said: Vec<String> = log.try_iter().collect();
    let refused = said
        .iter()
        .filter(|l| l.contains("guard profile for plan 41 refused"))
        .count();
    assert_eq!(refused, 4, "{said:#?}");

    // The plan's own profile: it follows.
    guard_pub.send(&good_head, &good_values).unwrap();
    let followed = feed(2.0);
    assert!(
        followed.contains(&Mode::Track.code()),
        "never tracked after the good profile: {followed:?}"
    );
    let said: Vec<String> = log.try_iter().collect();
    assert!(
        said.iter()
            .any(|l| l.contains("tracker 0: plan 41") && l.contains("open spacing")),
        "{said:#?}"
    );
    e2e::terminate(tracker.0.take().unwrap());
    drop((plan_pub, guard_pub, poses, commands, bus));
    let _ = bus::ports::remove_namespace(&ns);
}
