//! A small, fast slice of the generated suite, planned in the test run: one room of every
//! family for the rotated ellipse and the crooked egg at 1 m and 10 m. The whole suite is a
//! benchmark (`planner bench --suite`), not a test.

use planner::planning::{self, PlanOptions};
use planner::shortcut;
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
                        // No plan, and so not this one nor the witness, beats the lower bound.
                        let duration = o.plan.boundary.t_end() - o.plan.boundary.t_start();
                        let witness = shortcut::duration(&g.witness);
                        if !(o.bound.seconds > 0.0
                            && o.bound.seconds <= duration
                            && o.bound.seconds <= witness)
                        {
                            failures.push(format!(
                                "{}: bound {} s, plan {duration} s, witness {witness} s",
                                g.name, o.bound.seconds
                            ));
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

#[test]
fn a_gap_narrower_than_a_field_cell_is_not_called_unreachable() {
    // Suite seed 1's second long room at 20 m: its gaps leave a free band of a few centimetres
    // for the thinnest shape's centroid, less than the distance field's 10 cm cells.
    let g = suite::generate(Family::Long, "rotated-ellipse", 20.0, 1, 1).unwrap();
    let options = PlanOptions {
        seed: Some(0),
        max_time: Some(60.0),
        unlimited_iterations: true,
        ..PlanOptions::default()
    };
    let out = planning::plan(&g.scenario, &options, &mut |_| {}).unwrap();
    assert!(!out.plan.metadata.approximate);
    assert!(out.verification.passed(), "{:?}", out.verification.failures);
}
