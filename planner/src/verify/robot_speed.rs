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

impl RobotSpeeds {
    /// The fastest robot over a plan's `segments`, circulating at `v`, sampled at most `dt`
    /// apart in each segment (its ends included), and when.
    pub fn fastest(&self, segments: &[Segment], v: f64, dt: f64) -> (f64, f64) {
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
