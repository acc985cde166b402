//! Helpers for end-to-end tests: build the workspace's binaries once, run them as processes.

use std::io::BufRead as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the workspace")
        .to_path_buf()
}

/// Path of a workspace binary, built (once per test process) with the profile of this test.
pub fn bin(name: &str) -> PathBuf {
    static BUILT: OnceLock<PathBuf> = OnceLock::new();
    let dir = BUILT.get_or_init(|| {
        // target/<profile>/deps/<this test> → target/<profile>
        let exe = std::env::current_exe().expect("test executable path");
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>/deps")
            .to_path_buf();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(workspace())
            .args(["build", "--workspace", "--bins", "--quiet"]);
        if profile_dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("run cargo build");
        assert!(status.success(), "cargo build --bins failed");
        profile_dir
    });
    dir.join(name)
}

/// Runs a workspace binary with arguments and returns its output.
pub fn run(name: &str, args: &[&str]) -> Output {
    Command::new(bin(name))
        .args(args)
        .current_dir(workspace())
        .output()
        .expect("start binary")
}

/// A fresh scratch directory for one test.
pub fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("perimeter-e2e-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// (t_ns, robot, left, right) rows of a `lab arena` wire log (`DIR/wire.csv`).
pub fn wire_log(dir: &Path) -> Vec<(u64, u32, i32, i32)> {
    std::fs::read_to_string(dir.join("wire.csv"))
        .unwrap_or_default()
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((
                f.first()?.parse().ok()?,
                f.get(1)?.parse().ok()?,
                f.get(2)?.parse().ok()?,
                f.get(3)?.parse().ok()?,
            ))
        })
        .collect()
}

/// Starts `lab arena` with `args` (after `arena`) and returns it with its robots line.
pub fn arena(args: &[String]) -> (std::process::Child, serde_json::Value) {
    use std::io::BufRead;
    let mut child = Command::new(bin("lab"))
        .arg("arena")
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start lab arena");
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().expect("arena stdout"))
        .read_line(&mut line)
        .expect("arena robots line");
    (
        child,
        serde_json::from_str(&line).expect("arena robots JSON"),
    )
}

/// Sends SIGTERM to `child` and waits up to 5 s for it to exit: its exit status.
pub fn terminate(mut child: std::process::Child) -> std::process::ExitStatus {
    // SAFETY: plain kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    for _ in 0..100 {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("did not exit within 5 s of SIGTERM");
}

/// Starts `cmd` with stderr piped; returns the child and the stderr lines up to (and
/// including) the first containing `until`.
pub fn start_until(
    mut cmd: std::process::Command,
    until: &str,
) -> (std::process::Child, Vec<String>) {
    let mut child = cmd
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start");
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    // Keeps reading to the end: a process whose stderr closes fails its last words.
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let mut lines = Vec::new();
    while let Ok(line) = rx.recv_timeout(std::time::Duration::from_secs(20)) {
        let done = line.contains(until);
        lines.push(line);
        if done {
            return (child, lines);
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("no line with {until:?}; stderr: {lines:#?}");
}
