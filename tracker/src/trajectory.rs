//! Robot trajectories S_i(t) = γ(t, s_i(t)) (paper Problem 2, eq. 5), precomputed once per plan.
//!
//! s(t) is integrated with RK4, error-controlled by step doubling (with Richardson extrapolation),
//! and with steps that end exactly on every segment knot, because τ̈ jumps there (erratum E5) and
//! a step straddling a knot loses RK4's order. Where ṡ is large, and in particular where γ_s = 0
//! (crooked egg with c0 or c1 = 0), eq. (5) is singular in t; there the stepper swaps the roles of
//! t and s and integrates dt/ds = 1/ṡ, which is zero rather than infinite at such a point, so the
//! robot passes through it at speed v.
//!
//! Every accepted step is a knot (t, s, ṡ) of a cubic Hermite table; evaluating S_i(t), Ṡ_i(t) is
//! a binary search, one cubic and one evaluation of γ: no allocation. The position is γ at the
//! interpolated s, so it is exactly on the curve; for constant speed, Ṡ = γ_t + γ_s ṡ with ṡ from
//! eq. (5) at that s, so |Ṡ| = v to rounding.
//!
//! After the plan the boundary rests; s(t) is then periodic up to whole laps, so the table holds
//! one lap on the final shape and is extended periodically. Before the plan the robot waits at
//! its start point.

use crate::ode::{self, Infeasibility};
use nalgebra::Vector2;
use region::Boundary;
use std::sync::Arc;

/// Largest time step (s); bounds the Hermite interpolation error between knots.
pub const H_MAX: f64 = 0.1;
/// Largest s-advance of one step.
const DS_MAX: f64 = 0.02;
/// Local error tolerance per step, in s (t-steps) or in seconds (s-steps).
const TOL: f64 = 1e-12;
/// Largest distance (m) between the Hermite interpolant and the integrated solution at the
/// middle of a step; steps shrink until the table meets it.
const INTERP_TOL: f64 = 1e-10;
/// Guard against runaway step counts (a 600 s plan needs ~2·10⁴ steps).
const MAX_STEPS: usize = 50_000_000;

/// One knot of the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Knot {
    /// Time (s).
    pub t: f64,
    /// Curve parameter, unwrapped (increases by 1 per lap).
    pub s: f64,
    /// ds/dt (may be +∞ exactly at a zero-speed point of the parameterisation).
    pub rate: f64,
}

/// The desired state of a robot at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Curve parameter, unwrapped.
    pub s: f64,
    /// Desired position S_i(t).
    pub position: Vector2<f64>,
    /// Desired velocity Ṡ_i(t).
    pub velocity: Vector2<f64>,
}

/// Why a trajectory cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// The speed is not a positive finite number.
    #[error("robot speed {0} must be positive and finite")]
    BadSpeed(f64),
    /// Eq. (5) has no advancing solution.
    #[error("speed {v} m/s is infeasible at t = {t:.4} s, s = {s:.6}: {why}")]
    Infeasible {
        /// Robot speed.
        v: f64,
        /// Time.
        t: f64,
        /// Curve parameter (wrapped to [0, 1)).
        s: f64,
        /// Which condition fails.
        why: Infeasibility,
    },
    /// The integrator could not make progress (should not happen on a valid boundary).
    #[error("integration stalled at t = {t:.6} s, s = {s:.6}")]
    Stalled {
        /// Time.
        t: f64,
        /// Curve parameter.
        s: f64,
    },
}

/// A robot's precomputed trajectory.
#[derive(Debug, Clone)]
pub struct Trajectory {
    boundary: Arc<Boundary>,
    /// The robot's speed: Ṡ comes from eq. (5) at the interpolated s.
    v: f64,
    knots: Vec<Knot>,
    /// Index of the knot at the plan's end; knots from here on are one lap on the final shape.
    plan_end: usize,
}

impl Trajectory {
    /// Integrates eq. (5) for a robot at speed `v` starting at s0 when the plan starts.
    pub fn constant_speed(
        boundary: Arc<Boundary>,
        v: f64,
        s0: f64,
    ) -> Result<Self, TrajectoryError> {
        if !(v.is_finite() && v > 0.0) {
            return Err(TrajectoryError::BadSpeed(v));
        }
        let mut int = Integrator::new(&boundary, v, boundary.t_start(), s0)?;
        let knots: Vec<f64> = boundary.knots().skip(1).collect();
        for t_knot in knots {
            int.advance_to_time(t_knot)?;
        }
        let plan_end = int.knots.len() - 1;
        let s_end = int.s;
        int.advance_to_s(s_end + 1.0)?;
        let knots = int.knots;
        Ok(Trajectory {
            boundary,
            v,
            knots,
            plan_end,
        })
    }

    /// The boundary this trajectory runs on.
    pub fn boundary(&self) -> &Arc<Boundary> {
        &self.boundary
    }

    /// The table.
    pub fn knots(&self) -> &[Knot] {
        &self.knots
    }

    /// Index of the knot at the plan's end.
    pub fn plan_end_index(&self) -> usize {
        self.plan_end
    }

    /// Start parameter s_i(t0).
    pub fn s0(&self) -> f64 {
        self.knots[0].s
    }

    /// Time of one lap on the final shape, after the plan.
    pub fn lap_period(&self) -> f64 {
        self.knots[self.knots.len() - 1].t - self.knots[self.plan_end].t
    }

    /// s_i(t) and ṡ_i(t) from the table (unwrapped s).
    pub fn s_at(&self, t: f64) -> (f64, f64) {
        let first = &self.knots[0];
        if t < first.t {
            return (first.s, 0.0);
        }
        let end = &self.knots[self.plan_end];
        if t <= end.t {
            return hermite(&self.knots[..=self.plan_end], t);
        }
        let period = self.lap_period();
        let laps = ((t - end.t) / period).floor();
        let (s, rate) = hermite(&self.knots[self.plan_end..], t - laps * period);
        (s + laps, rate)
    }

    /// S_i(t) and Ṡ_i(t). Before the plan starts the robot waits at its start point (zero velocity).
    pub fn sample(&self, t: f64) -> Sample {
        let (s, table_rate) = self.s_at(t);
        let e = self.boundary.eval(t, s);
        if t < self.knots[0].t {
            return Sample {
                s,
                position: e.p,
                velocity: Vector2::zeros(),
            };
        }
        let rate = match ode::s_rate(&e, self.v) {
            Ok(r) if r.is_finite() => r,
            // Exactly on a zero-speed point of the parameterisation: take the velocity a hair
            // further along, where eq. (5) is regular (the limit exists).
            Ok(_) => {
                let e2 = self.boundary.eval(t, s + 1e-9);
                let r = ode::s_rate(&e2, self.v).unwrap_or(table_rate);
                return Sample {
                    s,
                    position: e.p,
                    velocity: e2.dt + e2.ds * r,
                };
            }
            Err(_) => table_rate,
        };
        Sample {
            s,
            position: e.p,
            velocity: e.dt + e.ds * rate,
        }
    }
}

/// Cubic Hermite interpolation of s over `knots` at t (knots[0].t ≤ t ≤ last.t). Slopes are
/// limited (Fritsch–Carlson) so s stays monotone even next to an infinite ṡ.
fn hermite(knots: &[Knot], t: f64) -> (f64, f64) {
    let i = knots
        .partition_point(|k| k.t <= t)
        .clamp(1, knots.len() - 1)
        - 1;
    let (k0, k1) = (&knots[i], &knots[i + 1]);
    let h = k1.t - k0.t;
    if h <= 0.0 {
        return (k1.s, k1.rate);
    }
    let delta = (k1.s - k0.s) / h;
    let (mut m0, mut m1) = (k0.rate, k1.rate);
    if delta > 0.0 {
        let (alpha, beta) = ((m0 / delta).min(1e3), (m1 / delta).min(1e3));
        let r2 = alpha * alpha + beta * beta;
        if r2 > 9.0 {
            let tau = 3.0 / r2.sqrt();
            m0 = tau * alpha * delta;
            m1 = tau * beta * delta;
        }
    }
    let x = (t - k0.t) / h;
    let (x2, x3) = (x * x, x * x * x);
    let s = (2.0 * x3 - 3.0 * x2 + 1.0) * k0.s
        + (x3 - 2.0 * x2 + x) * h * m0
        + (-2.0 * x3 + 3.0 * x2) * k1.s
        + (x3 - x2) * h * m1;
    let ds = ((6.0 * x2 - 6.0 * x) * (k0.s - k1.s)) / h
        + (3.0 * x2 - 4.0 * x + 1.0) * m0
        + (3.0 * x2 - 2.0 * x) * m1;
    (s, ds)
}

/// Why one RK4 step could not be taken in the chosen independent variable.
enum StepFailure {
    /// A stage hit γ_s = 0: retry with s as the independent variable.
    Singular,
    /// Eq. (5) has no solution at a stage point.
    Infeasible(f64, f64, Infeasibility),
}

struct Integrator<'a> {
    boundary: &'a Boundary,
    v: f64,
    t: f64,
    s: f64,
    h_try: f64,
    ds_try: f64,
    steps: usize,
    knots: Vec<Knot>,
}

impl<'a> Integrator<'a> {
    fn new(boundary: &'a Boundary, v: f64, t: f64, s: f64) -> Result<Self, TrajectoryError> {
        let mut int = Integrator {
            boundary,
            v,
            t,
            s,
            h_try: H_MAX,
            ds_try: DS_MAX,
            steps: 0,
            knots: Vec::new(),
        };
        let rate = int.rate(t, s).map_err(|f| int.error(f))?;
        int.knots.push(Knot { t, s, rate });
        Ok(int)
    }

    fn error(&self, failure: StepFailure) -> TrajectoryError {
        match failure {
            StepFailure::Infeasible(t, s, why) => TrajectoryError::Infeasible {
                v: self.v,
                t,
                s: s - s.floor(),
                why,
            },
            StepFailure::Singular => TrajectoryError::Stalled {
                t: self.t,
                s: self.s,
            },
        }
    }

    fn rate(&self, t: f64, s: f64) -> Result<f64, StepFailure> {
        ode::s_rate(&self.boundary.eval(t, s), self.v)
            .map_err(|why| StepFailure::Infeasible(t, s, why))
    }

    fn t_per_s(&self, s: f64, t: f64) -> Result<f64, StepFailure> {
        ode::t_per_s(&self.boundary.eval(t, s), self.v)
            .map_err(|why| StepFailure::Infeasible(t, s, why))
    }

    /// One classical RK4 step of ds/dt from (t, s) with the known first stage `k1`.
    fn rk4_t(&self, t: f64, s: f64, k1: f64, h: f64) -> Result<f64, StepFailure> {
        let finite = |r: f64| {
            if r.is_finite() {
                Ok(r)
            } else {
                Err(StepFailure::Singular)
            }
        };
        let k1 = finite(k1)?;
        let k2 = finite(self.rate(t + h / 2.0, s + h * k1 / 2.0)?)?;
        let k3 = finite(self.rate(t + h / 2.0, s + h * k2 / 2.0)?)?;
        let k4 = finite(self.rate(t + h, s + h * k3)?)?;
        Ok(s + h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0)
    }

    /// One classical RK4 step of dt/ds from (s, t).
    fn rk4_s(&self, s: f64, t: f64, d: f64) -> Result<f64, StepFailure> {
        let k1 = self.t_per_s(s, t)?;
        let k2 = self.t_per_s(s + d / 2.0, t + d * k1 / 2.0)?;
        let k3 = self.t_per_s(s + d / 2.0, t + d * k2 / 2.0)?;
        let k4 = self.t_per_s(s + d, t + d * k3)?;
        Ok(t + d * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0)
    }

    /// Step doubling in t: the step's end knot and its error relative to the tolerances
    /// (≤ 1 is acceptable): integration error, and the table's interpolation error at the
    /// half step, whose solution the doubling computes anyway.
    fn double_step_t(&self, k1: f64, h: f64) -> Result<(Knot, f64), StepFailure> {
        let full = self.rk4_t(self.t, self.s, k1, h)?;
        let half = self.rk4_t(self.t, self.s, k1, h / 2.0)?;
        let mid_rate = self.rate(self.t + h / 2.0, half)?;
        let two = self.rk4_t(self.t + h / 2.0, half, mid_rate, h / 2.0)?;
        let (t, s) = (self.t + h, two + (two - full) / 15.0);
        let end = Knot {
            t,
            s,
            rate: self.rate(t, s)?,
        };
        let start = Knot {
            t: self.t,
            s: self.s,
            rate: k1,
        };
        let err = ((two - full).abs() / 15.0 / TOL).max(self.interpolation_error(
            start,
            end,
            self.t + h / 2.0,
            half,
        ));
        Ok((end, err))
    }

    /// Step doubling in s, like `double_step_t`.
    fn double_step_s(&self, k1: f64, d: f64) -> Result<(Knot, f64), StepFailure> {
        let full = self.rk4_s(self.s, self.t, d)?;
        let half = self.rk4_s(self.s, self.t, d / 2.0)?;
        let two = self.rk4_s(self.s + d / 2.0, half, d / 2.0)?;
        let (t, s) = (two + (two - full) / 15.0, self.s + d);
        let end = Knot {
            t,
            s,
            rate: self.rate(t, s)?,
        };
        let start = Knot {
            t: self.t,
            s: self.s,
            rate: k1,
        };
        let err = ((two - full).abs() / 15.0 / TOL).max(self.interpolation_error(
            start,
            end,
            half,
            self.s + d / 2.0,
        ));
        Ok((end, err))
    }

    /// Distance between the Hermite interpolant over one step and the solution (t_mid, s_mid)
    /// at its middle, relative to `INTERP_TOL`.
    fn interpolation_error(&self, start: Knot, end: Knot, t_mid: f64, s_mid: f64) -> f64 {
        let (s_interp, _) = hermite(&[start, end], t_mid);
        (s_interp - s_mid).abs() * self.boundary.eval(t_mid, s_mid).ds.norm() / INTERP_TOL
    }

    /// Step-size factor for a relative error `err`.
    fn grow(err: f64) -> f64 {
        if err == 0.0 {
            4.0
        } else {
            (0.9 * err.powf(-0.2)).clamp(0.2, 4.0)
        }
    }

    fn accept(&mut self, knot: Knot) -> Result<(), TrajectoryError> {
        self.steps += 1;
        if self.steps > MAX_STEPS || knot.t <= self.t || knot.s < self.s {
            return Err(TrajectoryError::Stalled {
                t: self.t,
                s: self.s,
            });
        }
        self.t = knot.t;
        self.s = knot.s;
        self.knots.push(knot);
        Ok(())
    }

    /// Tries a t-step of at most `h_limit`, shrinking on error. `Ok(false)` asks for an s-step.
    /// `land_at` is the knot that a full-length step reaches exactly.
    fn try_t_step(
        &mut self,
        k1: f64,
        h_limit: f64,
        land_at: Option<f64>,
    ) -> Result<bool, TrajectoryError> {
        let mut h = self.h_try.min(h_limit);
        loop {
            match self.double_step_t(k1, h) {
                Ok((mut knot, err)) if err <= 1.0 => {
                    match if h == h_limit { land_at } else { None } {
                        Some(t_knot) => knot.t = t_knot,
                        None => self.h_try = (h * Self::grow(err)).min(H_MAX),
                    }
                    self.accept(knot)?;
                    return Ok(true);
                }
                Ok((_, err)) => h *= Self::grow(err).min(0.5),
                Err(StepFailure::Singular) => return Ok(false),
                Err(f) => return Err(self.error(f)),
            }
            if h < 1e-13 * (1.0 + self.t.abs()) {
                return Ok(false);
            }
        }
    }

    /// Takes an s-step of at most `ds_limit`; returns the step's end knot without accepting it.
    fn s_step(&mut self, k1: f64, ds_limit: f64) -> Result<Knot, TrajectoryError> {
        let mut d = self.ds_try.min(ds_limit);
        loop {
            let (knot, err) = self.double_step_s(k1, d).map_err(|f| self.error(f))?;
            if err <= 1.0 {
                if d < ds_limit {
                    self.ds_try = (d * Self::grow(err)).min(DS_MAX);
                }
                return Ok(knot);
            }
            d *= Self::grow(err).min(0.5);
            if d < 1e-15 {
                return Err(TrajectoryError::Stalled {
                    t: self.t,
                    s: self.s,
                });
            }
        }
    }

    /// Integrates until t = `t_stop` exactly (a segment knot).
    fn advance_to_time(&mut self, t_stop: f64) -> Result<(), TrajectoryError> {
        while self.t < t_stop {
            let k1 = self.rate(self.t, self.s).map_err(|f| self.error(f))?;
            let h_limit = (t_stop - self.t).min(H_MAX);
            let land_at = (t_stop - self.t <= H_MAX).then_some(t_stop);
            if k1 * self.h_try.min(h_limit) <= DS_MAX && self.try_t_step(k1, h_limit, land_at)? {
                continue;
            }
            // ṡ is large (or infinite): step in s instead, unless that overshoots the knot, in
            // which case a short t-step lands on it.
            let ds_limit = if k1.is_finite() {
                DS_MAX.min(H_MAX * k1)
            } else {
                DS_MAX
            };
            let knot = self.s_step(k1, ds_limit)?;
            if knot.t > t_stop && self.try_t_step(k1, t_stop - self.t, Some(t_stop))? {
                continue;
            }
            self.accept(knot)?;
        }
        Ok(())
    }

    /// Integrates until s = `s_stop` exactly, on a boundary at rest (after the plan).
    fn advance_to_s(&mut self, s_stop: f64) -> Result<(), TrajectoryError> {
        while self.s < s_stop {
            let k1 = self.rate(self.t, self.s).map_err(|f| self.error(f))?;
            let cap = if k1.is_finite() {
                DS_MAX.min(H_MAX * k1)
            } else {
                DS_MAX
            };
            let mut knot = self.s_step(k1, cap.min(s_stop - self.s))?;
            if s_stop - knot.s < 1e-14 {
                knot.s = s_stop;
            }
            self.accept(knot)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
