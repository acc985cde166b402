//! The planner's validity checks: the paper's misses (E7) are caught, and the swept check is
//! sound against an independent dense re-check.

mod common;

use planner::validity::{Checker, Collision};
use planner::verify;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use region::boundary::Segment;

#[test]
fn an_obstacle_inside_the_region_is_a_collision() {
    // A post of radius 2 cm at the region's centre: nowhere near the boundary.
    let sc = common::room(
        "[[obstacle]]\nname = \"post\"\ntype = \"circle\"\ncenter = [0.4, 0.4]\nradius = 0.02\n",
        [1.6, 1.6],
    );
    let mut checker = Checker::new(&sc);
    assert_eq!(checker.check_config(&sc.start), Err(Collision::Encloses(0)));
    // The same post elsewhere is harmless.
    let sc = common::room(
        "[[obstacle]]\nname = \"post\"\ntype = \"circle\"\ncenter = [1.0, 1.0]\nradius = 0.02\n",
        [1.6, 1.6],
    );
    assert!(Checker::new(&sc).check_config(&sc.start).is_ok());
}

#[test]
fn an_edge_through_a_thin_wall_is_rejected_although_both_ends_are_free() {
    // A 1 cm wall at x = 0.9; the region moves from x = 0.4 to x = 1.4 in one segment.
    let sc = common::room(
        "[[obstacle]]\nname = \"wall\"\ntype = \"rectangle\"\ncenter = [0.9, 0.4]\nsize = [0.01, 0.4]\n",
        [1.6, 1.6],
    );
    let mut checker = Checker::new(&sc);
    let mut q_end = sc.start;
    q_end[1] = 1.4;
    assert!(checker.check_config(&sc.start).is_ok() && checker.check_config(&q_end).is_ok());
    let edge = Segment {
        t0: 0.0,
        duration: 20.0,
        q: sc.start,
        qd: [0.0, 0.05, 0.0, 0.0],
        u: [0.0; 4],
    };
    assert!((edge.end_state().0[1] - 1.4).abs() < 1e-12);
    assert!(!checker.check_segment(&edge));
    // Without the wall the same edge is fine.
    let free = common::room("", [1.6, 1.6]);
    assert!(Checker::new(&free).check_segment(&edge));
}

#[test]
fn edges_faster_than_the_robots_allow_are_rejected() {
    // At constant speed (the paper's bound).
    let mut sc = common::room("", [1.6, 1.6]);
    sc.robots.spacing = planner::scenario::Spacing::ConstantSpeed;
    let mut checker = Checker::new(&sc);
    // Spinning at 0.3 rad/s moves the tips of a 0.3 m semi-axis at 0.09 m/s: fine at v = 0.2.
    let mut q = sc.start;
    q[0] = 0.3;
    let spin = Segment {
        t0: 0.0,
        duration: 1.0,
        q,
        qd: [0.0, 0.0, 0.0, 0.3],
        u: [0.0; 4],
    };
    assert!(checker.check_segment(&spin));
    // Also translating diagonally at 0.113 m/s: the boundary may move at 0.203 m/s, above
    // (1 − ε)·v = 0.18 m/s, so robots could not keep up and the edge is refused.
    let fast = Segment {
        qd: [0.0, 0.08, 0.08, 0.3],
        ..spin
    };
    assert!(!checker.check_segment(&fast));
    // Evenly spaced, robots of 0.4 m/s circulating at 0.2 m/s have (1 − ε)·0.4 − 0.2 = 0.16 m/s
    // for the boundary's motion and its redistribution: the spin fits, the fast edge does not;
    // robots of 0.5 m/s (0.25 m/s left) take both.
    for (top, fast_fits) in [(0.4, false), (0.5, true)] {
        let mut even = common::room("", [1.6, 1.6]);
        even.robots.top_speed = top;
        let mut checker = Checker::new(&even);
        assert!(checker.check_segment(&spin), "top speed {top}");
        assert_eq!(checker.check_segment(&fast), fast_fits, "top speed {top}");
    }
    // Above v_max or u_max.
    assert!(!checker.check_segment(&Segment {
        qd: [0.0, 0.09, 0.0, 0.0],
        ..spin
    }));
    assert!(!checker.check_segment(&Segment {
        u: [0.0, 0.06, 0.0, 0.0],
        qd: [0.0; 4],
        ..spin
    }));
}

/// Every edge the checker accepts keeps the margin at every sampled time, as measured by the
/// verifier's independent code.
#[test]
fn accepted_edges_keep_the_margin_under_dense_independent_checks() {
    let sc = common::load("epuck_lab.toml");
    let mut checker = Checker::new(&sc);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut accepted = 0;
    let mut rejected = 0;
    while accepted < 60 {
        let mut q = sc.start;
        q[0] = rng.random_range(0.09f64..0.32);
        q[1] = rng.random_range(0.2f64..1.3);
        q[2] = rng.random_range(0.2f64..1.05);
        q[3] = rng.random_range(-3.0f64..3.0);
        if checker.check_config(&q).is_err() {
            continue;
        }
        let mut qd = [0.0; 4];
        let mut u = [0.0; 4];
        for j in 0..4 {
            qd[j] = rng.random_range(-1.0f64..1.0) * sc.v_max[j] * 0.5;
            u[j] = rng.random_range(-1.0f64..1.0) * sc.u_max[j];
        }
        let edge = Segment {
            t0: 0.0,
            duration: 6.0,
            q,
            qd,
            u,
        };
        if !checker.check_segment(&edge) {
            rejected += 1;
            continue;
        }
        accepted += 1;
        // The verifier expects a chain from the scenario's start; re-check the clearance alone.
        let report = verify::verify(&sc, &[edge]);
        assert!(
            report.min_clearance >= sc.margin() - 1e-6,
            "accepted edge {edge:?} comes within {} m (margin {})",
            report.min_clearance,
            sc.margin()
        );
        assert!(report.max_boundary_speed <= sc.speed_limit() * (1.0 + 1e-6));
    }
    assert!(rejected > 0, "the sample should also contain invalid edges");
}
