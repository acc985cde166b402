//! Two users on one host: the directory of the namespaces' roots (`/tmp/pmx`) is shared like
//! `/tmp`, so a second user opens namespaces of their own (here `lab record` for half a second),
//! and a namespace another user's processes hold is refused with the reason instead of
//! iceoryx2's bare "InternalError". Switching users needs root (setpriv --reuid); without it
//! only the shared mode is checked.

use e2e::bin;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::PathBuf;
use std::process::{Command, Output};

const NOBODY: u32 = 65534;

fn my_uid() -> u32 {
    std::fs::metadata("/proc/self").unwrap().uid()
}

/// Where nobody's `lab record` writes (the temporary directory is everyone's).
fn recording(ns: &str) -> PathBuf {
    std::env::temp_dir().join(format!("perimeter-{ns}.mcap"))
}

/// `lab record --namespace NS` for half a second as user nobody, or None where this test cannot
/// switch users.
fn record_as_nobody(ns: &str) -> Option<Output> {
    if my_uid() != 0 || Command::new("setpriv").arg("--version").output().is_err() {
        eprintln!("skipped the second user: needs root and setpriv (util-linux)");
        return None;
    }
    let out = Command::new("setpriv")
        .args([
            &format!("--reuid={NOBODY}"),
            &format!("--regid={NOBODY}"),
            "--clear-groups",
        ])
        .arg(bin("lab"))
        .args(["record", "--namespace", ns, "--duration", "0.5", "--out"])
        .arg(recording(ns))
        .current_dir("/")
        .output()
        .unwrap();
    Some(out)
}

#[test]
fn a_second_user_opens_a_namespace_of_their_own() {
    let mine = format!("e2e-{}-users-mine", std::process::id());
    let theirs = format!("e2e-{}-users-theirs", std::process::id());
    let bus = bus::Bus::new(&mine, "users-test").unwrap();
    let root = std::fs::metadata(bus::root::ROOT).unwrap();
    if root.uid() == my_uid() {
        assert_eq!(root.permissions().mode() & 0o7777, 0o1777);
    }
    if let Some(out) = record_as_nobody(&theirs) {
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        let dir = std::fs::metadata(bus::ports::root_dir(&theirs)).unwrap();
        assert_eq!(dir.uid(), NOBODY);
    }
    drop(bus);
    let _ = std::fs::remove_file(recording(&theirs));
    bus::ports::remove_namespace(&theirs).unwrap();
    bus::ports::remove_namespace(&mine).unwrap();
}

#[test]
fn a_namespace_another_user_holds_is_refused_with_the_reason() {
    let ns = format!("e2e-{}-users-held", std::process::id());
    let bus = bus::Bus::new(&ns, "users-test").unwrap();
    if let Some(out) = record_as_nobody(&ns) {
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(&format!(
                "open namespace {ns}: {} belongs to another user (uid {})",
                bus::ports::root_dir(&ns),
                my_uid()
            )),
            "{stderr}"
        );
        assert!(stderr.contains("pick another --namespace"), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    drop(bus);
    let _ = std::fs::remove_file(recording(&ns));
    bus::ports::remove_namespace(&ns).unwrap();
}
