//! Processes on the bus whose stdout or stderr reader has gone (a closed pipe): every line they
//! print fails with EPIPE, which must neither panic them nor change how they stop. (The driver's
//! case, with robots moving, is in `driver.rs`.)

use e2e::bin;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// Starts `cmd` with both outputs piped and closes the reading ends at once.
fn start_unread(mut cmd: Command) -> Child {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    drop(child.stderr.take());
    child
}

/// Still running after its start-up lines, then SIGTERM: the exit status.
fn runs_then_stops(mut child: Child) -> std::process::ExitStatus {
    std::thread::sleep(Duration::from_millis(1000));
    assert!(
        child.try_wait().unwrap().is_none(),
        "it exited: {:?}",
        child.try_wait()
    );
    // SAFETY: plain kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    for _ in 0..100 {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    panic!("did not exit within 5 s of SIGTERM");
}

#[test]
fn tracker_run_keeps_waiting_for_its_plan() {
    let ns = format!("e2e-{}-closed-tracker", std::process::id());
    let mut cmd = Command::new(bin("tracker"));
    cmd.args(["run", "--robot", "0", "--namespace", &ns]);
    let status = runs_then_stops(start_unread(cmd));
    assert!(status.success(), "{status:?}");
    let _ = bus::ports::remove_namespace(&ns);
}

#[test]
fn camera_bridge_run_keeps_listening() {
    // Its first line, `listening ADDR`, goes to the closed stdout.
    let ns = format!("e2e-{}-closed-bridge", std::process::id());
    let mut cmd = Command::new(bin("camera_bridge"));
    cmd.args(["run", "--listen", "127.0.0.1:0", "--namespace", &ns]);
    let status = runs_then_stops(start_unread(cmd));
    assert!(status.success(), "{status:?}");
    let _ = bus::ports::remove_namespace(&ns);
}
