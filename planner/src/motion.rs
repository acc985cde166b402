//! What the robots can follow: the bound on a motion's speed that the scenario's spacing mode
//! asks the planner to keep (docs/math.md, "Bounds" and "Even spacing's speed bound").
//!
//! - Constant speed: every robot runs eq. (5) at v, which advances everywhere when the boundary
//!   moves slower than v; the bound is the shape's speed bound on |γ_t| and the limit (1 − ε) v.
//! - Even spacing: a robot at perimeter fraction λ moves at Ṡ = γ_t + T̂ (D + v), D the
//!   tangential speed at which the deforming curve redistributes its arc length
//!   ([`region::shapes::redistribution`]) and v the circulation. |Ṡ| ≤ |γ_t| + |D| + v, so the
//!   bound is speed bound + redistribution bound and the limit (1 − ε) V − v, V the top speed.
//!   The bound holds at every λ, so wherever the robots are.
//!
//! Both bounds are linear in the rates, which steering uses to slow a move down by one factor.

use crate::scenario::Scenario;
use region::shapes::redistribution::Redistribution;
use region::shapes::{Config, ShapeModel};

/// The bound and its limit for one scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionLimit {
    model: ShapeModel,
    /// Even spacing's redistribution table; none for constant speed.
    redistribution: Option<Redistribution>,
    limit: f64,
}

impl MotionLimit {
    /// The scenario's bound (its spacing mode) and limit.
    pub fn new(scenario: &Scenario) -> MotionLimit {
        let model = scenario.shape.model;
        let redistribution = scenario
            .robots
            .spacing
            .shares()
            .then(|| Redistribution::new(&model, &scenario.shape.lower, &scenario.shape.upper));
        MotionLimit {
            model,
            redistribution,
            limit: scenario.speed_limit(),
        }
    }

    /// Upper bound, over every q in [lo, hi] and |q̇_j| ≤ rate_j, of what the robots must add to
    /// their circulation: |γ_t| (constant speed), |γ_t| + |D| (even spacing).
    pub fn bound(&self, lo: &Config, hi: &Config, rate: &Config) -> f64 {
        self.model.speed_bound(lo, hi, rate)
            + self
                .redistribution
                .as_ref()
                .map_or(0.0, |r| r.bound(lo, hi, rate))
    }

    /// The largest value [`MotionLimit::bound`] may take.
    pub fn limit(&self) -> f64 {
        self.limit
    }

    /// Whether a motion over the box at these rates is within the limit.
    pub fn allows(&self, lo: &Config, hi: &Config, rate: &Config) -> bool {
        self.bound(lo, hi, rate) <= self.limit
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::validity::segment_box;
    use crate::verify::robot_speed;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use region::boundary::Segment;
    use std::path::Path;

    fn scenario(model: &str, area: &str, bounds: &str, start: &str) -> Scenario {
        let text = format!(
            "[arena]\nmax = [3.0, 3.0]\n[shape]\nmodel = \"{model}\"\n{area}bounds = {{ {bounds} }}\n\
             [start]\nq = {start}\n[goal]\ncenter = [2.0, 2.0]\ntolerance = 0.05\n\
             [dynamics]\nu_max = [0.1, 0.1, 0.1, 0.1]\nv_max = [0.1, 0.1, 0.1, 0.1]\n\
             [robots]\ncount = 4\nspeed = 0.05\n"
        );
        let text = if model == "crooked-egg" || model == "constant-area-ellipse" {
            text.replace("u_max = [0.1, 0.1, 0.1, 0.1]", "u_max = [0.1, 0.1, 0.1]")
                .replace("v_max = [0.1, 0.1, 0.1, 0.1]", "v_max = [0.1, 0.1, 0.1]")
        } else {
            text
        };
        Scenario::parse(&text, Path::new("test.toml")).unwrap()
    }

    /// On random segments of every model, the fastest robot measured by finite differences of
    /// their positions (verify's independent code) never exceeds v + the bound over the
    /// segment's box and rates — and the bound is not far above it.
    #[test]
    fn even_bound_holds_against_finite_differences_on_random_segments() {
        let cases = [
            scenario(
                "ellipse",
                "",
                "a = [0.1, 0.5], b = [0.1, 0.5]",
                "[0.3, 0.2, 1.0, 1.0]",
            ),
            scenario(
                "constant-area-ellipse",
                "area = 0.1\n",
                "a = [0.1, 0.6]",
                "[0.2, 1.0, 1.0]",
            ),
            scenario(
                "rotated-ellipse",
                "area = 0.1\n",
                "a = [0.1, 0.6], phi = [-7.0, 7.0]",
                "[0.2, 1.0, 1.0, 0.0]",
            ),
            scenario(
                "crooked-egg",
                "area = 0.1\n",
                "q0 = [-4.0, 4.0]",
                "[0.5, 1.0, 1.0]",
            ),
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for sc in &cases {
            let limit = MotionLimit::new(sc);
            let model = sc.shape.model;
            let dof = model.dof();
            let mut worst: f64 = 0.0;
            for _ in 0..12 {
                let mut seg = Segment {
                    t0: 0.0,
                    duration: rng.random_range(0.5..2.0),
                    q: sc.start,
                    qd: [0.0; 4],
                    u: [0.0; 4],
                };
                for j in 0..dof {
                    let (lo, hi) = (sc.shape.lower[j], sc.shape.upper[j]);
                    let span = (hi - lo).min(4.0);
                    let mid = lo + span * rng.random_range(0.3..0.7);
                    seg.q[j] = if j == 0 { mid } else { sc.start[j] };
                    seg.qd[j] = rng.random_range(-0.05..0.05);
                    seg.u[j] = rng.random_range(-0.02..0.02);
                }
                let (lo, hi) = segment_box(&seg, dof);
                if (0..dof).any(|j| lo[j] < sc.shape.lower[j] || hi[j] > sc.shape.upper[j]) {
                    continue;
                }
                let (_, qd_end) = seg.end_state();
                let mut rate = [0.0; 4];
                for j in 0..dof {
                    rate[j] = seg.qd[j].abs().max(qd_end[j].abs());
                }
                let allowed = sc.robots.speed + limit.bound(&lo, &hi, &rate);
                for k in 0..=8 {
                    let t = seg.duration * k as f64 / 8.0;
                    let fastest =
                        robot_speed::RobotSpeeds::new(&model).largest(&seg, t, sc.robots.speed);
                    assert!(
                        fastest <= allowed * (1.0 + 1e-4),
                        "{}: robot at {fastest} m/s, bound {allowed}",
                        model.name()
                    );
                    worst = worst.max(fastest / allowed);
                }
            }
            // Not vacuous: some sample comes within a factor 2 of the bound.
            assert!(worst > 0.5, "{}: loosest {worst}", model.name());
        }
    }
}
