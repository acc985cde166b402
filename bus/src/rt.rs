//! The real-time setup of a pipeline process: SCHED_FIFO priority, CPU affinity and locked
//! memory, all optional and off by default.
//!
//! Why it matters here: a camera frame wakes one tracker per robot at once. Unix-socket
//! notifications are "sync" wake-ups, so with normal scheduling the woken trackers pile up on the
//! camera bridge's CPU while the other one idles; pinning the trackers round-robin spreads the
//! burst, and a fixed priority order keeps the bridge's fan-out from being preempted halfway and
//! every pipeline process ahead of the rest of the machine.
//!
//! Missing privileges are not fatal: the process warns and runs with what it was allowed (a lab
//! PC without `CAP_SYS_NICE` still runs the robots). Asking for a CPU that does not exist is a
//! user error and fails.

use std::fmt::Write as _;

/// Command-line options of the real-time setup (flattened into every `run` subcommand).
#[derive(Debug, Clone, Default, PartialEq, Eq, clap::Args)]
#[command(next_help_heading = "Real-time")]
pub struct Realtime {
    /// Run with SCHED_FIFO at this priority (1–99). Needs CAP_SYS_NICE or an rtprio limit;
    /// without it the process warns and keeps normal scheduling.
    #[arg(long, value_name = "1-99", value_parser = clap::value_parser!(u8).range(1..=99))]
    pub rt_priority: Option<u8>,
    /// Pin the process to these CPUs (comma-separated ids).
    #[arg(long = "cpu", value_name = "CPUS", value_delimiter = ',')]
    pub cpus: Vec<usize>,
    /// Lock the process's memory (mlockall), so that no page fault delays a frame. Future
    /// mappings are locked too when RLIMIT_MEMLOCK allows it.
    #[arg(long)]
    pub lock_memory: bool,
}

/// What the setup achieved.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Applied {
    /// The SCHED_FIFO priority now in force.
    pub priority: Option<u8>,
    /// The CPUs the process is pinned to (empty: not pinned).
    pub cpus: Vec<usize>,
    /// Whether memory is locked (current mappings at least).
    pub memory_locked: bool,
    /// What was asked for and refused, one sentence each.
    pub warnings: Vec<String>,
}

impl Applied {
    /// Everything asked for is in force.
    pub fn complete(&self) -> bool {
        self.warnings.is_empty()
    }
}

/// A request that cannot be satisfied on this machine.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct RtError(String);

impl Realtime {
    /// True when nothing is asked for.
    pub fn is_off(&self) -> bool {
        self == &Realtime::default()
    }

    /// The command-line arguments that ask for this setup (to launch a process with it).
    pub fn to_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        if let Some(p) = self.rt_priority {
            args.push(format!("--rt-priority={p}"));
        }
        if !self.cpus.is_empty() {
            let list: Vec<String> = self.cpus.iter().map(usize::to_string).collect();
            args.push(format!("--cpu={}", list.join(",")));
        }
        if self.lock_memory {
            args.push("--lock-memory".into());
        }
        args
    }

    /// Applies the setup to the calling process. Call it on the main thread once the ports exist
    /// and before any other thread starts: threads inherit priority and affinity, and locking
    /// then covers the ports' shared memory.
    pub fn apply(&self) -> Result<Applied, RtError> {
        let mut done = Applied::default();
        if !self.cpus.is_empty() {
            pin(&self.cpus)?;
            done.cpus = self.cpus.clone();
        }
        if let Some(p) = self.rt_priority {
            match fifo(p) {
                Ok(()) => done.priority = Some(p),
                Err(e) => done.warnings.push(format!(
                    "SCHED_FIFO priority {p} refused ({e}; it needs CAP_SYS_NICE or an rtprio \
                     limit): normal scheduling"
                )),
            }
        }
        if self.lock_memory {
            match lock_memory() {
                Ok(None) => done.memory_locked = true,
                Ok(Some(w)) => {
                    done.memory_locked = true;
                    done.warnings.push(w);
                }
                Err(e) => done
                    .warnings
                    .push(format!("memory not locked (mlockall: {e})")),
            }
        }
        Ok(done)
    }
}

impl Realtime {
    /// `apply`, then tells stderr what is in force and what was refused, as `who: ...`.
    pub fn setup(&self, who: &str) -> Result<Applied, RtError> {
        let done = self.apply()?;
        if !self.is_off() {
            crate::say!("{who}: real-time: {}", done.describe());
        }
        for w in &done.warnings {
            crate::say!("{who}: warning: {w}");
        }
        Ok(done)
    }
}

impl Applied {
    /// One line: "SCHED_FIFO 20, CPU 0, memory locked".
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        match self.priority {
            Some(p) => parts.push(format!("SCHED_FIFO {p}")),
            None => parts.push("normal scheduling".to_string()),
        }
        if !self.cpus.is_empty() {
            let list: Vec<String> = self.cpus.iter().map(usize::to_string).collect();
            parts.push(format!("CPU {}", list.join(",")));
        }
        if self.memory_locked {
            parts.push("memory locked".to_string());
        }
        parts.join(", ")
    }
}

/// The CPUs this process may run on.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is valid; sched_getaffinity fills it for this process.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

fn pin(cpus: &[usize]) -> Result<(), RtError> {
    let allowed = allowed_cpus();
    if let Some(c) = cpus.iter().find(|c| !allowed.contains(c)) {
        let mut list = String::new();
        for (i, a) in allowed.iter().enumerate() {
            let _ = write!(list, "{}{a}", if i > 0 { "," } else { "" });
        }
        return Err(RtError(format!(
            "--cpu {c}: not a CPU this process may use (allowed: {list})"
        )));
    }
    // SAFETY: a zeroed cpu_set_t with the requested bits set (all < CPU_SETSIZE, checked above
    // against the kernel's own mask).
    let ok = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in cpus {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set) == 0
    };
    if ok {
        Ok(())
    } else {
        Err(RtError(format!(
            "--cpu: sched_setaffinity failed: {}",
            std::io::Error::last_os_error()
        )))
    }
}

fn fifo(priority: u8) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: plain system call on the calling thread with a valid parameter.
    let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Locks current mappings, and future ones when the limit is unlimited (a capped MCL_FUTURE
/// would make a later mapping, such as a new publisher's segment, fail). Returns a warning
/// when only the current mappings are locked.
fn lock_memory() -> std::io::Result<Option<String>> {
    // SAFETY: getrlimit fills the struct.
    let unlimited = unsafe {
        let mut l: libc::rlimit = std::mem::zeroed();
        libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut l) == 0 && l.rlim_cur == libc::RLIM_INFINITY
    };
    let root = unsafe { libc::geteuid() } == 0;
    let future = unlimited || root;
    let flags = libc::MCL_CURRENT | if future { libc::MCL_FUTURE } else { 0 };
    // SAFETY: plain system call.
    if unsafe { libc::mlockall(flags) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok((!future)
        .then(|| "RLIMIT_MEMLOCK is limited: only the current mappings are locked".to_string()))
}

/// Makes the calling thread a background one for good: normal scheduling at nice +10, so a
/// long computation (a tracker's trajectory for a new plan) takes about a tenth of a CPU that
/// the pipeline's hot path wants and all of one it does not — the camera bridge, the arena and
/// the other trackers keep their frames on time on a loaded machine. For a thread of its own.
pub fn into_background() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain system calls on the calling thread (Linux keeps policy and nice value per
    // thread; `0` names the caller) with valid arguments; lowering is always allowed.
    unsafe {
        libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
        libc::setpriority(libc::PRIO_PROCESS, 0, 10);
    }
}

/// The scheduling policy and priority of process `pid` (0: this one), as the kernel reports.
pub fn policy_of(pid: i32) -> std::io::Result<(i32, i32)> {
    // SAFETY: plain system calls; the parameter struct is filled by the kernel.
    unsafe {
        let policy = libc::sched_getscheduler(pid);
        if policy < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let mut p: libc::sched_param = std::mem::zeroed();
        if libc::sched_getparam(pid, &mut p) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok((policy, p.sched_priority))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        rt: Realtime,
    }

    fn parse(args: &[&str]) -> Result<Realtime, clap::Error> {
        Cli::try_parse_from(std::iter::once("x").chain(args.iter().copied())).map(|c| c.rt)
    }

    #[test]
    fn options_round_trip_through_arguments() {
        let rt = parse(&["--rt-priority", "20", "--cpu", "0,1", "--lock-memory"]).unwrap();
        assert_eq!(rt.rt_priority, Some(20));
        assert_eq!(rt.cpus, vec![0, 1]);
        assert!(rt.lock_memory);
        let args = rt.to_args();
        let again = parse(&args.iter().map(String::as_str).collect::<Vec<_>>()).unwrap();
        assert_eq!(again, rt);
        assert!(parse(&[]).unwrap().is_off());
        assert!(parse(&[]).unwrap().to_args().is_empty());
    }

    #[test]
    fn priorities_outside_fifo_range_are_refused() {
        assert!(parse(&["--rt-priority", "0"]).is_err());
        assert!(parse(&["--rt-priority", "100"]).is_err());
        assert!(parse(&["--cpu", "x"]).is_err());
    }

    #[test]
    fn nothing_asked_changes_nothing() {
        let before = (policy_of(0).unwrap(), allowed_cpus());
        let done = Realtime::default().apply().unwrap();
        assert_eq!(done, Applied::default());
        assert_eq!((policy_of(0).unwrap(), allowed_cpus()), before);
    }

    #[test]
    fn background_work_runs_at_normal_scheduling_and_nice_10() {
        // A thread of its own: the test harness's threads keep their scheduling.
        std::thread::spawn(|| {
            let rt = Realtime {
                rt_priority: Some(3),
                ..Default::default()
            };
            let fifo = rt.apply().unwrap().priority.is_some();
            if fifo {
                assert_eq!(policy_of(0).unwrap(), (libc::SCHED_FIFO, 3));
            }
            into_background();
            assert_eq!(policy_of(0).unwrap(), (libc::SCHED_OTHER, 0));
            // SAFETY: plain system call on the calling thread.
            let nice = unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) };
            assert_eq!(nice, 10);
        })
        .join()
        .unwrap();
        // Only that thread: this one keeps its nice value.
        // SAFETY: as above.
        assert_ne!(unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) }, 10);
    }

    #[test]
    fn a_cpu_that_is_not_there_is_an_error() {
        let rt = Realtime {
            cpus: vec![libc::CPU_SETSIZE as usize - 1],
            ..Default::default()
        };
        let e = rt.apply().unwrap_err().to_string();
        assert!(e.contains("not a CPU this process may use"), "{e}");
    }
}
