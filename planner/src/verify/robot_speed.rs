//! Even spacing's robot speeds, checked by finite differences of the robots' positions on the
//! boundary, independently of the planner's analytic bound and of the trackers' arc-length
//! tables: each curve γ(t ± h, ·) is a dense polygon, a robot at perimeter fraction λ is the
//! point a fraction λ along the polygon's length, and circulation at v relative to the
//! arc-length-preserving motion moves λ by ±h v / L(t). The central difference of those two
//! points is the robot's velocity (the λ steps' second-order terms are equal and cancel).

use crate::outline;
use nalgebra::Vector2;
use region::boundary::Segment;
use region::shapes::ShapeModel;

/// Points of the polygon each curve is measured on.
const POINTS: usize = 4096;
/// Robots' perimeter fractions sampled at each time.
const PLACES: usize = 256;

/// A curve at one time as a closed polygon with its cumulative chord lengths.
struct Curve {
    points: Vec<Vector2<f64>>,
    /// cumulative[k] = length from point 0 to point k; POINTS + 1 entries (last = L).
    cumulative: Vec<f64>,
}

impl Curve {
    fn new(model: &ShapeModel, ring: &[(f64, f64)], seg: &Segment, t: f64) -> Curve {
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
}

impl RobotSpeeds {
    /// For curves of `model`.
    pub fn new(model: &ShapeModel) -> RobotSpeeds {
        RobotSpeeds {
            model: *model,
            ring: outline::ring(model, POINTS),
        }
    }

    /// The largest speed of a robot anywhere on the boundary at time t of segment `seg`,
    /// circulating at `v`: max over λ of |S(t + h, λ + h v/L) − S(t − h, λ − h v/L)| / 2h, with
    /// the difference kept inside the segment (τ̈ jumps at knots).
    pub fn largest(&self, seg: &Segment, t: f64, v: f64) -> f64 {
        largest(&self.model, &self.ring, seg, t, v)
    }
}

fn largest(model: &ShapeModel, ring: &[(f64, f64)], seg: &Segment, t: f64, v: f64) -> f64 {
    let h = (1e-3f64).min(seg.duration / 4.0);
    let (ta, tb) = ((t - h).max(seg.t0), (t + h).min(seg.t0 + seg.duration));
    let (a, b) = (
        Curve::new(model, ring, seg, ta),
        Curve::new(model, ring, seg, tb),
    );
    // L at the midpoint, to O(h²): over a millisecond, far inside the check's 1e-4.
    let length = 0.5 * (a.length() + b.length());
    let step = 0.5 * (tb - ta) * v / length;
    (0..PLACES)
        .map(|k| {
            let lambda = k as f64 / PLACES as f64;
            ((b.at(lambda + step) - a.at(lambda - step)) / (tb - ta)).norm()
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
