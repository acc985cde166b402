//! Perimeter's planner library: scenarios, the room and its distance field, the kinodynamic RRT
//! with steering and smoothing, independent verification and pictures. The shapes, the boundary
//! function and the plan file are the `region` crate's.

// Math over parallel per-parameter arrays (q, q̇, u, bounds) reads better with one index.
#![allow(clippy::needless_range_loop)]

pub mod assign;
pub mod bound_grid;
pub mod cells;
pub mod connect;
pub mod duration_bound;
pub mod escort;
pub mod field;
pub mod fit;
pub mod guard;
pub mod heuristic;
pub mod inscribed;
pub mod live;
pub mod loss;
pub mod map;
pub mod motion;
pub mod nearest;
pub mod outline;
pub mod planning;
pub mod plot;
pub mod polygon;
pub mod protect;
pub mod rejoin;
pub mod respace;
pub mod rrt;
pub mod scenario;
pub mod shortcut;
pub mod steer;
pub mod suite;
#[cfg(test)]
mod test_room;
pub mod turning;
pub mod validity;
pub mod verify;
pub mod walls;
