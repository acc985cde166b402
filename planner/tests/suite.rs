//! A small, fast slice of the generated suite, planned in the test run: one room of every
//! family for the rotated ellipse and the crooked egg at 1 m and 10 m. The whole suite is a
//! benchmark (`planner bench --suite`), not a test.

use planner::planning::{self, PlanOptions};
use planner::suite::{self, Family};
use planner::verify;

#[test]
fn the_default_planner_solves_a_slice_of_the_generated_suite() {
    let mut failures = Vec::new();
    for family in Family::ALL {
        for model in ["rotated-ellipse", "crooked-egg"] {
            for scale in [1.0, 10.0] {
                let g = suite::generate(family, model, scale, 5, 0).unwrap();
                let options = PlanOptions {
                    seed: Some(0),
                    max_time: Some(60.0),
                    unlimited_iterations: true,
                    ..PlanOptions::default()
                };
                match planning::plan(&g.scenario, &options, &mut |_| {}) {
                    Ok(o) if !o.plan.metadata.approximate => {
                        // An independent re-check of what was written.
                        let report = verify::verify(&g.scenario, o.plan.boundary.segments());
                        if !report.passed() {
                            failures.push(format!("{}: {:?}", g.name, report.failures));
                        }
                    }
                    Ok(_) => failures.push(format!("{}: not solved in 60 s", g.name)),
                    Err(e) => failures.push(format!("{}: {e}", g.name)),
                }
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
