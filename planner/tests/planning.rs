//! Planning end to end in-process: solutions, determinism, approximate results, errors before
//! planning, and verification catching bad plans.

mod common;

use planner::planning::{self, PlanError, PlanOptions};
use planner::scenario::Algorithm;
use planner::scenario::Scenario;
use planner::verify;
use region::Segment;
use std::path::Path;

fn plan(sc: &Scenario) -> planning::PlanOutcome {
    planning::plan(sc, &PlanOptions::default(), &mut |_| {}).unwrap()
}

#[test]
fn the_lab_scenario_solves_with_a_verified_smoothed_plan() {
    let sc = common::load("epuck_lab.toml");
    let out = plan(&sc);
    let meta = &out.plan.metadata;
    assert!(!meta.approximate);
    assert!(out.verification.passed(), "{:?}", out.verification.failures);
    let stats = meta.stats.as_ref().unwrap();
    assert!(stats.duration <= stats.duration_before_smoothing + 1e-9);
    assert!(stats.min_clearance >= sc.margin() - 1e-6);
    assert!(stats.max_boundary_speed <= sc.speed_limit());
    assert_eq!(meta.scenario_hash.as_deref(), Some(sc.hash.as_str()));
    // Starts at rest at the start, ends at rest on the goal.
    let b = &out.plan.boundary;
    assert_eq!(b.segments()[0].q, sc.start);
    let (q_end, qd_end) = b.segments().last().unwrap().end_state();
    let c = sc.shape.model.centroid(&q_end);
    let goal = sc.goal.centroid.unwrap();
    assert!((c.x - goal[0]).hypot(c.y - goal[1]) <= sc.goal.tolerance);
    assert!(qd_end.iter().all(|v| v.abs() < 1e-9));
    // The first search's improved plan goes round the gap the slow way; a search after it
    // finds one within 28 s (the lab's bound is 23.75 s).
    assert!(stats.duration <= 28.0, "{} s", stats.duration);
    let r = out.restarts;
    assert!(
        r.run >= 1 && r.best.is_some_and(|n| (1..=r.run).contains(&n)),
        "{r:?}"
    );
}

#[test]
fn searches_after_the_first_stop_once_the_plan_is_near_the_bound() {
    // Seed 1 of the short lab is improved to within 1.1 × its bound: no other search runs.
    let sc = Scenario::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/data/short_lab.toml"
    )))
    .unwrap();
    let out = plan(&sc);
    let stats = out.plan.metadata.stats.as_ref().unwrap();
    assert!(
        stats.duration <= 1.1 * out.bound.seconds,
        "{} s",
        stats.duration
    );
    assert_eq!(out.restarts.run, 0, "{:?}", out.restarts);
}

#[test]
fn the_first_solution_is_byte_identical_for_the_same_seed() {
    let sc = common::load("epuck_lab.toml");
    let a = planning::plan(
        &sc,
        &PlanOptions {
            seed: Some(7),
            first: true,
            ..PlanOptions::default()
        },
        &mut |_| {},
    )
    .unwrap();
    let b = planning::plan(
        &sc,
        &PlanOptions {
            seed: Some(7),
            first: true,
            ..PlanOptions::default()
        },
        &mut |_| {},
    )
    .unwrap();
    let c = planning::plan(
        &sc,
        &PlanOptions {
            seed: Some(8),
            first: true,
            ..PlanOptions::default()
        },
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(a.plan.to_json(), b.plan.to_json());
    assert_ne!(a.plan.to_json(), c.plan.to_json());
}

#[test]
fn an_iteration_cap_the_scenario_sets_ends_the_search() {
    let mut sc = common::load("paper_ellipse.toml");
    sc.planner.max_iterations = Some(30);
    let out = plan(&sc);
    let meta = &out.plan.metadata;
    assert!(meta.approximate);
    let d = meta.goal_distance.unwrap();
    assert!(d > sc.goal.tolerance, "{d}");
    assert_eq!(meta.stats.as_ref().unwrap().termination, "iterations");
    assert_eq!(meta.stats.as_ref().unwrap().iterations, 30);
    assert!(out.ending().contains("cap of 30"), "{}", out.ending());
}

/// A room no plan solves although the pre-checks pass: the wall's gap is 4 mm narrower than the
/// thinnest admissible ellipse plus its margins, which the distance field's slack of half a
/// cell's diagonal (7 mm here) lets through.
fn unsolvable_room() -> Scenario {
    // The thinnest shape (a = 0.3 m, b = 0.05/(0.3 π) = 0.0531 m) with the 0.055 m margin needs
    // a 0.2161 m gap; it is 0.2121 m, centred on a row of the field's 1 cm cells.
    let gap = 2.0 * (0.05 / (0.3 * std::f64::consts::PI) + 0.055) - 0.004;
    let (south, north) = (1.005 - gap / 2.0, 1.005 + gap / 2.0);
    let walls = format!(
        "[[obstacle]]\nname = \"south\"\ntype = \"rectangle\"\ncenter = [1.0, {}]\nsize = [0.1, {south}]\n\
         [[obstacle]]\nname = \"north\"\ntype = \"rectangle\"\ncenter = [1.0, {}]\nsize = [0.1, {}]\n",
        south / 2.0,
        (north + 2.0) / 2.0,
        2.0 - north
    );
    let mut sc = common::room(&walls, [1.6, 1.0]);
    sc.planner.max_iterations = None;
    sc.planner.max_time = 1.0;
    sc
}

#[test]
fn without_a_cap_the_time_budget_alone_ends_the_search() {
    for algorithm in [Algorithm::Connect, Algorithm::Paper] {
        let sc = unsolvable_room();
        let options = PlanOptions {
            algorithm: Some(algorithm),
            ..PlanOptions::default()
        };
        let out = planning::plan(&sc, &options, &mut |_| {}).unwrap();
        let stats = out.plan.metadata.stats.as_ref().unwrap();
        assert!(out.plan.metadata.approximate, "{algorithm:?}");
        assert_eq!(stats.termination, "time", "{algorithm:?}");
        assert!(
            out.ending().contains("1 s budget ran out"),
            "{}",
            out.ending()
        );
        // Behaviour, not speed: the clock is read before every extension, so the search stops
        // at the budget and not, as the default cap did, thousands of iterations early or late.
        let search = out.phase_times[1];
        assert!(
            (0.9..3.0).contains(&search),
            "{algorithm:?}: search took {search} s for a 1 s budget ({} iterations)",
            stats.iterations
        );
        // The same room with a cap still stops at the cap.
        let mut capped = sc.clone();
        capped.planner.max_iterations = Some(5);
        let out = planning::plan(&capped, &options, &mut |_| {}).unwrap();
        let stats = out.plan.metadata.stats.as_ref().unwrap();
        assert_eq!(stats.termination, "iterations", "{algorithm:?}");
        assert_eq!(stats.iterations, 5);
    }
}

#[test]
fn a_zero_iteration_cap_is_refused_with_a_hint() {
    let text = std::fs::read_to_string(common::scenario_file("epuck_lab.toml")).unwrap();
    let bad = text.replacen("max_iterations = 40000", "max_iterations = 0", 1);
    let err = Scenario::parse(&bad, Path::new("lab.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("max_iterations must be ≥ 1"), "{err}");
}

#[test]
fn the_papers_rrt_still_solves_the_lab() {
    let sc = common::load("epuck_lab.toml");
    let options = PlanOptions {
        algorithm: Some(Algorithm::Paper),
        ..PlanOptions::default()
    };
    let out = planning::plan(&sc, &options, &mut |_| {}).unwrap();
    assert!(!out.plan.metadata.approximate);
    assert!(out.verification.passed(), "{:?}", out.verification.failures);
}

#[test]
fn a_goal_on_the_eggs_pole_leaves_its_form_free() {
    // The maze egg's pole must end within 5 cm of (4.2, 4.0); q0 is free.
    let text = std::fs::read_to_string(common::scenario_file("paper_egg_maze.toml")).unwrap();
    let text = text.replace(
        "center = [4.2, 4.2]\ntolerance = 0.1",
        "q = { cx = 4.2, cy = 4.0 }\nq_tolerance = { cx = 0.05, cy = 0.05 }",
    );
    assert!(text.contains("q_tolerance = { cx"));
    let sc = Scenario::parse(&text, Path::new("pole.toml")).unwrap();
    assert!(sc.goal.centroid.is_none());
    let out = plan(&sc);
    assert!(!out.plan.metadata.approximate);
    assert!(out.verification.passed(), "{:?}", out.verification.failures);
    let (q_end, _) = out.plan.boundary.segments().last().unwrap().end_state();
    assert!(
        (q_end[1] - 4.2).abs() <= 0.05 && (q_end[2] - 4.0).abs() <= 0.05,
        "{q_end:?}"
    );
    // A plan that ends elsewhere fails verification on the pole, not on the centroid.
    let elsewhere = planning::plan(
        &common::load("paper_egg_maze.toml"),
        &PlanOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    let report = verify::verify(&sc, elsewhere.plan.boundary.segments());
    assert!(
        report.failures.iter().any(|f| f.contains("final cx")),
        "{:?}",
        report.failures
    );
}

#[test]
fn goal_coordinates_are_checked_when_the_scenario_loads() {
    let base = std::fs::read_to_string(common::scenario_file("paper_egg_maze.toml")).unwrap();
    let bad = [
        (
            "q = { cx = 4.2 }\nq_tolerance = { cx = 0.1 }",
            "both centre coordinates",
        ),
        (
            "q = { qq = 4.2, cx = 1.0, cy = 1.0 }\nq_tolerance = { qq = 0.1, cx = 0.1, cy = 0.1 }",
            "unknown parameter `qq`",
        ),
        (
            "q = { cx = 4.2, cy = 4.0 }\nq_tolerance = { cx = 0.1 }",
            "same parameters",
        ),
        ("q = [1.0, 2.0]\nq_tolerance = [0.1, 0.1]", "takes 3 values"),
        ("center = [4.2, 4.2]", "must be given together"),
    ];
    for (goal, expected) in bad {
        let text = base.replace("center = [4.2, 4.2]\ntolerance = 0.1", goal);
        let err = Scenario::parse(&text, Path::new("bad.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains(expected), "{goal}: {err}");
        assert!(err.contains("bad.toml"), "{err}");
    }
}

#[test]
fn a_start_in_collision_names_the_obstacle() {
    let sc = common::room(
        "[[obstacle]]\nname = \"crate\"\ntype = \"rectangle\"\ncenter = [0.55, 0.4]\nsize = [0.1, 0.1]\n",
        [1.6, 1.6],
    );
    let err = planning::plan(&sc, &PlanOptions::default(), &mut |_| {}).unwrap_err();
    assert!(matches!(err, PlanError::Start(_)));
    assert!(err.to_string().contains("'crate'"), "{err}");
}

#[test]
fn unreachable_goals_are_reported_before_planning() {
    // A wall with a 0.12 m gap: the thinnest admissible ellipse (b = 0.053 m) plus the margin
    // (0.055 m) needs 0.216 m.
    let walls = "[[obstacle]]\nname = \"south\"\ntype = \"rectangle\"\ncenter = [1.0, 0.47]\nsize = [0.1, 0.94]\n\
                 [[obstacle]]\nname = \"north\"\ntype = \"rectangle\"\ncenter = [1.0, 1.53]\nsize = [0.1, 0.94]\n";
    let sc = common::room(walls, [1.6, 1.6]);
    let err = planning::plan(&sc, &PlanOptions::default(), &mut |_| {}).unwrap_err();
    assert!(matches!(err, PlanError::Unreachable(_)), "{err}");
    // A goal centre next to an obstacle cannot hold any admissible shape.
    let sc = common::room(
        "[[obstacle]]\nname = \"pillar\"\ntype = \"circle\"\ncenter = [1.6, 1.6]\nradius = 0.1\n",
        [1.6, 1.75],
    );
    let err = planning::plan(&sc, &PlanOptions::default(), &mut |_| {}).unwrap_err();
    assert!(
        matches!(err, PlanError::Goal(_)) && err.to_string().contains("'pillar'"),
        "{err}"
    );
}

#[test]
fn verification_catches_a_plan_through_a_wall_and_too_fast_motion() {
    let sc = common::room(
        "[[obstacle]]\nname = \"wall\"\ntype = \"rectangle\"\ncenter = [1.0, 0.4]\nsize = [0.02, 0.4]\n",
        [1.6, 0.4],
    );
    // Straight along x from 0.4 to 1.6 at rest-to-rest: accelerate 6 s, brake 6 s (|u| = 0.0333).
    let u = 1.2 / 36.0;
    let first = Segment {
        t0: 0.0,
        duration: 6.0,
        q: sc.start,
        qd: [0.0; 4],
        u: [0.0, u, 0.0, 0.0],
    };
    let (q, qd) = first.end_state();
    let second = Segment {
        t0: 6.0,
        duration: 6.0,
        q,
        qd,
        u: [0.0, -u, 0.0, 0.0],
    };
    let report = verify::verify(&sc, &[first, second]);
    assert!(!report.passed());
    assert!(
        report
            .failures
            .iter()
            .any(|f| f.contains("'wall'") && f.contains("below the margin")),
        "{:?}",
        report.failures
    );
    assert!(
        report
            .failures
            .iter()
            .any(|f| f.contains("q̇_cx") && f.contains("exceeds v_max")),
        "{:?}",
        report.failures
    );
    // The same motion in an empty room but faster than the robots can follow: evenly spaced
    // (the default), the fastest robot is above 90 % of their top speed …
    let mut fast = common::room("", [1.6, 0.4]);
    fast.robots.speed = 0.1;
    fast.robots.top_speed = 0.2;
    fast.v_max = [1.0; 4];
    let report = verify::verify(&fast, &[first, second]);
    assert!(
        report
            .failures
            .iter()
            .any(|f| f.contains("even spacing at 0.1 m/s needs a robot to move at")),
        "{:?}",
        report.failures
    );
    assert!(report.min_clearance > fast.margin());
    // … and at constant speed the boundary outruns them.
    fast.robots.spacing = planner::scenario::Spacing::ConstantSpeed;
    let report = verify::verify(&fast, &[first, second]);
    assert!(
        report.failures.iter().any(|f| f.contains("boundary speed")),
        "{:?}",
        report.failures
    );
}

#[test]
fn scenario_errors_name_line_column_and_expectation() {
    let text = std::fs::read_to_string(common::scenario_file("epuck_lab.toml")).unwrap();
    let bad = text.replacen("radius = 0.08", "radius = \"big\"", 1);
    let err = Scenario::parse(&bad, Path::new("lab.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("lab.toml") && err.contains("line 34, column 10") && err.contains("expected"),
        "{err}"
    );
    let bad = text.replacen("tolerance = 0.03", "tolerance = 0.03\ncolour = \"red\"", 1);
    let err = Scenario::parse(&bad, Path::new("lab.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("unknown field `colour`"), "{err}");
    let bad = text.replacen("q = [0.138, 0.3, 0.4, 0.0]", "q = [0.5, 0.3, 0.4, 0.0]", 1);
    let err = Scenario::parse(&bad, Path::new("lab.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("[start] q") && err.contains("outside its bounds"),
        "{err}"
    );
    let bad = text.replacen("model = \"rotated-ellipse\"", "model = \"hexagon\"", 1);
    assert!(
        Scenario::parse(&bad, Path::new("lab.toml"))
            .unwrap_err()
            .to_string()
            .contains("unknown model `hexagon`")
    );
}

/// A solved plan that passes verification and turns no tighter than `limit` anywhere.
fn solved_within_turn_limit(out: &planning::PlanOutcome, limit: f64) {
    assert!(!out.plan.metadata.approximate);
    assert!(out.verification.passed(), "{:?}", out.verification.failures);
    let r = out.verification.min_turn_radius;
    assert!(r >= limit, "turns with {r} m, below {limit} m");
}

#[test]
fn min_turn_radius_keeps_the_egg_away_from_its_sharp_forms() {
    // Without a limit the maze plan passes forms whose pole is a point (radius → 0).
    // (The limit narrows the form's bounds when the file is read, so it is left out of the text.)
    let path = common::scenario_file("paper_egg_maze.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("min_turn_radius = \"robots\"\n"));
    let unlimited =
        Scenario::parse(&text.replace("min_turn_radius = \"robots\"\n", ""), &path).unwrap();
    let free = plan(&unlimited);
    assert!(
        free.verification.min_turn_radius < 0.01,
        "{}",
        free.verification.min_turn_radius
    );
    // The file's own limit, the robots' (4.8 cm): the maze is still solved, within it.
    let limited = common::load("paper_egg_maze.toml");
    let r = limited.min_turn_radius();
    assert!((r - 0.1 * 0.39 / (2.0 * (0.8 - 0.39))).abs() < 1e-12, "{r}");
    solved_within_turn_limit(&plan(&limited), r);

    let mut sc = unlimited.clone();
    sc.safety.min_turn_radius = planner::turning::TurnRadius::Metres(0.05);
    let report = verify::verify(&sc, free.plan.boundary.segments());
    assert!(
        report
            .failures
            .iter()
            .any(|f| f.contains("min_turn_radius")),
        "{:?}",
        report.failures
    );
    // A start sharper than the limit is refused before planning.
    sc.safety.min_turn_radius = planner::turning::TurnRadius::Metres(10.0);
    let err = planning::plan(&sc, &PlanOptions::default(), &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("min_turn_radius"), "{err}");

    // A cluttered room whose witness keeps one form: half its radius is a limit it can meet.
    let g = planner::suite::generate(planner::suite::Family::Clutter, "crooked-egg", 3.0, 2, 0)
        .unwrap();
    let mut sc = g.scenario.clone();
    let model = sc.shape.model;
    sc.safety.min_turn_radius =
        planner::turning::TurnRadius::Metres(0.5 * model.curvature_radius(&sc.start));
    let limit = sc.min_turn_radius();
    let out = plan(&sc);
    solved_within_turn_limit(&out, limit);
    // An independent check of the whole plan: dense samples of the exact curvature.
    let b = &out.plan.boundary;
    for i in 0..=400 {
        let t = b.t_start() + (b.t_end() - b.t_start()) * i as f64 / 400.0;
        let r = model.curvature_radius(&b.config(t));
        assert!(r >= limit * (1.0 - 1e-6), "radius {r} at t = {t}");
    }
}

#[test]
fn the_robots_turn_limit_is_read_and_bad_values_are_refused() {
    let lab = planner::scenario::EPUCK_LAB;
    let path = Path::new("lab.toml");
    let sc = Scenario::parse(lab, path).unwrap();
    // 53 mm wheels at 0.06 m/s that reach π · 41 mm/s: 2.3 cm, and a ≤ (A² / (π² R))^⅓.
    let r = 0.053 * 0.06 / (2.0 * (std::f64::consts::PI * 0.041 - 0.06));
    assert!((sc.min_turn_radius() - r).abs() < 1e-12);
    let a_max = (0.06f64 * 0.06 / (std::f64::consts::PI.powi(2) * r)).cbrt();
    assert!(
        (sc.shape.upper[0] - a_max).abs() < 1e-12,
        "{}",
        sc.shape.upper[0]
    );
    for (line, expect) in [
        (
            "min_turn_radius = \"fast\"",
            "expected a radius in metres or \"robots\"",
        ),
        ("min_turn_radius = -0.01", "must be ≥ 0"),
        (
            "min_turn_radius = 0.5",
            "the start's boundary turns with a radius",
        ),
    ] {
        let text = lab.replace("min_turn_radius = \"robots\"", line);
        let err = Scenario::parse(&text, path).unwrap_err().to_string();
        assert!(err.contains(expect), "{line}: {err}");
    }
    // Robots asked to circulate at their top speed cannot turn at all.
    let text = lab.replace("speed = 0.06", "speed = 0.2").replace(
        "[robots]\n",
        "[robots]\nkind = \"differential-drive\"\ntop_speed = 0.2\nspacing = \"constant-speed\"\n",
    );
    let err = Scenario::parse(&text, path).unwrap_err().to_string();
    assert!(err.contains("cannot turn at all"), "{err}");
}

#[test]
fn more_robots_than_the_boundary_holds_are_refused() {
    let mut sc = common::load("epuck_lab.toml");
    // 0.06 m² has at least 2√(0.06 π) = 0.868 m of boundary: 12 e-pucks (0.84 m) fit, 13 do not.
    sc.robots.count = 12;
    assert!(planning::plan(&sc, &PlanOptions::default(), &mut |_| {}).is_ok());
    assert!(planner::fit::crowding(&sc).is_some());
    sc.robots.count = 13;
    let err = planning::plan(&sc, &PlanOptions::default(), &mut |_| {}).unwrap_err();
    assert!(matches!(err, PlanError::RobotsDoNotFit(_)), "{err}");
    assert!(err.to_string().contains("0.868"), "{err}");
}

#[test]
fn no_plan_of_the_repositorys_scenarios_beats_the_duration_bound() {
    for name in [
        "epuck_lab.toml",
        "paper_ellipse.toml",
        "paper_egg_maze.toml",
    ] {
        let out = plan(&common::load(name));
        let stats = out.plan.metadata.stats.as_ref().unwrap();
        let bound = stats.duration_bound.unwrap();
        assert!(
            bound > 0.0 && bound <= stats.duration,
            "{name}: bound {bound} s, plan {} s",
            stats.duration
        );
        assert!((stats.duration_over_bound.unwrap() - stats.duration / bound).abs() < 1e-12);
        assert_eq!(bound, out.bound.seconds);
    }
}

#[test]
fn improvement_never_lengthens_a_plan_and_every_improved_plan_verifies() {
    use planner::suite::{Family, generate};
    let maze = generate(Family::Maze, "rotated-ellipse", 3.0, 5, 0).unwrap();
    // Thousands of shortcuts here once added up steering's rounding until the plan no longer
    // ended at rest.
    let clutter = generate(Family::Clutter, "rotated-ellipse", 10.0, 1, 0).unwrap();
    let runs = [
        (common::load("epuck_lab.toml"), 4),
        (common::load("paper_ellipse.toml"), 4),
        (common::load("paper_egg_maze.toml"), 4),
        (maze.scenario, 4),
        (clutter.scenario, 0),
    ];
    let mut gained = 0.0;
    for (sc, seed) in &runs {
        let options = |first| PlanOptions {
            seed: Some(*seed),
            first,
            ..PlanOptions::default()
        };
        let first = planning::plan(sc, &options(true), &mut |_| {}).unwrap();
        let best = planning::plan(sc, &options(false), &mut |_| {}).unwrap();
        let (f, b) = (
            first.plan.metadata.stats.as_ref().unwrap(),
            best.plan.metadata.stats.as_ref().unwrap(),
        );
        // `--first` stops at the first solution's smoothing; improvement starts from exactly
        // that plan and only ever accepts faster pieces.
        assert_eq!(first.improvement_attempts, 0, "{}", sc.name);
        assert_eq!(f.duration_first, None, "{}", sc.name);
        assert_eq!(b.duration_first, Some(f.duration), "{}", sc.name);
        assert!(
            b.duration <= f.duration,
            "{}: {} > {}",
            sc.name,
            b.duration,
            f.duration
        );
        // A later search's plan replaces the first one's only when it is faster still.
        if let Some(n) = best.restarts.best {
            assert!((1..=best.restarts.run).contains(&n), "{}", sc.name);
        }
        gained += f.duration - b.duration;
        let report = verify::verify(sc, best.plan.boundary.segments());
        assert!(report.passed(), "{}: {:?}", sc.name, report.failures);
        assert!(b.duration >= b.duration_bound.unwrap(), "{}", sc.name);
    }
    assert!(gained > 0.0, "improvement shortened none of the plans");
}
