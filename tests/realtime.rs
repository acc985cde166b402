//! The real-time setup (`--rt-priority`, `--cpu`, `--lock-memory`) as the kernel sees it: the
//! processes are started for real and their scheduling is read back from /proc. Where the test
//! may not grant SCHED_FIFO (no CAP_SYS_NICE), the processes must say so and keep running.

use e2e::{bin, scratch, start_until, terminate};
use std::process::Command;
use std::time::Duration;

/// (policy, rt_priority) of a task from its `stat` file (fields 41 and 40).
fn sched_of(stat: &str) -> (u32, u32) {
    let after = &stat[stat.rfind(')').expect("comm in parentheses") + 1..];
    let f: Vec<&str> = after.split_whitespace().collect();
    // f[0] is field 3 (state).
    (f[41 - 3].parse().unwrap(), f[40 - 3].parse().unwrap())
}

fn status_field(pid: u32, key: &str) -> String {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix(key))
        .map(|v| v.trim().to_string())
        .unwrap_or_default()
}

/// Every thread's (policy, priority).
fn threads(pid: u32) -> Vec<(u32, u32)> {
    std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap()
        .map(|t| sched_of(&std::fs::read_to_string(t.unwrap().path().join("stat")).unwrap()))
        .collect()
}

const SCHED_OTHER: u32 = 0;
const SCHED_FIFO: u32 = 1;
const SCHED_IDLE: u32 = 5;

#[test]
fn tracker_runs_with_the_priority_cpu_and_locked_memory_it_was_given() {
    let cpus = bus::rt::allowed_cpus();
    let cpu = *cpus.last().unwrap();
    let ns = format!("e2e-{}-rt-tracker", std::process::id());
    let mut cmd = Command::new(bin("tracker"));
    cmd.args(["run", "--robot", "0", "--namespace", &ns]).args([
        "--rt-priority",
        "7",
        "--cpu",
        &cpu.to_string(),
        "--lock-memory",
    ]);
    let (child, lines) = start_until(cmd, "real-time:");
    let pid = child.id();
    let said = lines.last().unwrap().clone();

    // Pinning needs no privilege: it always holds.
    assert_eq!(status_field(pid, "Cpus_allowed_list:"), cpu.to_string());
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    if said.contains("SCHED_FIFO 7") {
        assert_eq!(sched_of(&stat), (SCHED_FIFO, 7), "{said}");
    } else {
        assert!(said.contains("normal scheduling"), "{said}");
        let all = lines.join("\n");
        assert!(
            all.contains("warning: SCHED_FIFO priority 7 refused"),
            "{all}"
        );
        assert_eq!(sched_of(&stat).0, SCHED_OTHER);
    }
    if said.contains("memory locked") {
        let locked: u64 = status_field(pid, "VmLck:")
            .trim_end_matches("kB")
            .trim()
            .parse()
            .unwrap();
        assert!(locked > 0, "VmLck {locked} kB after mlockall");
    }
    // Still an ordinary, well-behaved process: it stops on SIGTERM.
    assert!(terminate(child).success());
    let _ = bus::ports::remove_namespace(&ns);
}

#[test]
fn without_cap_sys_nice_it_warns_and_runs_normally() {
    // setpriv drops the capability for the child alone, whoever runs the test (root included).
    if Command::new("setpriv").arg("--version").output().is_err() {
        eprintln!("skipped: no setpriv (util-linux) on this machine");
        return;
    }
    let ns = format!("e2e-{}-rt-nocap", std::process::id());
    let mut cmd = Command::new("setpriv");
    cmd.arg("--bounding-set=-sys_nice")
        .arg(bin("tracker"))
        .args([
            "run",
            "--robot",
            "1",
            "--namespace",
            &ns,
            "--rt-priority",
            "9",
        ]);
    let (child, lines) = start_until(cmd, "waiting for a plan");
    let all = lines.join("\n");
    assert!(
        all.contains("tracker 1: real-time: normal scheduling"),
        "{all}"
    );
    assert!(
        all.contains("tracker 1: warning: SCHED_FIFO priority 9 refused"),
        "{all}"
    );
    let stat = std::fs::read_to_string(format!("/proc/{}/stat", child.id())).unwrap();
    assert_eq!(sched_of(&stat), (SCHED_OTHER, 0));
    assert!(terminate(child).success());
    let _ = bus::ports::remove_namespace(&ns);
}

#[test]
fn driver_link_threads_inherit_the_setup() {
    let dir = scratch("rt-driver");
    // Nothing listens on port 9: the link thread keeps reconnecting, which is enough.
    std::fs::write(
        dir.join("fleet.toml"),
        "[[robot]]\nid = 0\nprotocol = \"epuck2-wifi\"\naddress = \"127.0.0.1:9\"\n",
    )
    .unwrap();
    let ns = format!("e2e-{}-rt-driver", std::process::id());
    let mut cmd = Command::new(bin("robot_driver"));
    cmd.args(["run", "--fleet", dir.join("fleet.toml").to_str().unwrap()])
        .args(["--namespace", &ns, "--rt-priority", "3"]);
    let (child, lines) = start_until(cmd, "robot_driver: 1 robots");
    let pid = child.id();
    let setup = lines.iter().find(|l| l.contains("real-time:")).unwrap();
    let tasks = threads(pid);
    assert!(tasks.len() >= 2, "main thread and a link thread: {tasks:?}");
    let expected = if setup.contains("SCHED_FIFO 3") {
        (SCHED_FIFO, 3)
    } else {
        (SCHED_OTHER, 0)
    };
    assert!(tasks.iter().all(|&t| t == expected), "{setup}: {tasks:?}");
    assert!(terminate(child).success());
    let _ = bus::ports::remove_namespace(&ns);
}

#[test]
fn a_cpu_that_does_not_exist_is_a_clear_error() {
    let ns = format!("e2e-{}-rt-badcpu", std::process::id());
    let o = Command::new(bin("tracker"))
        .args(["run", "--robot", "0", "--namespace", &ns, "--cpu", "4000"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--cpu 4000: not a CPU this process may use"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let _ = bus::ports::remove_namespace(&ns);
}

#[test]
fn priorities_outside_the_fifo_range_are_refused_by_the_parser() {
    for p in ["0", "100", "high"] {
        let o = Command::new(bin("camera_bridge"))
            .args(["run", "--listen", "127.0.0.1:0", "--rt-priority", p])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{p}: {err}");
        assert!(err.contains("--rt-priority"), "{err}");
    }
}

#[test]
fn keep_awake_spins_one_lowest_priority_thread_per_cpu_and_stops_on_sigterm() {
    let cpus = bus::rt::allowed_cpus();
    let mut cmd = Command::new(bin("lab"));
    cmd.arg("keep-awake");
    let (child, _) = start_until(cmd, "spinning at SCHED_IDLE");
    let pid = child.id();
    // The spinners start right after the line; give them a moment to set their policy.
    std::thread::sleep(Duration::from_millis(300));
    let mut spinners: Vec<String> = Vec::new();
    for t in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap() {
        let dir = t.unwrap().path();
        let stat = std::fs::read_to_string(dir.join("stat")).unwrap();
        if sched_of(&stat).0 == SCHED_IDLE {
            let status = std::fs::read_to_string(dir.join("status")).unwrap();
            let allowed = status
                .lines()
                .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
                .unwrap()
                .trim()
                .to_string();
            spinners.push(allowed);
        }
    }
    spinners.sort();
    let mut expected: Vec<String> = cpus.iter().map(usize::to_string).collect();
    expected.sort();
    assert_eq!(
        spinners, expected,
        "one SCHED_IDLE thread pinned to each CPU"
    );
    assert!(terminate(child).success());
}
