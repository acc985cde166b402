//! Processes on the bus whose stdout or stderr reader has gone (a closed pipe): every line they
//! print fails with EPIPE, which must neither panic them nor change how they stop. (The driver's
//! case, with robots moving, is in `driver.rs`.)

use e2e::{bin, terminate};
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
    terminate(child)
}

/// `PROGRAM ARGS… --namespace NS` with unread outputs must run, then stop cleanly on SIGTERM.
fn survives_unread_outputs(program: &str, args: &[&str]) {
    let ns = format!("e2e-{}-closed-{program}", std::process::id());
    let mut cmd = Command::new(bin(program));
    cmd.args(args).args(["--namespace", &ns]);
    let status = runs_then_stops(start_unread(cmd));
    assert!(status.success(), "{program}: {status:?}");
    let _ = bus::ports::remove_namespace(&ns);
}

#[test]
fn tracker_run_keeps_waiting_for_its_plan() {
    survives_unread_outputs("tracker", &["run", "--robot", "0"]);
}

#[test]
fn camera_bridge_run_keeps_listening() {
    // Its first line, `listening ADDR`, goes to the closed stdout.
    survives_unread_outputs("camera_bridge", &["run", "--listen", "127.0.0.1:0"]);
}
