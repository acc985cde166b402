//! Even spacing's robot speeds, checked by finite differences of the robots' positions on the
//! boundary, independently of the planner's analytic bound and of the trackers' arc-length
//! tables: each curve γ(t ± h, ·) is a dense polygon, a robot at perimeter fraction λ is the
//! point a fraction λ along the polygon's length, and circulation at v relative to the
//! arc-length-preserving motion moves λ by ±h v / L(t). The central difference of those two
//! points is the robot's velocity (the λ steps' second-order terms are equal and cancel).
//!
//! Open spacing is the same in the guard profile's weighted length: each chord counts its
//! length times the weight w at its middle, a robot is a share of that, and circulation moves
//! the share by ±h v / W(t) (W = L Ω̄, the weighted length) — none of the trackers' spline
//! integrals and inversions.

use crate::outline;
use nalgebra::Vector2;
use region::boundary::Segment;
use region::guard::GuardProfile;
use region::shapes::ShapeModel;

/// Points of the polygon each curve is measured on.
const POINTS: usize = 4096;
/// Robots' perimeter fractions sampled at each time.
const PLACES: usize = 256;

/// A curve at one time as a closed polygon with its cumulative chord lengths, weighted in open
/// spacing.
struct Curve {
    points: Vec<Vector2<f64>>,
    /// cumulative[k] = (weighted) length from point 0 to point k; POINTS + 1 entries (last = L,
    /// or W).
    cumulative: Vec<f64>,
}

impl Curve {
    fn new(
        model: &ShapeModel,
        ring: &[(f64, f64)],
        seg: &Segment,
        t: f64,
        guard: Option<&GuardProfile>,
    ) -> Curve {
        let (q, _) = seg.state_after(t - seg.t0);
        // The same points as model.point(k / POINTS, q), without the trigonometry per point.
        let mut points = Vec::with_capacity(POINTS);
        outline::trace(model, &q, ring, &mut points);
        // The chords first (a loop the compiler vectorises), then their running sum.
        let mut cumulative = vec![0.0; POINTS + 1];
        for (c, w) in cumulative[1..].iter_mut().zip(points.windows(2)) {
            *c = (w[1] - w[0]).norm();
        }
        cumulative[POINTS] = (points[0] - points[POINTS - 1]).norm();
        for k in 1..=POINTS {
            cumulative[k] += cumulative[k - 1];
        }
        if let Some(g) = guard {
            // Each chord weighted at its middle's perimeter fraction.
            let (g, length) = (g.at(t), cumulative[POINTS]);
            let mut weighted = 0.0;
            let mut before = 0.0;
            for k in 1..=POINTS {
                let (a, b) = (before, cumulative[k]);
                before = b;
                weighted += (b - a) * g.weight(0.5 * (a + b) / length);
                cumulative[k] = weighted;
            }
        }
        Curve { points, cumulative }
    }

    fn length(&self) -> f64 {
        self.cumulative[POINTS]
    }

    /// The point a fraction λ (any real, taken modulo 1) along the polygon.
    fn at(&self, lambda: f64) -> Vector2<f64> {
        let target = (lambda - lambda.floor()) * self.length();
        let k = self
            .cumulative
            .partition_point(|&c| c <= target)
            .clamp(1, POINTS)
            - 1;
        let span = self.cumulative[k + 1] - self.cumulative[k];
        let x = if span > 0.0 {
            (target - self.cumulative[k]) / span
        } else {
            0.0
        };
        self.points[k] + (self.points[(k + 1) % POINTS] - self.points[k]) * x
    }
}

/// Robot speeds of one shape model: the polygon's sines and cosines, computed once.
pub struct RobotSpeeds {
    model: ShapeModel,
    ring: Vec<(f64, f64)>,
    guard: Option<GuardProfile>,
}

impl RobotSpeeds {
    /// For curves of `model`, in even spacing.
    pub fn new(model: &ShapeModel) -> RobotSpeeds {
        RobotSpeeds::guarded(model, None)
    }

    /// For curves of `model`, in open spacing by `guard` (even spacing when `None`).
    pub fn guarded(model: &ShapeModel, guard: Option<GuardProfile>) -> RobotSpeeds {
        RobotSpeeds {
            model: *model,
            ring: outline::ring(model, POINTS),
            guard: guard.filter(|g| !g.is_open()),
        }
    }

    /// The largest speed of a robot anywhere on the boundary at time t of segment `seg`,
    /// circulating at `v`: max over λ of |S(t + h, λ + h v/L) − S(t − h, λ − h v/L)| / 2h, with
    /// the difference kept inside the segment (τ̈ jumps at knots).
    pub fn largest(&self, seg: &Segment, t: f64, v: f64) -> f64 {
        let h = (1e-3f64).min(seg.duration / 4.0);
        let (ta, tb) = ((t - h).max(seg.t0), (t + h).min(seg.t0 + seg.duration));
        let curve = |t| Curve::new(&self.model, &self.ring, seg, t, self.guard.as_ref());
        largest(&curve(ta), &curve(tb), tb - ta, v)
    }
}

/// Every STRIDE-th sample time is measured first; the others only where they could hold the
/// fastest robot.
const STRIDE: usize = 8;
/// How much steeper than the steepest coarse difference of its segment the fastest robot's
/// speed may change between two coarse samples.
const SLOPE_SAFETY: f64 = 2.0;

impl RobotSpeeds {
    /// The fastest robot over a plan's `segments`, circulating at `v`, sampled at most `dt`
    /// apart in each segment (its ends included), and when.
    ///
    /// Measuring every sample is most of a plan's verification, and the fastest robot's speed
    /// changes slowly (by the robots' acceleration), so every [`STRIDE`]-th sample of a segment
    /// is measured first. Between two of them the speed can exceed their mean by at most half
    /// the span times its slope, bounded by [`SLOPE_SAFETY`] × the steepest coarse difference
    /// in the segment; the samples of a span are measured only if that bound reaches the
    /// fastest speed found so far, spans with the highest bounds first. The result is the
    /// dense pass's (`the_coarse_pass_finds_the_dense_maximum` compares them).
    pub fn fastest(&self, segments: &[Segment], v: f64, dt: f64) -> (f64, f64) {
        let mut best = (0.0, segments.first().map_or(0.0, |s| s.t0));
        // (bound, segment, first sample, last sample, samples in the segment)
        let mut spans: Vec<(f64, usize, usize, usize, usize)> = Vec::new();
        for (k, seg) in segments.iter().enumerate() {
            let n = ((seg.duration / dt).ceil() as usize).max(1);
            let time = |i: usize| seg.t0 + seg.duration * i as f64 / n as f64;
            let coarse: Vec<(usize, f64)> = (0..=n)
                .step_by(STRIDE)
                .chain((!n.is_multiple_of(STRIDE)).then_some(n))
                .map(|i| (i, self.largest(seg, time(i), v)))
                .collect();
            for &(i, speed) in &coarse {
                if speed > best.0 {
                    best = (speed, time(i));
                }
            }
            let slope = coarse
                .windows(2)
                .map(|w| (w[1].1 - w[0].1).abs() / (time(w[1].0) - time(w[0].0)))
                .fold(0.0, f64::max);
            for w in coarse.windows(2) {
                let ((i, a), (j, b)) = (w[0], w[1]);
                // Two coarse samples alone say nothing of the slope: such segments are dense.
                let bound = if coarse.len() < 4 {
                    f64::INFINITY
                } else {
                    0.5 * (a + b + SLOPE_SAFETY * slope * (time(j) - time(i)))
                };
                if j > i + 1 {
                    spans.push((bound, k, i, j, n));
                }
            }
        }
        spans.sort_by(|a, b| b.0.total_cmp(&a.0));
        for (bound, k, i, j, n) in spans {
            if bound < best.0 {
                break;
            }
            let seg = &segments[k];
            for m in i + 1..j {
                let t = seg.t0 + seg.duration * m as f64 / n as f64;
                let speed = self.largest(seg, t, v);
                if speed > best.0 {
                    best = (speed, t);
                }
            }
        }
        best
    }

    /// [`RobotSpeeds::fastest`] measuring every sample.
    #[cfg(test)]
    fn fastest_dense(&self, segments: &[Segment], v: f64, dt: f64) -> (f64, f64) {
        let mut best = (0.0, segments.first().map_or(0.0, |s| s.t0));
        for seg in segments {
            let n = ((seg.duration / dt).ceil() as usize).max(1);
            for i in 0..=n {
                let t = seg.t0 + seg.duration * i as f64 / n as f64;
                let speed = self.largest(seg, t, v);
                if speed > best.0 {
                    best = (speed, t);
                }
            }
        }
        best
    }
}

/// The fastest robot between curves `a` and `b`, `span` seconds apart.
fn largest(a: &Curve, b: &Curve, span: f64, v: f64) -> f64 {
    // L (or W) at the midpoint, to O(h²): over a millisecond, far inside the check's 1e-4.
    let length = 0.5 * (a.length() + b.length());
    let step = 0.5 * span * v / length;
    (0..PLACES)
        .map(|k| {
            let lambda = k as f64 / PLACES as f64;
            ((b.at(lambda + step) - a.at(lambda - step)) / span).norm()
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A circle of radius r translating at c: every robot's velocity is c + v T̂, so the fastest
    /// is exactly c + v (where the tangent points along the motion).
    #[test]
    fn translating_circle_closed_form() {
        let model = ShapeModel::Ellipse;
        let seg = Segment {
            t0: 0.0,
            duration: 4.0,
            q: [0.2, 0.2, 0.0, 0.0],
            qd: [0.0, 0.0, 0.03, 0.0],
            u: [0.0; 4],
        };
        let fastest = RobotSpeeds::new(&model).largest(&seg, 2.0, 0.05);
        assert!((fastest - 0.08).abs() < 1e-4, "{fastest}");
    }

    /// Open spacing: the finite differences on weighted polygons against the trackers' own
    /// trajectories (spline integrals, inversion, analytic velocities) at the same 256 shares,
    /// on a rotating, stretching, drifting ellipse under a profile that moves and grows.
    #[test]
    fn open_spacing_speeds_match_the_trackers_trajectories() {
        use region::Boundary;
        use std::sync::Arc;
        use tracker::even::{EvenTrajectory, Offset, Phase};
        let model = ShapeModel::RotatedEllipse { area: 0.06 };
        let seg = Segment {
            t0: 0.0,
            duration: 6.0,
            q: [0.16, 0.4, 0.3, 0.2],
            qd: [0.01, 0.02, 0.01, 0.1],
            u: [0.0, 0.002, 0.0, -0.01],
        };
        let b = Arc::new(Boundary::new(model, vec![seg]).unwrap());
        let (cells, rows) = (32, 13);
        let values = (0..rows * cells)
            .map(|k| {
                let (r, j) = (k / cells, k % cells);
                let d = (j as f64 - 3.0 - 0.8 * r as f64).rem_euclid(cells as f64);
                if d < 12.0 {
                    f64::from(((1.0 - (d - 6.0).abs() / 6.0) * (0.4 + 0.05 * r as f64)) as f32)
                } else {
                    0.0
                }
            })
            .collect();
        let guard = GuardProfile {
            speedup: 1.8,
            t0: 0.0,
            dt: 0.5,
            cells,
            values,
        };
        let v = 0.05;
        let speeds = RobotSpeeds::guarded(&model, Some(guard.clone()));
        let phase = Arc::new(Phase::guarded(b.clone(), v, Some(Arc::new(guard))));
        for t in [0.5, 1.7, 3.05, 4.4, 5.5] {
            let fd = speeds.largest(&seg, t, v);
            let lam_c = phase.at(t).0;
            let exact = (0..PLACES)
                .map(|k| {
                    let share = k as f64 / PLACES as f64 - lam_c;
                    EvenTrajectory::new(phase.clone(), Offset::fixed(share))
                        .sample(t)
                        .velocity
                        .norm()
                })
                .fold(0.0, f64::max);
            assert!(
                (fd - exact).abs() < 1e-4 * exact,
                "t = {t}: finite differences {fd}, trackers {exact}"
            );
        }
    }

    /// Four random C¹ segments of constant accelerations from rest at `centre` to places
    /// within `spread`, or `None` if the form (q₀) leaves centre ± spread.
    fn chain(
        rng: &mut rand_chacha::ChaCha8Rng,
        dof: usize,
        centre: [f64; 4],
        spread: [f64; 4],
    ) -> Option<Vec<Segment>> {
        use rand::RngExt;
        let (mut q, mut qd, mut t0) = (centre, [0.0; 4], 0.0);
        let mut segments = Vec::new();
        for _ in 0..4 {
            let duration = rng.random_range(0.05..3.0);
            let mut u = [0.0; 4];
            for j in 0..dof {
                let target = centre[j] + rng.random_range(-1.0..1.0) * spread[j];
                u[j] = 2.0 * (target - q[j] - qd[j] * duration) / (duration * duration);
            }
            let seg = Segment {
                t0,
                duration,
                q,
                qd,
                u,
            };
            let (lo, hi) = (centre[0] - spread[0], centre[0] + spread[0]);
            if (0..=32).any(|k| {
                let form = seg.state_after(duration * k as f64 / 32.0).0[0];
                !(lo..=hi).contains(&form)
            }) {
                return None;
            }
            (q, qd) = seg.end_state();
            t0 += duration;
            segments.push(seg);
        }
        Some(segments)
    }

    /// The coarse pass against measuring every sample, on random chains of constant
    /// accelerations (C¹, some segments short) of the rotated ellipse, whose form, centre and
    /// angle all move, and of the egg, whose bend sweeps through its window, in even spacing
    /// and under a moving guard profile.
    #[test]
    fn the_coarse_pass_finds_the_dense_maximum() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let models = [
            (
                ShapeModel::RotatedEllipse { area: 0.06 },
                [0.12, 0.5, 0.5, 0.0],
                [0.04, 0.3, 0.3, 2.0],
            ),
            (
                ShapeModel::CrookedEgg { area: 0.06 },
                [0.0, 0.5, 0.5, 0.0],
                [0.8, 0.3, 0.3, 0.0],
            ),
        ];
        let guard = GuardProfile {
            speedup: 1.6,
            t0: 0.0,
            dt: 0.5,
            cells: 16,
            values: (0..16 * 20)
                .map(|k| {
                    f64::from(
                        (0.5 + 0.5 * ((k % 16) as f64 * 0.4 + (k / 16) as f64 * 0.3).sin()) as f32,
                    )
                })
                .collect(),
        };
        // Spinning while drifting at constant rates: the fastest robot peaks inside segments.
        let spinning = (0..4).map(|k| {
            let seg = Segment {
                t0: 0.0,
                duration: 6.0,
                q: [0.14, 0.5, 0.5, 0.3 * k as f64],
                qd: [0.0, 0.02, 0.01 * k as f64, 0.6 + 0.2 * k as f64],
                u: [0.0; 4],
            };
            (ShapeModel::RotatedEllipse { area: 0.06 }, vec![seg])
        });
        let random = models.into_iter().flat_map(|(model, centre, spread)| {
            // Within the form's bounds, as a plan is (a thin ellipse's robots race): a chain
            // that leaves them is drawn again.
            (0..10)
                .map(|_| {
                    loop {
                        if let Some(chain) = chain(&mut rng, model.dof(), centre, spread) {
                            break (model, chain);
                        }
                    }
                })
                .collect::<Vec<_>>()
        });
        let mut refined = 0;
        for (plan, (model, segments)) in spinning.chain(random).enumerate() {
            let speeds = if plan % 2 == 0 {
                RobotSpeeds::new(&model)
            } else {
                RobotSpeeds::guarded(&model, Some(guard.clone()))
            };
            let dt = 0.02;
            let coarse = speeds.fastest(&segments, 0.05, dt);
            let dense = speeds.fastest_dense(&segments, 0.05, dt);
            assert_eq!(coarse.0, dense.0, "{} plan {plan}", model.name());
            // Not always at a coarse sample: the refinement is exercised.
            let seg = segments.iter().rev().find(|s| s.t0 <= dense.1).unwrap();
            let n = ((seg.duration / dt).ceil() as usize).max(1);
            let i = ((dense.1 - seg.t0) / seg.duration * n as f64).round() as usize;
            refined += usize::from(!i.is_multiple_of(STRIDE) && i != n);
        }
        assert!(
            refined >= 3,
            "{refined} of 24 maxima between coarse samples"
        );
    }

    /// A circle growing at ṙ: arc length is redistributed evenly (D = 0 by symmetry), the radial
    /// velocity ṙ is perpendicular to the circulation: speed √(ṙ² + v²).
    #[test]
    fn growing_circle_closed_form() {
        let model = ShapeModel::Ellipse;
        let seg = Segment {
            t0: 0.0,
            duration: 4.0,
            q: [0.2, 0.2, 0.0, 0.0],
            qd: [0.02, 0.02, 0.0, 0.0],
            u: [0.0; 4],
        };
        let fastest = RobotSpeeds::new(&model).largest(&seg, 1.0, 0.05);
        assert!((fastest - 0.02f64.hypot(0.05)).abs() < 1e-4, "{fastest}");
    }
}
