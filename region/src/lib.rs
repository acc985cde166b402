//! The region's boundary math, shared by the planner and the trackers: shapes Φ(s, q) with
//! their derivatives and bounds, the boundary function γ(t, s) = Φ(s, τ(t)), arc length along
//! it, the plan file format and a plan's form on the bus. Nothing here knows about obstacles or
//! search. docs/math.md derives every formula; "Eq. (n)" in these docs is equation n of the paper
//! (Saldaña et al., ICRA 2016) and "erratum En" is entry n of that page's table of the paper's
//! errors and their corrections.

// Math over parallel per-parameter arrays (q, q̇, u, bounds) reads better with one index.
#![allow(clippy::needless_range_loop)]

pub mod arclength;
pub mod boundary;
pub mod guard;
pub mod nearest;
pub mod plan_file;
pub mod shapes;
pub mod wire;

pub use boundary::{Boundary, BoundaryError, BoundaryEval, Segment};
pub use shapes::{Config, MAX_DOF, ShapeError, ShapeEval, ShapeModel};
