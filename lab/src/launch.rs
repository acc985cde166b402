//! Starting, watching and stopping the pipeline's processes. Each child's stderr goes to
//! `DIR/<name>.log`; stopping is SIGTERM, then SIGKILL after a grace period, and every child is
//! reaped so none is left behind (a zombie would look alive to iceoryx2's dead-node detection).

use anyhow::{Context, Result, bail};
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// A running child.
pub struct Process {
    /// Name used in messages and log files.
    pub name: String,
    /// The child.
    pub child: Child,
    /// Its exit status, once reaped.
    pub status: Option<ExitStatus>,
}

/// The pipeline's children.
pub struct Launcher {
    bin_dir: PathBuf,
    log_dir: PathBuf,
    /// Children, in start order.
    pub processes: Vec<Process>,
    /// Children `stop` had to SIGKILL, for the verdict.
    pub killed: Vec<String>,
}

/// Directory of the workspace's binaries (next to this executable). Run through cargo
/// (`cargo run -p lab`, which builds only `lab`), it builds the others first, every time: a
/// binary left from an older checkout would otherwise run beside a newer lab (an up-to-date
/// build takes a fraction of a second).
pub fn binaries() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locate the lab executable")?;
    let dir = exe.parent().context("executable directory")?.to_path_buf();
    let names = ["planner", "tracker", "camera_bridge", "robot_driver"];
    let Ok(cargo) = std::env::var("CARGO") else {
        if names.iter().all(|n| dir.join(n).exists()) {
            return Ok(dir);
        }
        bail!(
            "the pipeline's binaries ({}) are not next to {}: build them with `cargo build --release --workspace`",
            names.join(", "),
            exe.display()
        );
    };
    // This lab's own workspace, wherever its target directory is.
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .context("workspace directory")?;
    let mut cmd = Command::new(cargo);
    cmd.current_dir(workspace)
        .args(["build", "--bins", "--workspace", "--quiet"]);
    if dir.file_name().is_some_and(|n| n == "release") {
        cmd.arg("--release");
    }
    let status = cmd.status().context("run cargo build")?;
    if !status.success() {
        bail!("cargo build --bins failed ({status})");
    }
    Ok(dir)
}

/// [`binaries`], with `perimeter_bridge` among them (a feature of its crate, so the
/// workspace's own build leaves it out): built through cargo as the others are, else it must
/// be there.
pub fn with_bridge() -> Result<PathBuf> {
    let dir = binaries()?;
    if let Ok(cargo) = std::env::var("CARGO") {
        let workspace = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .context("workspace directory")?;
        let mut cmd = Command::new(cargo);
        cmd.current_dir(workspace).args([
            "build",
            "-p",
            "bridge",
            "--features",
            "zenoh",
            "--bins",
            "--quiet",
        ]);
        if dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        let status = cmd.status().context("run cargo build")?;
        if !status.success() {
            bail!("cargo build -p bridge --features zenoh failed ({status})");
        }
    }
    if !dir.join("perimeter_bridge").exists() {
        bail!(
            "perimeter_bridge is not next to the lab in {}: build it with `cargo build --release --locked -p bridge --features zenoh`",
            dir.display()
        );
    }
    Ok(dir)
}

impl Launcher {
    /// A launcher for binaries in `bin_dir`, logging to `log_dir`.
    pub fn new(bin_dir: PathBuf, log_dir: PathBuf) -> Launcher {
        Launcher {
            bin_dir,
            log_dir,
            processes: Vec::new(),
            killed: Vec::new(),
        }
    }

    /// Starts `program args…` as `name`; with `stdout` its standard output is returned for
    /// reading, else it goes to the log too.
    pub fn spawn(
        &mut self,
        name: &str,
        program: &str,
        args: &[String],
        stdout: bool,
    ) -> Result<Option<ChildStdout>> {
        self.spawn_env(name, program, args, stdout, &[])
    }

    /// [`Launcher::spawn`] with `env` added to the child's environment.
    pub fn spawn_env(
        &mut self,
        name: &str,
        program: &str,
        args: &[String],
        stdout: bool,
        env: &[(&str, String)],
    ) -> Result<Option<ChildStdout>> {
        let log = std::fs::File::create(self.log_dir.join(format!("{name}.log")))
            .with_context(|| format!("log file for {name}"))?;
        let mut cmd = Command::new(self.bin_dir.join(program));
        cmd.args(args).stdin(Stdio::null()).stderr(log.try_clone()?);
        cmd.envs(env.iter().map(|(k, v)| (k, v)));
        cmd.stdout(if stdout {
            Stdio::piped()
        } else {
            Stdio::from(log)
        });
        // If the lab itself is killed, the kernel sends SIGTERM to its children: no orphans, and
        // the driver still stops every robot.
        // SAFETY: prctl is async-signal-safe and touches only the child's own state.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let mut child = cmd
            .spawn()
            .with_context(|| format!("start {name} ({})", self.bin_dir.join(program).display()))?;
        let out = child.stdout.take();
        self.processes.push(Process {
            name: name.to_string(),
            child,
            status: None,
        });
        Ok(out)
    }

    /// Reaps exited children; returns the first newly exited one (name, status).
    pub fn poll(&mut self) -> Option<(String, ExitStatus)> {
        let mut first = None;
        for p in self.processes.iter_mut().filter(|p| p.status.is_none()) {
            if let Ok(Some(s)) = p.child.try_wait() {
                p.status = Some(s);
                if first.is_none() {
                    first = Some((p.name.clone(), s));
                }
            }
        }
        first
    }

    /// Waits up to `timeout` for every child to exit; true if they all did.
    pub fn wait_all(&mut self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            self.poll();
            if self.processes.iter().all(|p| p.status.is_some()) {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Exit status of child `name`, once reaped.
    pub fn status(&self, name: &str) -> Option<ExitStatus> {
        self.processes
            .iter()
            .find(|p| p.name == name)
            .and_then(|p| p.status)
    }

    /// Process ids by name.
    pub fn pids(&self) -> Vec<(String, u32)> {
        self.processes
            .iter()
            .map(|p| (p.name.clone(), p.child.id()))
            .collect()
    }

    /// The last `lines` lines of child `name`'s log (its stderr), indented for quoting under a
    /// message of the lab's; None when the log is empty or unreadable.
    pub fn log_tail(&self, name: &str, lines: usize) -> Option<String> {
        let text = std::fs::read(self.log_dir.join(format!("{name}.log"))).ok()?;
        let text = String::from_utf8_lossy(&text);
        let all: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        let tail = &all[all.len().saturating_sub(lines)..];
        (!tail.is_empty()).then(|| {
            tail.iter()
                .map(|l| format!("  {l}"))
                .collect::<Vec<_>>()
                .join("\n")
        })
    }

    /// [`read_until`] on child `name`'s stdout, for its startup line. When none comes, the error
    /// says whether the child exited (and how) and quotes the end of its log: the child's own
    /// account of why it could not start (a port in use, a bad option), which would otherwise
    /// only be in `DIR/<name>.log`.
    pub fn read_startup<T>(
        &mut self,
        name: &str,
        out: ChildStdout,
        timeout: Duration,
        pick: impl FnMut(&str) -> Option<T> + Send + 'static,
    ) -> Result<T>
    where
        T: Send + 'static,
    {
        let err = match read_until(out, timeout, pick) {
            Ok(v) => return Ok(v),
            Err(e) => e,
        };
        // A child that closed its output is usually exiting: give it a moment to be reaped,
        // so its status can be told.
        let deadline = Instant::now() + Duration::from_millis(500);
        while self.status(name).is_none() && Instant::now() < deadline {
            self.poll();
            std::thread::sleep(Duration::from_millis(10));
        }
        let how = match self.status(name) {
            Some(s) => format!("{name} exited ({s}) without its startup line"),
            None => format!("{name} did not start: {err}"),
        };
        let log = self.log_dir.join(format!("{name}.log"));
        match self.log_tail(name, 8) {
            Some(tail) => bail!("{how}; the end of {}:\n{tail}", log.display()),
            None => bail!("{how} (nothing in {})", log.display()),
        }
    }

    /// Sends SIGTERM to the named children (all when `names` is empty) and waits up to `grace`
    /// for them, then SIGKILLs the rest. Every one is reaped.
    pub fn stop(&mut self, names: &[&str], grace: Duration) {
        let selected =
            |p: &Process| names.is_empty() || names.iter().any(|n| p.name.starts_with(n));
        for p in self
            .processes
            .iter()
            .filter(|p| p.status.is_none() && selected(p))
        {
            // SAFETY: kill(2) on our own unreaped child's pid.
            unsafe { libc::kill(p.child.id() as libc::pid_t, libc::SIGTERM) };
        }
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline
            && self
                .processes
                .iter()
                .any(|p| p.status.is_none() && selected(p))
        {
            self.poll();
            std::thread::sleep(Duration::from_millis(20));
        }
        for p in self
            .processes
            .iter_mut()
            .filter(|p| p.status.is_none() && selected(p))
        {
            eprintln!("lab: {} did not stop within {grace:?}; killing it", p.name);
            self.killed.push(p.name.clone());
            let _ = p.child.kill();
            p.status = p.child.wait().ok();
        }
    }
}

/// Reads lines from a child's stdout until `pick` accepts one (or the stream ends).
pub fn read_until<T>(
    out: ChildStdout,
    timeout: Duration,
    mut pick: impl FnMut(&str) -> Option<T> + Send + 'static,
) -> Result<T>
where
    T: Send + 'static,
{
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if let Some(v) = pick(&line) {
                let _ = tx.send(v);
                return;
            }
        }
    });
    rx.recv_timeout(timeout).map_err(|e| match e {
        std::sync::mpsc::RecvTimeoutError::Timeout => {
            anyhow::anyhow!("no startup line within {timeout:?}")
        }
        // The reader ended: the stream closed before a line was accepted.
        std::sync::mpsc::RecvTimeoutError::Disconnected => {
            anyhow::anyhow!("its output closed without a startup line")
        }
    })
}
