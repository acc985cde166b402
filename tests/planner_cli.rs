//! `planner` as a user runs it: plan → verify → plot, and the plan feeding `tracker`.

use e2e::{run, scratch};

fn ok(o: &std::process::Output) -> String {
    assert!(
        o.status.success(),
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn plan_verify_plot_and_track_the_lab_scenario() {
    let dir = scratch("planner-lab");
    let plan = dir.join("lab.plan.json");
    let tree = dir.join("lab.tree.json");
    let p = plan.to_str().unwrap();
    let lab = "scenarios/epuck_lab.toml";
    let out = ok(&run(
        "planner",
        &[
            "plan",
            "--scenario",
            lab,
            "--seed",
            "3",
            "--first",
            "--out",
            p,
            "--tree",
            tree.to_str().unwrap(),
        ],
    ));
    assert!(
        out.contains("result     solved")
            && out.contains("ended      solved")
            && out.contains("before smoothing")
            && out.contains("bound      no plan can take less than"),
        "{out}"
    );

    // The written plan records where it came from.
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&plan).unwrap()).unwrap();
    assert_eq!(json["format"], "perimeter-plan");
    assert_eq!(json["metadata"]["seed"], 3);
    assert_eq!(json["metadata"]["approximate"], false);
    assert_eq!(
        json["metadata"]["scenario_hash"].as_str().unwrap().len(),
        16
    );
    assert!(
        json["metadata"]["stats"]["validity_checks"]
            .as_u64()
            .unwrap()
            > 0
    );

    // A second run with the same seed writes the same bytes (the first solution does not depend
    // on the clock).
    let again = dir.join("again.json");
    ok(&run(
        "planner",
        &[
            "plan",
            "--scenario",
            lab,
            "--seed",
            "3",
            "--first",
            "--out",
            again.to_str().unwrap(),
        ],
    ));
    assert_eq!(
        std::fs::read(&plan).unwrap(),
        std::fs::read(&again).unwrap()
    );

    let out = ok(&run("planner", &["verify", "--scenario", lab, p]));
    assert!(
        out.contains("ok ") && out.contains("clearance  min"),
        "{out}"
    );

    let svg = dir.join("lab.svg");
    ok(&run(
        "planner",
        &[
            "plot",
            "--scenario",
            lab,
            p,
            "--out",
            svg.to_str().unwrap(),
            "--tree",
            tree.to_str().unwrap(),
        ],
    ));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.starts_with("<svg")
            && text.matches("<path").count() > 12
            && text.trim_end().ends_with("</svg>")
    );

    // The plan is something the robots can follow evenly spaced at the scenario's speed
    // (0.06 m/s), below 90 % of an e-puck's top speed.
    let csv = dir.join("traj.csv");
    let out = ok(&run(
        "tracker",
        &[
            "trajectories",
            "--plan",
            p,
            "--robots",
            "4",
            "--speed",
            "0.06",
            "--max-speed",
            "0.1159",
            "--out",
            csv.to_str().unwrap(),
        ],
    ));
    assert!(
        out.contains("largest 1.0000") && out.contains("smallest 1.0000"),
        "{out}"
    );
    assert_eq!(json["metadata"]["spacing"], "even");
    let fastest = json["metadata"]["stats"]["max_robot_speed"]
        .as_f64()
        .unwrap();
    assert!(fastest > 0.06 && fastest <= 0.9 * 0.1288, "{fastest}");
}

/// A plan made for constant speed at 0.1 m/s passes its own check, but `verify` refuses it for
/// even spacing: the robots' circulation on top of the boundary's motion would exceed 90 % of
/// an e-puck's top speed.
#[test]
fn verify_refuses_a_plan_whose_even_spacing_is_too_fast() {
    let dir = scratch("planner-even-too-fast");
    let text = std::fs::read_to_string(e2e::workspace().join("scenarios/epuck_lab.toml"))
        .unwrap()
        .replace("speed = 0.06\n", "speed = 0.1\n")
        // At 0.1 m/s an e-puck turns no tighter than 9.2 cm, which no ellipse that passes the
        // gap keeps: this test is about the speed bound alone.
        .replace("min_turn_radius = \"robots\"\n", "");
    assert!(text.contains("speed = 0.1\n") && !text.contains("min_turn_radius"));
    let scenario = dir.join("fast.toml");
    std::fs::write(&scenario, text).unwrap();
    let (s, plan) = (scenario.to_str().unwrap(), dir.join("fast.plan.json"));
    let p = plan.to_str().unwrap();
    ok(&run(
        "planner",
        &[
            "plan",
            "--scenario",
            s,
            "--spacing",
            "constant-speed",
            "--out",
            p,
        ],
    ));
    ok(&run("planner", &["verify", "--scenario", s, p]));
    let o = run(
        "planner",
        &["verify", "--scenario", s, p, "--spacing", "even"],
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(
        out.contains("FAIL       even spacing at 0.1 m/s needs a robot to move at"),
        "{out}"
    );
}

#[test]
fn verify_rejects_a_plan_for_another_room() {
    let dir = scratch("planner-wrong-room");
    let plan = dir.join("lab.plan.json");
    let p = plan.to_str().unwrap();
    ok(&run(
        "planner",
        &[
            "plan",
            "--scenario",
            "scenarios/epuck_lab.toml",
            "--seed",
            "2",
            "--out",
            p,
        ],
    ));
    // The same room with a crate dropped on the planned path.
    let text = std::fs::read_to_string(e2e::workspace().join("scenarios/epuck_lab.toml")).unwrap();
    let blocked = dir.join("blocked.toml");
    std::fs::write(&blocked, format!("{text}\n[[obstacle]]\nname = \"dropped crate\"\ntype = \"circle\"\ncenter = [0.75, 0.66]\nradius = 0.05\n")).unwrap();
    let o = run(
        "planner",
        &["verify", "--scenario", blocked.to_str().unwrap(), p],
    );
    assert_eq!(o.status.code(), Some(1));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("FAIL") && out.contains("dropped crate"),
        "{out}"
    );
}

#[test]
fn bad_scenarios_fail_with_position_and_reason() {
    let dir = scratch("planner-bad");
    let bad = dir.join("bad.toml");
    let text = std::fs::read_to_string(e2e::workspace().join("scenarios/epuck_lab.toml")).unwrap();
    std::fs::write(&bad, text.replacen("count = 4", "count = -4", 1)).unwrap();
    let o = run(
        "planner",
        &[
            "plan",
            "--scenario",
            bad.to_str().unwrap(),
            "--out",
            dir.join("x.json").to_str().unwrap(),
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        err.contains("bad.toml") && err.contains("line ") && err.contains("count"),
        "{err}"
    );

    // The start inside a wall names the wall.
    std::fs::write(
        &bad,
        text.replacen(
            "q = [0.138, 0.3, 0.4, 0.0]",
            "q = [0.138, 0.7, 0.3, 0.0]",
            1,
        ),
    )
    .unwrap();
    let o = run(
        "planner",
        &[
            "plan",
            "--scenario",
            bad.to_str().unwrap(),
            "--out",
            dir.join("x.json").to_str().unwrap(),
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("start configuration") && err.contains("'wall south'"),
        "{err}"
    );
    assert!(
        !dir.join("x.json").exists(),
        "no plan is written on failure"
    );

    let o = run(
        "planner",
        &["plan", "--scenario", "no/such.toml", "--out", "x.json"],
    );
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("no/such.toml"));
    assert!(ok(&run("planner", &["--help"])).contains("verify"));
}
