//! Recordings that survive the lab: a `lab run` killed outright leaves a `run.mcap` readable up
//! to its last flushed chunk (damage reported at its end, not the file refused); one stopped
//! with SIGTERM finishes it properly and still writes its report.

use camera_bridge::recording::{self, Message};
use e2e::{bin, scratch, workspace};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn namespace(test: &str) -> String {
    format!("e2e-{}-{test}", std::process::id())
}

/// `lab run` of the short scenario, patrolling long enough to be stopped by the test, once it
/// is escorting and has recorded for `after` more.
fn escorting(test: &str, after: Duration) -> (Child, std::path::PathBuf, String) {
    let dir = scratch(test);
    let ns = namespace(test);
    let mut child = Command::new(bin("lab"))
        .current_dir(workspace())
        .args(["run", "tests/data/short_lab.toml", "--patrol", "60"])
        .args(["--namespace", &ns, "--out"])
        .arg(&dir)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let deadline = Instant::now() + Duration::from_secs(90);
    while !rx
        .recv_timeout(Duration::from_secs(90))
        .expect("lab output")
        .contains("[escorting]")
    {
        assert!(Instant::now() < deadline, "never reached escorting");
    }
    std::thread::sleep(after);
    // Keep draining its stderr so that the lab never blocks writing to it.
    std::thread::spawn(move || for _ in rx {});
    (child, dir, ns)
}

fn alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(pid, 0) == 0 }
}

/// Waits for the run's children (which get SIGTERM from the kernel when the lab dies).
fn children_gone(dir: &Path) {
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("pids.json")).unwrap()).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    for (name, pid) in json.as_object().unwrap() {
        let pid = pid.as_i64().unwrap() as i32;
        while alive(pid) {
            assert!(Instant::now() < deadline, "{name} outlived the lab");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// SIGTERM, as Ctrl-C would be, and its exit status once it has shut the pipeline down.
fn terminate(mut child: Child) -> std::process::ExitStatus {
    // SAFETY: plain kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("lab did not exit within 30 s of SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn frames_in(path: &Path) -> (u64, recording::Outcome) {
    let mut frames = 0;
    let outcome = recording::read_messages(path, |m| {
        if let Message::Frame(_) = m {
            frames += 1;
        }
    })
    .unwrap();
    (frames, outcome)
}

#[test]
fn a_lab_killed_outright_leaves_its_recording_readable_up_to_the_kill() {
    let (mut child, dir, ns) = escorting("killed-lab", Duration::from_millis(2500));
    // SAFETY: killing the lab this test started.
    unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
    child.wait().unwrap();
    children_gone(&dir);
    // What the kill left behind in the namespace (the lab's own node) is the next run's to
    // clear; this test clears it itself.
    let _ = bus::ports::remove_namespace(&ns);
    assert!(!dir.join("report.html").exists());

    let path = dir.join("run.mcap");
    let (frames, outcome) = frames_in(&path);
    // Escorting starts after gathering: several seconds of 30 Hz frames, at most the last
    // second (the flush interval) lost.
    assert!(frames > 60, "{frames} frames, {outcome:?}");
    let damage = outcome
        .damage
        .clone()
        .expect("an unfinished file is reported");
    assert_eq!(damage.offset, outcome.bytes, "{damage}");
    assert!(damage.what.contains("not finished"), "{damage}");

    // The offline latency analysis reads it too, and says it is damaged.
    let out = Command::new(bin("lab"))
        .arg("latency")
        .arg(&path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning")
            && stderr.contains(&format!("damaged at byte {}", damage.offset)),
        "{stderr}"
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("end to end"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_lab_stopped_with_sigterm_finishes_its_recording_and_report() {
    let (child, dir, ns) = escorting("terminated-lab", Duration::from_millis(1000));
    let status = terminate(child);
    // Stopped by the operator before the plan's end: a failed run, reported.
    assert_eq!(status.code(), Some(1));
    assert!(dir.join("report.html").exists());
    assert!(dir.join("metrics.json").exists());
    let (frames, outcome) = frames_in(&dir.join("run.mcap"));
    assert_eq!(outcome.damage, None);
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(frames, metrics["frames_received"].as_u64().unwrap());
    assert_eq!(bus::ports::namespace_files(&ns), Vec::<String>::new());
    let _ = std::fs::remove_dir_all(&dir);
}
