//! Open spacing planned end to end in-process: the guard profile a plan gets, what it gains, the
//! headroom it costs, and the room where it changes nothing.

mod common;

use planner::guard;
use planner::planning::{self, PlanOptions};
use planner::scenario::{Scenario, Spacing};
use planner::suite::{Family, generate};
use planner::validity::Checker;
use planner::verify;
use planner::walls::Preference;
use region::Boundary;
use region::arclength::ArcLength;
use region::boundary::Segment;
use region::plan_file::Plan;
use region::shapes::{Config, MAX_DOF};
use std::path::Path;

fn plan(sc: &Scenario) -> planning::PlanOutcome {
    planning::plan(sc, &PlanOptions::default(), &mut |_| {}).unwrap()
}

#[test]
fn the_corridor_gets_a_guard_profile_that_shortens_every_wait_and_verifies() {
    let sc = common::load("epuck_corridor.toml");
    assert_eq!(sc.robots.spacing, Spacing::Open);
    let out = plan(&sc);
    let choice = out.guard.as_ref().expect("open spacing chooses a profile");
    let g = out.plan.guard.as_ref().unwrap();
    assert_eq!(g, &choice.profile);
    // The corridor's walls guard most of the boundary; robots run 1.8 × v along them, so an
    // open point waits about a quarter less than in even spacing.
    assert!(
        choice.protected_fraction > 0.5,
        "{}",
        choice.protected_fraction
    );
    assert!((g.speedup - 1.8).abs() < 1e-9, "k = {}", g.speedup);
    assert!(choice.mean_weight < 0.8, "Ω̄ = {}", choice.mean_weight);
    // Three robots like these guard the open boundary as well as the scenario's four in even
    // spacing (the lab measured 4.53 s against 4.58 s), and wait longer than four.
    let (fewest, wait) = choice.fewest.expect("fewer robots do");
    assert_eq!(fewest, 3);
    assert!(
        wait > choice.longest_open_wait && wait <= choice.even_longest_open_wait,
        "{wait} against {} and {}",
        choice.longest_open_wait,
        choice.even_longest_open_wait
    );
    // Every robot below (1 − ε) × its top speed, by the verifier's own finite differences.
    let top = (1.0 - sc.safety.speed_margin) * sc.robots.top_speed;
    assert!(out.verification.passed(), "{:?}", out.verification.failures);
    assert!(out.verification.max_robot_speed <= top * (1.0 + 1e-4));
    // Faster than even spacing could: the robots do run faster where walls guard.
    assert!(out.verification.max_robot_speed > 1.5 * sc.robots.speed);
    // The plan file carries the profile, and `verify` with it passes; as even spacing the
    // same plan is slower than its limits allow, but valid too.
    let text = out.plan.to_json();
    let again = Plan::parse(&text, Path::new("corridor.json")).unwrap();
    assert_eq!(again.guard.as_ref(), Some(g));
    let report = verify::verify_guarded(&sc, again.boundary.segments(), again.guard.as_ref());
    assert!(report.passed(), "{:?}", report.failures);
    // The headroom for k × v slows the region: its bound is above even spacing's.
    let even = sc.clone().with_spacing(Spacing::Even).unwrap();
    assert!(sc.speed_limit() < even.speed_limit());
    assert!(out.bound.seconds > planning::duration_bound_of(&even).seconds);
}

#[test]
fn a_room_whose_walls_guard_nothing_gives_even_spacing() {
    let sc = common::room("", [1.6, 1.6])
        .with_spacing(Spacing::Open)
        .unwrap();
    let out = plan(&sc);
    let choice = out.guard.as_ref().unwrap();
    assert_eq!(choice.protected_fraction, 0.0);
    let g = out.plan.guard.as_ref().unwrap();
    assert!(g.is_open(), "{g:?}");
    assert_eq!(choice.mean_weight, 1.0);
    assert!(out.verification.passed(), "{:?}", out.verification.failures);
}

#[test]
fn a_speed_up_the_robots_cannot_reach_is_refused() {
    let text = std::fs::read_to_string(common::scenario_file("epuck_corridor.toml")).unwrap();
    for (k, why) in [
        ("0.5", "must be a number ≥ 1"),
        ("2.0", "leaves no room for the region to move"),
    ] {
        let bad = text.replace(
            "protected_speedup = 1.8",
            &format!("protected_speedup = {k}"),
        );
        let e = Scenario::parse(&bad, Path::new("bad.toml")).unwrap_err();
        assert!(e.to_string().contains(why), "{k}: {e}");
    }
}

/// The generated maze (rotated ellipse, 1 m) with open spacing, a short budget and a wall
/// preference, so that walls guard some of the way.
fn maze() -> Scenario {
    let mut sc = generate(Family::Maze, "rotated-ellipse", 1.0, 1, 0)
        .unwrap()
        .scenario
        .with_spacing(Spacing::Open)
        .unwrap();
    sc.planner.max_time = 4.0;
    sc.planner.wall_preference = 1.0;
    sc
}

/// The perimeter of configuration `q`, by the region's own arc length.
fn perimeter(sc: &Scenario, q: Config) -> f64 {
    let still = Segment {
        t0: 0.0,
        duration: 1.0,
        q,
        qd: [0.0; MAX_DOF],
        u: [0.0; MAX_DOF],
    };
    let b = Boundary::new(sc.shape.model, vec![still]).unwrap();
    ArcLength::new(&b, 0.0).length()
}

/// After the plan the robots patrol the goal's still shape. The maze's goal is in the middle of
/// a lane, where walls guard nothing, so there every point waits the goal's lap over N, L / (N v):
/// whatever profile the planner weighs, its predicted longest open wait is no shorter, and the
/// floor it reports is that lap.
#[test]
fn a_goal_in_the_open_holds_the_open_boundarys_longest_wait_at_its_lap() {
    let sc = maze();
    let out = plan(&sc);
    let boundary = &out.plan.boundary;
    let checker = Checker::new(&sc);
    let choices = guard::choose(&sc, checker.map(), boundary);
    let lap = ArcLength::new(boundary, boundary.t_end()).length() / sc.robots.speed;
    let floor = lap / sc.robots.count as f64;
    assert!(choices.len() > 1, "some profile is weighed");
    for c in &choices {
        assert_eq!(c.goal_protected, 0.0);
        assert!(
            (c.floor - floor).abs() < 1e-9 * floor,
            "{} {floor}",
            c.floor
        );
        assert!(
            c.longest_open_wait >= floor * (1.0 - 1e-3),
            "k = {}: {} s against the goal's {floor} s",
            c.profile.speedup,
            c.longest_open_wait
        );
    }
    assert!(
        out.guard
            .unwrap()
            .describe(sc.robots.speed)
            .contains("whatever the profile"),
        "the plan says so"
    );
}

/// What no plan of a room gets below, as a share of even spacing's longest open wait: the
/// roundest goal form's perimeter over the longest form's, times what walls guarding the most
/// guarded goal configuration give with the largest speed-up (the two need not be the same
/// configuration, so this is below both). Goal configurations are sampled: every form on a
/// grid, centres on a grid around the goal point wide enough for the centroid to fall anywhere
/// within the tolerance. Returns (floor, largest guarded share, valid goal configurations).
fn room_floor(mut sc: Scenario) -> (f64, f64, usize) {
    sc.planner.wall_preference = 1.0;
    let pref = Preference::of(&sc).unwrap();
    let mut checker = Checker::new(&sc);
    let model = sc.shape.model;
    let (cx, cy) = model.centre_indices();
    let form: Vec<usize> = (0..model.dof()).filter(|&j| j != cx && j != cy).collect();
    let goal = sc.goal.point(&model);
    let step = 0.5 * sc.goal.tolerance;
    let (mut valid, mut guarded, mut shortest, mut longest) = (0, 0.0f64, f64::INFINITY, 0.0f64);
    // Up to two form coordinates (the rotated ellipse's a and φ, the egg's q0).
    let (first, second) = if form.len() > 1 { (40, 24) } else { (400, 0) };
    for i in 0..=first {
        for k in 0..=second {
            let mut q = sc.shape.lower;
            for (n, &j) in form.iter().enumerate() {
                let f = if n == 0 {
                    i as f64 / first as f64
                } else {
                    k as f64 / second as f64
                };
                q[j] = sc.shape.lower[j] + f * (sc.shape.upper[j] - sc.shape.lower[j]);
            }
            let length = perimeter(&sc, q);
            longest = longest.max(length);
            for a in -12..=12 {
                for b in -12..=12 {
                    let mut c = q;
                    c[cx] = goal[0] + a as f64 * step;
                    c[cy] = goal[1] + b as f64 * step;
                    if !sc.goal.contains(&model, &c) || checker.check_config(&c).is_err() {
                        continue;
                    }
                    valid += 1;
                    shortest = shortest.min(length);
                    guarded = guarded.max(1.0 - pref.open_fraction(checker.map(), &c));
                }
            }
        }
    }
    let k_max = (1.0 - sc.safety.speed_margin) * sc.robots.top_speed / sc.robots.speed;
    let floor = shortest / longest * (1.0 - (1.0 - 1.0 / k_max) * guarded);
    (floor, guarded, valid)
}

/// No plan of the mazes can shorten the open boundary's longest wait by a quarter against even
/// spacing (docs/tracker.md, "Open spacing and the maze"): after the plan the robots patrol the
/// goal, which is in the open, so an open point waits at least the roundest goal form's
/// L_min / (N v) there, while even spacing's longest wait is at most the longest form's
/// L_max / (N v). In the 1 m maze no valid goal configuration has any boundary guarded. The
/// corridor, whose goal walls guard, is below a quarter: the bound tells the rooms apart. (The
/// egg's 1 m maze is not here: some of its goal configurations are 35 % guarded, and the bound,
/// 0.71, does not rule a quarter out.)
#[test]
fn no_plan_of_the_mazes_can_shorten_the_longest_open_wait_by_a_quarter() {
    let (floor, guarded, valid) = room_floor(maze());
    assert!(valid > 1000, "{valid} valid goal configurations");
    assert_eq!(guarded, 0.0);
    assert!((floor - 0.789).abs() < 0.005, "{floor}");
    for (name, sc) in [
        ("paper_egg_maze.toml", common::load("paper_egg_maze.toml")),
        (
            "the 10 m maze",
            generate(Family::Maze, "rotated-ellipse", 10.0, 1, 0)
                .unwrap()
                .scenario,
        ),
        (
            "the egg's 10 m maze",
            generate(Family::Maze, "crooked-egg", 10.0, 1, 0)
                .unwrap()
                .scenario,
        ),
    ] {
        let (floor, guarded, valid) = room_floor(sc);
        assert!(valid > 1000, "{name}: {valid} valid goal configurations");
        assert!(floor > 0.75, "{name}: {floor} ({guarded} guarded)");
    }
    let (floor, guarded, _) = room_floor(common::load("epuck_corridor.toml"));
    assert!(
        floor < 0.75 && guarded > 0.5,
        "the corridor: {floor} ({guarded} guarded)"
    );
}
