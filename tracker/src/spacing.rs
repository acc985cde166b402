//! Placing N robots on the boundary and keeping them spaced.
//!
//! - Constant speed (the paper): every robot runs eq. (5) at speed v from a start at equal
//!   arc-length spacing on γ(t0, ·). Spacing then breathes: robots bunch where the tangent is
//!   parallel to the boundary's motion (paper §V-A).
//! - Even spacing (beyond the paper, the default): robot i keeps the perimeter fraction
//!   i/N + Λ(t), the fleet circulating at v relative to the boundary's arc-length-preserving
//!   motion ([`crate::even`]). Speeds vary and must stay inside the robots' limits, which the
//!   planner bounds when it plans for even spacing.
//! - Open spacing: even spacing in the weighted length of the plan's guard profile — equal arc
//!   length where no wall guards the boundary, k × v through where one does.

use crate::desired::Desired;
use crate::even::{EvenTrajectory, Offset, Phase};
use crate::trajectory::{Trajectory, TrajectoryError};
use region::Boundary;
use region::arclength::ArcLength;
use region::guard::GuardProfile;
use std::sync::Arc;

/// How the fleet moves along the boundary.
#[derive(Debug, Clone, PartialEq)]
pub enum SpacingMode {
    /// Every robot at constant speed v (eq. 5).
    ConstantSpeed,
    /// Equal arc-length spacing at all times; every speed must stay in [min_speed, max_speed].
    EvenSpacing {
        /// Lowest admissible speed (m/s).
        min_speed: f64,
        /// Highest admissible speed (m/s).
        max_speed: f64,
    },
    /// Even spacing in the weighted length of a plan's guard profile (crate::even): equal arc
    /// length on open boundary, k × v where a wall guards it; the same speed range applies.
    Open {
        /// Lowest admissible speed (m/s).
        min_speed: f64,
        /// Highest admissible speed (m/s).
        max_speed: f64,
        /// The plan's guard profile.
        guard: Arc<GuardProfile>,
    },
}

/// Why a fleet's trajectories cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpacingError {
    /// No robots.
    #[error("the fleet needs at least one robot")]
    NoRobots,
    /// A robot's trajectory failed.
    #[error("robot {robot}: {reason}")]
    Trajectory {
        /// Robot index.
        robot: usize,
        /// Why.
        reason: TrajectoryError,
    },
    /// Even spacing needs a speed outside the admissible range.
    #[error(
        "even spacing needs robot {robot} to move at {speed:.4} m/s at t = {t:.3} s, outside [{min_speed:.4}, {max_speed:.4}] m/s"
    )]
    SpeedOutOfRange {
        /// Robot index.
        robot: usize,
        /// Time.
        t: f64,
        /// Needed speed.
        speed: f64,
        /// Admissible minimum.
        min_speed: f64,
        /// Admissible maximum.
        max_speed: f64,
    },
}

/// Seconds between the samples at which even spacing's speeds are checked (every knot too).
pub const SPEED_CHECK_DT: f64 = 0.05;

/// Start parameters of `n` robots at equal arc-length spacing on γ(t0, ·), robot 0 at `s_first`.
/// Returned unwrapped and increasing, in [s_first, s_first + 1).
pub fn equal_arc_starts(boundary: &Boundary, n: usize, s_first: f64) -> Vec<f64> {
    let arc = ArcLength::new(boundary, boundary.t_start());
    let (base, step) = (arc.sigma(s_first), arc.length() / n as f64);
    (0..n)
        .map(|i| {
            if i == 0 {
                s_first
            } else {
                arc.inverse(base + i as f64 * step)
            }
        })
        .collect()
}

/// Trajectories for `n` robots circulating at `v`, robot i starting at perimeter fraction i/N.
pub fn fleet(
    boundary: Arc<Boundary>,
    n: usize,
    v: f64,
    mode: SpacingMode,
) -> Result<Vec<Desired>, SpacingError> {
    if n == 0 {
        return Err(SpacingError::NoRobots);
    }
    match mode {
        SpacingMode::ConstantSpeed => equal_arc_starts(&boundary, n, 0.0)
            .iter()
            .enumerate()
            .map(|(robot, &s0)| {
                Trajectory::constant_speed(boundary.clone(), v, s0)
                    .map(Desired::ConstantSpeed)
                    .map_err(|reason| SpacingError::Trajectory { robot, reason })
            })
            .collect(),
        SpacingMode::EvenSpacing { .. } | SpacingMode::Open { .. } => {
            let (min_speed, max_speed, guard) = match mode {
                SpacingMode::EvenSpacing {
                    min_speed,
                    max_speed,
                } => (min_speed, max_speed, None),
                SpacingMode::Open {
                    min_speed,
                    max_speed,
                    guard,
                } => (min_speed, max_speed, Some(guard)),
                SpacingMode::ConstantSpeed => unreachable!("matched above"),
            };
            if !(v.is_finite() && v > 0.0) {
                return Err(SpacingError::Trajectory {
                    robot: 0,
                    reason: TrajectoryError::BadSpeed(v),
                });
            }
            let phase = Arc::new(Phase::guarded(boundary.clone(), v, guard));
            (0..n)
                .map(|robot| {
                    let traj =
                        EvenTrajectory::new(phase.clone(), Offset::fixed(robot as f64 / n as f64));
                    let (slowest, fastest) = speed_extremes(&traj);
                    for (speed, t) in [slowest, fastest] {
                        if !(min_speed..=max_speed).contains(&speed) {
                            return Err(SpacingError::SpeedOutOfRange {
                                robot,
                                t,
                                speed,
                                min_speed,
                                max_speed,
                            });
                        }
                    }
                    Ok(Desired::Even(traj))
                })
                .collect()
        }
    }
}

/// (slowest, fastest) speed of an even-spacing robot with their times, over the plan (every
/// [`SPEED_CHECK_DT`] and every knot) and one step after it, where it circulates at v.
fn speed_extremes(traj: &EvenTrajectory) -> ((f64, f64), (f64, f64)) {
    let b = traj.boundary();
    let (t0, t1) = (b.t_start(), b.t_end() + SPEED_CHECK_DT);
    let steps = ((t1 - t0) / SPEED_CHECK_DT).ceil() as usize;
    let mut out = ((f64::INFINITY, t0), (0.0, t0));
    for t in (0..=steps)
        .map(|k| (t0 + k as f64 * SPEED_CHECK_DT).min(t1))
        .chain(b.knots())
    {
        let v = traj.sample(t).velocity.norm();
        if v < out.0.0 {
            out.0 = (v, t);
        }
        if v > out.1.0 {
            out.1 = (v, t);
        }
    }
    out
}

/// Spacing and speed statistics of a fleet over a time window.
#[derive(Debug, Clone, PartialEq)]
pub struct SpacingReport {
    /// Largest gap between neighbours, as a fraction of L(t)/N, over all sampled times.
    pub largest_gap: f64,
    /// Time average of the largest gap (fraction of L(t)/N).
    pub mean_largest_gap: f64,
    /// Smallest gap (fraction of L(t)/N): robots bunching shows here.
    pub smallest_gap: f64,
    /// Mean over times and pairs of |gap / (L/N) − 1|.
    pub mean_gap_deviation: f64,
    /// Per robot: (lowest, highest) speed |Ṡ_i| seen.
    pub speed_range: Vec<(f64, f64)>,
    /// Number of sampled times.
    pub samples: usize,
}

/// Samples the fleet every `dt` seconds over [t_from, t_to].
pub fn spacing_report(fleet: &[Desired], t_from: f64, t_to: f64, dt: f64) -> SpacingReport {
    let n = fleet.len();
    let boundary = fleet[0].boundary();
    let steps = ((t_to - t_from) / dt).ceil().max(0.0) as usize;
    let mut report = SpacingReport {
        largest_gap: 0.0,
        mean_largest_gap: 0.0,
        smallest_gap: f64::INFINITY,
        mean_gap_deviation: 0.0,
        speed_range: vec![(f64::INFINITY, 0.0); n],
        samples: steps + 1,
    };
    let mut positions = vec![0.0; n];
    for k in 0..=steps {
        let t = (t_from + k as f64 * dt).min(t_to);
        let arc = ArcLength::new(boundary, t);
        let length = arc.length();
        for (i, traj) in fleet.iter().enumerate() {
            let smp = traj.sample(t);
            let speed = smp.velocity.norm();
            let range = &mut report.speed_range[i];
            *range = (range.0.min(speed), range.1.max(speed));
            positions[i] = arc.sigma(smp.s - smp.s.floor());
        }
        positions.sort_by(f64::total_cmp);
        let ideal = length / n as f64;
        let mut largest: f64 = 0.0;
        for i in 0..n {
            let gap = if i + 1 < n {
                positions[i + 1] - positions[i]
            } else {
                positions[0] + length - positions[i]
            };
            let ratio = gap / ideal;
            largest = largest.max(ratio);
            report.smallest_gap = report.smallest_gap.min(ratio);
            report.mean_gap_deviation += (ratio - 1.0).abs();
        }
        report.largest_gap = report.largest_gap.max(largest);
        report.mean_largest_gap += largest;
    }
    report.mean_largest_gap /= report.samples as f64;
    report.mean_gap_deviation /= (report.samples * n) as f64;
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::*;
    use region::ShapeModel;

    #[test]
    fn starts_are_equally_spaced_in_arc_length_not_in_s() {
        let b = single(
            ShapeModel::Ellipse,
            1.0,
            &[0.5, 0.1, 0.0, 0.0],
            &[0.0; 4],
            &[0.0; 4],
        );
        let starts = equal_arc_starts(&b, 4, 0.0);
        let arc = ArcLength::new(&b, 0.0);
        for (i, &s) in starts.iter().enumerate() {
            assert!((arc.sigma(s) - i as f64 * arc.length() / 4.0).abs() < 1e-12);
        }
        // By symmetry the quarter-arc points of an ellipse are the axis ends, s = i/4 …
        assert!((starts[1] - 0.25).abs() < 1e-12);
        // … but for 3 robots they are not at s = 1/3, 2/3.
        let three = equal_arc_starts(&b, 3, 0.0);
        assert!((three[1] - 1.0 / 3.0).abs() > 0.01);
    }

    /// Constant speed bunches on a translating ellipse; even spacing keeps gaps at L/N with
    /// speeds that vary, every robot alike.
    #[test]
    fn even_spacing_keeps_equal_gaps_while_constant_speed_bunches() {
        let b = drifting_ellipse();
        let (v, n) = (0.1, 4);
        let constant = fleet(b.clone(), n, v, SpacingMode::ConstantSpeed).unwrap();
        let mode = SpacingMode::EvenSpacing {
            min_speed: 0.01,
            max_speed: 0.2,
        };
        let even = fleet(b.clone(), n, v, mode).unwrap();
        let t_end = b.t_end() + 30.0;
        let rc = spacing_report(&constant, 0.0, t_end, 0.05);
        let re = spacing_report(&even, 0.0, t_end, 0.05);
        assert!(rc.largest_gap > 1.05 && rc.smallest_gap < 0.95, "{rc:?}");
        assert!(
            re.largest_gap - 1.0 < 1e-6 && 1.0 - re.smallest_gap < 1e-6,
            "{re:?}"
        );
        for (lo, hi) in &rc.speed_range {
            assert!((lo - v).abs() < 1e-9 && (hi - v).abs() < 1e-9);
        }
        assert!(
            re.speed_range.iter().all(|(lo, hi)| hi - lo > 1e-3),
            "{re:?}"
        );
        // Same starts as constant speed, and after the plan every robot circulates at v.
        for (c, e) in constant.iter().zip(&even) {
            assert!((c.s0() - e.s0()).abs() < 1e-9);
            assert!((e.sample(b.t_end() + 3.0).velocity.norm() - v).abs() < 1e-6);
        }
    }

    #[test]
    fn even_spacing_reports_impossible_speed_limits() {
        let b = translating_circle(0.3, 0.05, 10.0);
        let mode = SpacingMode::EvenSpacing {
            min_speed: 0.0,
            max_speed: 0.101,
        };
        match fleet(b.clone(), 3, 0.1, mode) {
            Err(SpacingError::SpeedOutOfRange { robot, speed, .. }) => {
                assert_eq!(robot, 0);
                assert!(speed > 0.101 && speed <= 0.15 + 1e-9, "{speed}");
            }
            other => panic!("expected a speed error, got {other:?}"),
        }
        // A translating circle is not deformed: every robot moves at c + v T̂, and the one
        // whose tangent comes to point along the motion (robot 2, within 1.6 s) reaches c + v.
        let wide = SpacingMode::EvenSpacing {
            min_speed: 0.0,
            max_speed: 0.2,
        };
        let fleet = fleet(b, 3, 0.1, wide).unwrap();
        let report = spacing_report(&fleet, 0.0, 10.0, 0.01);
        let fastest = report.speed_range.iter().map(|r| r.1).fold(0.0, f64::max);
        assert!((fastest - 0.15).abs() < 1e-4, "{fastest}");
        let slowest = report.speed_range.iter().map(|r| r.0).fold(1.0, f64::min);
        assert!((slowest - 0.05).abs() < 1e-4, "{slowest}");
    }
}
