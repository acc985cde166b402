//! Where a robot is on the plan: the plan time of a capture stamp, the controlled point the
//! tracker steers, and a point's position along the boundary. Shared by the lab's figures and
//! guard measure and the live view.

use bus::{PlanHeader, RobotPose};
use nalgebra::Vector2;
use region::Boundary;
use region::arclength::ArcLength;

/// The controlled point at distance `d` ahead of the robot centre.
pub fn offset_point(p: &RobotPose, d: f64) -> Vector2<f64> {
    Vector2::new(p.x + d * p.theta.cos(), p.y + d * p.theta.sin())
}

/// Plan time of a capture stamp.
pub fn plan_time(header: &PlanHeader, boundary: &Boundary, capture_ns: u64) -> f64 {
    boundary.t_start() + (capture_ns as f64 - header.start_ns as f64) * 1e-9
}

/// Arc-length position of the boundary point nearest p.
pub fn arc_position(boundary: &Boundary, arc: &ArcLength, t: f64, p: Vector2<f64>) -> f64 {
    arc.sigma(region::nearest::nearest(boundary, t, p).0)
}
