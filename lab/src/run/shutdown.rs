//! Shutting down, always in the same order: the producers of commands (trackers and planner:
//! their last word is a stop), then the driver (it stops every robot and confirms), then the
//! rest; SIGKILL after 3 s. The e-puck firmware keeps its last speeds forever, so a driver that
//! did not end cleanly has its robots stopped directly.

use crate::launch::Launcher;
use std::path::PathBuf;
use std::time::Duration;

/// The robots this host's driver drives: the fleet file's, or those of them the hosts file
/// leaves on this host.
#[derive(Debug, Clone)]
pub struct Driven {
    /// The fleet file.
    pub fleet: PathBuf,
    /// Its robots driven here (None: all).
    pub robots: Option<Vec<u32>>,
}

/// Stops the trackers and the planner, then the drivers: this host's, and the rehearsed other
/// hosts' (`lab node`, which stops its own driver first).
pub(super) fn stop_command_sources(launcher: &mut Launcher) {
    stop_here(launcher);
    launcher.stop(&["node-"], Duration::from_secs(6));
}

/// The trackers and the planner, then this host's driver.
fn stop_here(launcher: &mut Launcher) {
    launcher.stop(&["tracker", "planner"], Duration::from_secs(3));
    launcher.stop(&["robot_driver"], Duration::from_secs(3));
}

/// [`stop_command_sources`] in a run over several hosts; returns the network stalls the bridges
/// said during the run. A host lost in the run's last moments is known only once the bridges'
/// deadline has passed, and stopping a rehearsed host ends its bridge, which the others would
/// count too: so the count is taken one deadline after the robots were stopped, before the
/// rehearsed hosts are. `drain` is called every 50 ms of that wait (the recording goes on).
pub(super) fn stop_command_sources_across_hosts(
    launcher: &mut Launcher,
    deadline_ms: u64,
    dir: &std::path::Path,
    drain: &mut dyn FnMut(),
) -> u64 {
    stop_here(launcher);
    let until = std::time::Instant::now() + Duration::from_millis(deadline_ms + 150);
    while std::time::Instant::now() < until {
        drain();
        std::thread::sleep(
            Duration::from_millis(50)
                .min(until.saturating_duration_since(std::time::Instant::now())),
        );
    }
    let stalls = crate::verdict::network_stalls(dir).unwrap_or(0);
    launcher.stop(&["node-"], Duration::from_secs(6));
    stalls
}

/// Whatever happened: no child outlives the lab, a driver that failed has its robots stopped
/// directly (unless supervision did already) and every exit status is printed.
pub(super) fn finish(
    launcher: &mut Launcher,
    driven_fleet: Option<&Driven>,
    stopped_directly: bool,
) {
    stop_command_sources(launcher);
    // A driver that did not end cleanly (killed after the grace period, or failed) may have left
    // robots moving.
    if let Some(f) = driven_fleet
        && !stopped_directly
        && launcher
            .status("robot_driver")
            .is_some_and(|s| !s.success())
    {
        stop_directly(f);
    }
    launcher.stop(&[], Duration::from_secs(3));
    for p in &launcher.processes {
        eprintln!(
            "lab: {:<14} {}",
            p.name,
            p.status
                .map(|s| s.to_string())
                .unwrap_or_else(|| "still running?".into())
        );
    }
}

/// The second line of defence when the driver is gone: every robot it drove gets a stop
/// directly (`robot_driver stop`, in process), each result on stderr.
pub(super) fn stop_directly(driven: &Driven) {
    let f =
        match robot_driver::fleet::Fleet::load(&driven.fleet).and_then(|f| match &driven.robots {
            Some(ids) => f.only(ids),
            None => Ok(f),
        }) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("lab: cannot stop the robots directly: {e:#}");
                return;
            }
        };
    stop_fleet_directly(&f);
}

/// Every robot of `f` gets a stop directly, each result on stderr.
pub fn stop_fleet_directly(f: &robot_driver::fleet::Fleet) {
    eprintln!("lab: robot_driver is gone; stopping every robot directly");
    for (o, r) in robot_driver::stop::stop_fleet(f, Duration::from_secs(1))
        .iter()
        .zip(&f.robots)
    {
        eprintln!("lab: {}", o.line(r));
    }
}
