//! Following the desired trajectory: eq. (7) tracking input, eq. (12) feedback linearisation
//! to a unicycle command, and e-puck wheel speeds.
//!
//! Eq. (12) controls the point p = r + d (cos θ, sin θ) a distance d ahead of the axle (a
//! differential-drive robot cannot move its axle centre sideways, but p is fully actuated), so
//! eq. (7) is applied to that point: w = Ṡ + k (S − p).

use nalgebra::Vector2;

/// A robot pose in arena metres and radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading θ (rad, counter-clockwise from +x).
    pub theta: f64,
}

impl Pose {
    /// The controlled point d ahead of the axle centre.
    pub fn offset_point(&self, d: f64) -> Vector2<f64> {
        Vector2::new(self.x + d * self.theta.cos(), self.y + d * self.theta.sin())
    }
}

/// Eq. (7): the velocity the controlled point should have, w = Ṡ + k (S − p).
pub fn tracking_input(
    desired: Vector2<f64>,
    desired_velocity: Vector2<f64>,
    point: Vector2<f64>,
    k: f64,
) -> Vector2<f64> {
    desired_velocity + (desired - point) * k
}

/// Eq. (12): (v, ω) that give the offset point velocity `w`:
/// v = w_x cos θ + w_y sin θ, ω = (−w_x sin θ + w_y cos θ)/d.
pub fn unicycle_command(w: Vector2<f64>, theta: f64, d: f64) -> (f64, f64) {
    let (sin, cos) = theta.sin_cos();
    (w.x * cos + w.y * sin, (-w.x * sin + w.y * cos) / d)
}

/// Differential-drive geometry and motor limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiffDrive {
    /// Wheel diameter (m).
    pub wheel_diameter: f64,
    /// Distance between the wheels (m).
    pub axle: f64,
    /// Motor steps per wheel revolution.
    pub steps_per_revolution: f64,
    /// Largest |steps/s| a wheel accepts.
    pub max_steps_per_second: f64,
}

/// The e-puck: 41 mm wheels, 53 mm apart, 1000 steps per turn, ±1000 steps/s (`docs/epuck.md` §3).
pub const EPUCK: DiffDrive = DiffDrive {
    wheel_diameter: 0.041,
    axle: 0.053,
    steps_per_revolution: 1000.0,
    max_steps_per_second: 1000.0,
};

/// Wheel speeds in motor steps per second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelSpeeds {
    /// Left wheel (steps/s).
    pub left: i16,
    /// Right wheel (steps/s).
    pub right: i16,
    /// True when the request exceeded the limit and both wheels were scaled down together.
    pub saturated: bool,
}

impl DiffDrive {
    /// A differential-drive robot whose wheels reach `top_speed` (m/s) at full command, its
    /// wheels `wheel_base` (m) apart, spoken to in the e-puck's units: ±1000 steps/s is full
    /// speed. The e-puck itself is `with_top_speed(π · 0.041, 0.053)`.
    pub fn with_top_speed(top_speed: f64, wheel_base: f64) -> DiffDrive {
        DiffDrive {
            wheel_diameter: top_speed / std::f64::consts::PI,
            axle: wheel_base,
            ..EPUCK
        }
    }

    /// Metres travelled per motor step.
    pub fn metres_per_step(&self) -> f64 {
        std::f64::consts::PI * self.wheel_diameter / self.steps_per_revolution
    }

    /// Top linear speed (m/s).
    pub fn max_speed(&self) -> f64 {
        self.max_steps_per_second * self.metres_per_step()
    }

    /// Wheel speeds for (v, ω), saturated by scaling both wheels by the same factor so the turning
    /// radius v/ω is kept. Non-finite input gives a stop.
    pub fn wheel_speeds(&self, v: f64, omega: f64) -> WheelSpeeds {
        if !(v.is_finite() && omega.is_finite()) {
            return WheelSpeeds {
                left: 0,
                right: 0,
                saturated: true,
            };
        }
        let per_step = self.metres_per_step();
        let left = (v - omega * self.axle / 2.0) / per_step;
        let right = (v + omega * self.axle / 2.0) / per_step;
        let peak = left.abs().max(right.abs());
        let (scale, saturated) = if peak > self.max_steps_per_second {
            (self.max_steps_per_second / peak, true)
        } else {
            (1.0, false)
        };
        WheelSpeeds {
            left: (left * scale).round() as i16,
            right: (right * scale).round() as i16,
            saturated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn tracking_input_is_feedforward_plus_proportional_error() {
        let w = tracking_input(
            Vector2::new(1.0, 2.0),
            Vector2::new(0.1, 0.0),
            Vector2::new(0.5, 2.5),
            2.0,
        );
        assert_eq!(w, Vector2::new(1.1, -1.0));
    }

    #[test]
    fn feedback_linearisation_by_hand() {
        // Facing +y, wanting the point to move +y at 0.1: straight ahead.
        let (v, omega) = unicycle_command(Vector2::new(0.0, 0.1), PI / 2.0, 0.02);
        assert!((v - 0.1).abs() < 1e-15 && omega.abs() < 1e-12);
        // Facing +x, wanting the point to move +y at 0.1 with d = 0.02: turn left at 5 rad/s.
        let (v, omega) = unicycle_command(Vector2::new(0.0, 0.1), 0.0, 0.02);
        assert!(v.abs() < 1e-15 && (omega - 5.0).abs() < 1e-12);
        // The offset point then really moves with w: ṗ = (v cos θ − d ω sin θ, v sin θ + d ω cos θ).
        let (theta, d, w) = (0.7, 0.03, Vector2::new(0.04, -0.07));
        let (v, omega) = unicycle_command(w, theta, d);
        let p_dot = Vector2::new(
            v * theta.cos() - d * omega * theta.sin(),
            v * theta.sin() + d * omega * theta.cos(),
        );
        assert!((p_dot - w).norm() < 1e-15);
    }

    #[test]
    fn epuck_wheel_speeds_by_hand() {
        // 1 step = π·41 mm/1000 = 0.128805 mm; 0.1 m/s straight = 776.36 steps/s → 776.
        let s = EPUCK.wheel_speeds(0.1, 0.0);
        assert_eq!((s.left, s.right, s.saturated), (776, 776, false));
        assert!((EPUCK.max_speed() - 0.128805).abs() < 1e-6);
        // Spin at 2 rad/s: each wheel at ±0.053 m/s = ±411.48 steps/s.
        let s = EPUCK.wheel_speeds(0.0, 2.0);
        assert_eq!((s.left, s.right), (-411, 411));
        // 0.12 m/s with 1 rad/s: 0.0935 → 725.9 and 0.1465 → 1137.4; scaled by 1000/1137.4 keeps
        // the ratio (and so the turning radius): 638 / 1000.
        let s = EPUCK.wheel_speeds(0.12, 1.0);
        assert_eq!((s.left, s.right, s.saturated), (638, 1000, true));
        let s = EPUCK.wheel_speeds(-0.5, 0.0);
        assert_eq!((s.left, s.right), (-1000, -1000));
        assert_eq!(
            EPUCK.wheel_speeds(f64::NAN, 0.0),
            WheelSpeeds {
                left: 0,
                right: 0,
                saturated: true
            }
        );
    }
}
