//! Perimeter's tracker library: robot trajectories on the boundary (eq. 5), minimum speed,
//! placement and spacing, and the e-puck control law (eq. 7, eq. 12).

pub mod control;
pub mod desired;
pub mod even;
pub mod export;
pub mod follow;
pub mod ode;
pub mod placement;
pub mod run;
pub mod spacing;
pub mod trajectory;
pub mod vmin;

#[cfg(test)]
mod fixtures;

pub use desired::Desired;
pub use trajectory::{Sample, Trajectory, TrajectoryError};
