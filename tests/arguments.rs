//! Argument hygiene: nonsense numbers are usage errors (exit 2) naming the option, output that
//! would be absurdly large is refused, and a child that cannot start says why through `lab run`.

use e2e::{run, scratch};

fn refused(name: &str, args: &[&str], option: &str) {
    let out = run(name, args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{name} {args:?}: {stderr}");
    assert!(stderr.contains(option), "{name} {args:?}: {stderr}");
}

#[test]
fn nan_infinite_and_negative_seconds_are_usage_errors() {
    fn run_<'a>(extra: &[&'a str]) -> Vec<&'a str> {
        let mut v = vec![
            "run",
            "tests/data/short_lab.toml",
            "--namespace",
            "e2e-never-started",
        ];
        v.extend_from_slice(extra);
        v
    }
    refused("lab", &run_(&["--patrol", "nan"]), "--patrol");
    refused("lab", &run_(&["--duration", "-1"]), "--duration");
    refused("lab", &run_(&["--patrol", "-5"]), "--patrol");
    refused("lab", &run_(&["--duration", "inf"]), "--duration");
    refused("lab", &run_(&["--camera-rate", "0"]), "--camera-rate");
    refused("lab", &run_(&["--camera-drop", "1.5"]), "--camera-drop");
    refused(
        "lab",
        &["record", "--out", "x.mcap", "--duration", "nan"],
        "--duration",
    );
    refused("lab", &["latency", "--every", "0"], "--every");
    let bridge_run =
        |flag: &'static str, value: &'static str| ["run", "--listen", "127.0.0.1:0", flag, value];
    refused(
        "camera_bridge",
        &bridge_run("--top-speed", "nan"),
        "--top-speed",
    );
    refused(
        "camera_bridge",
        &bridge_run("--jump-allowance", "-1"),
        "--jump-allowance",
    );
    refused(
        "camera_bridge",
        &["replay", "x.mcap", "--rate", "nan"],
        "--rate",
    );
    refused(
        "camera_bridge",
        &["replay", "x.mcap", "--start-offset", "-1"],
        "--start-offset",
    );
    refused(
        "planner",
        &["run", "--scenario", "x.toml", "--see-timeout", "1e300"],
        "--see-timeout",
    );
    fn traj<'a>(extra: &[&'a str]) -> Vec<&'a str> {
        let mut v = vec![
            "trajectories",
            "--plan",
            "p.json",
            "--robots",
            "2",
            "--out",
            "o.csv",
        ];
        v.extend_from_slice(extra);
        v
    }
    refused("tracker", &traj(&["--speed", "0.1", "--dt", "nan"]), "--dt");
    refused(
        "tracker",
        &traj(&["--speed", "0.1", "--after", "-1"]),
        "--after",
    );
    refused("tracker", &traj(&["--speed", "-0.1"]), "--speed");
    // The message says what was wrong with the value.
    let out = run("lab", &run_(&["--duration", "-1"]));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot be negative"));
}

#[test]
fn trajectories_that_would_fill_the_disk_are_refused_before_writing() {
    let dir = scratch("absurd-dt");
    let plan = e2e::workspace().join("scenarios/ellipse_translate_rotate_shrink.plan.json");
    let csv = dir.join("t.csv");
    let args = |dt: &str| {
        vec![
            "trajectories".to_string(),
            "--plan".into(),
            plan.to_string_lossy().into_owned(),
            "--robots".into(),
            "4".into(),
            "--speed".into(),
            "0.1".into(),
            // The hand-written plan is made for constant speed (even spacing would ask the
            // followers for more than an e-puck's top speed).
            "--mode".into(),
            "constant-speed".into(),
            "--dt".into(),
            dt.into(),
            "--out".into(),
            csv.to_string_lossy().into_owned(),
        ]
    };
    let a = args("1e-9");
    let out = run("tracker", &a.iter().map(String::as_str).collect::<Vec<_>>());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("the limit is 10000000 rows"), "{stderr}");
    assert!(!csv.exists(), "a refused export leaves no file");
    let a = args("0.5");
    let out = run("tracker", &a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_child_that_cannot_start_has_its_own_error_shown_by_lab_run() {
    let dir = scratch("bad-child");
    let ns = format!("e2e-{}-bad-child", std::process::id());
    let out = run(
        "lab",
        &[
            "run",
            "tests/data/short_lab.toml",
            "--protocols",
            "0=bogus",
            "--namespace",
            &ns,
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("arena exited"), "{stderr}");
    // The arena's own words, not only "no startup line within 10s".
    assert!(stderr.contains("unknown protocol `bogus`"), "{stderr}");
    assert!(!stderr.contains("no startup line"), "{stderr}");
    assert_eq!(bus::ports::namespace_files(&ns), Vec::<String>::new());
    let _ = std::fs::remove_dir_all(&dir);
}
