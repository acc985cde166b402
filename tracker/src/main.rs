//! `tracker`: robot trajectories on a planned boundary.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use region::guard::GuardProfile;
use region::plan_file::Plan;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::Arc;
use tracker::spacing::{self, SpacingMode};
use tracker::vmin;

#[derive(Parser)]
#[command(
    name = "tracker",
    version,
    about = "Robot trajectories on a moving, deforming boundary (Perimeter)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Compute every robot's desired trajectory S_i(t) for a plan and write it as CSV.
    ///
    /// Robots start at equal arc-length spacing on the initial boundary (robot 0 at s = 0) and
    /// go counter-clockwise. Prints the minimum-speed check and spacing statistics.
    Trajectories(TrajectoriesArgs),
    /// Follow the plan on the bus with one robot: gather to its start point, then track S_i(t)
    /// with eq. 7 and eq. 12, and keep circulating the final boundary after the plan ends.
    ///
    /// The robots share the boundary as the plan was made for (its header says: even spacing or
    /// constant speed), and a robot the plan no longer assigns (lost, retired) is stopped.
    /// Publishes a wheel command for every pose frame; holds when the robot is not visible or the
    /// pose is older than 0.3 s; sends a stop when the plan stops or on SIGINT/SIGTERM.
    Run {
        /// Robot id.
        #[arg(long)]
        robot: u32,
        /// Bus namespace.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
        #[command(flatten)]
        realtime: bus::rt::Realtime,
    },
}

/// How the robots share the boundary.
#[derive(clap::Args)]
struct SpacingArgs {
    /// How robots move along the boundary.
    #[arg(long, value_enum, default_value = "even")]
    mode: Mode,
    /// Even spacing: lowest admissible robot speed (m/s).
    #[arg(long, default_value_t = 0.0, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
    min_speed: f64,
    /// Even spacing: highest admissible robot speed (m/s); default: the e-puck's top speed.
    #[arg(long, value_parser = bus::args::positive, allow_negative_numbers = true)]
    max_speed: Option<f64>,
}

impl SpacingArgs {
    /// The mode, for a plan whose guard profile (if any) is `guard`.
    fn mode(&self, guard: Option<&GuardProfile>, plan: &std::path::Path) -> Result<SpacingMode> {
        let max_speed = self
            .max_speed
            .unwrap_or(tracker::control::EPUCK.max_speed());
        Ok(match self.mode {
            Mode::ConstantSpeed => SpacingMode::ConstantSpeed,
            Mode::Even => SpacingMode::EvenSpacing {
                min_speed: self.min_speed,
                max_speed,
            },
            Mode::Open => SpacingMode::Open {
                min_speed: self.min_speed,
                max_speed,
                guard: Arc::new(guard.cloned().ok_or_else(|| {
                    anyhow::anyhow!(
                        "{}: open spacing needs the plan's guard profile; plan with `planner plan --spacing open`",
                        plan.display()
                    )
                })?),
            },
        })
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum Mode {
    /// Every robot at constant speed v (the paper, eq. 5).
    ConstantSpeed,
    /// Equal arc-length spacing at all times, circulating at v relative to the boundary's
    /// arc-length-preserving motion; the robots' speeds vary.
    #[value(alias = "even-spacing")]
    Even,
    /// Even spacing in the plan's guard profile's weighted length: equal arc length where no
    /// wall guards the boundary, k × v through where one does (the plan must carry the profile).
    Open,
}

#[derive(clap::Args)]
struct TrajectoriesArgs {
    /// Plan file (JSON, see docs/math.md, "Plan files").
    #[arg(long)]
    plan: PathBuf,
    /// Number of robots.
    #[arg(long)]
    robots: usize,
    /// Robot speed v in m/s (an e-puck tops out near 0.129 m/s); in even spacing the
    /// circulation speed relative to the boundary's arc-length-preserving motion.
    #[arg(long, value_parser = bus::args::positive, allow_negative_numbers = true)]
    speed: f64,
    #[command(flatten)]
    spacing: SpacingArgs,
    /// Output time step in seconds.
    #[arg(long, default_value_t = 0.1, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
    dt: f64,
    /// Keep sampling this many seconds after the plan ends (robots circulate the final shape).
    #[arg(long, default_value_t = 0.0, value_parser = bus::args::seconds, allow_negative_numbers = true)]
    after: f64,
    /// Output CSV file (columns t,robot,x,y,s,vx,vy,speed).
    #[arg(long)]
    out: PathBuf,
}

fn trajectories(args: TrajectoriesArgs) -> Result<()> {
    if args.robots == 0 {
        bail!("--robots must be at least 1");
    }
    let plan = Plan::load(&args.plan)?;
    let mode = args.spacing.mode(plan.guard.as_ref(), &args.plan)?;
    let boundary = Arc::new(plan.boundary);
    let (t0, t1) = (boundary.t_start(), boundary.t_end() + args.after);
    // Refused before the file is created: nothing half-written is left behind.
    let rows = tracker::export::row_count(t0, t1, args.dt, args.robots);
    if rows > tracker::export::MAX_ROWS as f64 {
        bail!(
            "--dt {} s over {:.3} s ({} s after the plan) for {} robots would write {rows:.3e} rows; the limit is {} rows (about 1 GB of CSV): use a larger --dt or a smaller --after",
            args.dt,
            t1 - t0,
            args.after,
            args.robots,
            tracker::export::MAX_ROWS
        );
    }
    let bounds = vmin::speed_bounds(&boundary);
    // Eq. (5) needs v > v_min; even spacing circulates relative to the curve's own motion and
    // has no such floor (its speeds are checked against the limits instead).
    if matches!(args.spacing.mode, Mode::ConstantSpeed) && args.speed <= bounds.v_min {
        let (t, s) = bounds.v_min_at;
        bail!(
            "speed {} m/s is infeasible for {}: robots need v > v_min = {:.4} m/s (reached at t = {t:.3} s, s = {s:.4})",
            args.speed,
            args.plan.display(),
            bounds.v_min
        );
    }
    let fleet = spacing::fleet(boundary.clone(), args.robots, args.speed, mode)
        .with_context(|| format!("cannot compute trajectories for {}", args.plan.display()))?;
    let file = std::fs::File::create(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut out = BufWriter::new(file);
    let rows = tracker::export::write_csv(&mut out, &fleet, t0, t1, args.dt)
        .and_then(|rows| out.flush().map(|_| rows))
        .with_context(|| format!("cannot write {}", args.out.display()))?;

    let model = boundary.model();
    println!(
        "plan       {} ({}, {} segments, {:.3} s)",
        args.plan.display(),
        model.name(),
        boundary.segments().len(),
        boundary.t_end() - t0
    );
    let (t, s) = bounds.v_min_at;
    println!(
        "speed      v = {:.4} m/s, v_min = {:.4} m/s (at t = {t:.3} s, s = {s:.4}), max |γ_t| = {:.4} m/s: {}",
        args.speed,
        bounds.v_min,
        bounds.max_boundary_speed,
        if matches!(args.spacing.mode, Mode::Even | Mode::Open) {
            "(constant speed's floor; even spacing has none)"
        } else if args.speed > bounds.max_boundary_speed {
            "ok"
        } else {
            "ok (above v_min, below the simple bound)"
        }
    );
    let starts: Vec<String> = fleet.iter().map(|f| format!("{:.4}", f.s0())).collect();
    let mode_name = match args.spacing.mode {
        Mode::ConstantSpeed => "constant-speed",
        Mode::Even => "even",
        Mode::Open => "open",
    };
    println!(
        "robots     {} ({mode_name}), start s = [{}]",
        args.robots,
        starts.join(", ")
    );
    let report = spacing::spacing_report(&fleet, t0, t1, args.dt);
    println!(
        "spacing    gap / (L/N): largest {:.4}, mean largest {:.4}, smallest {:.4}, mean |dev| {:.4}",
        report.largest_gap, report.mean_largest_gap, report.smallest_gap, report.mean_gap_deviation
    );
    for (i, (lo, hi)) in report.speed_range.iter().enumerate() {
        println!(
            "robot {i:<4} speed {lo:.4} .. {hi:.4} m/s, lap on the final shape {:.3} s",
            fleet[i].lap_period()
        );
    }
    println!("wrote      {rows} rows to {}", args.out.display());
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    if matches!(cli.command, Command::Trajectories(_)) {
        bus::sigpipe::exit_quietly_on_broken_pipe();
    }
    let result = match cli.command {
        Command::Trajectories(args) => trajectories(args),
        Command::Run {
            robot,
            namespace,
            realtime,
        } => tracker::run::run(robot, &namespace, &realtime),
    };
    if let Err(e) = result {
        bus::say!("tracker: error: {e:#}");
        std::process::exit(1);
    }
}
