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

use crate::scenario::{Scenario, Spacing};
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
        let redistribution = (scenario.robots.spacing == Spacing::Even)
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
