//! The tightest turn the robots can follow, and the forms of the region that leaves.
//!
//! A differential-drive robot at speed v on a curve of radius R drives its outer wheel at
//! v (1 + L/(2R)) (wheels L apart), which must stay within its top speed V: R ≥ L v / (2 (V − v)).
//! `[safety] min_turn_radius = "robots"` asks for that radius at the robots' circulation speed;
//! the boundary's smallest radius of curvature is then kept at least that everywhere.
//!
//! The limit cuts the forms a region may take down to those that turn no tighter: for the
//! ellipses a range of the axis a, for the crooked egg a window of q0 between two of its pointed
//! forms (q0 = ±1, ±3, where the pole's radius of curvature is 0). q0 cannot jump such a form, so
//! the egg keeps the window its start lies in. `narrow` cuts the scenario's bounds to what is
//! left, which saves the search from sampling forms the validity check would refuse.

use crate::scenario::Robots;
use region::shapes::{Config, ShapeModel};
use serde::Deserialize;
use std::f64::consts::PI;

/// `[safety] min_turn_radius`: a radius (m), or `"robots"` for the robots' own limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TurnRadius {
    /// A radius in metres (0: no limit).
    Metres(f64),
    /// L v / (2 (V − v)) of the `[robots]` section.
    Robots,
}

impl Default for TurnRadius {
    fn default() -> Self {
        TurnRadius::Metres(0.0)
    }
}

impl TurnRadius {
    /// The radius in metres for these robots (infinite when they are asked to run at their top
    /// speed: no turn at all is left to them).
    pub fn metres(self, robots: &Robots) -> f64 {
        match self {
            TurnRadius::Metres(r) => r,
            TurnRadius::Robots => {
                robot_turn_radius(robots.wheel_base, robots.top_speed, robots.speed)
            }
        }
    }
}

impl<'de> Deserialize<'de> for TurnRadius {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Metres(f64),
            Name(String),
        }
        match Raw::deserialize(d)
            .map_err(|_| serde::de::Error::custom("expected a radius in metres or \"robots\""))?
        {
            Raw::Metres(r) => Ok(TurnRadius::Metres(r)),
            Raw::Name(n) if n == "robots" => Ok(TurnRadius::Robots),
            Raw::Name(n) => Err(serde::de::Error::custom(format!(
                "unknown min_turn_radius `{n}`: expected a radius in metres or \"robots\""
            ))),
        }
    }
}

/// R = L v / (2 (V − v)): the tightest turn at speed `v` of wheels `wheel_base` apart that reach
/// `top_speed`.
pub fn robot_turn_radius(wheel_base: f64, top_speed: f64, v: f64) -> f64 {
    if v >= top_speed {
        f64::INFINITY
    } else {
        wheel_base * v / (2.0 * (top_speed - v))
    }
}

/// The parameter bounds cut to the forms whose radius of curvature is at least `radius`, around
/// the form of `start` (which must be one of them). Only the form parameters change; an error
/// says why nothing is left.
pub fn narrow(
    model: &ShapeModel,
    lower: &Config,
    upper: &Config,
    start: &Config,
    radius: f64,
) -> Result<(Config, Config), String> {
    let (mut lo, mut hi) = (*lower, *upper);
    if radius <= 0.0 {
        return Ok((lo, hi));
    }
    let at_start = model.curvature_radius(start);
    if at_start < radius {
        return Err(format!(
            "the start's boundary turns with a radius of {at_start:.4} m, below min_turn_radius = {radius:.4} m"
        ));
    }
    match *model {
        ShapeModel::ConstantAreaEllipse { area } | ShapeModel::RotatedEllipse { area } => {
            // a ≥ b: b²/a = A²/(π² a³) ≥ R; a ≤ b: a²/b = π a³/A ≥ R.
            lo[0] = lo[0].max((radius * area / PI).cbrt());
            hi[0] = hi[0].min((area * area / (PI * PI * radius)).cbrt());
        }
        ShapeModel::Ellipse => {
            // min²/max ≥ R needs min ≥ R, and max ≤ min²/R ≤ (the other's upper bound)²/R.
            let (ua, ub) = (hi[0], hi[1]);
            lo[0] = lo[0].max(radius);
            lo[1] = lo[1].max(radius);
            hi[0] = hi[0].min(ub * ub / radius);
            hi[1] = hi[1].min(ua * ua / radius);
        }
        ShapeModel::CrookedEgg { .. } => {
            let ok = |q0: f64| {
                let mut q = *start;
                q[0] = q0;
                model.curvature_radius(&q) >= radius
            };
            lo[0] = window_end(ok, start[0], lower[0]);
            hi[0] = window_end(ok, start[0], upper[0]);
        }
    }
    if (0..model.dof()).any(|j| lo[j] > hi[j]) {
        return Err(format!(
            "no form within [shape] bounds turns with a radius of min_turn_radius = {radius:.4} m or more"
        ));
    }
    Ok((lo, hi))
}

/// How far from `from` (where `ok` holds) towards `limit` `ok` keeps holding: steps of 0.02 in
/// q0, then bisection to 1e-9 on the last step. Between two pointed forms the egg's smallest
/// radius of curvature rises to one maximum and falls again, so a step finds the only way out.
fn window_end(ok: impl Fn(f64) -> bool, from: f64, limit: f64) -> f64 {
    const STEP: f64 = 0.02;
    let dir = if limit >= from { 1.0 } else { -1.0 };
    let mut good = from;
    loop {
        let next = if ((limit - good) * dir) <= STEP {
            limit
        } else {
            good + dir * STEP
        };
        if !ok(next) {
            let mut bad = next;
            while (bad - good).abs() > 1e-9 {
                let mid = 0.5 * (good + bad);
                if ok(mid) {
                    good = mid;
                } else {
                    bad = mid;
                }
            }
            return good;
        }
        if next == limit {
            return limit;
        }
        good = next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The formula against the outer wheel's speed: at R = L v / (2 (V − v)) it is exactly V.
    #[test]
    fn the_robots_radius_puts_the_outer_wheel_at_top_speed() {
        let (l, top, v) = (0.053, 0.1288, 0.06);
        let r = robot_turn_radius(l, top, v);
        assert!((v * (1.0 + l / (2.0 * r)) - top).abs() < 1e-12);
        assert!((r - 0.02309).abs() < 1e-4, "{r}");
        assert_eq!(robot_turn_radius(l, top, top), f64::INFINITY);
    }

    /// Every form inside the narrowed bounds turns no tighter than the limit; just outside, the
    /// ellipses and the egg do (checked by sampling the model's own curvature).
    #[test]
    fn narrowed_bounds_hold_exactly_the_forms_that_keep_the_radius() {
        let radius = 0.03;
        let cases = [
            (
                ShapeModel::RotatedEllipse { area: 0.06 },
                [0.05, 0.5, 0.5, -6.3],
                [0.32, 0.5, 0.5, 6.3],
                [0.138, 0.5, 0.5, 0.0],
            ),
            (
                ShapeModel::ConstantAreaEllipse { area: 0.06 },
                [0.05, 0.5, 0.5, 0.0],
                [0.4, 0.5, 0.5, 0.0],
                [0.138, 0.5, 0.5, 0.0],
            ),
            (
                ShapeModel::CrookedEgg { area: 0.3 },
                [-4.0, 0.5, 0.5, 0.0],
                [4.0, 0.5, 0.5, 0.0],
                [-2.1, 0.5, 0.5, 0.0],
            ),
        ];
        for (model, lower, upper, start) in cases {
            let (lo, hi) = narrow(&model, &lower, &upper, &start, radius).unwrap();
            assert!(
                lo[0] > lower[0] && hi[0] < upper[0],
                "{model:?}: {lo:?} {hi:?}"
            );
            assert!(lo[0] <= start[0] && start[0] <= hi[0]);
            for i in 0..=200 {
                let mut q = start;
                q[0] = lo[0] + (hi[0] - lo[0]) * i as f64 / 200.0;
                let r = model.curvature_radius(&q);
                assert!(r >= radius * (1.0 - 1e-6), "{model:?} at {q:?}: {r}");
            }
            for outside in [lo[0] - 1e-3, hi[0] + 1e-3] {
                let mut q = start;
                q[0] = outside;
                assert!(
                    model.curvature_radius(&q) < radius,
                    "{model:?} at {outside}"
                );
            }
        }
    }

    /// The egg keeps the window between two pointed forms that its start lies in.
    #[test]
    fn the_egg_keeps_its_window() {
        let model = ShapeModel::CrookedEgg { area: 0.3 };
        let (lower, upper) = ([-4.0, 0.0, 0.0, 0.0], [4.0, 5.0, 5.0, 0.0]);
        let (lo, hi) = narrow(&model, &lower, &upper, &[0.3, 1.0, 1.0, 0.0], 0.02).unwrap();
        assert!(lo[0] > -1.0 && hi[0] < 1.0, "{lo:?} {hi:?}");
        assert_eq!((lo[1], hi[1]), (0.0, 5.0));
    }

    /// A start that turns too tightly, or a limit no form meets, is refused with the reason.
    #[test]
    fn impossible_limits_are_refused() {
        let model = ShapeModel::RotatedEllipse { area: 0.06 };
        let (lower, upper) = ([0.09, 0.0, 0.0, -6.3], [0.32, 1.0, 1.0, 6.3]);
        let thin = [0.3, 0.5, 0.5, 0.0];
        let e = narrow(&model, &lower, &upper, &thin, 0.03).unwrap_err();
        assert!(e.contains("start"), "{e}");
        let e = narrow(&model, &lower, &upper, &[0.138, 0.5, 0.5, 0.0], 0.2).unwrap_err();
        assert!(e.contains("min_turn_radius"), "{e}");
        let unlimited = narrow(&model, &lower, &upper, &thin, 0.0).unwrap();
        assert_eq!(unlimited, (lower, upper));
    }
}
