//! `robot_driver`: talks to the e-pucks and keeps them safe.

use anyhow::{Context, Result};
use bus::{Bus, EStop, LinkStatus, Topic, WheelCommand, now_ns};
use clap::{Parser, Subcommand};
use iceoryx2::prelude::*;
use robot_driver::driver::{Driver, Heard};
use robot_driver::fleet::Fleet;
use robot_driver::link::{self, Link, Repeats};
use robot_driver::watchdog::Receipt;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// From the end of the loop (a signal, an error) to the last confirmed stop: every link is asked
/// at once and waited for until then; a link still stuck in a slow exchange is abandoned, so the
/// process exits within a second whatever one robot does. A healthy link needs one exchange
/// (milliseconds); the rest is for a link that is reconnecting, and leaves half a second for
/// the waits' grace, the bus teardown and a loaded machine.
const SHUTDOWN_DEADLINE: Duration = Duration::from_millis(500);

#[derive(Parser)]
#[command(
    name = "robot_driver",
    version,
    about = "Drives the e-pucks from the trackers' commands and stops them when anything goes stale (Perimeter)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Connect to every robot of the fleet and execute the trackers' wheel commands.
    ///
    /// A robot is stopped when its commands stop arriving for cmd_timeout (longer, up to
    /// max_cmd_timeout, while they come slower than a third of it), when a command answers
    /// a pose older than max_pose_age, while the e-stop is latched, and on SIGINT/SIGTERM
    /// (every robot gets a stop before the process exits).
    Run {
        /// Fleet file (TOML, see docs/driver.md "Fleet files").
        #[arg(long)]
        fleet: PathBuf,
        /// Drive only these robots of the fleet (ids, e.g. `4,5,6,7`): a lab whose robots are
        /// split over several hosts gives each host's driver its own (docs/hosts.md).
        #[arg(long, value_delimiter = ',')]
        robots: Option<Vec<u32>>,
        /// Bus namespace.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
        /// Applies to the link threads too.
        #[command(flatten)]
        realtime: bus::rt::Realtime,
    },
    /// Stop every robot of the fleet directly, without a running driver: the second line of
    /// defence after `robot_driver run` died (the e-puck firmware keeps its last speeds forever).
    ///
    /// Connects to all robots in parallel, sends each a stop (zero wheel speeds) and confirms it
    /// by the robot's reply, retrying a failed attempt a few times within --timeout-ms. Prints one
    /// line per robot; exits 1 if any robot could not be confirmed stopped. Do not run it next to
    /// a live driver: a robot takes one client at a time (a WiFi e-puck) or shares its serial
    /// line (Bluetooth), and the driver's next command would move it again anyway.
    Stop {
        /// Fleet file (TOML, see docs/driver.md "Fleet files").
        #[arg(long)]
        fleet: PathBuf,
        /// Time allowed per robot (they are stopped in parallel, so this bounds the whole run).
        #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=60_000))]
        timeout_ms: u64,
    },
    /// Connect to every robot of the fleet once: print protocol, firmware version, battery and
    /// round-trip time; exit 1 if any robot is unreachable. Sends only stops.
    Probe {
        /// Fleet file.
        #[arg(long)]
        fleet: PathBuf,
    },
}

fn run(
    fleet_path: PathBuf,
    robots: Option<Vec<u32>>,
    namespace: String,
    rt: bus::rt::Realtime,
) -> Result<()> {
    let mut fleet = Fleet::load(&fleet_path)?;
    if let Some(ids) = &robots {
        fleet = fleet
            .only(ids)
            .with_context(|| format!("{}: --robots", fleet_path.display()))?;
    }
    let bus = Bus::new(&namespace, "robot_driver")?;
    let commands = fleet
        .robots
        .iter()
        .map(|r| bus.subscriber::<WheelCommand>(Topic::Command(r.id)))
        .collect::<Result<Vec<_>, _>>()?;
    let estop_sub = bus.subscriber::<EStop>(Topic::EStop)?;
    let status_pub = bus.publisher::<LinkStatus>(Topic::Link)?;
    // Before the link threads start: they inherit priority and CPUs.
    rt.setup("robot_driver")?;
    let (tx, rx) = mpsc::channel();
    let links: Vec<Link> = fleet
        .robots
        .iter()
        .map(|r| Link::spawn(r.clone(), tx.clone()))
        .collect::<std::io::Result<_>>()
        .context("start the link threads")?;
    let mut driver = Driver::new(&fleet);
    // Refused commands come at the tracker's rate: one line per kind, then counts.
    let mut refusals = Repeats::new(link::LOG_WINDOW);
    // Each robot's command timeout as last said (the fleet's to begin with).
    let mut timeouts_said = vec![fleet.driver.cmd_timeout_ms * 1_000_000; links.len()];

    let waiter = bus::Waiter::new()?;
    let guards = commands
        .iter()
        .map(|c| waiter.on_event(c.listener()))
        .collect::<Result<Vec<_>, _>>()?;
    let estop_guard = waiter.on_event(estop_sub.listener())?;
    // The watchdog tick: stale commands are noticed within cmd_timeout + one tick.
    let tick = waiter.every(Duration::from_millis(10))?;
    bus::say!(
        "robot_driver: {} robots, namespace {namespace}",
        links.len()
    );

    let mut failure: Option<String> = None;
    let result = waiter.run(|id| {
        let now = now_ns();
        if id.has_event_from(&estop_guard) {
            match estop_sub.latest() {
                Ok(Some(e)) => driver.on_estop(e.latched != 0),
                Ok(None) => {}
                Err(e) => bus::say!("robot_driver: e-stop channel: {e}"),
            }
        }
        for (i, g) in guards.iter().enumerate() {
            if id.has_event_from(g) {
                match commands[i].latest() {
                    Ok(Some(cmd)) => match driver.on_command(i, cmd, now) {
                        Heard::Receipt(Receipt::Refused(e)) => refusals.say(format!(
                            "robot_driver: robot {}: command refused ({e}); robot stopped",
                            driver.id(i)
                        )),
                        Heard::OtherRobot(other) => refusals.say(format!(
                            "robot_driver: command for robot {other} on robot {}'s channel ignored",
                            driver.id(i)
                        )),
                        Heard::Receipt(_) => {}
                    },
                    Ok(None) => {}
                    Err(e) => {
                        failure = Some(e.to_string());
                        return CallbackProgression::Stop;
                    }
                }
            }
        }
        let _ = id.has_event_from(&tick);
        for ((link, d), said) in links
            .iter()
            .zip(driver.on_tick(now))
            .zip(timeouts_said.iter_mut())
        {
            if d.stale_stop {
                bus::say!("robot_driver: robot {} stopped: {:?}", link.id, d.verdict);
            }
            // The timeout in force, when it moved by a quarter since last said.
            let t = d.order.cmd_timeout_ns;
            if t.abs_diff(*said) * 4 > *said {
                bus::say!(
                    "robot_driver: robot {}: commands stop it after {:.0} ms without one",
                    link.id,
                    t as f64 * 1e-6
                );
                *said = t;
            }
            link.set(d.order);
        }
        while let Ok(s) = rx.try_recv() {
            let _ = status_pub.send(s);
        }
        CallbackProgression::Continue
    });

    // Whatever ended the loop — a signal, an error — every robot gets a stop first, all links
    // at once against one deadline.
    let outcomes = link::shutdown_all(&links, Instant::now() + SHUTDOWN_DEADLINE);
    while let Ok(s) = rx.try_recv() {
        let _ = status_pub.send(s);
    }
    link::report_shutdown(&outcomes, SHUTDOWN_DEADLINE);
    if let Some(f) = failure {
        anyhow::bail!("bus failure: {f}");
    }
    result?;
    Ok(())
}

fn stop(fleet_path: PathBuf, timeout_ms: u64) -> Result<()> {
    let fleet = Fleet::load(&fleet_path)?;
    robot_driver::stop::stop_and_report(&fleet, Duration::from_millis(timeout_ms))
}

fn probe(fleet_path: PathBuf) -> Result<()> {
    let fleet = Fleet::load(&fleet_path)?;
    robot_driver::probe::probe_and_report(&fleet)
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            fleet,
            robots,
            namespace,
            realtime,
        } => run(fleet, robots, namespace, realtime),
        Command::Stop { fleet, timeout_ms } => stop(fleet, timeout_ms),
        Command::Probe { fleet } => probe(fleet),
    };
    if let Err(e) = result {
        bus::say!("robot_driver: error: {e:#}");
        std::process::exit(1);
    }
}
