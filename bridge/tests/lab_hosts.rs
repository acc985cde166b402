//! The default scenario split over two "hosts" on this machine: `lab run --hosts` keeps the
//! camera, the planner, the trackers and the driver of robots 0 and 1 on the control host, and
//! rehearses a second host (its own bus namespace, its clock 1000 s ahead) whose `lab node`
//! drives robots 2 and 3 through its own bridge. The run must pass its verdict — every robot
//! tracked, its link reported, no stale stops, which a stamp left on the wrong clock would
//! cause — with no network stall, and the latency figures must be those of one host.

use std::path::{Path, PathBuf};
use std::process::Command;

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
    dir
}

#[test]
fn the_default_scenario_passes_with_two_robots_driven_from_another_host() {
    let bins = bin_dir();
    let pid = std::process::id();
    let out = std::env::temp_dir().join(format!("perimeter-lab-hosts-{pid}"));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let hosts = out.join("hosts.toml");
    std::fs::write(
        &hosts,
        format!(
            "lab = \"hosts{pid}\"\nlisten = \"tcp/127.0.0.1:{port}\"\n\n[[host]]\nname = \"arena-b\"\nrobots = [2, 3]\nconnect = \"tcp/127.0.0.1:{port}\"\nrehearse = true\nclock_offset_s = 1000.0\n"
        ),
    )
    .unwrap();
    let run = out.join("run");
    let result = Command::new(bins.join("lab"))
        .args(["run", "--hosts"])
        .arg(&hosts)
        .arg("--out")
        .arg(&run)
        .args(["--namespace", &format!("hosts{pid}")])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    eprintln!("{stderr}");
    assert!(result.status.success(), "lab run failed");
    assert!(stderr.contains("lab: every host is up: arena-b (robots 2,3)"));

    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics["verdict"]["passed"], true, "{}", metrics["verdict"]);
    assert_eq!(metrics["network_stalls"], 0);
    // Each host's driver drove its own two robots.
    let log = |p: &str| std::fs::read_to_string(run.join(p)).unwrap_or_default();
    assert!(log("robot_driver.log").contains("robot_driver: 2 robots"));
    assert!(log("arena-b/robot_driver.log").contains("robot_driver: 2 robots"));
    // The rehearsed host measured the control host's clock 1000 s behind its own.
    let far = log("arena-b/perimeter_bridge.log");
    assert!(
        far.contains("peer control joined (its clock -1000.0"),
        "{far}"
    );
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
