//! `planner suite`: writes the generated benchmark suite as scenario files.

use anyhow::{Context, Result, bail};
use planner::suite::{self, Family};
use region::boundary::Boundary;
use region::plan_file::{Plan, PlanMetadata};
use std::path::PathBuf;

/// Arguments of `planner suite`.
#[derive(clap::Args)]
pub struct SuiteArgs {
    /// Directory to write the scenarios into (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Seed: the same seed writes the same files on every machine.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Scenarios per family, model and scale.
    #[arg(long, default_value_t = 2)]
    per_family: usize,
    /// Arena scales (longer side, m), comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = suite::SCALES)]
    scales: Vec<f64>,
    /// Families, comma-separated (gaps, maze, clutter, long, hairpin).
    #[arg(long, value_delimiter = ',', default_values_t = Family::ALL.map(|f| f.name().to_string()))]
    families: Vec<String>,
    /// Shape models, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = suite::MODELS.map(String::from))]
    models: Vec<String>,
    /// Leave out the fixed members (the repository's scenarios).
    #[arg(long)]
    no_fixed: bool,
}

/// Writes the suite: NAME.toml and its witness NAME.witness.json (a plan `planner verify` and
/// `planner plot` take) per scenario, and index.csv.
pub fn run(args: SuiteArgs) -> Result<()> {
    let mut families = Vec::new();
    for f in &args.families {
        families.push(Family::parse(f).with_context(|| {
            format!("unknown family `{f}`, expected gaps, maze, clutter, long or hairpin")
        })?);
    }
    let mut models = Vec::new();
    for m in &args.models {
        models.push(*suite::MODELS.iter().find(|x| *x == m).with_context(|| {
            format!("unknown model `{m}`, expected one of {:?}", suite::MODELS)
        })?);
    }
    if let Some(s) = args
        .scales
        .iter()
        .find(|s| !(s.is_finite() && **s >= 0.5 && **s <= 100.0))
    {
        bail!("scale {s} m is outside [0.5, 100]");
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let write = |name: &str, text: &str| -> Result<()> {
        let path = args.out.join(name);
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
    };
    let mut index = String::from("file,family,model,scale_m,witness_duration_s\n");
    if !args.no_fixed {
        for (name, text) in suite::FIXED {
            write(&format!("{name}.toml"), text)?;
            index.push_str(&format!("{name}.toml,fixed,,,\n"));
        }
    }
    let mut count = 0;
    for &family in &families {
        for &model in &models {
            for &scale in &args.scales {
                for i in 0..args.per_family {
                    let g = suite::generate(family, model, scale, args.seed, i)?;
                    write(&format!("{}.toml", g.name), &g.toml)?;
                    let boundary = Boundary::new(g.scenario.shape.model, g.witness.clone())
                        .map_err(|e| anyhow::anyhow!("witness of {}: {e}", g.name))?;
                    let duration = boundary.t_end() - boundary.t_start();
                    let plan = Plan {
                        boundary,
                        metadata: PlanMetadata {
                            generator: format!("planner suite {}", env!("CARGO_PKG_VERSION")),
                            description: Some(
                                "witness motion: proves the scenario solvable".into(),
                            ),
                            scenario: Some(g.name.clone()),
                            seed: Some(args.seed),
                            ..PlanMetadata::default()
                        },
                        guard: None,
                    };
                    write(&format!("{}.witness.json", g.name), &plan.to_json())?;
                    index.push_str(&format!(
                        "{}.toml,{},{model},{scale},{duration:.2}\n",
                        g.name,
                        family.name()
                    ));
                    count += 1;
                }
            }
        }
    }
    write("index.csv", &index)?;
    println!(
        "wrote {count} generated scenarios{} and index.csv to {}",
        if args.no_fixed {
            ""
        } else {
            ", the 3 fixed ones"
        },
        args.out.display()
    );
    Ok(())
}
