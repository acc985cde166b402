//! `planner`: plans the boundary motion for a scenario, verifies, plots and benchmarks plans.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use planner::map::Map;
use planner::planning::{self, PlanOptions};
use planner::scenario::{Scenario, Spacing};
use planner::verify::{self, VerifyReport};
use region::plan_file::Plan;
use std::path::PathBuf;

mod bench;
mod suite_cli;

#[derive(Parser)]
#[command(
    name = "planner",
    version,
    about = "Plans how the escorted region moves and deforms from start to goal (Perimeter)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Plan a scenario (guided RRT-Connect, or the paper's RRT), improve the plan with the rest of the time budget and write it (refuses plans that fail verification).
    Plan {
        /// Scenario file (TOML, see docs/planner.md "Scenario files").
        #[arg(long)]
        scenario: PathBuf,
        /// Seed for the ChaCha8 generator (default: the scenario's `planner.seed`).
        #[arg(long)]
        seed: Option<u64>,
        /// Output plan file (JSON).
        #[arg(long)]
        out: PathBuf,
        /// Also write the search tree (centroids and parents) as JSON, for `plot --tree`.
        #[arg(long)]
        tree: Option<PathBuf>,
        /// Skip shortcut smoothing (and so the improvement).
        #[arg(long)]
        no_smooth: bool,
        /// Plan for this way of sharing the boundary instead of the scenario's
        /// `[robots] spacing`: `even`, `open` or `constant-speed`.
        #[arg(long)]
        spacing: Option<Spacing>,
        /// Return the first solution, smoothed by the scenario's `shortcut_iterations`
        /// attempts, instead of spending the rest of `max_time` improving it (a solved search
        /// then writes the same plan for the same seed, whatever the machine's speed).
        #[arg(long)]
        first: bool,
    },
    /// Re-check a plan against its scenario with independent code; exit 1 on any failure.
    Verify {
        /// Scenario file.
        #[arg(long)]
        scenario: PathBuf,
        /// Plan file.
        plan: PathBuf,
        /// Check the robots' speeds for this way of sharing the boundary (default: the one
        /// the plan was made for, written in its metadata, else the scenario's).
        #[arg(long)]
        spacing: Option<Spacing>,
    },
    /// Draw a plan as SVG: arena, obstacles, the region over time, the centre path.
    Plot {
        /// Scenario file.
        #[arg(long)]
        scenario: PathBuf,
        /// Plan file.
        plan: PathBuf,
        /// Output SVG file.
        #[arg(long)]
        out: PathBuf,
        /// Number of region outlines drawn.
        #[arg(long, default_value_t = 12)]
        frames: usize,
        /// Tree file written by `plan --tree`.
        #[arg(long)]
        tree: Option<PathBuf>,
    },
    /// Plan one scenario or a suite directory over many seeds and report OMPL-style metrics.
    Bench(bench::BenchArgs),
    /// Write the generated benchmark suite (walls with gaps, mazes, clutter, long rooms, hairpins at
    /// 1–20 m, every shape model), each scenario with a verified witness motion.
    Suite(suite_cli::SuiteArgs),
    /// Run as the pipeline's planner: wait until the camera sees every robot, plan, assign start
    /// points, publish the armed plan, wait for the robots to gather, start the plan clock.
    Run {
        /// Scenario file.
        #[arg(long)]
        scenario: PathBuf,
        /// Bus namespace.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
        /// Seconds to wait until every robot is seen.
        #[arg(long, default_value_t = 20.0, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
        see_timeout: f64,
        /// Seconds the robots may take to gather at their start points.
        #[arg(long, default_value_t = 60.0, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
        gather_timeout: f64,
        /// Also write the search tree as JSON once planned (as `plan --tree`; the lab's report
        /// draws it).
        #[arg(long)]
        tree: Option<PathBuf>,
        /// Plan for this way of sharing the boundary instead of the scenario's
        /// `[robots] spacing`: `even`, `open` or `constant-speed`.
        #[arg(long)]
        spacing: Option<Spacing>,
        /// When a robot is lost (link down or unseen for --loss-timeout, battery low, retired
        /// by `lab retire`): `respace` the others to equal shares once it is confirmed stopped
        /// or out of the arena and at least 2 are left (else everyone stops), or `stop` every
        /// robot.
        #[arg(long, value_enum, default_value_t = planner::escort::OnLoss::Respace)]
        on_robot_loss: planner::escort::OnLoss,
        /// Seconds a robot's link may be down, or the camera not see it, before it counts as
        /// lost.
        #[arg(long, default_value_t = 1.0, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
        loss_timeout: f64,
        /// Seconds a lost robot has to be confirmed stopped (by the driver or the camera)
        /// before every robot is stopped instead.
        #[arg(long, default_value_t = 3.0, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
        confirm_timeout: f64,
        /// Metres: a lost robot that is back (seen again for 2 s, link up, battery not low, or
        /// allowed back by `lab retire --rejoin`) rejoins at a largest gap once its controlled
        /// point is within this of the boundary with a clear straight drive to it (0: never
        /// rejoin).
        #[arg(long, default_value_t = planner::escort::DEFAULT_REJOIN_REACH, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
        rejoin_reach: f64,
    },
}

/// The scenario at `path`, with the command line's spacing if it names one.
fn load_scenario(path: &std::path::Path, spacing: Option<Spacing>) -> Result<Scenario> {
    let sc = Scenario::load(path)?;
    Ok(match spacing {
        Some(s) => sc.with_spacing(s)?,
        None => sc,
    })
}

fn print_verification(v: &VerifyReport, spacing: Spacing) {
    let (t, p) = v.min_clearance_at;
    println!(
        "clearance  min {:.4} m from {} at t = {t:.2} s near ({:.3}, {:.3})",
        v.min_clearance, v.min_clearance_against, p.x, p.y
    );
    println!(
        "speed      max |γ_t| = {:.4} m/s at t = {:.2} s",
        v.max_boundary_speed, v.max_boundary_speed_at
    );
    if v.max_robot_speed > 0.0 {
        println!(
            "robots     {} spacing: max robot speed {:.4} m/s at t = {:.2} s (finite differences)",
            spacing.name(),
            v.max_robot_speed,
            v.max_robot_speed_at
        );
    }
    println!(
        "curvature  min radius {:.4} m at t = {:.2} s (the tightest turn a robot on the boundary makes)",
        v.min_turn_radius, v.min_turn_radius_at
    );
    println!(
        "samples    {} at Δt ≤ {:.4} s; area error {:.1e}",
        v.samples, v.dt, v.area_error
    );
    for f in &v.failures {
        println!("FAIL       {f}");
    }
}

fn plan_command(
    scenario: PathBuf,
    seed: Option<u64>,
    out: PathBuf,
    tree: Option<PathBuf>,
    no_smooth: bool,
    spacing: Option<Spacing>,
    first: bool,
) -> Result<()> {
    let sc = load_scenario(&scenario, spacing)?;
    let options = PlanOptions {
        seed,
        smooth: !no_smooth,
        first,
        ..PlanOptions::default()
    };
    let mut progress = |p: &planner::rrt::Progress| {
        eprintln!(
            "planner: {:6.1} s  {:7} iterations  {:6} vertices  best {:.3} m from the goal",
            p.elapsed, p.iterations, p.tree_size, p.best_distance
        );
    };
    let outcome = planning::plan(&sc, &options, &mut progress)
        .with_context(|| format!("cannot plan {}", scenario.display()))?;
    outcome.plan.save(&out)?;
    if let Some(path) = tree {
        let json = planner::plot::tree_json(&sc.shape.model, &outcome.tree);
        std::fs::write(&path, serde_json::to_string(&json)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let stats = outcome.plan.metadata.stats.clone().unwrap_or_default();
    let status = if outcome.plan.metadata.approximate {
        format!(
            "APPROXIMATE: {:.3} m short of the goal",
            outcome.plan.metadata.goal_distance.unwrap_or(f64::NAN)
        )
    } else {
        "solved".to_string()
    };
    println!(
        "scenario   {} ({}), {} robots at {} m/s, {} spacing",
        sc.name,
        scenario.display(),
        sc.robots.count,
        sc.robots.speed,
        sc.robots.spacing.name()
    );
    if sc.min_turn_radius() > 0.0 {
        let forms: Vec<String> = sc
            .shape
            .model
            .parameter_names()
            .iter()
            .enumerate()
            .filter(|(j, _)| {
                let (ci, cj) = sc.shape.model.centre_indices();
                *j != ci && *j != cj
            })
            .map(|(j, n)| format!("{n} ∈ [{:.4}, {:.4}]", sc.shape.lower[j], sc.shape.upper[j]))
            .collect();
        println!(
            "turning    the boundary turns with a radius ≥ {:.4} m{}; forms left: {}",
            sc.min_turn_radius(),
            if sc.safety.min_turn_radius == planner::turning::TurnRadius::Robots {
                " (the robots' own: L v / (2 (V − v)))"
            } else {
                ""
            },
            forms.join(", ")
        );
    }
    println!(
        "result     {status}; {} iterations, {} vertices, {} validity checks in {:.3} s ({:.0} checks/s)",
        stats.iterations,
        stats.tree_size,
        stats.validity_checks,
        outcome.planning_time,
        stats.validity_checks as f64 / outcome.planning_time.max(1e-9)
    );
    println!("ended      {}", outcome.ending());
    let [tf, ts, tm, ti, tv] = outcome.phase_times;
    println!(
        "phases     field {tf:.3} s, search {ts:.3} s, smoothing {tm:.3} s, improvement {ti:.3} s, verification {tv:.3} s"
    );
    let improved = match stats.duration_first {
        Some(d) => {
            let r = &outcome.restarts;
            let from = match r.best {
                Some(n) => format!("the plan from search {}", n + 1),
                None => "the first search's plan".into(),
            };
            format!(
                "{d:.2} s smoothed, {:.2} s improved ({} shortcuts in {} attempts; {} searches, {from})",
                stats.duration,
                outcome.improvements,
                outcome.improvement_attempts,
                r.run + 1
            )
        }
        None => format!("{:.2} s after", stats.duration),
    };
    println!(
        "duration   {:.2} s before smoothing, {improved} ({} segments)",
        stats.duration_before_smoothing,
        outcome.plan.boundary.segments().len()
    );
    let bound = &outcome.bound;
    println!(
        "bound      no plan can take less than {:.2} s (its way takes ≥ {:.2} s at full speed; limit: {}); this one takes {}",
        bound.seconds,
        bound.cruise,
        bound.limit,
        match stats.duration_over_bound {
            Some(r) => format!("{r:.2} × the bound"),
            None => "any time (the start is in the goal)".into(),
        }
    );
    if let Some(w) = &outcome.walls {
        println!("walls      {}", w.describe());
    }
    if let Some(g) = &outcome.guard {
        println!("guard      {}", g.describe(sc.robots.speed));
        if let Some(k) = sc.robots.protected_speedup {
            // What the headroom for k × v costs: the bounds of both, no second plan needed.
            let even = sc.clone().with_spacing(Spacing::Even)?;
            println!(
                "trade-off  headroom for {k} × v through guarded boundary leaves the region {:.4} m/s against even spacing's {:.4} m/s: no plan can take less than {:.2} s against {:.2} s",
                sc.speed_limit(),
                even.speed_limit(),
                outcome.bound.seconds,
                planning::duration_bound_of(&even).seconds
            );
        }
    }
    print_verification(&outcome.verification, sc.robots.spacing);
    let (shortest, at) =
        planner::fit::shortest_on_plan(&sc.shape.model, outcome.plan.boundary.segments());
    println!(
        "robots     {} × {:.3} m side by side need {:.3} m of boundary; the shortest on the plan is {shortest:.3} m at t = {at:.2} s",
        sc.robots.count,
        2.0 * sc.robots.radius,
        planner::fit::needed(&sc)
    );
    if let Some(warning) = planner::fit::crowding(&sc) {
        println!("warning    {warning}");
    }
    println!("wrote      {}", out.display());
    if outcome.plan.metadata.approximate {
        std::process::exit(2);
    }
    Ok(())
}

fn verify_command(scenario: PathBuf, plan: PathBuf, spacing: Option<Spacing>) -> Result<()> {
    let p = Plan::load(&plan)?;
    let written = match &p.metadata.spacing {
        Some(name) => Some(
            name.parse::<Spacing>()
                .map_err(|e| anyhow::anyhow!("{}: metadata.spacing: {e}", plan.display()))?,
        ),
        None => None,
    };
    let sc = load_scenario(&scenario, spacing.or(written))?;
    if p.boundary.model() != &sc.shape.model {
        bail!(
            "{} uses shape {:?} but {} plans {:?}",
            plan.display(),
            p.boundary.model(),
            scenario.display(),
            sc.shape.model
        );
    }
    if sc.robots.spacing == Spacing::Open && p.guard.is_none() {
        bail!(
            "{}: open spacing, but the plan has no guard profile (plan it with `--spacing open`)",
            plan.display()
        );
    }
    let report = verify::verify_guarded(&sc, p.boundary.segments(), p.guard.as_ref());
    print_verification(&report, sc.robots.spacing);
    if !report.passed() {
        bail!(
            "{} fails verification against {} ({} problems)",
            plan.display(),
            scenario.display(),
            report.failures.len()
        );
    }
    println!(
        "ok         {} is valid for {}",
        plan.display(),
        scenario.display()
    );
    Ok(())
}

fn plot_command(
    scenario: PathBuf,
    plan: PathBuf,
    out: PathBuf,
    frames: usize,
    tree: Option<PathBuf>,
) -> Result<()> {
    let sc = Scenario::load(&scenario)?;
    let p = Plan::load(&plan)?;
    let edges = match tree {
        Some(path) => {
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            let json: serde_json::Value = serde_json::from_str(&text)
                .with_context(|| format!("{} is not JSON", path.display()))?;
            let edges = planner::plot::tree_edges(&json)
                .with_context(|| format!("{}: expected {{\"vertices\": [...]}}", path.display()))?;
            Some(edges)
        }
        None => None,
    };
    let map = Map::new(&sc);
    let svg = planner::plot::svg(&sc, &map, &p.boundary, frames, edges.as_ref());
    std::fs::write(&out, svg).with_context(|| format!("cannot write {}", out.display()))?;
    println!("wrote {}", out.display());
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Run { .. }) {
        bus::sigpipe::exit_quietly_on_broken_pipe();
    }
    let result = match cli.command {
        Command::Plan {
            scenario,
            seed,
            out,
            tree,
            no_smooth,
            spacing,
            first,
        } => plan_command(scenario, seed, out, tree, no_smooth, spacing, first),
        Command::Verify {
            scenario,
            plan,
            spacing,
        } => verify_command(scenario, plan, spacing),
        Command::Plot {
            scenario,
            plan,
            out,
            frames,
            tree,
        } => plot_command(scenario, plan, out, frames, tree),
        Command::Bench(args) => bench::run(args),
        Command::Suite(args) => suite_cli::run(args),
        Command::Run {
            scenario,
            namespace,
            see_timeout,
            gather_timeout,
            tree,
            spacing,
            on_robot_loss,
            loss_timeout,
            confirm_timeout,
            rejoin_reach,
        } => load_scenario(&scenario, spacing).and_then(|sc| {
            planner::live::run(
                &sc,
                &namespace,
                planner::live::LiveSettings {
                    see_timeout,
                    gather_timeout,
                    tree,
                    escort: planner::escort::EscortSettings {
                        on_loss: on_robot_loss,
                        loss: planner::loss::LossSettings {
                            timeout: loss_timeout,
                            confirm_timeout,
                        },
                        rejoin_reach,
                    },
                },
            )
        }),
    };
    if let Err(e) = result {
        bus::say!("planner: error: {e:#}");
        std::process::exit(1);
    }
}
