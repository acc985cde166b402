//! Lower bounds on the distance to the obstacles anywhere in the arena, from exact distances
//! at the nodes of a grid (computed as they are first needed): the distance to a set is 1-Lipschitz, so a point p at distance r
//! from node n is at least D(n) − r from every obstacle. The non-convex region's clearance
//! uses these bounds to compute exact edge distances only for the few boundary edges that can
//! be the nearest (`Map::clearance`).

use nalgebra::Vector2;

/// Grid nodes along the arena's longer side.
const NODES: usize = 256;

/// Exact obstacle distances on a grid of nodes, each computed when a bound first needs it (a
/// search or a plan's checks touch the nodes along its way, often a small part of the room).
pub struct BoundGrid {
    origin: Vector2<f64>,
    cell: f64,
    nx: usize,
    ny: usize,
    /// NaN until computed.
    values: Vec<f64>,
}

impl BoundGrid {
    /// A grid of nodes spanning [min, max], none computed yet.
    pub fn new(min: Vector2<f64>, max: Vector2<f64>) -> BoundGrid {
        let size = max - min;
        let cell = size.x.max(size.y) / (NODES - 1) as f64;
        let nx = (size.x / cell).ceil() as usize + 1;
        let ny = (size.y / cell).ceil() as usize + 1;
        BoundGrid {
            origin: min,
            cell,
            nx,
            ny,
            values: vec![f64::NAN; nx * ny],
        }
    }

    /// A lower bound on the distance from every point within `radius` of p to the obstacles:
    /// the best of the four surrounding nodes' bounds. `distance` is the exact distance (0
    /// inside obstacles), always the same function for one grid.
    pub fn lower_bound(
        &mut self,
        p: Vector2<f64>,
        radius: f64,
        distance: impl Fn(Vector2<f64>) -> f64,
    ) -> f64 {
        let x = ((p.x - self.origin.x) / self.cell).floor();
        let y = ((p.y - self.origin.y) / self.cell).floor();
        let i = (x.max(0.0) as usize).min(self.nx - 2);
        let j = (y.max(0.0) as usize).min(self.ny - 2);
        let mut best = f64::NEG_INFINITY;
        for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let node = self.origin + Vector2::new((i + di) as f64, (j + dj) as f64) * self.cell;
            let value = &mut self.values[(j + dj) * self.nx + i + di];
            if value.is_nan() {
                *value = distance(node);
            }
            best = best.max(*value - (p - node).norm());
        }
        best - radius
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn bounds_never_exceed_the_true_distance() {
        // Distance to a disc of radius 0.3 at (1, 1), and to a point at (0.2, 1.7).
        let d = |p: Vector2<f64>| {
            ((p - Vector2::new(1.0, 1.0)).norm() - 0.3)
                .max(0.0)
                .min((p - Vector2::new(0.2, 1.7)).norm())
        };
        let mut grid = BoundGrid::new(Vector2::zeros(), Vector2::new(2.0, 1.8));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut slack: f64 = 0.0;
        for _ in 0..10_000 {
            let p = Vector2::new(rng.random_range(-0.1..2.1), rng.random_range(-0.1..1.9));
            let r = rng.random_range(0.0..0.05);
            let lb = grid.lower_bound(p, r, d);
            // Every point of the disc of radius r around p is at least lb away.
            for k in 0..16 {
                let a = k as f64 * std::f64::consts::PI / 8.0;
                let q = p + Vector2::new(a.cos(), a.sin()) * r;
                assert!(lb <= d(q) + 1e-12, "{lb} > {}", d(q));
            }
            if p.x >= 0.0 && p.x <= 2.0 && p.y >= 0.0 && p.y <= 1.8 {
                slack = slack.max(d(p) - r - lb);
            }
        }
        // And the bounds are tight to within a cell's diagonal.
        assert!(slack <= 2.0 / 255.0 * 1.42 + 1e-9, "{slack}");
    }
}
