//! Even spacing: every robot keeps its share of the perimeter at all times.
//!
//! Robot i sits at the perimeter fraction λ_i(t) = o_i(t) + Λ(t): σ(t, s_i) = λ_i L(t). The
//! fleet's common phase Λ circulates at v relative to the boundary's arc-length-preserving
//! motion, Λ̇ = v / L(t), Λ(t0) = 0; the offsets o_i are i/N, and change only when the fleet
//! re-spaces (a robot lost: o_i moves from `offset_from` to `offset_to` over the header's
//! window, on a quintic smoothstep). Differentiating σ(t, s_i) = λ_i L,
//!
//!   σ_t(s_i) + |γ_s| ṡ_i = λ̇_i L + λ_i L_t,  Ṡ_i = γ_t + T̂ (λ̇_i L + λ_i L_t − σ_t(s_i)),
//!
//! the boundary's velocity plus a tangential speed: the circulation v, the redistribution of arc
//! length as the shape deforms, and the re-spacing. The planner bounds that speed for every λ
//! (docs/math.md, "Even spacing"), so wherever the robots are.
//!
//! Only Λ is tabulated (one number per time, shared by the fleet); a robot's point is computed
//! when asked, from the arc-length table of γ(t, ·) — on the stack, no allocation.

use crate::trajectory::Sample;
use nalgebra::Vector2;
use region::Boundary;
use region::arclength::ArcLength;
use region::guard::GuardProfile;
use std::sync::Arc;

/// Largest error of Λ's cubic Hermite table against Simpson's rule at mid-step (fraction of a
/// lap: a few nanometres); steps halve until met.
const PHASE_TOL: f64 = 1e-9;
/// Longest step of Λ's table (s): L(t) is smooth between knots, where steps end anyway.
const PHASE_H_MAX: f64 = 1.0;

/// The fleet's common phase Λ(t), tabulated over the plan; after it Λ grows at v / L_final.
///
/// In open spacing Λ is a share of the weighted length Ω (region::guard) and Λ̇ = v / (L Ω̄),
/// Ω̄ = Ω(1) the mean weight: a robot then moves at v / w relative to the boundary's
/// weight-preserving motion, v on open boundary.
#[derive(Debug, Clone)]
pub struct Phase {
    boundary: Arc<Boundary>,
    v: f64,
    guard: Option<Arc<GuardProfile>>,
    /// (t, Λ, Λ̇) over [t_start, t_end] (and on until the guard profile settles).
    table: Vec<(f64, f64, f64)>,
}

impl Phase {
    /// Integrates Λ̇ = v / L(t) over the plan: steps of at most a second that end on every knot
    /// (L̇ jumps there with τ̈), Simpson's rule per step, halved until the Hermite table agrees
    /// with Simpson at mid-step.
    pub fn new(boundary: Arc<Boundary>, v: f64) -> Phase {
        Phase::guarded(boundary, v, None)
    }

    /// [`Phase::new`] in the weighted length of `guard` (open spacing; `None` or a profile that
    /// protects nothing: even spacing, exactly).
    pub fn guarded(boundary: Arc<Boundary>, v: f64, guard: Option<Arc<GuardProfile>>) -> Phase {
        let guard = guard.filter(|g| !g.is_open());
        let mean_weight = |t: f64| guard.as_ref().map_or(1.0, |g| g.at(t).total().0);
        let rate = |t: f64| v / (region::arclength::perimeter(&boundary, t) * mean_weight(t));
        let t0 = boundary.t_start();
        let mut table = vec![(t0, 0.0, rate(t0))];
        let mut knots: Vec<f64> = boundary.knots().skip(1).collect();
        if let Some(g) = &guard {
            // The profile's spline is constant two rows after its last: integrate up to there.
            let settled = g.t0 + g.dt * (g.values.len() / g.cells + 1) as f64;
            if settled > boundary.t_end() {
                knots.push(settled);
            }
        }
        for t_knot in knots {
            loop {
                let &(t, lam, r0) = table.last().expect("the table starts with t0");
                if t >= t_knot {
                    break;
                }
                let mut h = PHASE_H_MAX.min(t_knot - t);
                loop {
                    let (rm, r1) = (rate(t + 0.5 * h), rate(t + h));
                    let next = lam + h / 6.0 * (r0 + 4.0 * rm + r1);
                    // Simpson over the first half, against the table's cubic at mid-step.
                    let rq = rate(t + 0.25 * h);
                    let half = lam + h / 12.0 * (r0 + 4.0 * rq + rm);
                    let cubic = 0.5 * (lam + next) + h / 8.0 * (r0 - r1);
                    if (cubic - half).abs() <= PHASE_TOL || h < 1e-6 {
                        let t1 = if h == t_knot - t { t_knot } else { t + h };
                        table.push((t1, next, r1));
                        break;
                    }
                    h *= 0.5;
                }
            }
        }
        Phase {
            boundary,
            v,
            guard,
            table,
        }
    }

    /// The boundary.
    pub fn boundary(&self) -> &Arc<Boundary> {
        &self.boundary
    }

    /// The circulation speed v.
    pub fn speed(&self) -> f64 {
        self.v
    }

    /// The guard profile whose weighted length the fleet shares (open spacing), if any.
    pub fn guard(&self) -> Option<&Arc<GuardProfile>> {
        self.guard.as_ref()
    }

    /// Λ(t) and Λ̇(t); before the plan Λ = 0 (robots wait at their start points).
    pub fn at(&self, t: f64) -> (f64, f64) {
        let first = self.table[0];
        if t <= first.0 {
            return (0.0, first.2);
        }
        let last = self.table[self.table.len() - 1];
        if t >= last.0 {
            return (last.1 + (t - last.0) * last.2, last.2);
        }
        let i = self
            .table
            .partition_point(|k| k.0 <= t)
            .clamp(1, self.table.len() - 1)
            - 1;
        let ((ta, la, ra), (tb, lb, rb)) = (self.table[i], self.table[i + 1]);
        let h = tb - ta;
        let x = (t - ta) / h;
        let (x2, x3) = (x * x, x * x * x);
        let lam = (2.0 * x3 - 3.0 * x2 + 1.0) * la
            + (x3 - 2.0 * x2 + x) * h * ra
            + (-2.0 * x3 + 3.0 * x2) * lb
            + (x3 - x2) * h * rb;
        let rate = (6.0 * x2 - 6.0 * x) * (la - lb) / h
            + (3.0 * x2 - 4.0 * x + 1.0) * ra
            + (3.0 * x2 - 2.0 * x) * rb;
        (lam, rate)
    }
}

/// One robot's share of the perimeter over time: `from` until `t0`, then a quintic smoothstep
/// to `to` over `duration` (zero velocity and acceleration at both ends).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Offset {
    /// Perimeter fraction before the window.
    pub from: f64,
    /// Perimeter fraction after it.
    pub to: f64,
    /// Plan time the window opens (s).
    pub t0: f64,
    /// Its length (s); 0: no window.
    pub duration: f64,
}

impl Offset {
    /// A fixed share.
    pub fn fixed(at: f64) -> Offset {
        Offset {
            from: at,
            to: at,
            t0: 0.0,
            duration: 0.0,
        }
    }

    /// o(t) and ȯ(t).
    pub fn at(&self, t: f64) -> (f64, f64) {
        if self.duration <= 0.0 || t <= self.t0 {
            return (self.from, 0.0);
        }
        let x = (t - self.t0) / self.duration;
        if x >= 1.0 {
            return (self.to, 0.0);
        }
        let d = self.to - self.from;
        let p = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
        let dp = 30.0 * x * x * (1.0 - x) * (1.0 - x);
        (self.from + d * p, d * dp / self.duration)
    }
}

/// A robot's even-spacing trajectory.
#[derive(Debug, Clone)]
pub struct EvenTrajectory {
    phase: Arc<Phase>,
    /// Its share of the perimeter.
    pub offset: Offset,
}

impl EvenTrajectory {
    /// The robot at `offset` on the fleet's `phase`.
    pub fn new(phase: Arc<Phase>, offset: Offset) -> EvenTrajectory {
        EvenTrajectory { phase, offset }
    }

    /// The boundary.
    pub fn boundary(&self) -> &Arc<Boundary> {
        &self.phase.boundary
    }

    /// S_i(t) and Ṡ_i(t); before the plan the robot waits at its start point.
    pub fn sample(&self, t: f64) -> Sample {
        let b = &self.phase.boundary;
        let t0 = b.t_start();
        let tq = t.max(t0);
        let arc = ArcLength::new(b, tq);
        let (lam_c, lam_c_rate) = self.phase.at(tq);
        let (o, o_rate) = self.offset.at(tq);
        let length = arc.length();
        // The robot's perimeter fraction and its rate; in open spacing the fleet shares the
        // weighted length: Ω(λ) = frac(μ) Ω̄, so w λ̇ + Ω_t(λ) = μ̇ Ω̄ + frac(μ) Ω̄_t.
        let share = o + lam_c;
        let (lam, lam_rate) = match &self.phase.guard {
            None => (share, lam_c_rate + o_rate),
            Some(g) => {
                let g = g.at(tq);
                // Unwrapped like the share, as in even spacing.
                let lam = g.inverse(share) + share.floor();
                let (total, total_rate) = g.total();
                let within = lam - lam.floor();
                let rate = ((lam_c_rate + o_rate) * total + (share - share.floor()) * total_rate
                    - g.omega(within).1)
                    / g.weight(within);
                (lam, rate)
            }
        };
        let s = arc.inverse(lam * length);
        let e = b.eval(tq, s);
        if t < t0 {
            return Sample {
                s,
                position: e.p,
                velocity: Vector2::zeros(),
            };
        }
        let along = lam_rate * length + lam * arc.length_rate() - arc.sigma_rate(s);
        // Where |γ_s| vanishes (the egg's singular forms) the tangent is the limit a hair
        // further along.
        let tangent = if e.ds.norm() > 1e-12 {
            e.ds.normalize()
        } else {
            let ds = b.eval(tq, s + 1e-9).ds;
            ds / ds.norm().max(f64::MIN_POSITIVE)
        };
        Sample {
            s,
            position: e.p,
            velocity: e.dt + tangent * along,
        }
    }

    /// Start parameter s_i(t0).
    pub fn s0(&self) -> f64 {
        self.sample(self.phase.boundary.t_start()).s
    }

    /// Time of one lap on the final shape, after the plan.
    pub fn lap_period(&self) -> f64 {
        let b = &self.phase.boundary;
        let weight = self
            .phase
            .guard
            .as_ref()
            .map_or(1.0, |g| g.at(f64::INFINITY).total().0);
        ArcLength::new(b, b.t_end()).length() * weight / self.phase.v
    }

    /// The robot's largest speed and when, sampled every `dt` over the plan and its
    /// re-spacing window, and at every knot.
    pub fn fastest(&self, dt: f64) -> (f64, f64) {
        let b = &self.phase.boundary;
        let end = b
            .t_end()
            .max(self.offset.t0 + self.offset.duration)
            .max(b.t_start());
        let steps = ((end - b.t_start()) / dt).ceil() as usize;
        (0..=steps)
            .map(|k| (b.t_start() + k as f64 * dt).min(end))
            .chain(b.knots())
            .map(|t| (self.sample(t).velocity.norm(), t))
            .fold((0.0, b.t_start()), |a, x| if x.0 > a.0 { x } else { a })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::drifting_ellipse;

    #[test]
    fn phase_integrates_v_over_length() {
        let b = drifting_ellipse();
        let phase = Phase::new(b.clone(), 0.1);
        // Λ(t) against the trapezoid rule on a fine grid (an independent quadrature).
        let (t0, t1) = (b.t_start(), b.t_end());
        let n = 20_000;
        let h = (t1 - t0) / n as f64;
        let rate = |t: f64| 0.1 / ArcLength::new(&b, t).length();
        let mut acc = 0.0;
        for k in 0..n {
            let t = t0 + k as f64 * h;
            acc += 0.5 * h * (rate(t) + rate(t + h));
        }
        assert!(
            (phase.at(t1).0 - acc).abs() < 1e-7,
            "{} vs {acc}",
            phase.at(t1).0
        );
        // Λ̇ = v / L at any time.
        for t in [0.3, 2.7, 5.55] {
            assert!((phase.at(t).1 - rate(t)).abs() < 1e-7 * rate(t));
        }
    }

    #[test]
    fn robots_keep_their_share_and_velocities_match_positions() {
        let b = drifting_ellipse();
        let phase = Arc::new(Phase::new(b.clone(), 0.08));
        let n = 5;
        let robots: Vec<EvenTrajectory> = (0..n)
            .map(|i| EvenTrajectory::new(phase.clone(), Offset::fixed(i as f64 / n as f64)))
            .collect();
        for k in 0..60 {
            let t = b.t_start() + 0.137 * k as f64;
            let arc = ArcLength::new(&b, t);
            let first = arc.sigma(robots[0].sample(t).s);
            for (i, r) in robots.iter().enumerate() {
                let smp = r.sample(t);
                let gap = arc.sigma(smp.s) - first - i as f64 * arc.length() / n as f64;
                assert!(gap.abs() < 1e-9, "robot {i} at t = {t}: off by {gap}");
                // Central differences of the positions.
                let h = 1e-5;
                let fd = (r.sample(t + h).position - r.sample(t - h).position) / (2.0 * h);
                if t - h > b.t_start() {
                    assert!((fd - smp.velocity).norm() < 1e-6, "robot {i} t = {t}");
                }
            }
        }
    }

    /// 2 and 32 robots on every kind of boundary motion (an egg changing form, a rotating and
    /// a drifting ellipse): shares exact, velocities the derivative of the positions.
    #[test]
    fn from_two_to_thirty_two_robots_on_every_shape() {
        use crate::fixtures::{rotating_ellipse, sweeping_egg};
        for b in [sweeping_egg(), rotating_ellipse(), drifting_ellipse()] {
            let phase = Arc::new(Phase::new(b.clone(), 0.05));
            for n in [2usize, 32] {
                let robots: Vec<EvenTrajectory> = (0..n)
                    .map(|i| EvenTrajectory::new(phase.clone(), Offset::fixed(i as f64 / n as f64)))
                    .collect();
                for k in 0..8 {
                    let t = b.t_start() + 0.1 + (b.t_end() - b.t_start()) * k as f64 / 8.0;
                    let arc = ArcLength::new(&b, t);
                    let first = arc.sigma(robots[0].sample(t).s);
                    for (i, r) in robots.iter().enumerate() {
                        let smp = r.sample(t);
                        let want = first + i as f64 * arc.length() / n as f64;
                        assert!((arc.sigma(smp.s) - want).abs() < 1e-9, "n = {n}, robot {i}");
                        let h = 1e-5;
                        let fd = (r.sample(t + h).position - r.sample(t - h).position) / (2.0 * h);
                        assert!(
                            (fd - smp.velocity).norm() < 1e-5,
                            "n = {n}, robot {i}, t = {t}"
                        );
                    }
                }
            }
        }
    }

    /// A guard profile over `b`: two protected stretches that drift towards each other, merge
    /// into one that grows, then split again.
    fn drifting_guard(b: &Boundary) -> Arc<GuardProfile> {
        let (cells, dt) = (32, 0.5);
        let rows = ((b.t_end() - b.t_start()) / dt) as usize + 1;
        let values = (0..rows * cells)
            .map(|k| {
                let (r, j) = (k / cells, k % cells);
                // The stretches' centres: 8 cells apart at the ends, together in the middle.
                let x = r as f64 / (rows - 1) as f64;
                let apart = 8.0 * (2.0 * x - 1.0).abs();
                let bump = |centre: f64| {
                    let d = (j as f64 - centre + 16.0).rem_euclid(cells as f64) - 16.0;
                    (1.0 - d.abs() / 3.0).max(0.0)
                };
                (bump(12.0 - apart) + bump(12.0 + apart)).min(1.0) * (0.6 + 0.4 * x)
            })
            .collect();
        Arc::new(GuardProfile {
            speedup: 2.0,
            t0: b.t_start(),
            dt,
            cells,
            values,
        })
    }

    /// Open spacing: the robots share the weighted length exactly, and their velocities are the
    /// derivative of their positions, through the plan, after it, and while re-spacing.
    #[test]
    fn guarded_robots_share_the_weighted_length_and_velocities_match_positions() {
        use crate::fixtures::{rotating_ellipse, sweeping_egg};
        for b in [drifting_ellipse(), rotating_ellipse(), sweeping_egg()] {
            let guard = drifting_guard(&b);
            let phase = Arc::new(Phase::guarded(b.clone(), 0.06, Some(guard.clone())));
            let n = 5;
            let mut robots: Vec<EvenTrajectory> = (0..n)
                .map(|i| EvenTrajectory::new(phase.clone(), Offset::fixed(i as f64 / n as f64)))
                .collect();
            robots[2].offset = Offset {
                from: 0.4,
                to: 0.5,
                t0: b.t_start() + 1.0,
                duration: 2.0,
            };
            for k in 0..40 {
                let t = b.t_start() + 0.05 + (b.t_end() + 4.0 - b.t_start()) * k as f64 / 40.0;
                let arc = ArcLength::new(&b, t);
                let g = guard.at(t);
                let weighted = |r: &EvenTrajectory| {
                    let s = r.sample(t).s;
                    g.omega(arc.sigma(s - s.floor()) / arc.length()).0 / g.total().0
                };
                let first = weighted(&robots[0]);
                for (i, r) in robots.iter().enumerate() {
                    let share = r.offset.at(t).0 - robots[0].offset.at(t).0;
                    let gap = (weighted(r) - first - share).rem_euclid(1.0);
                    assert!(
                        gap.min(1.0 - gap) < 1e-9,
                        "robot {i} at t = {t}: off by {gap}"
                    );
                    let h = 1e-5;
                    let fd = (r.sample(t + h).position - r.sample(t - h).position) / (2.0 * h);
                    let v = r.sample(t).velocity;
                    assert!(
                        (fd - v).norm() < 1e-5 * (1.0 + v.norm()),
                        "robot {i} t = {t}"
                    );
                    // C¹: the velocity has no jump, at a row of the profile (every 0.5 s) too.
                    // (Before the plan robots wait: from its start on.)
                    let row = guard.t0 + ((t - guard.t0) / guard.dt).round().max(1.0) * guard.dt;
                    let jump = r.sample(row + 1e-7).velocity - r.sample(row - 1e-7).velocity;
                    assert!(jump.norm() < 1e-5, "robot {i}: velocity jumps at t = {row}");
                }
            }
        }
    }

    /// A profile that guards nothing is even spacing, bit for bit.
    #[test]
    fn an_open_profile_is_even_spacing_exactly() {
        let b = drifting_ellipse();
        let even = Arc::new(Phase::new(b.clone(), 0.07));
        let open = Arc::new(Phase::guarded(
            b.clone(),
            0.07,
            Some(Arc::new(GuardProfile::open(b.t_start()))),
        ));
        assert!(open.guard().is_none());
        for i in 0..3 {
            let (a, c) = (
                EvenTrajectory::new(even.clone(), Offset::fixed(i as f64 / 3.0)),
                EvenTrajectory::new(open.clone(), Offset::fixed(i as f64 / 3.0)),
            );
            for k in 0..50 {
                let t = -1.0 + 0.3 * k as f64;
                assert_eq!(a.sample(t), c.sample(t), "robot {i} at t = {t}");
            }
        }
    }

    /// On a still boundary with a fixed profile a robot moves at v / w: v where it is open, k v
    /// where it is protected.
    #[test]
    fn guarded_robots_run_k_times_as_fast_through_protected_boundary() {
        let b = crate::fixtures::single(
            region::ShapeModel::Ellipse,
            20.0,
            &[0.4, 0.3, 0.0, 0.0],
            &[0.0; 4],
            &[0.0; 4],
        );
        let cells = 16;
        let row: Vec<f64> = (0..cells).map(|j| if j < 8 { 1.0 } else { 0.0 }).collect();
        let guard = Arc::new(GuardProfile {
            speedup: 3.0,
            t0: 0.0,
            dt: 1.0,
            cells,
            values: row.repeat(3),
        });
        let phase = Arc::new(Phase::guarded(b.clone(), 0.05, Some(guard.clone())));
        let robot = EvenTrajectory::new(phase, Offset::fixed(0.0));
        let g = guard.at(5.0);
        let (mut fast, mut slow) = (0, 0);
        for k in 0..400 {
            let t = 0.5 + k as f64 * 0.04;
            let smp = robot.sample(t);
            let arc = ArcLength::new(&b, t);
            let w = g.weight(arc.sigma(smp.s - smp.s.floor()) / arc.length());
            let speed = smp.velocity.norm();
            assert!(
                (speed - 0.05 / w).abs() < 1e-9,
                "t = {t}: {speed} at w = {w}"
            );
            if w < 0.34 {
                fast += 1;
            } else if w > 0.999 {
                slow += 1;
            }
        }
        assert!(fast > 20 && slow > 20, "{fast} {slow}");
    }

    #[test]
    fn re_spacing_moves_smoothly_to_the_new_share() {
        let b = drifting_ellipse();
        let phase = Arc::new(Phase::new(b.clone(), 0.08));
        let offset = Offset {
            from: 0.25,
            to: 1.0 / 3.0,
            t0: 2.0,
            duration: 3.0,
        };
        assert_eq!(offset.at(1.0), (0.25, 0.0));
        assert_eq!(offset.at(5.5), (1.0 / 3.0, 0.0));
        // ȯ against central differences, and its peak 15/8 × the mean.
        let peak = (0..300)
            .map(|k| {
                let t = 2.0 + 0.01 * k as f64;
                let fd = (offset.at(t + 1e-6).0 - offset.at(t - 1e-6).0) / 2e-6;
                assert!((fd - offset.at(t).1).abs() < 1e-6);
                offset.at(t).1
            })
            .fold(0.0, f64::max);
        assert!((peak - 15.0 / 8.0 * (1.0 / 12.0) / 3.0).abs() < 1e-6);
        let r = EvenTrajectory::new(phase, offset);
        let h = 1e-5;
        for t in [2.5, 3.5, 4.9] {
            let fd = (r.sample(t + h).position - r.sample(t - h).position) / (2.0 * h);
            assert!((fd - r.sample(t).velocity).norm() < 1e-6);
        }
    }
}
