//! `lab node`: one other host's side of a run split over hosts (docs/hosts.md): its bridge to
//! the control host, the driver of its robots and its camera's bridge (either may be absent).
//! It runs until SIGINT/SIGTERM; then, or when any process ends, the driver is stopped first
//! (it stops every robot and confirms), then the rest. A driver that did not end cleanly has
//! its robots stopped directly. The robots are just as safe while the control host is away: the
//! bridge stops them within its deadline of losing it, the driver when commands stop coming.

use crate::hosts::{self, Hosts};
use crate::launch::{self, Launcher};
use anyhow::{Result, bail};
use robot_driver::fleet::Fleet;
use std::path::PathBuf;
use std::time::Duration;

/// Settings of `lab node`.
#[derive(Debug, Clone)]
pub struct NodeSettings {
    /// The hosts file.
    pub hosts: PathBuf,
    /// This host's name in it.
    pub name: String,
    /// The lab's fleet file (this host drives its own robots of it; a host with only a camera
    /// needs none).
    pub fleet: Option<PathBuf>,
    /// This host's bus namespace.
    pub namespace: String,
    /// Where the logs go.
    pub log_dir: PathBuf,
}

/// Runs this host's side until a signal or a process ends; an error if a process failed.
pub fn node(s: &NodeSettings) -> Result<()> {
    let hosts = Hosts::load(&s.hosts)?;
    let host = hosts.host(&s.name)?;
    let fleet = match (&s.fleet, host.robots.is_empty()) {
        (_, true) => None,
        (Some(path), false) => Some((
            path,
            Fleet::load(path)?.only(&host.robots).map_err(|e| {
                anyhow::anyhow!("{}: host {}'s robots: {e}", path.display(), host.name)
            })?,
        )),
        (None, false) => bail!(
            "host {} drives robots {}: give the lab's --fleet",
            host.name,
            hosts::robot_list(&host.robots)
        ),
    };
    bus::ports::check_namespace(&s.namespace)?;
    let live = bus::ports::live_nodes(&s.namespace)?;
    if !live.is_empty() {
        bail!(
            "namespace {} is in use by {}: stop those processes or pick another --namespace",
            s.namespace,
            live.join(", ")
        );
    }
    bus::ports::remove_namespace(&s.namespace)?;
    std::fs::create_dir_all(&s.log_dir)?;
    bus::signals::install();
    let mut launcher = Launcher::new(launch::with_bridge()?, s.log_dir.clone());
    launcher.spawn(
        "perimeter_bridge",
        "perimeter_bridge",
        &hosts.node_bridge_args(host, &s.namespace),
        false,
    )?;
    let ids = hosts::robot_list(&host.robots);
    if let Some((path, _)) = &fleet {
        launcher.spawn(
            "robot_driver",
            "robot_driver",
            &[
                "run".into(),
                "--fleet".into(),
                path.to_string_lossy().into_owned(),
                "--robots".into(),
                ids.clone(),
                "--namespace".into(),
                s.namespace.clone(),
            ],
            false,
        )?;
    }
    if let Some(c) = &host.camera {
        let mut args = c.args.clone();
        args.extend([
            "--namespace".into(),
            s.namespace.clone(),
            "--camera".into(),
            c.number.to_string(),
        ]);
        launcher.spawn("camera_bridge", "camera_bridge", &args, false)?;
    }
    let runs: Vec<String> = fleet
        .as_ref()
        .map(|_| format!("drives robots {ids}"))
        .into_iter()
        .chain(
            host.camera
                .as_ref()
                .map(|c| format!("runs camera {}", c.number)),
        )
        .collect();
    eprintln!(
        "lab node: {} {} on namespace {}; its bridge connects to {} (logs in {})",
        host.name,
        runs.join(" and "),
        s.namespace,
        host.connect,
        s.log_dir.display()
    );
    let ended = loop {
        if bus::signals::requested() {
            break None;
        }
        if let Some(ended) = launcher.poll() {
            break Some(ended);
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    if let Some((name, status)) = &ended {
        eprintln!("lab node: {name} exited ({status}); stopping");
        if let Some(tail) = launcher.log_tail(name, 8) {
            eprintln!("lab node: the end of {name}'s log:\n{tail}");
        }
    }
    if let Some((_, fleet)) = &fleet {
        launcher.stop(&["robot_driver"], Duration::from_secs(3));
        if launcher
            .status("robot_driver")
            .is_some_and(|s| !s.success())
        {
            crate::run::stop_fleet_directly(fleet);
        }
    }
    launcher.stop(&[], Duration::from_secs(3));
    for p in &launcher.processes {
        eprintln!(
            "lab node: {:<16} {}",
            p.name,
            p.status
                .map(|s| s.to_string())
                .unwrap_or_else(|| "still running?".into())
        );
    }
    let _ = bus::ports::remove_namespace(&s.namespace);
    let failed: Vec<&str> = launcher
        .processes
        .iter()
        .filter(|p| !p.status.is_some_and(|s| s.success()))
        .map(|p| p.name.as_str())
        .collect();
    match ended {
        Some((name, _)) => bail!("{name} ended before the node was stopped"),
        None if !failed.is_empty() => bail!("{} did not end cleanly", failed.join(", ")),
        None => Ok(()),
    }
}
