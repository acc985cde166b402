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

/// No plan of the maze can shorten the open boundary's longest wait by a quarter against even
/// spacing: no valid configuration at the goal (centre within its tolerance, any form and angle)
/// has a wall guarding any of its boundary, so the patrol after the plan waits at least the
/// roundest form's L_min / (N v), while even spacing's longest wait is at most the longest
/// form's L_max / (N v) (docs/tracker.md, "Open spacing").
#[test]
fn no_plan_of_the_generated_maze_can_shorten_the_longest_open_wait_by_a_quarter() {
    let sc = maze();
    let pref = Preference::of(&sc).unwrap();
    let mut checker = Checker::new(&sc);
    let centre = sc.goal.point(&sc.shape.model);
    let (lo, hi) = (sc.shape.lower[0], sc.shape.upper[0]);
    let forms: Vec<f64> = (0..=24).map(|i| lo + (hi - lo) * i as f64 / 24.0).collect();
    let mut valid = 0;
    for &a in &forms {
        for k in 0..36 {
            let phi = std::f64::consts::PI * k as f64 / 36.0;
            for (r, m) in [(0.0, 1), (0.5, 8), (1.0, 16)] {
                for j in 0..m {
                    let angle = std::f64::consts::TAU * j as f64 / m as f64;
                    let d = r * sc.goal.tolerance;
                    let q = [
                        a,
                        centre[0] + d * angle.cos(),
                        centre[1] + d * angle.sin(),
                        phi,
                    ];
                    if checker.check_config(&q).is_err() {
                        continue;
                    }
                    valid += 1;
                    let open = pref.open_fraction(checker.map(), &q);
                    assert_eq!(open, 1.0, "walls guard {q:?}");
                }
            }
        }
    }
    assert!(valid > 1000, "{valid} valid goal configurations");
    let lengths: Vec<f64> = forms
        .iter()
        .map(|&a| perimeter(&sc, [a, 0.5, 0.5, 0.0]))
        .collect();
    let round = perimeter(
        &sc,
        [
            (sc.shape.model.area_constant().unwrap() / std::f64::consts::PI).sqrt(),
            0.5,
            0.5,
            0.0,
        ],
    );
    let longest = lengths.iter().fold(0.0f64, |m, &l| m.max(l));
    assert!(lengths.iter().all(|&l| l >= round * (1.0 - 1e-9)));
    let floor = round / longest;
    assert!(
        floor > 0.75,
        "the best any plan can do: {floor:.3} × even spacing's longest wait"
    );
}
