//! The boundary function γ(t, s) = Φ(s, τ(t)), Eq. (2) (the paper's Definition 2), with τ
//! piecewise quadratic: the double integrator q̈ = u of Eq. (3) under a constant u per segment.
//!
//! Each segment holds a constant acceleration u, so on [t0, t0 + T]
//! τ(t) = q + q̇ (t − t0) + u (t − t0)²/2. τ is C¹: q and q̇ match at every knot, q̈ jumps
//! (erratum E5), which is why consumers integrate with steps aligned to `knots()`.
//! Before the first segment and after the last the boundary rests (q̇ = 0) at its first / final
//! configuration.

use crate::shapes::{Config, MAX_DOF, ShapeError, ShapeModel};
use nalgebra::Vector2;

/// One quadratic piece of τ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Start time in seconds (plan clock).
    pub t0: f64,
    /// Duration in seconds (> 0).
    pub duration: f64,
    /// Configuration at t0.
    pub q: Config,
    /// Configuration rate at t0.
    pub qd: Config,
    /// Constant acceleration over the segment.
    pub u: Config,
}

impl Segment {
    /// End time.
    pub fn t1(&self) -> f64 {
        self.t0 + self.duration
    }

    /// (τ, τ̇) at `dt` seconds after the segment start (not clamped).
    pub fn state_after(&self, dt: f64) -> (Config, Config) {
        let mut q = [0.0; MAX_DOF];
        let mut qd = [0.0; MAX_DOF];
        for j in 0..MAX_DOF {
            q[j] = self.q[j] + dt * (self.qd[j] + 0.5 * dt * self.u[j]);
            qd[j] = self.qd[j] + dt * self.u[j];
        }
        (q, qd)
    }

    /// (τ, τ̇) at the segment's end.
    pub fn end_state(&self) -> (Config, Config) {
        self.state_after(self.duration)
    }
}

/// Why a list of segments is not a valid boundary.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoundaryError {
    /// No segments at all.
    #[error("a boundary needs at least one segment")]
    Empty,
    /// A time, duration or coefficient is NaN or infinite, or a duration is not positive.
    #[error("segment {segment}: {what}")]
    BadSegment {
        /// Segment index.
        segment: usize,
        /// What is wrong.
        what: String,
    },
    /// τ leaves the shape's domain inside a segment.
    #[error("segment {segment}: at t = {t:.6} s the configuration is invalid: {reason}")]
    Shape {
        /// Segment index.
        segment: usize,
        /// Time where it happens.
        t: f64,
        /// The shape's complaint.
        reason: ShapeError,
    },
    /// Segment `knot` does not start where segment `knot − 1` ends.
    #[error("knot {knot} (between segments {} and {knot}): {what}", knot - 1)]
    Discontinuous {
        /// Index of the later segment.
        knot: usize,
        /// Which quantity breaks and by how much.
        what: String,
    },
}

/// γ and its derivatives at one (t, s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundaryEval {
    /// γ(t, s).
    pub p: Vector2<f64>,
    /// γ_s.
    pub ds: Vector2<f64>,
    /// γ_ss.
    pub dss: Vector2<f64>,
    /// γ_t = Φ_q · τ̇.
    pub dt: Vector2<f64>,
    /// γ_st = Φ_sq · τ̇.
    pub dst: Vector2<f64>,
}

/// A validated boundary function.
#[derive(Debug, Clone, PartialEq)]
pub struct Boundary {
    model: ShapeModel,
    segments: Vec<Segment>,
}

/// Relative tolerance of the C¹ check at knots and of time contiguity.
const KNOT_TOLERANCE: f64 = 1e-9;

impl Boundary {
    /// The shape `q` held still from t = 0 for `duration` s (a region at rest, as a start or a
    /// goal is).
    pub fn still(model: ShapeModel, q: [f64; 4], duration: f64) -> Result<Self, BoundaryError> {
        Boundary::new(
            model,
            vec![Segment {
                t0: 0.0,
                duration,
                q,
                qd: [0.0; 4],
                u: [0.0; 4],
            }],
        )
    }

    /// Checks the segments (finite, positive durations, contiguous, C¹ at every knot, τ inside
    /// the shape's domain throughout) and builds the boundary.
    pub fn new(model: ShapeModel, segments: Vec<Segment>) -> Result<Self, BoundaryError> {
        model.check_model().map_err(|reason| BoundaryError::Shape {
            segment: 0,
            t: 0.0,
            reason,
        })?;
        if segments.is_empty() {
            return Err(BoundaryError::Empty);
        }
        let dof = model.dof();
        for (i, seg) in segments.iter().enumerate() {
            let coeffs = seg.q[..dof]
                .iter()
                .chain(&seg.qd[..dof])
                .chain(&seg.u[..dof]);
            if !(seg.t0.is_finite() && seg.duration.is_finite())
                || coeffs.clone().any(|x| !x.is_finite())
            {
                return Err(BoundaryError::BadSegment {
                    segment: i,
                    what: "non-finite value".into(),
                });
            }
            if seg.duration <= 0.0 {
                return Err(BoundaryError::BadSegment {
                    segment: i,
                    what: format!("duration {} must be positive", seg.duration),
                });
            }
            if [seg.q, seg.qd, seg.u]
                .iter()
                .any(|v| v[dof..].iter().any(|&x| x != 0.0))
            {
                return Err(BoundaryError::BadSegment {
                    segment: i,
                    what: format!("entries past the model's {dof} parameters must be zero"),
                });
            }
            check_domain(&model, i, seg)?;
            if i > 0 {
                check_knot(i, &segments[i - 1], seg, dof)?;
            }
        }
        Ok(Boundary { model, segments })
    }

    /// The shape model.
    pub fn model(&self) -> &ShapeModel {
        &self.model
    }

    /// The segments, in time order.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Start of the first segment.
    pub fn t_start(&self) -> f64 {
        self.segments[0].t0
    }

    /// End of the last segment.
    pub fn t_end(&self) -> f64 {
        self.segments[self.segments.len() - 1].t1()
    }

    /// Every knot time: the start, each segment boundary and the end.
    pub fn knots(&self) -> impl Iterator<Item = f64> + '_ {
        std::iter::once(self.t_start()).chain(self.segments.iter().map(Segment::t1))
    }

    /// Index of the segment that holds `t` (t0 ≤ t < t1); `None` outside the plan.
    pub fn segment_index(&self, t: f64) -> Option<usize> {
        if t < self.t_start() || t > self.t_end() {
            return None;
        }
        Some(
            self.segments
                .partition_point(|seg| seg.t0 <= t)
                .saturating_sub(1),
        )
    }

    /// (τ(t), τ̇(t)); at rest at the first / final configuration outside the plan.
    pub fn state(&self, t: f64) -> (Config, Config) {
        match self.segment_index(t) {
            Some(i) => self.segments[i].state_after(t - self.segments[i].t0),
            None if t < self.t_start() => (self.segments[0].q, [0.0; MAX_DOF]),
            None => (
                self.segments[self.segments.len() - 1].end_state().0,
                [0.0; MAX_DOF],
            ),
        }
    }

    /// γ, γ_s, γ_ss, γ_t and γ_st at (t, s); s may be any real (the curve is 1-periodic).
    pub fn eval(&self, t: f64, s: f64) -> BoundaryEval {
        let (q, qd) = self.state(t);
        let e = self.model.eval_unchecked(s - s.floor(), &q);
        let mut dt = Vector2::zeros();
        let mut dst = Vector2::zeros();
        let dof = self.model.dof();
        for ((dq, dsdq), rate) in e.dq.iter().zip(&e.dsdq).zip(&qd).take(dof) {
            dt += dq * *rate;
            dst += dsdq * *rate;
        }
        BoundaryEval {
            p: e.p,
            ds: e.ds,
            dss: e.dss,
            dt,
            dst,
        }
    }

    /// γ(t, s) alone.
    pub fn point(&self, t: f64, s: f64) -> Vector2<f64> {
        let (q, _) = self.state(t);
        self.model.point(s - s.floor(), &q)
    }

    /// The configuration at t.
    pub fn config(&self, t: f64) -> Config {
        self.state(t).0
    }
}

/// τ stays in the shape's domain over the whole segment. The domain is a box per coordinate
/// (a > 0, |q0| ≤ 4), so it suffices to check the configuration at both ends and at each
/// coordinate's vertex time, where that coordinate reaches its extreme.
fn check_domain(model: &ShapeModel, index: usize, seg: &Segment) -> Result<(), BoundaryError> {
    let vertices = (0..model.dof()).filter_map(|j| {
        let tv = -seg.qd[j] / seg.u[j];
        (seg.u[j] != 0.0 && tv > 0.0 && tv < seg.duration).then_some(tv)
    });
    for dt in [0.0, seg.duration].into_iter().chain(vertices) {
        let (q, _) = seg.state_after(dt);
        model.check(&q).map_err(|reason| BoundaryError::Shape {
            segment: index,
            t: seg.t0 + dt,
            reason,
        })?;
    }
    Ok(())
}

fn check_knot(
    knot: usize,
    prev: &Segment,
    next: &Segment,
    dof: usize,
) -> Result<(), BoundaryError> {
    let near = |a: f64, b: f64| (a - b).abs() <= KNOT_TOLERANCE * (1.0 + a.abs().max(b.abs()));
    if !near(prev.t1(), next.t0) {
        return Err(BoundaryError::Discontinuous {
            knot,
            what: format!(
                "segment {} ends at t = {} but segment {knot} starts at t = {}",
                knot - 1,
                prev.t1(),
                next.t0
            ),
        });
    }
    let (q_end, qd_end) = prev.end_state();
    for j in 0..dof {
        for (name, left, right) in [("q", q_end[j], next.q[j]), ("qd", qd_end[j], next.qd[j])] {
            if !near(left, right) {
                return Err(BoundaryError::Discontinuous {
                    knot,
                    what: format!(
                        "{name}[{j}] is {left} at the end of segment {} but {right} at the start of segment {knot}",
                        knot - 1
                    ),
                });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(t0: f64, duration: f64, q: [f64; 3], qd: [f64; 3], u: [f64; 3]) -> Segment {
        Segment {
            t0,
            duration,
            q: [q[0], q[1], q[2], 0.0],
            qd: [qd[0], qd[1], qd[2], 0.0],
            u: [u[0], u[1], u[2], 0.0],
        }
    }

    fn model() -> ShapeModel {
        ShapeModel::ConstantAreaEllipse { area: 0.2 }
    }

    fn two_segments() -> Vec<Segment> {
        let a = seg(
            0.0,
            2.0,
            [0.3, 0.0, 0.0],
            [0.0, 0.1, 0.0],
            [0.01, 0.0, 0.05],
        );
        let (q, qd) = a.end_state();
        vec![
            a,
            Segment {
                t0: 2.0,
                duration: 3.0,
                q,
                qd,
                u: [-0.01, 0.02, 0.0, 0.0],
            },
        ]
    }

    #[test]
    fn gamma_t_matches_time_differences() {
        let b = Boundary::new(model(), two_segments()).unwrap();
        let h = 1e-6;
        for &t in &[0.3, 1.7, 2.5, 4.9] {
            for i in 0..10 {
                let s = i as f64 / 10.0 + 0.05;
                let e = b.eval(t, s);
                let fd = (b.point(t + h, s) - b.point(t - h, s)) / (2.0 * h);
                assert!((e.dt - fd).norm() < 1e-8, "γ_t at t={t}, s={s}");
                let fd_s = (b.eval(t + h, s).ds - b.eval(t - h, s).ds) / (2.0 * h);
                assert!((e.dst - fd_s).norm() < 1e-7, "γ_st at t={t}, s={s}");
            }
        }
    }

    #[test]
    fn rests_outside_the_plan() {
        let b = Boundary::new(model(), two_segments()).unwrap();
        let (q_end, _) = b.segments()[1].end_state();
        assert_eq!(b.state(-1.0), (b.segments()[0].q, [0.0; MAX_DOF]));
        assert_eq!(b.state(99.0), (q_end, [0.0; MAX_DOF]));
        assert_eq!(b.eval(99.0, 0.3).dt, Vector2::zeros());
        assert_eq!(b.segment_index(2.0), Some(1));
        assert_eq!(b.segment_index(5.0), Some(1));
        assert_eq!(b.knots().collect::<Vec<_>>(), vec![0.0, 2.0, 5.0]);
    }

    #[test]
    fn broken_knots_are_rejected_with_their_index() {
        let mut segs = two_segments();
        segs.push(seg(5.0, 1.0, [0.0, 0.0, 0.0], [0.0; 3], [0.0; 3]));
        let (q, qd) = segs[1].end_state();
        segs[2].q = q;
        segs[2].qd = qd;
        assert!(Boundary::new(model(), segs.clone()).is_ok());
        let mut bad_q = segs.clone();
        bad_q[2].q[1] += 1e-3;
        assert!(matches!(
            Boundary::new(model(), bad_q),
            Err(BoundaryError::Discontinuous { knot: 2, .. })
        ));
        let mut bad_qd = segs.clone();
        bad_qd[1].qd[2] += 1e-3;
        assert!(matches!(
            Boundary::new(model(), bad_qd),
            Err(BoundaryError::Discontinuous { knot: 1, .. })
        ));
        let mut gap = segs;
        gap[2].t0 = 5.5;
        assert!(matches!(
            Boundary::new(model(), gap),
            Err(BoundaryError::Discontinuous { knot: 2, .. })
        ));
    }

    #[test]
    fn domain_is_checked_inside_segments() {
        // a starts and ends positive but dips to −0.1 at t = 2 (vertex of the parabola).
        let s = seg(0.0, 4.0, [0.3, 0.0, 0.0], [-0.4, 0.0, 0.0], [0.2, 0.0, 0.0]);
        match Boundary::new(model(), vec![s]) {
            Err(BoundaryError::Shape {
                segment: 0,
                t,
                reason: ShapeError::NonPositiveAxis { .. },
            }) => {
                assert!((t - 2.0).abs() < 1e-12)
            }
            other => panic!("expected a domain error, got {other:?}"),
        }
        let z = seg(0.0, 0.0, [0.3, 0.0, 0.0], [0.0; 3], [0.0; 3]);
        assert!(matches!(
            Boundary::new(model(), vec![z]),
            Err(BoundaryError::BadSegment { .. })
        ));
        assert_eq!(Boundary::new(model(), vec![]), Err(BoundaryError::Empty));
    }
}
