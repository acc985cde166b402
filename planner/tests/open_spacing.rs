//! Open spacing planned end to end in-process: the guard profile a plan gets, what it gains, the
//! headroom it costs, and the room where it changes nothing.

mod common;

use planner::planning::{self, PlanOptions};
use planner::scenario::{Scenario, Spacing};
use planner::verify;
use region::plan_file::Plan;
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
