//! Validity checks per second on one core: random configurations of the paper's egg (maze) and
//! ellipse scenarios at 64, 128 and 256 boundary points. `cargo bench -p planner --bench validity`
//! prints the median and spread over repeated batches.

use planner::scenario::Scenario;
use planner::validity::Checker;
use rand::{RngExt, SeedableRng};
use std::path::Path;
use std::time::Instant;

const BATCH: usize = 20_000;
const REPEATS: usize = 7;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    for name in ["paper_egg_maze", "paper_ellipse"] {
        let mut sc = Scenario::load(&root.join(format!("{name}.toml"))).expect("scenario loads");
        for points in [64, 128, 256] {
            sc.planner.polygon_points = points;
            let mut checker = Checker::new(&sc);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let (lo, hi) = (sc.shape.lower, sc.shape.upper);
            let dof = sc.shape.model.dof();
            let configs: Vec<_> = (0..BATCH)
                .map(|_| {
                    let mut q = [0.0; 4];
                    for j in 0..dof {
                        q[j] = rng.random_range(lo[j]..=hi[j]);
                    }
                    q
                })
                .collect();
            let mut rates: Vec<f64> = (0..REPEATS)
                .map(|_| {
                    let t = Instant::now();
                    let free = configs
                        .iter()
                        .filter(|q| checker.check_config(q).is_ok())
                        .count();
                    std::hint::black_box(free);
                    BATCH as f64 / t.elapsed().as_secs_f64()
                })
                .collect();
            rates.sort_by(f64::total_cmp);
            println!(
                "{name:<16} {points:>3} points: median {:>7.0} checks/s (min {:.0}, max {:.0}, {REPEATS} × {BATCH})",
                rates[REPEATS / 2],
                rates[0],
                rates[REPEATS - 1]
            );
        }
    }
}
