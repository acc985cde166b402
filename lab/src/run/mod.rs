//! `lab run`: launches the pipeline (with the simulated arena, or a real fleet), shows the
//! phase and progress, supervises the processes, records the bus, and writes the report.
//!
//! Start order: camera bridge (its UDP port), arena (the robots' TCP ports, written into a fleet
//! file), driver, trackers, planner. Stop order: trackers and planner (their last word is a stop
//! command), driver (stops every robot and confirms), bridge, arena. A process that dies is
//! reported by name and exit status and ends the run the same way; nothing is restarted, because
//! a restarted tracker or planner would resume a plan whose clock kept running.

mod shutdown;
mod start;
mod stream;
mod supervise;

use crate::launch::{self, Launcher};
use crate::report;
use anyhow::{Context, Result, bail};
use planner::scenario::Scenario;
use std::path::PathBuf;

pub use shutdown::stop_fleet_directly;

/// The built-in default scenario (the e-puck lab).
pub use planner::scenario::EPUCK_LAB as DEFAULT_SCENARIO;

/// Settings of `lab run`.
#[derive(Debug, Clone, Default)]
pub struct RunSettings {
    /// Scenario file; None: the built-in e-puck lab.
    pub scenario: Option<PathBuf>,
    /// Real robots instead of the simulated arena (then `listen` is the detector's UDP target).
    pub fleet: Option<PathBuf>,
    /// UDP address the camera bridge listens on with a real fleet.
    pub listen: String,
    /// Stop after this many seconds of wall time.
    pub duration: Option<f64>,
    /// Seconds of patrolling the final boundary after the plan ends.
    pub patrol: f64,
    /// What the planner does when a robot is lost (`--on-robot-loss`).
    pub on_robot_loss: planner::escort::OnLoss,
    /// Link down or unseen this long loses a robot (s; `--loss-timeout`).
    pub loss_timeout: f64,
    /// A robot back rejoins within this of the boundary (m; `--rejoin-reach`).
    pub rejoin_reach: f64,
    /// Report directory; None: a new folder under `runs/`.
    pub out: Option<PathBuf>,
    /// Bus namespace.
    pub namespace: String,
    /// Simulated robots' start poses; None: around the start region.
    pub robot_poses: Option<Vec<[f64; 3]>>,
    /// Camera settings for the simulation: rate (Hz), noise (m), latency (s), drop probability.
    pub camera: (f64, f64, f64, f64),
    /// The simulated camera renders frames (these settings) for `camera_bridge capture`
    /// instead of sending metric detections.
    pub render: Option<sim::rendered_camera::RenderArgs>,
    /// Simulated robots' protocols, `lab arena --protocols` syntax.
    pub protocols: String,
    /// How the robots share the boundary, instead of the scenario's (`planner run --spacing`).
    pub spacing: Option<planner::scenario::Spacing>,
    /// Run on a recording's pose frames instead of a camera, robots off.
    pub replay: Option<PathBuf>,
    /// Launch the hot path with the real-time setup (`realtime`).
    pub realtime: bool,
    /// Keep the CPUs out of their idle state for the run (`lab keep-awake`).
    pub keep_awake: bool,
    /// Faults for the simulated robots, `lab arena --fault` syntax.
    pub faults: Vec<String>,
    /// The simulated camera sends no capture stamps.
    pub camera_no_stamps: bool,
    /// Serve the live view on this address (`lab run --live`).
    pub live: Option<String>,
    /// View channels in `run.mcap` at most this many messages a second each (None: all; 0:
    /// none).
    pub view_rate: Option<f64>,
    /// Overrides of the verdict's safety limits.
    pub limits: crate::verdict::LimitFlags,
    /// Whom the camera bridge hears (`camera_bridge run --allow-from`, `--key-file`); real
    /// detectors only (with `fleet`).
    pub trust: camera_bridge::udp::TrustArgs,
    /// How far a robot moves between frames, for the bridge's jump check.
    pub motion: camera_bridge::jump::MotionArgs,
    /// The hosts file: some robots' drivers run on other hosts (docs/hosts.md).
    pub hosts: Option<PathBuf>,
}

/// The real-time setup of each hot-path process under `lab run --realtime`.
///
/// Priorities follow the frame's fan-out and fan-in. The bridge outranks the trackers, so its
/// notification of every tracker is not preempted halfway by the first one it wakes. The driver
/// ranks below the trackers: it runs once the trackers on its CPU are done with a frame and takes
/// all their commands in one wake-up, instead of preempting a tracker for every command (measured
/// with `transport_bench`: at 100 Hz and 16 robots this halves the end-to-end p99 of equal priorities).
/// It still outranks every normal process, and its watchdog deadlines (tens of ms) are far longer
/// than a frame's burst (< 1 ms). Trackers go round-robin over the CPUs, because a socket
/// notification is a "sync" wake-up that would otherwise queue every tracker on the bridge's CPU.
/// The planner is left alone: it computes, and a real-time planner would starve the trackers.
pub mod realtime {
    use bus::rt::Realtime;

    /// The camera bridge (live or replay).
    pub fn bridge() -> Realtime {
        Realtime {
            rt_priority: Some(30),
            cpus: Vec::new(),
            lock_memory: true,
        }
    }

    /// The tracker of the `k`-th robot, given the CPUs available.
    pub fn tracker(k: usize, cpus: &[usize]) -> Realtime {
        Realtime {
            rt_priority: Some(20),
            cpus: cpus
                .get(k % cpus.len().max(1))
                .copied()
                .into_iter()
                .collect(),
            lock_memory: true,
        }
    }

    /// The driver.
    pub fn driver() -> Realtime {
        Realtime {
            rt_priority: Some(10),
            cpus: Vec::new(),
            lock_memory: true,
        }
    }
}

fn run_dir() -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    let base = format!(
        "runs/{year:04}{month:02}{day:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    );
    let mut dir = PathBuf::from(&base);
    let mut k = 1;
    while dir.exists() {
        k += 1;
        dir = PathBuf::from(format!("{base}-{k}"));
    }
    dir
}

/// What must hold before any process starts: the bus's robot limit and room for the robots
/// on the region's boundary (a warning when they will be crowded).
fn check_limits(sc: &Scenario, path: &std::path::Path) -> Result<()> {
    let n = sc.robots.count;
    if n > bus::MAX_ROBOTS {
        bail!(
            "{}: [robots] count = {n}, but the bus carries at most {} robots (pose frames, plan assignments)",
            path.display(),
            bus::MAX_ROBOTS
        );
    }
    if let Some(why) = planner::fit::check_scenario(sc) {
        bail!("{}: the robots do not fit: {why}", path.display());
    }
    if let Some(warning) = planner::fit::crowding(sc) {
        bus::say!("lab: warning: {warning}");
    }
    Ok(())
}

/// Runs the lab; returns the report directory.
pub fn run(settings: RunSettings) -> Result<PathBuf> {
    let dir = settings.out.clone().unwrap_or_else(run_dir);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let scenario_path = match &settings.scenario {
        Some(p) => p.clone(),
        None => {
            let p = dir.join("scenario.toml");
            std::fs::write(&p, DEFAULT_SCENARIO)?;
            p
        }
    };
    let sc = match settings.spacing {
        Some(spacing) => Scenario::load(&scenario_path)?.with_spacing(spacing)?,
        None => Scenario::load(&scenario_path)?,
    };
    let n = sc.robots.count;
    if settings.fleet.is_some() && sc.robots.kind != planner::scenario::RobotKind::EPuck {
        bail!(
            "{}: its robots are not e-pucks ([robots] kind), and the driver speaks only the e-puck's protocols: such a scenario runs in the simulated lab only",
            scenario_path.display()
        );
    }
    if settings.hosts.is_some() && settings.replay.is_some() {
        bail!("--hosts puts drivers on other hosts, and a replay drives no robots");
    }
    let cameras = match &settings.hosts {
        Some(f) => crate::hosts::Hosts::load(f)?.remote_cameras().len() + 1,
        None => 1,
    };
    if cameras > 1 && settings.render.is_some() {
        bail!(
            "--camera render is one camera of the whole floor: with cameras on other hosts, rehearse with the metric camera (each host's camera sees its part of the floor)"
        );
    }
    check_limits(&sc, &scenario_path)?;
    let limits = crate::verdict::Limits::new(&sc, &settings.limits)?;
    if settings.fleet.is_none() && settings.replay.is_none() {
        let (rate, noise, latency, drop) = settings.camera;
        crate::timing::check_camera(rate, noise, latency, drop)?;
        sim::faults::parse(&settings.faults, n).map_err(anyhow::Error::msg)?;
    }
    let ns = settings.namespace.clone();
    bus::ports::check_namespace(&ns)?;
    // A run in progress is not to be joined; what a crashed one left behind goes.
    let live = bus::ports::live_nodes(&ns)?;
    if !live.is_empty() {
        bail!(
            "namespace {ns} is in use by {}: stop those processes or pick another --namespace",
            live.join(", ")
        );
    }
    bus::ports::remove_namespace(&ns)?;

    // Listening before anything starts (a taken port fails the run here), in a thread of its
    // own with its own bus subscriptions: the supervision never waits for it.
    let live_view = view::start_for_run(settings.live.as_deref(), &ns, &sc, n as u32)?;
    let bins = if settings.hosts.is_some() {
        launch::with_bridge()?
    } else {
        launch::binaries()?
    };
    let mut launcher = Launcher::new(bins, dir.clone());
    // The fleet the driver drives, for stopping its robots directly if it dies.
    let mut driven_fleet: Option<shutdown::Driven> = None;
    let mut stopped_directly = false;
    let outcome = (|| -> Result<(String, bool)> {
        start::launch(
            &settings,
            &sc,
            &scenario_path,
            &dir,
            &mut launcher,
            &mut driven_fleet,
        )?;
        let supervise::Supervised {
            rec,
            analysis,
            phase: ph,
            ending,
            ok,
            watch,
            written,
            network_stalls,
        } = supervise::supervise(
            &settings,
            &sc,
            &dir,
            limits,
            &mut launcher,
            driven_fleet.as_ref(),
            &mut stopped_directly,
        )?;
        let analysed = analysis.finish(&rec, watch.stop_ns(), &ph, &ending);
        let mut m = analysed.metrics;
        m.network_stalls = network_stalls;
        m.camera = match (&settings.replay, &settings.fleet, &settings.render) {
            (Some(f), _, _) => format!("replay of {}", f.display()),
            (_, Some(_), _) => "a real camera's detections (camera_bridge run)".into(),
            (_, _, Some(r)) => format!(
                "rendered {} frames, tags detected by camera_bridge capture",
                r.resolution
            ),
            _ => "metric detections (true poses + noise)".into(),
        };
        if cameras > 1 {
            m.camera = format!("{} cameras, merged: {}", cameras, m.camera);
        }
        m.spacing = sc.robots.spacing.name().into();
        let verdict = watch.judge(
            &mut m,
            &sc,
            &rec,
            &analysed.tally,
            &analysed.losses,
            &launcher,
        );
        report::write(&dir, &sc, &rec, &m, &analysed.latency, Some(&verdict))?;
        let w = written?;
        eprintln!(
            "lab: recorded {} messages ({} pose frames, {} sequence gaps) in {} ({:.1} MiB)",
            w.messages,
            w.frames,
            w.frame_gaps,
            dir.join("run.mcap").display(),
            w.bytes as f64 / 1048576.0
        );
        eprintln!("lab: camera: {}", m.camera);
        // A run that never got going has no samples: its figures say so instead of NaN or inf.
        let shown = |v: f64, scale: f64, unit: &str, digits: usize| {
            if v.is_finite() {
                format!("{:.*} {unit}", digits, v * scale)
            } else {
                "no data".to_string()
            }
        };
        let tracked = m.mean_tracking_error_m.is_finite();
        let end = &m.latency.hops[latency::END_TO_END];
        eprintln!(
            "lab: tracking error mean {}, max {}; closest obstacle {}; latency capture→wire p50 {}, p99 {}",
            shown(m.mean_tracking_error_m, 100.0, "cm", 2),
            shown(
                if tracked {
                    m.max_tracking_error_m
                } else {
                    f64::NAN
                },
                100.0,
                "cm",
                2
            ),
            shown(m.min_obstacle_distance_m, 100.0, "cm", 1),
            shown(end.p50_us, 1e-3, "ms", 2),
            shown(end.p99_us, 1e-3, "ms", 2)
        );
        if !m.guard.gap_range.is_empty() {
            eprintln!(
                "lab: guarding ({} spacing): neighbour gaps {:.2} .. {:.2} × L/N; longest wait of a boundary point {:.2} s, {:.2} × its ideal L̄/(N v) (L̄/(N v) = {:.2} s over the escort)",
                m.spacing,
                m.smallest_gap,
                m.largest_gap,
                m.guard.revisit_time_s,
                m.guard.revisit_ratio,
                m.guard.ideal_revisit_s
            );
            eprintln!(
                "lab: open boundary (no wall within {:.1} cm): {:.2} m on average; an open point waited at most {:.2} s, {:.2} × what ideal even spacing gives on the same plan ({:.2} s)",
                100.0 * planner::protect::Protection::of(&sc).within,
                m.guard.open_mean_length_m,
                m.guard.open_revisit_time_s,
                m.guard.open_revisit_vs_even,
                m.guard.even_open_revisit_time_s
            );
        } else {
            eprintln!(
                "lab: guarding ({} spacing): no data (the escort never ran)",
                m.spacing
            );
        }
        crate::verdict::print(&m, Some(&verdict));
        Ok(crate::verdict::conclude(Some(&verdict), ending, ok))
    })();
    shutdown::finish(&mut launcher, driven_fleet.as_ref(), stopped_directly);
    drop(live_view);
    let _ = bus::ports::remove_namespace(&ns);
    let (ending, ok) = outcome?;
    println!("report: {}", dir.join("report.html").display());
    if !ok {
        bail!("{ending} (report in {})", dir.display());
    }
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::realtime;

    #[test]
    fn trackers_go_round_robin_over_the_cpus_below_the_bridge_and_above_the_driver() {
        let cpus = [2, 5];
        let placed: Vec<Vec<usize>> = (0..5).map(|k| realtime::tracker(k, &cpus).cpus).collect();
        assert_eq!(placed, [[2], [5], [2], [5], [2]]);
        // No CPU list known: not pinned rather than a panic.
        assert!(realtime::tracker(3, &[]).cpus.is_empty());
        let (b, t, d) = (
            realtime::bridge().rt_priority,
            realtime::tracker(0, &cpus).rt_priority,
            realtime::driver().rt_priority,
        );
        assert!(b > t && t > d && d.is_some(), "{b:?} {t:?} {d:?}");
    }
}
