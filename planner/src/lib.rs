//! Perimeter's planner library: shapes Φ(s, q), the boundary function γ(t, s) = Φ(s, τ(t)) and
//! the plan file format.

pub mod arclength;
pub mod boundary;
pub mod plan_file;
pub mod shapes;

pub use boundary::{Boundary, BoundaryError, BoundaryEval, Segment};
pub use shapes::{Config, MAX_DOF, ShapeError, ShapeEval, ShapeModel};
