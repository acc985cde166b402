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
    assert!((v["speedup"].as_f64().unwrap() - 1.7).abs() < 1e-9, "{v}");
    assert_eq!(v["cells"].as_u64(), Some(64));
}
