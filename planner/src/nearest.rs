//! Nearest vertex of a search tree, exactly, without scanning every vertex.
//!
//! The search's metric is a weighted sum over every coordinate, Σ w_j |Δq_j|, so the centre
//! coordinates' terms alone are a lower bound: at least w · max(|Δx|, |Δy|) with w the smaller
//! of their two weights. Vertices are bucketed by centre on a grid; the query visits rings of
//! cells outward from the target's and stops once a ring's bound exceeds the best distance
//! found. A hard room grows trees of tens of thousands of vertices, most iterations end trapped,
//! and a linear scan per iteration was most of the search's time there.

use region::shapes::Config;

/// Grid cells along each side at most (the cell grows for larger rooms).
const MAX_CELLS: usize = 256;

/// Vertices bucketed by their centre coordinates.
pub struct NearestIndex {
    /// Indices of the centre coordinates in a configuration.
    centre: (usize, usize),
    /// The grid's lower corner and cell size (in the centre coordinates' units).
    origin: (f64, f64),
    cell: f64,
    size: (usize, usize),
    /// The smaller of the centre coordinates' metric weights.
    weight: f64,
    buckets: Vec<Vec<usize>>,
    /// Occupied cells' bounding box (min x, min y, max x, max y), None while empty.
    occupied: Option<(usize, usize, usize, usize)>,
}

impl NearestIndex {
    /// An index over centres within `lo`..`hi` (coordinates `centre`), with cells of about
    /// `cell`, for a metric whose centre weights are at least `weight` (> 0).
    pub fn new(
        centre: (usize, usize),
        lo: &Config,
        hi: &Config,
        cell: f64,
        weight: f64,
    ) -> NearestIndex {
        let (ci, cj) = centre;
        let span = (hi[ci] - lo[ci]).max(hi[cj] - lo[cj]).max(1e-9);
        let cell = cell.max(span / MAX_CELLS as f64);
        let cells = |j: usize| (((hi[j] - lo[j]) / cell).floor() as usize + 1).min(MAX_CELLS + 1);
        let size = (cells(ci), cells(cj));
        NearestIndex {
            centre,
            origin: (lo[ci], lo[cj]),
            cell,
            size,
            weight,
            buckets: vec![Vec::new(); size.0 * size.1],
            occupied: None,
        }
    }

    fn cell_of(&self, q: &Config) -> (usize, usize) {
        let at = |x: f64, o: f64, n: usize| {
            ((x - o) / self.cell).floor().clamp(0.0, (n - 1) as f64) as usize
        };
        (
            at(q[self.centre.0], self.origin.0, self.size.0),
            at(q[self.centre.1], self.origin.1, self.size.1),
        )
    }

    /// Adds vertex `id` at `q`.
    pub fn insert(&mut self, id: usize, q: &Config) {
        let (x, y) = self.cell_of(q);
        self.buckets[y * self.size.0 + x].push(id);
        self.occupied = Some(match self.occupied {
            None => (x, y, x, y),
            Some((x0, y0, x1, y1)) => (x0.min(x), y0.min(y), x1.max(x), y1.max(y)),
        });
    }

    /// The vertex of `points` nearest `target` under `distance` and its distance (the lowest
    /// index among equals), None while the index is empty.
    pub fn nearest(
        &self,
        points: &[Config],
        target: &Config,
        distance: impl Fn(&Config, &Config) -> f64,
    ) -> Option<(usize, f64)> {
        let (x0, y0, x1, y1) = self.occupied?;
        let (tx, ty) = self.cell_of(target);
        let (tx, ty) = (tx as i64, ty as i64);
        let (x0, y0, x1, y1) = (x0 as i64, y0 as i64, x1 as i64, y1 as i64);
        // Rings nearer than the occupied box are empty; rings beyond its far side too.
        let first = (x0 - tx).max(tx - x1).max(y0 - ty).max(ty - y1).max(0);
        let last = (tx - x0).max(x1 - tx).max(ty - y0).max(y1 - ty);
        let mut best: Option<(usize, f64)> = None;
        let visit = |x: i64, y: i64, best: &mut Option<(usize, f64)>| {
            if x < x0 || x > x1 || y < y0 || y > y1 {
                return;
            }
            for &id in &self.buckets[y as usize * self.size.0 + x as usize] {
                let d = distance(&points[id], target);
                let better = match *best {
                    None => true,
                    Some((b, bd)) => d < bd || (d == bd && id < b),
                };
                if better {
                    *best = Some((id, d));
                }
            }
        };
        for r in first..=last {
            // Any centre in ring r is at least r − 1 cells from the target's, along one axis.
            if let Some((_, bd)) = best
                && self.weight * (r - 1) as f64 * self.cell > bd
            {
                break;
            }
            if r == 0 {
                visit(tx, ty, &mut best);
                continue;
            }
            for x in (tx - r).max(x0)..=(tx + r).min(x1) {
                visit(x, ty - r, &mut best);
                visit(x, ty + r, &mut best);
            }
            for y in (ty - r + 1).max(y0)..=(ty + r - 1).min(y1) {
                visit(tx - r, y, &mut best);
                visit(tx + r, y, &mut best);
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_nearest_vertex_is_the_one_a_linear_scan_finds() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let weights = [0.7, 1.0, 1.3, 2.5];
        let distance = |a: &Config, b: &Config| {
            (0..4)
                .map(|j| weights[j] * (a[j] - b[j]).abs())
                .sum::<f64>()
        };
        let (lo, hi) = ([0.1, 0.0, 0.0, -6.3], [0.4, 3.0, 2.0, 6.3]);
        for cell in [0.01, 0.2, 5.0] {
            let mut index = NearestIndex::new((1, 2), &lo, &hi, cell, 1.0);
            let mut points: Vec<Config> = Vec::new();
            let draw = |rng: &mut ChaCha8Rng| -> Config {
                // Some targets outside the bounds: samples are clamped, targets need not be.
                [
                    rng.random_range(0.1..0.4),
                    rng.random_range(-0.5..3.5),
                    rng.random_range(-0.5..2.5),
                    rng.random_range(-6.3..6.3),
                ]
            };
            assert!(index.nearest(&points, &draw(&mut rng), distance).is_none());
            for n in 0..600 {
                let mut q = draw(&mut rng);
                // Clustered vertices as a tree grows them, and repeats.
                if n % 3 == 0 && !points.is_empty() {
                    q = points[rng.random_range(0..points.len())];
                    q[1] += rng.random_range(-0.05..0.05);
                }
                points.push(q);
                index.insert(points.len() - 1, &q);
                let target = draw(&mut rng);
                let scan = points
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (i, distance(p, &target)))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .unwrap();
                assert_eq!(index.nearest(&points, &target, distance), Some(scan));
            }
        }
    }
}
