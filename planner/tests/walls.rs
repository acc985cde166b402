//! Plans that use walls (`[planner] wall_preference`): the improvement trades duration for
//! boundary that walls guard, never raises its cost J = T + β ∫ o dt, and leaves less of the
//! boundary open than the same search without the preference; `--first` ignores it.

use planner::planning::{self, PlanOptions};
use planner::suite::{Family, generate};
use planner::validity::Checker;
use planner::verify;
use planner::walls::Preference;

#[test]
fn a_wall_preference_guards_more_of_the_boundary_and_never_raises_its_cost() {
    let mut sc = generate(Family::Maze, "rotated-ellipse", 1.0, 1, 0)
        .unwrap()
        .scenario;
    sc.planner.max_time = 4.0;
    let options = |first| PlanOptions {
        seed: Some(0),
        first,
        ..PlanOptions::default()
    };
    let plain = planning::plan(&sc, &options(false), &mut |_| {}).unwrap();
    assert!(plain.walls.is_none());
    sc.planner.wall_preference = 1.0;
    let first = planning::plan(&sc, &options(true), &mut |_| {}).unwrap();
    assert!(first.walls.is_none(), "--first has no improvement to trade");
    let walls = planning::plan(&sc, &options(false), &mut |_| {}).unwrap();
    let trade = walls.walls.clone().expect("the trade-off is reported");
    assert_eq!(trade.weight, 1.0);

    // The reported figures against a fresh computation on the plans.
    let checker = Checker::new(&sc);
    let preference = Preference::of(&sc).unwrap();
    let mean_open = |out: &planning::PlanOutcome| {
        let segments = out.plan.boundary.segments();
        let t = out.plan.boundary.t_end() - out.plan.boundary.t_start();
        preference.total_open_time(checker.map(), segments) / t
    };
    // J = T + β ∫ o dt, from the mean open fraction ō = ∫ o dt / T.
    let cost = |t: f64, open: f64| t * (1.0 + trade.weight * open);
    assert!((trade.open - mean_open(&walls)).abs() < 1e-12);
    assert_eq!(trade.first_duration, walls.first_duration);
    assert!(
        cost(trade.duration, trade.open) <= cost(trade.first_duration, trade.first_open),
        "{}",
        trade.describe()
    );
    assert!(
        mean_open(&walls) < mean_open(&plain) - 0.01,
        "with the preference {:.3} of the boundary is open, without {:.3}",
        mean_open(&walls),
        mean_open(&plain)
    );
    let report = verify::verify(&sc, walls.plan.boundary.segments());
    assert!(report.passed(), "{:?}", report.failures);
}

#[test]
fn a_negative_wall_preference_is_refused() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let text = std::fs::read_to_string(root.join("epuck_corridor.toml"))
        .unwrap()
        .replace("[planner]", "[planner]\nwall_preference = -1");
    let err = planner::scenario::Scenario::parse(&text, std::path::Path::new("corridor.toml"))
        .unwrap_err();
    assert!(err.to_string().contains("wall_preference"), "{err}");
}
