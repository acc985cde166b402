//! `lab`: the operator's tool. Flags and wiring only: every command's work is in the library
//! (`lab::run`, `lab::operator`, …), the simulated lab in `sim`. Long because of the flags'
//! help texts, which are the commands' documentation (`lab run --help`).

use anyhow::Result;
use clap::{Parser, Subcommand};
use lab::run::{self, RunSettings};
use sim::{self as arena, ArenaSettings};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "lab",
    version,
    about = "Runs Perimeter: the whole pipeline, the simulated arena, reports (Perimeter)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once at start: the size of the largest variant (`run`'s flags) costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// Launch and supervise the whole pipeline, then write DIR/report.html and DIR/metrics.json.
    ///
    /// Without arguments: the built-in e-puck lab scenario with 4 simulated robots. Ctrl-C stops
    /// the robots first, then every process.
    Run {
        /// Scenario file (default: the built-in e-puck lab).
        scenario: Option<PathBuf>,
        /// Simulated arena (the default).
        #[arg(long, conflicts_with = "fleet")]
        sim: bool,
        /// Drive real robots from this fleet file instead of the simulated arena.
        #[arg(long)]
        fleet: Option<PathBuf>,
        /// With --fleet: the UDP address the camera bridge listens on.
        #[arg(long, default_value = "0.0.0.0:5600")]
        listen: String,
        /// Stop after this many seconds of wall time.
        #[arg(long, value_parser = bus::args::seconds, allow_negative_numbers = true)]
        duration: Option<f64>,
        /// Seconds of patrolling the final boundary after the plan ends.
        #[arg(long, default_value_t = 5.0, value_parser = bus::args::seconds, allow_negative_numbers = true)]
        patrol: f64,
        /// Report directory (default: a new folder under runs/).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Bus namespace (isolates several labs or tests on one host).
        #[arg(long, default_value = "perimeter")]
        namespace: String,
        /// Simulated start poses "x,y,theta;x,y,theta;..." (default: around the start region).
        #[arg(long)]
        robot_poses: Option<String>,
        /// Simulated camera: `metric` (true poses + noise as detection datagrams, the default)
        /// or `render` (rendered grayscale frames, tags detected by `camera_bridge capture`).
        #[arg(long, default_value = "metric", conflicts_with_all = ["fleet", "replay"])]
        camera: String,
        #[command(flatten)]
        render: arena::rendered_camera::RenderArgs,
        /// Simulated camera: frames per second.
        #[arg(long, default_value_t = 30.0, value_parser = bus::args::positive, allow_negative_numbers = true)]
        camera_rate: f64,
        /// Simulated camera: position noise standard deviation (m).
        #[arg(long, default_value_t = 0.002, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
        camera_noise: f64,
        /// Simulated camera: capture-to-send latency (s).
        #[arg(long, default_value_t = 0.01, value_parser = bus::args::seconds, allow_negative_numbers = true)]
        camera_latency: f64,
        /// Simulated camera: probability of dropping a frame.
        #[arg(long, default_value_t = 0.0, value_parser = bus::args::probability, allow_negative_numbers = true)]
        camera_drop: f64,
        /// Simulated camera: send no capture stamps (`lab arena --no-capture-stamps`).
        #[arg(long, conflicts_with_all = ["fleet", "replay"])]
        camera_no_stamps: bool,
        /// Simulated robots' protocols "0=epuck1-bt,1=epuck2-bt" (others: epuck2-wifi).
        #[arg(long, default_value = "")]
        protocols: String,
        /// How the robots share the boundary, instead of the scenario's `[robots] spacing`
        /// (default `even`): `even` (equal arc length between neighbours at all times, robot
        /// speeds varying within their top speed), `open` (even spacing on the boundary no wall
        /// guards, robots running faster through where one does: docs/math.md "Open spacing")
        /// or `constant-speed` (the paper: every robot at v; neighbours bunch where the boundary
        /// deforms). The planner plans for it.
        #[arg(long)]
        spacing: Option<planner::scenario::Spacing>,
        /// Run the pipeline on a recording's pose frames (MCAP), robots off: no arena, no driver.
        #[arg(long, conflicts_with_all = ["fleet", "sim"])]
        replay: Option<PathBuf>,
        /// Real-time setup of the hot path: SCHED_FIFO (camera bridge 30, trackers 20, driver
        /// 10), trackers pinned round-robin over the CPUs, memory locked. Needs CAP_SYS_NICE;
        /// without it the processes warn and run normally. See docs/pipeline.md "Real-time setup".
        #[arg(long)]
        realtime: bool,
        /// Keep every CPU out of its idle state during the run (`lab keep-awake`): removes the
        /// idle-exit latency of each wake-up at the price of 100 % CPU. Needs --realtime:
        /// normally scheduled processes would wait behind the spinners (measured: p99 in ms).
        #[arg(long, requires = "realtime")]
        keep_awake: bool,
        /// Simulated robots' faults, as `lab arena --fault`, each after the robot's N-th command
        /// (about 30 a second): ROBOT:drop-after=N, ROBOT:stall=N:MS, ROBOT:corrupt=N,
        /// ROBOT:block=N:MS, and the ways to lose a robot: ROBOT:power-off=N (wheels stop, radio
        /// dead), ROBOT:link-down=N (radio dead, wheels keep turning), ROBOT:hide=N:MS (the
        /// camera loses it), ROBOT:power-off=N:MS (off for MS, then back with its wheels still),
        /// ROBOT:battery=N:RAW (the battery reads RAW; the simulated fleet's threshold is 2850);
        /// N may be @S, S seconds after the robot first moved; repeatable.
        #[arg(long, conflicts_with_all = ["fleet", "replay"])]
        fault: Vec<String>,
        /// When a robot is lost during the run (its link down or the camera not seeing it for
        /// --loss-timeout, its battery low, `lab retire`): `respace` the others to equal shares
        /// once it is confirmed stopped or out of the arena and 2 or more are left (else every
        /// robot stops), or `stop` every robot. The verdict records each loss.
        #[arg(long, value_enum, default_value_t = planner::escort::OnLoss::Respace)]
        on_robot_loss: planner::escort::OnLoss,
        /// Seconds a robot's link may be down, or the camera not see it, before it is lost.
        #[arg(long, default_value_t = 1.0, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
        loss_timeout: f64,
        /// Metres: a lost robot that is back (seen again, link up, battery not low, or allowed
        /// back by `lab retire --rejoin`) rejoins at a largest gap once it stands within this of
        /// the boundary with a clear drive to it (`planner run --rejoin-reach`; 0: never).
        #[arg(long, default_value_t = planner::escort::DEFAULT_REJOIN_REACH, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
        rejoin_reach: f64,
        /// Serve the live view while the run goes: the Foxglove WebSocket protocol and a built-in
        /// page (open http://ADDR/ in a browser, or connect Foxglove to ws://ADDR). `--live`
        /// alone serves 127.0.0.1:8765, `--live=ADDR` another address; `lab view` does the same
        /// for a pipeline already running. See docs/viewing.md.
        #[arg(long, num_args = 0..=1, require_equals = true, default_missing_value = "127.0.0.1:8765", value_name = "ADDR")]
        live: Option<String>,
        /// View channels in the recording (/scene, /robots/poses, /robots/K/figures, /latency)
        /// at most HZ messages a second each, to bound the file on long runs (all by default:
        /// about 14 MiB a minute with 4 robots, half of it view channels; 0: none). The raw
        /// channels are always complete.
        #[arg(long, value_name = "HZ", value_parser = bus::args::non_negative, allow_negative_numbers = true)]
        view_rate: Option<f64>,
        /// Verdict: largest tracking error allowed (m; default the scenario's tracking allowance
        /// + 0.03, the planner's gather tolerance).
        #[arg(long)]
        max_tracking_error: Option<f64>,
        /// Verdict: closest a robot's centre may come to an obstacle or wall (m; default the
        /// robot radius).
        #[arg(long)]
        min_obstacle_distance: Option<f64>,
        /// Verdict: closest two robots' centres may come (m; default two radii).
        #[arg(long)]
        min_robot_distance: Option<f64>,
        /// Verdict: longest a robot may go without a fresh pose (s; default 1).
        #[arg(long)]
        max_unseen: Option<f64>,
        /// Verdict, even spacing: smallest neighbour gap along the boundary allowed once the
        /// plan has settled (fraction of L(t)/N; default 0.85).
        #[arg(long)]
        min_gap: Option<f64>,
        /// Verdict, even spacing: largest neighbour gap allowed (fraction of L(t)/N; default 1.15).
        #[arg(long)]
        max_gap: Option<f64>,
        #[command(flatten)]
        trust: Box<camera_bridge::udp::TrustArgs>,
        #[command(flatten)]
        motion: Box<camera_bridge::jump::MotionArgs>,
        /// Hosts file: the drivers of some robots run on other hosts (`lab node` there, or
        /// started here for hosts marked `rehearse`), joined to this host's bus by
        /// perimeter_bridge over Zenoh; planning waits until every host is heard. See
        /// docs/hosts.md.
        #[arg(long, conflicts_with = "replay")]
        hosts: Option<PathBuf>,
    },
    /// One other host's side of a run split over hosts (docs/hosts.md): the bridge to the
    /// control host, the driver of this host's robots and its camera's bridge (the hosts file
    /// says which), until SIGINT/SIGTERM. The driver stops first (every robot stopped and
    /// confirmed), then the rest; while the control host is away, the robots are stopped within
    /// the hosts file's deadline_ms.
    Node {
        /// Hosts file (the same on every host).
        #[arg(long)]
        hosts: PathBuf,
        /// This host's name in it.
        #[arg(long)]
        name: String,
        /// The lab's fleet file; this host drives its own robots of it (a host with only a
        /// camera needs none).
        #[arg(long)]
        fleet: Option<PathBuf>,
        /// This host's bus namespace.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
        /// Where the logs of its processes go (bridge, driver, camera).
        #[arg(long, default_value = ".")]
        log_dir: PathBuf,
    },
    /// Record every channel of a running pipeline into an MCAP file (JSON, opens in Foxglove)
    /// until SIGINT/SIGTERM or --duration, with the view channels in Foxglove's schemas (scene,
    /// poses, figures, latency; see docs/viewing.md).
    Record {
        /// Bus namespace.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
        /// Scenario the pipeline runs (arena and obstacles of the scene; default the built-in
        /// e-puck lab).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
        /// Robots whose command channels to record.
        #[arg(long, default_value_t = 4)]
        robots: u32,
        /// Stop after this many seconds.
        #[arg(long, value_parser = bus::args::seconds, allow_negative_numbers = true)]
        duration: Option<f64>,
        /// View channels in the recording (/scene, /robots/poses, /robots/K/figures, /latency)
        /// at most HZ messages a second each, to bound the file on long runs (all by default:
        /// about 14 MiB a minute with 4 robots, half of it view channels; 0: none). The raw
        /// channels are always complete.
        #[arg(long, value_name = "HZ", value_parser = bus::args::non_negative, allow_negative_numbers = true)]
        view_rate: Option<f64>,
    },
    /// Serve a running pipeline live: the Foxglove WebSocket protocol (foxglove.websocket.v1;
    /// connect Foxglove to ws://ADDR) and a built-in page that draws the arena, the region and
    /// the robots (http://ADDR/), until SIGINT/SIGTERM or --duration.
    ///
    /// Channels: /scene (foxglove.SceneUpdate), /robots/poses (foxglove.PosesInFrame),
    /// /robots/K/figures, /latency, and the raw /poses, /link, /robots/K/command. Prints
    /// "listening http://ADDR/" first. A slow client loses messages (counted), never delays
    /// the pipeline.
    View {
        /// Bus namespace of the running pipeline.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
        /// Address to serve on (port 0: any free port).
        #[arg(long, default_value = "127.0.0.1:8765")]
        listen: String,
        /// Scenario the pipeline runs (arena and obstacles; default the built-in e-puck lab).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Robots 0..N to show (default the scenario's count).
        #[arg(long)]
        robots: Option<u32>,
        /// Stop after this many seconds.
        #[arg(long, value_parser = bus::args::seconds, allow_negative_numbers = true)]
        duration: Option<f64>,
    },
    /// Latency from camera capture to the bytes on the robot links, per hop and end to end:
    /// count, min, p50, p90, p99, p99.9, max, mean, std, frames dropped and superseded.
    ///
    /// Offline from a recording (`lab latency RUN.mcap`) or live from a running pipeline
    /// (`lab latency --namespace N`, until Ctrl-C or --duration).
    Latency(LatencyArgs),
    /// Benchmark the capture path on rendered frames: robots found, position and heading error
    /// against the true poses (RMS, worst) and time per frame on one core, per image size,
    /// noise level and decimation (a Markdown table; docs/camera.md has one).
    CameraBench {
        #[command(flatten)]
        settings: lab::camera_bench::Settings,
        /// Also write the rows as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Keep CPUs out of their idle state (a SCHED_IDLE busy thread per CPU) until SIGINT/SIGTERM.
    ///
    /// Removes the idle-exit latency of every wake-up (tens of µs on a VM) at the price of 100 %
    /// CPU; real-time tasks preempt the spinners at once. Pair it with `lab run --realtime`:
    /// normally scheduled processes still wait behind the spinners' time slices. See docs/pipeline.md
    /// "Real-time setup".
    KeepAwake {
        /// CPUs to keep awake (comma-separated; default all this process may use).
        #[arg(long = "cpu", value_delimiter = ',')]
        cpus: Vec<usize>,
    },
    /// Latch the emergency stop (every robot stops, commands are ignored) or clear it.
    ///
    /// The latch lives in the running robot_driver. When none runs in the namespace (it died),
    /// give --fleet: every robot of the fleet file is then sent a stop directly, confirmed by its
    /// reply (`robot_driver stop`); without --fleet that case fails (exit 1). `lab run` writes
    /// the simulated arena's fleet file to DIR/fleet.toml.
    Estop {
        /// Clear the latched e-stop instead.
        #[arg(long, conflicts_with = "fleet")]
        clear: bool,
        /// Fleet file to stop directly when no robot_driver runs (nothing is latched then: a
        /// driver started later drives the robots again).
        #[arg(long)]
        fleet: Option<PathBuf>,
        /// Bus namespace.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
    },
    /// Take a robot out of the running escort (an operator's decision: a robot to service, one
    /// behaving oddly). The planner stops it; the others re-space without it when that is safe
    /// (`planner run --on-robot-loss`), else every robot stops. Waits for the planner's answer
    /// in the plan header; exit 1 if no plan runs, the robot does not escort, or no answer came.
    /// With --rejoin, a robot an operator retired may come back: it rejoins at a largest gap
    /// once it stands near the boundary (`planner run --rejoin-reach`).
    Retire {
        /// The robot's id.
        #[arg(long)]
        robot: u32,
        /// Allow a robot an operator retired back into the escort instead: waits until it has
        /// rejoined (it waits for the boundary to come within reach, and for a largest gap).
        #[arg(long)]
        rejoin: bool,
        /// Bus namespace.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
        /// Seconds to wait for the planner's answer.
        #[arg(long, default_value_t = 5.0, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
        timeout: f64,
    },
    /// The simulated lab: e-puck2 WiFi robots on loopback TCP and an overhead camera emulator.
    ///
    /// Prints {"robots": [{"id", "address"}]} on the first line, then runs until SIGINT/SIGTERM.
    Arena {
        /// Start poses "x,y,theta;x,y,theta;..." (robot ids 0, 1, ...).
        #[arg(long)]
        robots: String,
        /// The camera: `metric` (true poses + noise as detection datagrams to --camera-to) or
        /// `render` (grayscale frames on the bus's image channel for `camera_bridge capture
        /// --shm`; see the rendered camera's flags and docs/camera.md).
        #[arg(long, default_value = "metric")]
        camera: String,
        /// UDP address to send detection datagrams to (metric camera). Several cameras: repeat
        /// it, each as ADDR@x0,y0,x1,y1 (the part of the floor it sees, m), with its own noise,
        /// drops and bridge; `;clock=S` stamps a camera's frames on a clock S seconds ahead (its
        /// host's), `;phase=F` has it capture F of a period after the others (free-running).
        #[arg(long)]
        camera_to: Vec<String>,
        /// Rendered camera: the floor it frames, x0,y0,x1,y1 (m).
        #[arg(long, default_value = "0,0,1.5,1.25")]
        floor: String,
        /// Rendered camera: bus namespace of the image channel.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
        #[command(flatten)]
        render: arena::rendered_camera::RenderArgs,
        /// Frames per second.
        #[arg(long, default_value_t = 30.0, value_parser = bus::args::positive, allow_negative_numbers = true)]
        rate: f64,
        /// Position noise standard deviation (m).
        #[arg(long, default_value_t = 0.002, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
        noise: f64,
        /// Heading noise standard deviation (rad).
        #[arg(long, default_value_t = 0.01, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
        heading_noise: f64,
        /// Capture-to-send latency (s).
        #[arg(long, default_value_t = 0.01, value_parser = bus::args::seconds, allow_negative_numbers = true)]
        latency: f64,
        /// Probability of dropping a frame.
        #[arg(long, default_value_t = 0.0, value_parser = bus::args::probability, allow_negative_numbers = true)]
        drop: f64,
        /// Send no capture stamps, like a detector that has none (the bridge then stamps each
        /// frame with its receive time, which hides the detector's latency).
        #[arg(long)]
        no_capture_stamps: bool,
        /// Noise seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Directory for wire.csv and truth.csv.
        #[arg(long, default_value = ".")]
        log_dir: PathBuf,
        /// Robot protocols "0=epuck1-bt,1=epuck2-bt" (others: epuck2-wifi). Serial robots get a
        /// PTY whose path is printed as their "device".
        #[arg(long, default_value = "")]
        protocols: String,
        /// Inject a fault: ROBOT:drop-after=N, ROBOT:stall=N:MS, ROBOT:corrupt=N or
        /// ROBOT:block=N:MS (the wheels do not turn for MS ms; repeatable).
        #[arg(long)]
        fault: Vec<String>,
        /// The robots' top speed at ±1000 steps/s (m/s): the e-puck's by default; another
        /// differential-drive robot is simulated with its own (and --wheel-base).
        #[arg(long, default_value_t = planner::scenario::EPUCK_TOP_SPEED, value_parser = bus::args::positive, allow_negative_numbers = true)]
        top_speed: f64,
        /// Distance between the robots' wheels (m).
        #[arg(long, default_value_t = planner::scenario::EPUCK_WHEEL_BASE, value_parser = bus::args::positive, allow_negative_numbers = true)]
        wheel_base: f64,
        /// The robots' body radius (m): two closer than twice this touch and are pushed apart.
        #[arg(long, default_value_t = sim::epuck::BODY_RADIUS, value_parser = bus::args::positive, allow_negative_numbers = true)]
        body_radius: f64,
    },
}

fn parse_poses(text: &str) -> Result<Vec<[f64; 3]>> {
    text.split(';')
        .filter(|p| !p.trim().is_empty())
        .map(|p| {
            let v: Vec<f64> = p
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| anyhow::anyhow!("pose `{p}`: expected x,y,theta numbers"))?;
            match v[..] {
                [x, y, t] if v.iter().all(|x| x.is_finite()) => Ok([x, y, t]),
                _ => anyhow::bail!("pose `{p}`: expected x,y,theta"),
            }
        })
        .collect()
}

/// The scenario file given, or the built-in e-puck lab.
fn scenario_or_default(path: Option<&std::path::Path>) -> Result<planner::scenario::Scenario> {
    match path {
        Some(p) => Ok(planner::scenario::Scenario::load(p)?),
        None => Ok(planner::scenario::Scenario::parse(
            run::DEFAULT_SCENARIO,
            std::path::Path::new("(built-in e-puck lab)"),
        )?),
    }
}

fn check_robots(robots: u32) -> Result<()> {
    if robots == 0 || robots as usize > bus::MAX_ROBOTS {
        anyhow::bail!("--robots: expected 1 to {} robots", bus::MAX_ROBOTS);
    }
    Ok(())
}

fn view(
    namespace: &str,
    listen: &str,
    scenario: Option<&std::path::Path>,
    robots: Option<u32>,
    duration: Option<f64>,
) -> Result<()> {
    let sc = scenario_or_default(scenario)?;
    let robots = robots.unwrap_or(sc.robots.count as u32);
    check_robots(robots)?;
    view::run(namespace, &sc, robots, listen, duration)
}

/// Writes a report to stdout; a reader that went away (`| head`) is not an error.
fn emit(text: &str) -> Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|_| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}

#[derive(clap::Args)]
struct LatencyArgs {
    /// Recording to analyse (MCAP from `lab run` or `lab record`); live from the bus without.
    recording: Option<PathBuf>,
    /// Live: bus namespace.
    #[arg(long, default_value = "perimeter")]
    namespace: String,
    /// Live: robots 0..N whose command channels to watch.
    #[arg(long, default_value_t = 4)]
    robots: u32,
    /// Live: stop after this many seconds.
    #[arg(long, value_parser = bus::args::seconds, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Live: seconds between progress lines on stderr.
    #[arg(long, default_value_t = 5.0, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
    every: f64,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// Also write the per-hop histograms as an SVG plot.
    #[arg(long)]
    svg: Option<PathBuf>,
    /// Offline: also write a Chrome/Perfetto trace (open in ui.perfetto.dev).
    #[arg(long, requires = "recording")]
    trace: Option<PathBuf>,
}

fn latency(a: LatencyArgs) -> Result<()> {
    if !(a.every > 0.0 && a.every.is_finite()) {
        anyhow::bail!("--every must be a positive number of seconds");
    }
    if a.recording.is_none() && (a.robots == 0 || a.robots as usize > bus::MAX_ROBOTS) {
        anyhow::bail!("--robots: expected 1 to {} robots", bus::MAX_ROBOTS);
    }
    let (analysis, trace) = match &a.recording {
        Some(path) => {
            let (analysis, trace, outcome) = latency::offline(path, a.trace.is_some())?;
            if let Some(w) = outcome.warning(path) {
                eprintln!("lab: warning: {w}");
            }
            (analysis, trace)
        }
        None => (
            latency::live(&a.namespace, a.robots, a.duration, a.every)?,
            None,
        ),
    };
    let summary = analysis.summary();
    if a.json {
        emit(&(serde_json::to_string_pretty(&summary)? + "\n"))?;
    } else {
        emit(&latency::table(&summary))?;
    }
    if let Some(path) = &a.svg {
        std::fs::write(path, latency::svg::histograms(analysis.histograms()))
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    }
    if let (Some(path), Some(trace)) = (&a.trace, trace) {
        std::fs::write(path, serde_json::to_vec(&trace.to_json())?)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    }
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            scenario,
            sim: _,
            fleet,
            listen,
            duration,
            patrol,
            out,
            namespace,
            robot_poses,
            camera,
            render,
            camera_rate,
            camera_noise,
            camera_latency,
            camera_drop,
            camera_no_stamps,
            protocols,
            spacing,
            replay,
            realtime,
            keep_awake,
            fault,
            on_robot_loss,
            loss_timeout,
            rejoin_reach,
            max_tracking_error,
            min_obstacle_distance,
            min_robot_distance,
            max_unseen,
            min_gap,
            max_gap,
            live,
            view_rate,
            trust,
            motion,
            hosts,
        } => robot_poses
            .map(|p| parse_poses(&p))
            .transpose()
            .and_then(|robot_poses| {
                let render = match camera.as_str() {
                    "metric" => None,
                    "render" => Some(render),
                    other => anyhow::bail!("--camera {other}: expected metric or render"),
                };
                run::run(RunSettings {
                    render,
                    scenario,
                    fleet,
                    listen,
                    duration,
                    patrol,
                    on_robot_loss,
                    loss_timeout,
                    rejoin_reach,
                    out,
                    namespace,
                    robot_poses,
                    camera: (camera_rate, camera_noise, camera_latency, camera_drop),
                    protocols,
                    spacing,
                    replay,
                    realtime,
                    keep_awake,
                    faults: fault,
                    camera_no_stamps,
                    live,
                    view_rate,
                    trust: *trust,
                    motion: *motion,
                    hosts,
                    limits: lab::verdict::LimitFlags {
                        max_tracking_error,
                        min_obstacle_distance,
                        min_robot_distance,
                        max_unseen,
                        min_gap,
                        max_gap,
                    },
                })
                .map(|_| ())
            }),
        Command::Node {
            hosts,
            name,
            fleet,
            namespace,
            log_dir,
        } => lab::node::node(&lab::node::NodeSettings {
            hosts,
            name,
            fleet,
            namespace,
            log_dir,
        }),
        Command::Estop {
            clear,
            namespace,
            fleet,
        } => lab::operator::estop(clear, &namespace, fleet.as_deref()),
        Command::Retire {
            robot,
            rejoin,
            namespace,
            timeout,
        } => lab::operator::retire(robot, rejoin, &namespace, timeout),
        Command::CameraBench { settings, json } => {
            lab::camera_bench::run(&settings).and_then(|rows| {
                emit(&lab::camera_bench::table(&rows))?;
                if let Some(path) = json {
                    std::fs::write(&path, serde_json::to_vec_pretty(&rows)?)
                        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
                }
                Ok(())
            })
        }
        Command::KeepAwake { cpus } => lab::awake::run(&cpus),
        Command::Latency(args) => latency(args),
        Command::Record {
            namespace,
            scenario,
            out,
            robots,
            duration,
            view_rate,
        } => check_robots(robots)
            .and_then(|_| scenario_or_default(scenario.as_deref()))
            .and_then(|sc| {
                lab::mcap_file::record(&namespace, &sc, &out, robots, duration, view_rate)
            }),
        Command::View {
            namespace,
            listen,
            scenario,
            robots,
            duration,
        } => view(&namespace, &listen, scenario.as_deref(), robots, duration),
        Command::Arena {
            robots,
            camera,
            camera_to,
            floor,
            namespace,
            render,
            rate,
            noise,
            heading_noise,
            latency,
            drop,
            no_capture_stamps,
            seed,
            log_dir,
            protocols,
            fault,
            top_speed,
            wheel_base,
            body_radius,
        } => parse_poses(&robots).and_then(|robots| {
            if !(rate > 0.0 && rate.is_finite()) {
                anyhow::bail!("--rate must be positive");
            }
            let protocols = arena::parse_protocols(&protocols, robots.len())?;
            let camera = match camera.as_str() {
                "metric" if camera_to.is_empty() => {
                    anyhow::bail!("--camera metric needs --camera-to ADDRESS")
                }
                "metric" => arena::Camera::Metric {
                    views: camera_to
                        .iter()
                        .map(|v| arena::camera::View::parse(v))
                        .collect::<Result<_, _>>()
                        .map_err(|e| anyhow::anyhow!("--camera-to {e}"))?,
                },
                "render" => {
                    bus::ports::check_namespace(&namespace)?;
                    let floor = camera_bridge::bridge::parse_arena(&floor)
                        .map_err(|e| anyhow::anyhow!("{}", e.replace("--arena", "--floor")))?;
                    arena::Camera::Render {
                        scene: Box::new(render.scene(floor, seed)?),
                        namespace,
                    }
                }
                other => anyhow::bail!("--camera {other}: expected metric or render"),
            };
            let faults = arena::faults::parse(&fault, robots.len()).map_err(anyhow::Error::msg)?;
            arena::run(ArenaSettings {
                protocols,
                faults,
                drive: tracker::control::DiffDrive::with_top_speed(top_speed, wheel_base),
                body_radius,
                robots,
                camera,
                rate,
                noise,
                heading_noise,
                latency,
                drop,
                capture_stamps: !no_capture_stamps,
                seed,
                log_dir,
            })
        }),
    };
    if let Err(e) = result {
        eprintln!("lab: error: {e:#}");
        std::process::exit(1);
    }
}
