//! Limits checked before anything starts: more robots than the bus carries, and more robots
//! than fit side by side on the region's boundary, are refused by `lab run` with the numbers
//! and without starting a process; a crowded fleet is warned about.

use e2e::{scratch, workspace};
use std::process::Command;

fn lab_run_with(test: &str, count: usize) -> (std::process::Output, std::path::PathBuf) {
    let dir = scratch(test);
    let text = std::fs::read_to_string(workspace().join("tests/data/short_lab.toml")).unwrap();
    let text = text.replacen("count = 4", &format!("count = {count}"), 1);
    assert!(text.contains(&format!("count = {count}")));
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, text).unwrap();
    let out = Command::new(e2e::bin("lab"))
        .current_dir(workspace())
        .args(["run", scenario.to_str().unwrap(), "--namespace"])
        .arg(format!("limits-{test}-{}", std::process::id()))
        .arg("--out")
        .arg(dir.join("run"))
        .output()
        .unwrap();
    (out, dir)
}

#[test]
fn more_robots_than_the_bus_carries_are_refused_before_anything_starts() {
    let (out, dir) = lab_run_with("too_many", 33);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("count = 33") && err.contains("at most 32"),
        "{err}"
    );
    // Nothing was launched: no process ids, no logs.
    assert!(!dir.join("run/pids.json").exists());
}

#[test]
fn robots_that_cannot_stand_on_the_boundary_are_refused_with_the_numbers() {
    // The short lab's region (0.04 m²) has at least 2√(π · 0.04) = 0.709 m of boundary; 11
    // e-pucks need 0.770 m.
    let (out, dir) = lab_run_with("no_room", 11);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("do not fit") && err.contains("0.770 m") && err.contains("0.709 m"),
        "{err}"
    );
    assert!(!dir.join("run/pids.json").exists());
}
