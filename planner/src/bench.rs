//! `planner bench`: many seeds, OMPL-style metrics, ablations.

use anyhow::{Context, Result};
use planner::field::FieldMethod;
use planner::planning::{self, PlanOptions};
use planner::scenario::Scenario;
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `planner bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Scenario file.
    #[arg(long)]
    scenario: PathBuf,
    /// Number of seeds (0 .. N−1).
    #[arg(long, default_value_t = 50)]
    seeds: u64,
    /// Write one CSV row per run.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Only the default configuration, no ablations.
    #[arg(long)]
    no_ablations: bool,
    /// Time budget per run in seconds (default: the scenario's `planner.max_time`).
    #[arg(long)]
    max_time: Option<f64>,
}

struct Run {
    config: &'static str,
    seed: u64,
    solved: bool,
    time: f64,
    duration: f64,
    tree: usize,
    checks: u64,
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// Runs the benchmark and prints the table.
pub fn run(args: BenchArgs) -> Result<()> {
    let sc = Scenario::load(&args.scenario)?;
    let mut configs: Vec<(&'static str, PlanOptions)> =
        vec![("default (FMM, alpha from scenario)", PlanOptions::default())];
    if !args.no_ablations {
        configs.push((
            "alpha = 1 (no heuristic)",
            PlanOptions {
                alpha: Some(1.0),
                ..PlanOptions::default()
            },
        ));
        configs.push((
            "Dijkstra heuristic",
            PlanOptions {
                field: FieldMethod::Dijkstra,
                ..PlanOptions::default()
            },
        ));
    }
    let mut runs = Vec::new();
    for (name, base) in &configs {
        for seed in 0..args.seeds {
            let options = PlanOptions {
                seed: Some(seed),
                ..*base
            };
            let r = planning::plan(&sc, &options, &mut |_| {});
            let run = match r {
                Ok(o) => {
                    let st = o.plan.metadata.stats.clone().unwrap_or_default();
                    Run {
                        config: name,
                        seed,
                        solved: !o.plan.metadata.approximate,
                        time: o.planning_time,
                        duration: st.duration,
                        tree: st.tree_size,
                        checks: st.validity_checks,
                    }
                }
                Err(e) => {
                    eprintln!("planner bench: seed {seed} ({name}): {e}");
                    Run {
                        config: name,
                        seed,
                        solved: false,
                        time: f64::NAN,
                        duration: f64::NAN,
                        tree: 0,
                        checks: 0,
                    }
                }
            };
            runs.push(run);
        }
        eprintln!("planner bench: {name} done");
    }
    println!(
        "scenario {} — {} seeds per configuration",
        sc.name, args.seeds
    );
    println!(
        "| configuration | success | median time (s) | p90 time (s) | median t_f (s) | median tree | checks/s |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (name, _) in &configs {
        let mine: Vec<&Run> = runs.iter().filter(|r| r.config == *name).collect();
        let solved: Vec<&&Run> = mine.iter().filter(|r| r.solved).collect();
        let mut times: Vec<f64> = mine
            .iter()
            .map(|r| if r.solved { r.time } else { f64::INFINITY })
            .collect();
        let mut durations: Vec<f64> = solved.iter().map(|r| r.duration).collect();
        let mut trees: Vec<f64> = solved.iter().map(|r| r.tree as f64).collect();
        let (checks, time): (u64, f64) = mine
            .iter()
            .filter(|r| r.time.is_finite())
            .fold((0, 0.0), |(c, t), r| (c + r.checks, t + r.time));
        println!(
            "| {name} | {}/{} | {:.3} | {:.3} | {:.1} | {:.0} | {:.0} |",
            solved.len(),
            mine.len(),
            percentile(&mut times.clone(), 0.5),
            percentile(&mut times, 0.9),
            percentile(&mut durations, 0.5),
            percentile(&mut trees, 0.5),
            checks as f64 / time.max(1e-9)
        );
    }
    if let Some(path) = args.out {
        let mut f = std::fs::File::create(&path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        writeln!(
            f,
            "config,seed,solved,time_s,duration_s,tree_size,validity_checks"
        )?;
        for r in &runs {
            writeln!(
                f,
                "{},{},{},{},{},{},{}",
                r.config, r.seed, r.solved, r.time, r.duration, r.tree, r.checks
            )?;
        }
    }
    Ok(())
}
