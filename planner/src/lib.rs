//! Perimeter's planner library: shapes Φ(s, q), the boundary function γ(t, s) = Φ(s, τ(t)) and
//! the plan file format, scenarios, the room and its distance field, the kinodynamic RRT with
//! steering and smoothing, independent verification and pictures.

// Math over parallel per-parameter arrays (q, q̇, u, bounds) reads better with one index.
#![allow(clippy::needless_range_loop)]

pub mod arclength;
pub mod assign;
pub mod bound_grid;
pub mod boundary;
pub mod connect;
pub mod field;
pub mod fit;
pub mod heuristic;
pub mod live;
pub mod map;
pub mod plan_file;
pub mod planning;
pub mod plot;
pub mod rrt;
pub mod scenario;
pub mod shapes;
pub mod shortcut;
pub mod steer;
pub mod suite;
pub mod validity;
pub mod verify;
pub mod wire;

pub use boundary::{Boundary, BoundaryError, BoundaryEval, Segment};
pub use shapes::{Config, MAX_DOF, ShapeError, ShapeEval, ShapeModel};
