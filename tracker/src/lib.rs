//! Perimeter's tracker library: robot trajectories on the boundary (eq. 5), minimum speed,
//! placement and spacing, and the e-puck control law (eq. 7, eq. 12).

pub mod ode;
pub mod trajectory;

#[cfg(test)]
mod fixtures;

pub use trajectory::{Sample, SpeedLaw, Trajectory, TrajectoryError};
