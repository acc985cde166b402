//! The vertex-ranking heuristic of Algorithm 1: geodesic distance to the goal, made shape-aware.
//!
//! The paper ranks vertices by the geodesic distance of their reference point on the 2-D map.
//! A region can only pass corridors at least 2 (r_in + margin) wide, where r_in is the radius of
//! the disc around its centroid that it contains (the semi-minor axis of an ellipse). So the
//! distance field is computed for a few dilation radii between the thinnest and the fattest
//! admissible shape, and a vertex is ranked on the field of the largest radius its own shape
//! still fits. A fat region in front of a narrow passage sees the passage closed and ranks
//! behind any vertex that has already thinned enough to go through; if no field of its
//! thickness reaches the goal at all, it ranks after every fitting vertex, ordered by the
//! thinnest field's distance.

use crate::cells::CellClearances;
use crate::field::{DistanceField, FieldMethod};
use crate::inscribed;
use nalgebra::Vector2;
use region::shapes::{Config, ShapeModel};

/// Most dilation levels.
const LEVELS: usize = 5;

/// Shape-aware geodesic distance to the goal.
pub struct Heuristic {
    model: ShapeModel,
    levels: Vec<(f64, DistanceField)>,
    penalty: f64,
    /// Crooked egg: inscribed radius tabulated over q0 ∈ [lo, hi], in steps of at most 0.01.
    egg_radius: Option<EggTable>,
}

struct EggTable {
    lo: f64,
    hi: f64,
    radii: Vec<f64>,
}

impl Heuristic {
    /// Builds the fields for shapes with parameters in [lo, hi].
    pub fn new(
        clearances: &CellClearances,
        goal: Vector2<f64>,
        model: ShapeModel,
        lo: &Config,
        hi: &Config,
        margin: f64,
        method: FieldMethod,
    ) -> Self {
        let (r_min, r_max) = inscribed::radius_range(&model, lo, hi);
        // Radii less than a cell apart give nearly the same field (a cell is blocked or free to
        // within half its diagonal): a level per cell of the range, up to LEVELS.
        let count = if r_max - r_min > 1e-3 {
            ((((r_max - r_min) / clearances.cell).ceil() as usize) + 1).clamp(2, LEVELS)
        } else {
            1
        };
        let levels = (0..count)
            .map(|k| {
                let r = if count == 1 {
                    r_min
                } else {
                    r_min + (r_max - r_min) * k as f64 / (count - 1) as f64
                };
                (
                    r,
                    DistanceField::from_clearances(clearances, goal, r + margin, method),
                )
            })
            .collect();
        let egg_radius = matches!(model, ShapeModel::CrookedEgg { .. }).then(|| {
            let steps = 2 * inscribed::egg_scan(lo, hi);
            EggTable {
                lo: lo[0],
                hi: hi[0],
                radii: (0..=steps)
                    .map(|i| {
                        let mut q = *lo;
                        q[0] = lo[0] + (hi[0] - lo[0]) * i as f64 / steps as f64;
                        inscribed::radius(&model, &q)
                    })
                    .collect(),
            }
        });
        let penalty = clearances.cell * (clearances.nx as f64).hypot(clearances.ny as f64);
        Heuristic {
            model,
            levels,
            penalty,
            egg_radius,
        }
    }

    /// The field of the thinnest admissible shape: infinite here means no shape gets through.
    pub fn thinnest(&self) -> &DistanceField {
        &self.levels[0].1
    }

    fn radius(&self, q: &Config) -> f64 {
        match &self.egg_radius {
            Some(table) => {
                let last = table.radii.len() - 1;
                let x = ((q[0] - table.lo) / (table.hi - table.lo).max(1e-300) * last as f64)
                    .clamp(0.0, last as f64);
                let i = (x as usize).min(last - 1);
                let f = x - i as f64;
                table.radii[i] * (1.0 - f) + table.radii[i + 1] * f
            }
            None => inscribed::radius(&self.model, q),
        }
    }

    /// Rank of configuration q: smaller is closer to the goal.
    pub fn value(&self, q: &Config) -> f64 {
        let c = self.model.centroid(q);
        let r = self.radius(q);
        let level = self
            .levels
            .iter()
            .rposition(|(radius, _)| *radius <= r + 1e-12)
            .unwrap_or(0);
        let d = self.levels[level].1.distance(c);
        if d.is_finite() {
            d
        } else {
            self.thinnest().distance(c) + self.penalty
        }
    }
}
