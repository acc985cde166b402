//! Benchmark: precomputing 4 robots' trajectories over a 600 s, 1000-segment plan, and the cost
//! of one S_i(t), Ṡ_i(t) evaluation, for constant speed and for even spacing (whose speed check
//! over the plan is part of its precomputation). Run with
//! `cargo bench -p tracker --bench trajectory`.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use region::{Boundary, Segment, ShapeModel};
use std::hint::black_box;
use std::sync::Arc;
use std::time::Instant;
use tracker::Desired;
use tracker::spacing::{self, SpacingMode};

/// A random but C¹ rotated-ellipse plan: each 0.6 s segment gets a random acceleration, damped
/// toward a nominal shape so the plan stays in the domain and below the robots' speed.
fn random_plan(segments: usize, duration: f64, seed: u64) -> Boundary {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let nominal = [0.3, 1.0, 1.0, 0.0];
    let limit = [0.004, 0.02, 0.02, 0.04];
    let (mut q, mut qd) = (nominal, [0.0; 4]);
    let dt = duration / segments as f64;
    let mut out = Vec::with_capacity(segments);
    for i in 0..segments {
        let mut u = [0.0; 4];
        for j in 0..4 {
            let pull = -0.05 * (q[j] - nominal[j]) - 0.5 * qd[j];
            u[j] = (rng.random_range(-1.0f64..1.0) * limit[j] + pull)
                .clamp(-2.0 * limit[j], 2.0 * limit[j]);
        }
        let seg = Segment {
            t0: i as f64 * dt,
            duration: dt,
            q,
            qd,
            u,
        };
        (q, qd) = seg.end_state();
        out.push(seg);
    }
    Boundary::new(ShapeModel::RotatedEllipse { area: 0.15 }, out).expect("valid random plan")
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let boundary = Arc::new(random_plan(1000, 600.0, 7));
    let bounds = tracker::vmin::speed_bounds(&boundary);
    let v = 0.1;
    assert!(
        v > bounds.v_min,
        "benchmark plan too fast: v_min = {}",
        bounds.v_min
    );

    for (name, mode) in [
        ("constant-speed", SpacingMode::ConstantSpeed),
        (
            "even",
            SpacingMode::EvenSpacing {
                min_speed: 0.0,
                max_speed: 1.0,
            },
        ),
    ] {
        measure(&boundary, name, mode, v);
    }
}

fn measure(boundary: &Arc<Boundary>, name: &str, mode: SpacingMode, v: f64) {
    let mut precompute = Vec::new();
    let mut fleet = Vec::new();
    for _ in 0..7 {
        let start = Instant::now();
        fleet = spacing::fleet(boundary.clone(), 4, v, mode.clone()).expect("feasible");
        precompute.push(start.elapsed().as_secs_f64() * 1e3);
    }
    precompute.sort_by(f64::total_cmp);
    let knots: usize = fleet
        .iter()
        .map(|t| match t {
            Desired::ConstantSpeed(c) => c.knots().len(),
            Desired::Even(_) => 0,
        })
        .sum();
    println!(
        "{name}: precompute 4 robots, 600 s plan, 1000 segments: median {:.1} ms, min {:.1} ms, max {:.1} ms ({knots} table knots in all)",
        percentile(&precompute, 0.5),
        precompute[0],
        precompute[precompute.len() - 1],
    );

    // Per-call cost, timed in batches of 32 calls at random times to amortise the clock read.
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let batch = 32;
    let mut per_call = Vec::new();
    let mut times = vec![0.0; batch];
    for _ in 0..20_000 {
        for t in times.iter_mut() {
            *t = rng.random_range(0.0f64..700.0);
        }
        let start = Instant::now();
        for &t in &times {
            black_box(fleet[1].sample(black_box(t)));
        }
        per_call.push(start.elapsed().as_nanos() as f64 / batch as f64);
    }
    per_call.sort_by(f64::total_cmp);
    println!(
        "{name}: evaluate S_i(t), Ṡ_i(t) at random t: median {:.0} ns, p99 {:.0} ns per call ({} batches of {batch})",
        percentile(&per_call, 0.5),
        percentile(&per_call, 0.99),
        per_call.len()
    );

    // A tracker's access pattern: pose frames at 30 Hz, so t only moves forward a little.
    let mut sequential = Vec::new();
    let mut t = 0.0;
    while t < 700.0 {
        let start = Instant::now();
        for k in 0..batch {
            black_box(fleet[1].sample(black_box(t + k as f64 / 30.0 / batch as f64)));
        }
        sequential.push(start.elapsed().as_nanos() as f64 / batch as f64);
        t += 1.0 / 30.0;
    }
    sequential.sort_by(f64::total_cmp);
    println!(
        "{name}: evaluate S_i(t), Ṡ_i(t) at 30 Hz frame times: median {:.0} ns, p99 {:.0} ns per call",
        percentile(&sequential, 0.5),
        percentile(&sequential, 0.99)
    );
}
