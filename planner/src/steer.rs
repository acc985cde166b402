//! Exact double-integrator steering between two states (q, q̇), with |q̈_j| ≤ u_max_j and
//! |q̇_j| ≤ v_max_j: per coordinate a parabola–line–parabola ramp (Hauser & Ng-Thow-Hing 2010),
//! all coordinates synchronised to one duration. The result is a list of constant-acceleration
//! segments, so τ stays piecewise quadratic and C¹.
//!
//! For a fixed duration T and acceleration a, a ramp accelerates from v0 to a cruise speed vc,
//! cruises, and accelerates to v1. Its displacement is
//! D(vc) = vc T − (vc − v0)|vc − v0|/(2a) + (v1 − vc)|v1 − vc|/(2a),
//! defined where the two ramps fit, |vc − v0| + |v1 − vc| ≤ aT, and there dD/dvc = T − τ1 − τ3 ≥ 0,
//! so the cruise speed that gives the required displacement is found by bisection.

use crate::motion::MotionLimit;
use region::boundary::Segment;
use region::shapes::{Config, MAX_DOF, ShapeModel};

/// A state of the double integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Configuration.
    pub q: Config,
    /// Rate.
    pub qd: Config,
}

/// One coordinate's ramp over [0, T].
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ramp {
    x0: f64,
    v0: f64,
    a1: f64,
    t1: f64,
    vc: f64,
    t2: f64,
    a3: f64,
}

impl Ramp {
    /// (position, velocity, acceleration) at time τ.
    fn at(&self, tau: f64) -> (f64, f64, f64) {
        let x1 = self.x0 + self.v0 * self.t1 + 0.5 * self.a1 * self.t1 * self.t1;
        if tau <= self.t1 {
            return (
                self.x0 + self.v0 * tau + 0.5 * self.a1 * tau * tau,
                self.v0 + self.a1 * tau,
                self.a1,
            );
        }
        if tau <= self.t1 + self.t2 {
            return (x1 + self.vc * (tau - self.t1), self.vc, 0.0);
        }
        let x2 = x1 + self.vc * self.t2;
        let r = tau - self.t1 - self.t2;
        (
            x2 + self.vc * r + 0.5 * self.a3 * r * r,
            self.vc + self.a3 * r,
            self.a3,
        )
    }
}

fn displacement(vc: f64, v0: f64, v1: f64, a: f64, t: f64) -> f64 {
    vc * t - (vc - v0) * (vc - v0).abs() / (2.0 * a) + (v1 - vc) * (v1 - vc).abs() / (2.0 * a)
}

/// The cruise speeds [lo, hi] between which the one that gives a ramp of exactly duration `t`
/// from (x0, v0) to (x1, v1) lies, if one does (a > 0): checking this is all a search for the
/// least duration needs, and much cheaper than finding the speed.
fn cruise_window(
    x0: f64,
    v0: f64,
    x1: f64,
    v1: f64,
    a: f64,
    vmax: f64,
    t: f64,
) -> Option<(f64, f64)> {
    let dx = x1 - x0;
    let tol = 1e-12 * (1.0 + dx.abs());
    if (v1 - v0).abs() > a * t || v0.abs() > vmax * (1.0 + 1e-12) || v1.abs() > vmax * (1.0 + 1e-12)
    {
        return None;
    }
    let lo = ((v0 + v1 - a * t) / 2.0).max(-vmax);
    let hi = ((v0 + v1 + a * t) / 2.0).min(vmax);
    let fits = lo <= hi
        && displacement(lo, v0, v1, a, t) <= dx + tol
        && displacement(hi, v0, v1, a, t) >= dx - tol;
    fits.then_some((lo, hi))
}

/// Whether a ramp of exactly duration `t` exists ([`ramp`] without building it).
fn fits(x0: f64, v0: f64, x1: f64, v1: f64, a: f64, vmax: f64, t: f64) -> bool {
    if a <= 0.0 {
        ramp(x0, v0, x1, v1, a, vmax, t).is_some()
    } else {
        cruise_window(x0, v0, x1, v1, a, vmax, t).is_some()
    }
}

/// The ramp of exactly duration `t` from (x0, v0) to (x1, v1), if one exists.
fn ramp(x0: f64, v0: f64, x1: f64, v1: f64, a: f64, vmax: f64, t: f64) -> Option<Ramp> {
    let dx = x1 - x0;
    let tol = 1e-12 * (1.0 + dx.abs());
    if a <= 0.0 {
        let ok = (v1 - v0).abs() <= 1e-12 && (dx - v0 * t).abs() <= tol;
        return ok.then_some(Ramp {
            x0,
            v0,
            a1: 0.0,
            t1: 0.0,
            vc: v0,
            t2: t,
            a3: 0.0,
        });
    }
    let (mut lo, mut hi) = cruise_window(x0, v0, x1, v1, a, vmax, t)?;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if displacement(mid, v0, v1, a, t) < dx {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-16 * (1.0 + mid.abs()) {
            break;
        }
    }
    let vc = 0.5 * (lo + hi);
    let (t1, t3) = ((vc - v0).abs() / a, (v1 - vc).abs() / a);
    let t2 = (t - t1 - t3).max(0.0);
    Some(Ramp {
        x0,
        v0,
        a1: a * (vc - v0).signum(),
        t1,
        vc,
        t2,
        a3: a * (v1 - vc).signum(),
    })
}

/// Shortest duration of a ramp for one coordinate (doubling, then bisection on feasibility).
fn min_duration(x0: f64, v0: f64, x1: f64, v1: f64, a: f64, vmax: f64) -> Option<f64> {
    if fits(x0, v0, x1, v1, a, vmax, 0.0) {
        return Some(0.0);
    }
    if a <= 0.0 {
        return (v0 != 0.0 && (v1 - v0).abs() <= 1e-12 && (x1 - x0) / v0 > 0.0)
            .then(|| (x1 - x0) / v0);
    }
    let mut lo = (v1 - v0).abs() / a;
    let mut hi = lo.max(1e-3);
    let mut tries = 0;
    while !fits(x0, v0, x1, v1, a, vmax, hi) {
        lo = hi;
        hi *= 2.0;
        tries += 1;
        if tries > 60 {
            return None;
        }
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if fits(x0, v0, x1, v1, a, vmax, mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}

/// Steers from `from` to `to` in the least synchronised time; segments start at t0 = 0.
pub fn steer(
    from: &State,
    to: &State,
    u_max: &Config,
    v_max: &Config,
    dof: usize,
) -> Option<Vec<Segment>> {
    let mut t = 0.0f64;
    for j in 0..dof {
        t = t.max(min_duration(
            from.q[j], from.qd[j], to.q[j], to.qd[j], u_max[j], v_max[j],
        )?);
    }
    if t <= 0.0 {
        return Some(Vec::new());
    }
    // A ramp may be infeasible for some durations above its minimum (a "gap" when the end
    // velocities are not zero); grow T slightly until every coordinate fits.
    let mut ramps = [None; MAX_DOF];
    for _ in 0..200 {
        let all = (0..dof).all(|j| {
            ramps[j] = ramp(
                from.q[j], from.qd[j], to.q[j], to.qd[j], u_max[j], v_max[j], t,
            );
            ramps[j].is_some()
        });
        if all {
            return Some(pieces(&ramps, dof, t));
        }
        t *= 1.02;
    }
    None
}

/// A rest-to-rest move along the straight line from `from` to `to` in configuration space:
/// q(t) = from + (to − from)·σ(t), with σ a scalar ramp 0 → 1 (accelerate, cruise, brake) as fast
/// as the tightest coordinate allows (σ̈ ≤ min u_j/|Δ_j|, σ̇ ≤ min v_j/|Δ_j|). Every piece has
/// one constant acceleration in every coordinate, and the motion stays on the segment, so the
/// swept configurations are known in advance. `None` when a moving coordinate has no
/// acceleration or rate to move with; an empty list when from = to.
pub fn straight(
    from: &Config,
    to: &Config,
    u_max: &Config,
    v_max: &Config,
    dof: usize,
) -> Option<Vec<Segment>> {
    let mut delta = [0.0; MAX_DOF];
    let (mut acc, mut speed) = (f64::INFINITY, f64::INFINITY);
    for j in 0..dof {
        delta[j] = to[j] - from[j];
        if delta[j] != 0.0 {
            acc = acc.min(u_max[j] / delta[j].abs());
            speed = speed.min(v_max[j] / delta[j].abs());
        }
    }
    if acc.is_infinite() {
        return Some(Vec::new());
    }
    if !(acc > 0.0 && speed > 0.0) {
        return None;
    }
    // Triangle when the cruise speed cannot be reached within half the way.
    let (t_ramp, t_cruise) = if speed * speed / acc >= 1.0 {
        ((1.0 / acc).sqrt(), 0.0)
    } else {
        (speed / acc, (1.0 - speed * speed / acc) / speed)
    };
    let peak = acc * t_ramp;
    let sigma_ramp = 0.5 * acc * t_ramp * t_ramp;
    // (start time, duration, σ, σ̇, σ̈) of the three pieces.
    let pieces = [
        (0.0, t_ramp, 0.0, 0.0, acc),
        (t_ramp, t_cruise, sigma_ramp, peak, 0.0),
        (t_ramp + t_cruise, t_ramp, 1.0 - sigma_ramp, peak, -acc),
    ];
    let mut out = Vec::with_capacity(3);
    for (t0, duration, sigma, sigma_dot, sigma_ddot) in pieces {
        if duration <= 0.0 {
            continue;
        }
        let mut seg = Segment {
            t0,
            duration,
            q: *from,
            qd: [0.0; MAX_DOF],
            u: [0.0; MAX_DOF],
        };
        for j in 0..dof {
            seg.q[j] = from[j] + delta[j] * sigma;
            seg.qd[j] = delta[j] * sigma_dot;
            seg.u[j] = delta[j] * sigma_ddot;
        }
        out.push(seg);
    }
    Some(out)
}

/// [`straight`] with the rates slowed down, if needed, so that the move stays within what the
/// robots can follow (`motion`'s bound over the box the move sweeps is linear in the rates, so
/// one scale factor is exact for the bound).
pub fn straight_limited(
    model: &ShapeModel,
    from: &Config,
    to: &Config,
    u_max: &Config,
    v_max: &Config,
    motion: &MotionLimit,
) -> Option<Vec<Segment>> {
    let dof = model.dof();
    let segs = straight(from, to, u_max, v_max, dof)?;
    let Some(cruise) = segs.iter().map(|s| s.end_state().1).reduce(|a, b| {
        let mut m = [0.0; MAX_DOF];
        for j in 0..dof {
            m[j] = a[j].abs().max(b[j].abs());
        }
        m
    }) else {
        return Some(segs);
    };
    let (mut lo, mut hi) = (*from, *from);
    for j in 0..dof {
        (lo[j], hi[j]) = (from[j].min(to[j]), from[j].max(to[j]));
    }
    let speed = motion.bound(&lo, &hi, &cruise);
    if speed <= motion.limit() {
        return Some(segs);
    }
    let scale = motion.limit() / speed * (1.0 - 1e-9);
    let mut v = *v_max;
    for j in 0..dof {
        v[j] = cruise[j] * scale;
    }
    straight(from, to, u_max, &v, dof)
}

/// Cuts the synchronised ramps at every switch time into constant-acceleration segments.
fn pieces(ramps: &[Option<Ramp>; MAX_DOF], dof: usize, t: f64) -> Vec<Segment> {
    let mut cuts = vec![0.0, t];
    for r in ramps.iter().take(dof).flatten() {
        cuts.extend(
            [r.t1, r.t1 + r.t2]
                .into_iter()
                .filter(|&c| c > 0.0 && c < t),
        );
    }
    cuts.sort_by(f64::total_cmp);
    cuts.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    let mut out = Vec::new();
    for w in cuts.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b - a < 1e-9 {
            continue;
        }
        let mut seg = Segment {
            t0: a,
            duration: b - a,
            q: [0.0; MAX_DOF],
            qd: [0.0; MAX_DOF],
            u: [0.0; MAX_DOF],
        };
        for (j, r) in ramps.iter().take(dof).enumerate() {
            let r = r.expect("every coordinate has a ramp");
            let (x, v, _) = r.at(a);
            seg.q[j] = x;
            seg.qd[j] = v;
            seg.u[j] = r.at(0.5 * (a + b)).2;
        }
        out.push(seg);
    }
    // Make the chain exactly C¹: each piece starts where the previous one ends.
    for i in 1..out.len() {
        let (q, qd) = out[i - 1].end_state();
        out[i].q = q;
        out[i].qd = qd;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn end(segs: &[Segment]) -> (Config, Config) {
        segs.last().unwrap().end_state()
    }

    #[test]
    fn rest_to_rest_is_bang_bang_in_minimum_time() {
        // 1 m with a = 1, no speed limit: t = 2 s (accelerate 1 s, brake 1 s).
        let from = State {
            q: [0.0; 4],
            qd: [0.0; 4],
        };
        let to = State {
            q: [1.0, 0.0, 0.0, 0.0],
            qd: [0.0; 4],
        };
        let segs = steer(
            &from,
            &to,
            &[1.0, 1.0, 0.0, 0.0],
            &[10.0, 10.0, 0.0, 0.0],
            2,
        )
        .unwrap();
        let total: f64 = segs.iter().map(|s| s.duration).sum();
        assert!((total - 2.0).abs() < 1e-6, "{total}");
        let (q, qd) = end(&segs);
        assert!((q[0] - 1.0).abs() < 1e-9 && qd[0].abs() < 1e-9);
        // With v_max = 0.5: accelerate 0.5 s, cruise 1.5 s, brake 0.5 s = 2.5 s.
        let segs = steer(&from, &to, &[1.0, 1.0, 0.0, 0.0], &[0.5, 0.5, 0.0, 0.0], 2).unwrap();
        let total: f64 = segs.iter().map(|s| s.duration).sum();
        assert!((total - 2.5).abs() < 1e-6, "{total}");
    }

    #[test]
    fn synchronised_coordinates_respect_limits_and_end_exactly() {
        let from = State {
            q: [0.3, 1.0, -2.0, 0.5],
            qd: [0.05, -0.2, 0.1, 0.0],
        };
        let to = State {
            q: [0.2, 1.5, -1.0, -0.5],
            qd: [0.0, 0.1, 0.0, 0.2],
        };
        let (u, v) = ([0.1, 0.3, 0.2, 0.5], [0.1, 0.4, 0.3, 0.6]);
        let segs = steer(&from, &to, &u, &v, 4).unwrap();
        let (q, qd) = end(&segs);
        for j in 0..4 {
            assert!(
                (q[j] - to.q[j]).abs() < 1e-9 && (qd[j] - to.qd[j]).abs() < 1e-9,
                "coordinate {j}"
            );
        }
        assert_eq!(segs[0].q, from.q);
        for (i, s) in segs.iter().enumerate() {
            let (_, qd_end) = s.end_state();
            for j in 0..4 {
                assert!(
                    s.u[j].abs() <= u[j] + 1e-12
                        && qd_end[j].abs() <= v[j] + 1e-9
                        && s.qd[j].abs() <= v[j] + 1e-9
                );
            }
            if i > 0 {
                assert!((s.t0 - segs[i - 1].t1()).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn impossible_targets_are_refused() {
        // A frozen coordinate cannot move.
        let from = State {
            q: [0.0; 4],
            qd: [0.0; 4],
        };
        let to = State {
            q: [1.0, 0.0, 0.0, 0.0],
            qd: [0.0; 4],
        };
        assert!(steer(&from, &to, &[0.0; 4], &[1.0; 4], 1).is_none());
        // An end velocity above the speed limit.
        let fast = State {
            q: [1.0, 0.0, 0.0, 0.0],
            qd: [2.0, 0.0, 0.0, 0.0],
        };
        assert!(steer(&from, &fast, &[1.0; 4], &[1.0; 4], 1).is_none());
    }
}
