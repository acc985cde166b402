//! `planner bench`: many seeds on one scenario (with ablations) or on a whole suite directory,
//! reported as OMPL's benchmark tools do: success rate, time quantiles with unsolved runs
//! censored at the time limit, linearly interpolated quantiles, tree size over all runs.

use anyhow::{Context, Result, bail};
use planner::field::FieldMethod;
use planner::planning::{self, PlanOptions};
use planner::scenario::Algorithm;
use planner::scenario::Scenario;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `planner bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Scenario file (with ablations unless --no-ablations).
    #[arg(long, required_unless_present = "suite", conflicts_with = "suite")]
    scenario: Option<PathBuf>,
    /// A directory of scenarios, e.g. written by `planner suite`: every *.toml in it, grouped
    /// by family (the file name up to its first '-'; the repository's own are "fixed").
    #[arg(long)]
    suite: Option<PathBuf>,
    /// Number of seeds (0 .. N−1).
    #[arg(long, default_value_t = 10)]
    seeds: u64,
    /// Write one CSV row per run.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Only the default configuration, no ablations (--scenario only).
    #[arg(long)]
    no_ablations: bool,
    /// Time limit per run in seconds; it alone ends an unsolved run (default: 30).
    #[arg(long, default_value_t = 30.0)]
    max_time: f64,
    /// Search for --suite runs: connect (default) or rrt (the paper's Algorithm 1).
    #[arg(long, value_parser = ["connect", "rrt"], default_value = "connect")]
    algorithm: String,
    /// Stop every run at its first solution (as `plan --first`): no anytime improvement.
    #[arg(long)]
    first: bool,
}

struct Run {
    scenario: String,
    group: String,
    config: &'static str,
    seed: u64,
    solved: bool,
    /// Wall-clock seconds to the first verified plan (improvement not counted), the limit for
    /// unsolved runs (censored).
    time: f64,
    duration: f64,
    /// The first solution's duration after its smoothing, before improvement.
    first_duration: f64,
    /// Wall-clock seconds of the anytime improvement (spent on validity checks too).
    improvement: f64,
    /// The scenario's lower bound on any plan's duration (NaN when planning failed before it).
    bound: f64,
    tree: usize,
    checks: u64,
    error: Option<String>,
}

/// The p-quantile of sorted values, linearly interpolated between order statistics (R's type 7,
/// as numpy and OMPL's plotting scripts compute it).
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let x = p.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    let next = sorted[(i + 1).min(sorted.len() - 1)];
    sorted[i] + f * (next - sorted[i])
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// A CSV field, quoted when it holds a comma, a quote or a line break (RFC 4180).
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn plan_once(
    sc: &Scenario,
    group: &str,
    config: &'static str,
    base: &PlanOptions,
    seed: u64,
    limit: f64,
    first: bool,
) -> Run {
    let options = PlanOptions {
        seed: Some(seed),
        first,
        max_time: Some(limit),
        unlimited_iterations: true,
        ..*base
    };
    let mut run = Run {
        scenario: sc.name.clone(),
        group: group.to_string(),
        config,
        seed,
        solved: false,
        time: limit,
        duration: f64::NAN,
        first_duration: f64::NAN,
        improvement: 0.0,
        bound: f64::NAN,
        tree: 0,
        checks: 0,
        error: None,
    };
    match planning::plan(sc, &options, &mut |_| {}) {
        Ok(o) => {
            let st = o.plan.metadata.stats.clone().unwrap_or_default();
            run.solved = !o.plan.metadata.approximate;
            if run.solved {
                run.time = (o.planning_time - o.phase_times[3]).min(limit);
                run.duration = st.duration;
                run.first_duration = o.first_duration;
                run.improvement = o.phase_times[3];
            }
            run.bound = o.bound.seconds;
            run.tree = st.tree_size;
            run.checks = st.validity_checks;
        }
        Err(e) => run.error = Some(e.to_string()),
    }
    run
}

/// Scenario files of a suite directory, in name order.
fn suite_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!(
            "{} holds no *.toml scenarios (write some with `planner suite --out {}`)",
            dir.display(),
            dir.display()
        );
    }
    Ok(files)
}

fn group_of(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    match stem.split_once('-') {
        Some((family, rest)) if planner::suite::Family::parse(family).is_some() => {
            // Family and shape: "gaps / crooked-egg".
            let model = [
                "rotated-ellipse",
                "crooked-egg",
                "constant-area-ellipse",
                "ellipse",
            ]
            .into_iter()
            .find(|m| rest.starts_with(m))
            .unwrap_or("");
            format!("{family} / {model}")
        }
        _ => "fixed".to_string(),
    }
}

fn table(runs: &[Run], key: impl Fn(&Run) -> String, limit: f64) {
    println!(
        "| {:<34} | success | time p50 (s) | time p90 (s) | mean time (s) | first t_f p50 (s) | t_f p50 (s) | t_f / bound p50 | t_f / bound max | tree p50 | checks/s |",
        "group"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let mut keys: Vec<String> = runs.iter().map(&key).collect();
    keys.dedup();
    let mut seen = std::collections::BTreeSet::new();
    keys.retain(|k| seen.insert(k.clone()));
    for k in keys {
        let mine: Vec<&Run> = runs.iter().filter(|r| key(r) == k).collect();
        let solved = mine.iter().filter(|r| r.solved).count();
        let times = sorted(mine.iter().map(|r| r.time).collect());
        let durations = sorted(
            mine.iter()
                .filter(|r| r.solved)
                .map(|r| r.duration)
                .collect(),
        );
        let firsts = sorted(
            mine.iter()
                .filter(|r| r.solved)
                .map(|r| r.first_duration)
                .collect(),
        );
        // How far solved plans are from the fastest possible (scenarios whose bound is 0, the
        // start already in the goal, have no ratio).
        let ratios = sorted(
            mine.iter()
                .filter(|r| r.solved && r.bound > 0.0)
                .map(|r| r.duration / r.bound)
                .collect(),
        );
        let trees = sorted(mine.iter().map(|r| r.tree as f64).collect());
        let (checks, time, busy) = mine.iter().fold((0u64, 0.0, 0.0), |(c, t, b), r| {
            (c + r.checks, t + r.time, b + r.time + r.improvement)
        });
        let mean = time / mine.len().max(1) as f64;
        let p90 = quantile(&times, 0.9);
        println!(
            "| {k:<34} | {solved}/{} ({:.0} %) | {:.3} | {}{:.3} | {mean:.3} | {:.1} | {:.1} | {:.2} | {:.2} | {:.0} | {:.0} |",
            mine.len(),
            100.0 * solved as f64 / mine.len().max(1) as f64,
            quantile(&times, 0.5),
            if p90 >= limit { "≥ " } else { "" },
            p90,
            quantile(&firsts, 0.5),
            quantile(&durations, 0.5),
            quantile(&ratios, 0.5),
            ratios.last().copied().unwrap_or(f64::NAN),
            quantile(&trees, 0.5),
            checks as f64 / busy.max(1e-9)
        );
    }
}

/// Runs the benchmark and prints the table.
pub fn run(args: BenchArgs) -> Result<()> {
    if !(args.max_time.is_finite() && args.max_time > 0.0) {
        bail!("--max-time must be a positive number of seconds");
    }
    let limit = args.max_time;
    let mut runs = Vec::new();
    if let Some(path) = &args.scenario {
        let sc = Scenario::load(path)?;
        let mut configs: Vec<(&'static str, PlanOptions)> =
            vec![("default", PlanOptions::default())];
        if !args.no_ablations {
            configs.push((
                "paper's RRT (Algorithm 1)",
                PlanOptions {
                    algorithm: Some(Algorithm::Paper),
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
        for (name, base) in &configs {
            for seed in 0..args.seeds {
                runs.push(plan_once(
                    &sc, &sc.name, name, base, seed, limit, args.first,
                ));
            }
            eprintln!("planner bench: {name} done");
        }
        println!(
            "scenario {} — {} seeds per configuration, {limit} s limit per run",
            sc.name, args.seeds
        );
        table(&runs, |r| r.config.to_string(), limit);
    } else if let Some(dir) = &args.suite {
        let files = suite_files(dir)?;
        for (i, path) in files.iter().enumerate() {
            let sc = Scenario::load(path)?;
            let group = group_of(path);
            let before = runs.len();
            let (config, algorithm) = if args.algorithm == "rrt" {
                ("rrt", Algorithm::Paper)
            } else {
                ("connect", Algorithm::Connect)
            };
            let options = PlanOptions {
                algorithm: Some(algorithm),
                ..PlanOptions::default()
            };
            for seed in 0..args.seeds {
                runs.push(plan_once(
                    &sc, &group, config, &options, seed, limit, args.first,
                ));
            }
            let mine = &runs[before..];
            eprintln!(
                "planner bench: [{}/{}] {}: {}/{} solved, mean {:.2} s",
                i + 1,
                files.len(),
                sc.name,
                mine.iter().filter(|r| r.solved).count(),
                mine.len(),
                mine.iter().map(|r| r.time).sum::<f64>() / mine.len().max(1) as f64
            );
        }
        println!(
            "suite {} — {} search{}, {} scenarios × {} seeds, {limit} s limit per run (unsolved runs count as {limit} s; time is to the first verified plan)",
            dir.display(),
            args.algorithm,
            if args.first {
                ", first solutions"
            } else {
                " with anytime improvement"
            },
            files.len(),
            args.seeds
        );
        table(&runs, |r| r.group.clone(), limit);
    }
    for r in runs.iter().filter(|r| r.error.is_some()) {
        eprintln!(
            "planner bench: {} seed {}: {}",
            r.scenario,
            r.seed,
            r.error.as_deref().unwrap_or_default()
        );
    }
    if let Some(path) = args.out {
        let mut f = std::fs::File::create(&path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        writeln!(
            f,
            "scenario,group,config,seed,solved,time_s,duration_s,first_duration_s,bound_s,tree_size,validity_checks,error"
        )?;
        for r in &runs {
            writeln!(
                f,
                "{},{},{},{},{},{},{},{},{},{},{},{}",
                csv_field(&r.scenario),
                csv_field(&r.group),
                csv_field(r.config),
                r.seed,
                r.solved,
                r.time,
                r.duration,
                r.first_duration,
                r.bound,
                r.tree,
                r.checks,
                csv_field(r.error.as_deref().unwrap_or_default())
            )?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_like_numpy() {
        // numpy.quantile([1, 2, 3, 4], [0.5, 0.9]) = [2.5, 3.7].
        let v = [1.0, 2.0, 3.0, 4.0];
        assert!((quantile(&v, 0.5) - 2.5).abs() < 1e-12);
        assert!((quantile(&v, 0.9) - 3.7).abs() < 1e-12);
        assert_eq!(quantile(&[5.0], 0.9), 5.0);
        assert!(quantile(&[], 0.5).is_nan());
    }

    #[test]
    fn csv_fields_with_commas_are_quoted() {
        assert_eq!(csv_field("plain"), "plain");
        assert_eq!(csv_field("default (FMM, α)"), "\"default (FMM, α)\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
    }
}
