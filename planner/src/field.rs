//! Geodesic distance to the goal on a grid of the room (the heuristic of Algorithm 1), computed
//! once per plan by fast marching (first-order upwind eikonal solver; Sethian 1996).
//!
//! Cells none of whose points can be `clearance` from every obstacle and wall are blocked; with
//! clearance = the smallest inscribed radius of any admissible shape + the margin, a corridor
//! that no shape can pass gets infinite distance. An 8-connected Dijkstra is kept for comparison
//! (it overestimates diagonal distances by up to 8 %).

use crate::cells::CellClearances;
use crate::map::Map;
use nalgebra::Vector2;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Which solver fills the field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldMethod {
    /// Fast marching.
    FastMarching,
    /// 8-connected Dijkstra.
    Dijkstra,
}

/// Distance-to-goal grid.
#[derive(Debug, Clone)]
pub struct DistanceField {
    origin: Vector2<f64>,
    cell: f64,
    nx: usize,
    ny: usize,
    values: Vec<f64>,
}

/// A grid cell's eight neighbours (the Dijkstra field's and the duration bound's steps).
pub(crate) const NEIGHBOURS: [(i64, i64); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

/// A heap entry (distance, cell index) for the grid searches (the field's and the duration
/// bound's geodesic).
#[derive(PartialEq)]
pub(crate) struct Item(pub(crate) f64, pub(crate) usize);
impl Eq for Item {}
impl PartialOrd for Item {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Item {
    // Min-heap on distance, ties broken by index for determinism.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .0
            .total_cmp(&self.0)
            .then_with(|| other.1.cmp(&self.1))
    }
}

impl DistanceField {
    /// Computes the field from `goal` over the map's arena.
    pub fn new(
        map: &Map,
        goal: Vector2<f64>,
        clearance: f64,
        cell: f64,
        method: FieldMethod,
    ) -> DistanceField {
        let clearances = CellClearances::new(map, cell, clearance);
        DistanceField::from_clearances(&clearances, goal, clearance, method)
    }

    /// Computes the field from `goal` on precomputed cell clearances.
    pub fn from_clearances(
        c: &CellClearances,
        goal: Vector2<f64>,
        clearance: f64,
        method: FieldMethod,
    ) -> DistanceField {
        let (origin, cell, nx, ny) = (c.origin, c.cell, c.nx, c.ny);
        let centre = |i: usize, j: usize| {
            origin + Vector2::new((i as f64 + 0.5) * cell, (j as f64 + 0.5) * cell)
        };
        let free = c.open(clearance);
        let mut values = vec![f64::INFINITY; nx * ny];
        let mut known = vec![false; nx * ny];
        let mut heap = BinaryHeap::new();
        // Seed exact distances in a small disc around the goal (removes the point-source error).
        let (gi, gj) = (
            ((goal.x - origin.x) / cell - 0.5).round() as i64,
            ((goal.y - origin.y) / cell - 0.5).round() as i64,
        );
        for dj in -3..=3i64 {
            for di in -3..=3i64 {
                let (i, j) = (gi + di, gj + dj);
                if i < 0 || j < 0 || i >= nx as i64 || j >= ny as i64 {
                    continue;
                }
                let k = j as usize * nx + i as usize;
                let d = (centre(i as usize, j as usize) - goal).norm();
                if free[k] && d <= 3.0 * cell {
                    values[k] = d;
                    heap.push(Item(d, k));
                }
            }
        }
        while let Some(Item(d, k)) = heap.pop() {
            if known[k] || d > values[k] {
                continue;
            }
            known[k] = true;
            let (i, j) = (k % nx, k / nx);
            let neighbours: &[(i64, i64)] = match method {
                FieldMethod::FastMarching => &[(1, 0), (-1, 0), (0, 1), (0, -1)],
                FieldMethod::Dijkstra => &NEIGHBOURS,
            };
            for &(di, dj) in neighbours {
                let (a, b) = (i as i64 + di, j as i64 + dj);
                if a < 0 || b < 0 || a >= nx as i64 || b >= ny as i64 {
                    continue;
                }
                let n = b as usize * nx + a as usize;
                if known[n] || !free[n] {
                    continue;
                }
                let candidate = match method {
                    FieldMethod::FastMarching => {
                        eikonal_update(&values, &known, nx, ny, a as usize, b as usize, cell)
                    }
                    FieldMethod::Dijkstra => d + cell * ((di * di + dj * dj) as f64).sqrt(),
                };
                if candidate < values[n] {
                    values[n] = candidate;
                    heap.push(Item(candidate, n));
                }
            }
        }
        DistanceField {
            origin,
            cell,
            nx,
            ny,
            values,
        }
    }

    /// Geodesic distance at p, bilinear between cell centres; blocked neighbours are left out of
    /// the interpolation, and ∞ only where all four are blocked.
    pub fn distance(&self, p: Vector2<f64>) -> f64 {
        let x = ((p.x - self.origin.x) / self.cell - 0.5).clamp(0.0, (self.nx - 1) as f64);
        let y = ((p.y - self.origin.y) / self.cell - 0.5).clamp(0.0, (self.ny - 1) as f64);
        let (i, j) = ((x as usize).min(self.nx - 2), (y as usize).min(self.ny - 2));
        let (fx, fy) = (x - i as f64, y - j as f64);
        let mut acc = 0.0;
        let mut weight = 0.0;
        for (di, dj, w) in [
            (0, 0, (1.0 - fx) * (1.0 - fy)),
            (1, 0, fx * (1.0 - fy)),
            (0, 1, (1.0 - fx) * fy),
            (1, 1, fx * fy),
        ] {
            let v = self.values[(j + dj) * self.nx + i + di];
            if v.is_finite() {
                acc += w * v;
                weight += w;
            }
        }
        if weight > 1e-9 {
            acc / weight
        } else {
            f64::INFINITY
        }
    }
}

/// Upwind update of one cell from its known neighbours: solves
/// (T − Tx)² + (T − Ty)² = h² when both directions contribute, else T = min + h.
impl DistanceField {
    /// The geodesic from `from` to the goal: steepest descent over the 8 neighbouring cells,
    /// one cell centre per step, ending where no neighbour is lower (the goal's cell). Empty
    /// when `from` cannot reach the goal.
    pub fn descend(&self, from: Vector2<f64>) -> Vec<Vector2<f64>> {
        let cell_of = |p: Vector2<f64>| {
            let i = ((p.x - self.origin.x) / self.cell).floor();
            let j = ((p.y - self.origin.y) / self.cell).floor();
            (
                (i.max(0.0) as usize).min(self.nx - 1),
                (j.max(0.0) as usize).min(self.ny - 1),
            )
        };
        let centre = |i: usize, j: usize| {
            self.origin + Vector2::new((i as f64 + 0.5) * self.cell, (j as f64 + 0.5) * self.cell)
        };
        let (mut i, mut j) = cell_of(from);
        // Start from the best finite cell next to `from` if its own cell is blocked.
        if !self.values[j * self.nx + i].is_finite() {
            let Some((a, b)) = self.neighbours(i, j).min_by(|x, y| {
                self.values[x.1 * self.nx + x.0].total_cmp(&self.values[y.1 * self.nx + y.0])
            }) else {
                return Vec::new();
            };
            if !self.values[b * self.nx + a].is_finite() {
                return Vec::new();
            }
            (i, j) = (a, b);
        }
        let mut path = vec![centre(i, j)];
        loop {
            let here = self.values[j * self.nx + i];
            let next = self
                .neighbours(i, j)
                .map(|(a, b)| (self.values[b * self.nx + a], a, b))
                .filter(|(v, _, _)| *v < here)
                .min_by(|x, y| x.0.total_cmp(&y.0));
            let Some((_, a, b)) = next else { break };
            (i, j) = (a, b);
            path.push(centre(i, j));
        }
        path
    }

    fn neighbours(&self, i: usize, j: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
        (-1i64..=1)
            .flat_map(|dj| (-1i64..=1).map(move |di| (di, dj)))
            .filter(|&(di, dj)| di != 0 || dj != 0)
            .map(move |(di, dj)| (i as i64 + di, j as i64 + dj))
            .filter(|&(a, b)| a >= 0 && b >= 0 && a < self.nx as i64 && b < self.ny as i64)
            .map(|(a, b)| (a as usize, b as usize))
    }
}

fn eikonal_update(
    values: &[f64],
    known: &[bool],
    nx: usize,
    ny: usize,
    i: usize,
    j: usize,
    h: f64,
) -> f64 {
    let get = |a: usize, b: usize| {
        let k = b * nx + a;
        if known[k] { values[k] } else { f64::INFINITY }
    };
    let tx = if i > 0 { get(i - 1, j) } else { f64::INFINITY }.min(if i + 1 < nx {
        get(i + 1, j)
    } else {
        f64::INFINITY
    });
    let ty = if j > 0 { get(i, j - 1) } else { f64::INFINITY }.min(if j + 1 < ny {
        get(i, j + 1)
    } else {
        f64::INFINITY
    });
    let (a, b) = (tx.min(ty), tx.max(ty));
    if b.is_infinite() || b - a >= h {
        a + h
    } else {
        (a + b + (2.0 * h * h - (a - b) * (a - b)).sqrt()) / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::test_room::room;

    #[test]
    fn fast_marching_is_close_to_euclidean_in_free_space() {
        let map = room("");
        let goal = Vector2::new(5.0, 5.0);
        let fmm = DistanceField::new(&map, goal, 0.0, 0.05, FieldMethod::FastMarching);
        let dij = DistanceField::new(&map, goal, 0.0, 0.05, FieldMethod::Dijkstra);
        let (mut worst_fmm, mut worst_dij) = (0.0f64, 0.0f64);
        for k in 0..64 {
            let angle = k as f64 / 64.0 * std::f64::consts::TAU;
            let p = goal + Vector2::new(angle.cos(), angle.sin()) * 4.0;
            worst_fmm = worst_fmm.max(fmm.distance(p) / 4.0 - 1.0);
            worst_dij = worst_dij.max(dij.distance(p) / 4.0 - 1.0);
        }
        assert!(worst_fmm < 0.03, "FMM error {worst_fmm}");
        assert!(
            worst_dij > 0.07,
            "Dijkstra's diagonal error should show ({worst_dij})"
        );
    }

    #[test]
    fn walls_make_detours_and_narrow_gaps_are_closed() {
        // A wall across the room with a 0.6 m gap at the top.
        let map =
            room("[[obstacle]]\ntype = \"rectangle\"\ncenter = [5.0, 4.7]\nsize = [0.2, 9.4]\n");
        let goal = Vector2::new(9.0, 1.0);
        let field = DistanceField::new(&map, goal, 0.1, 0.05, FieldMethod::FastMarching);
        let d = field.distance(Vector2::new(1.0, 1.0));
        // Around the wall top (5, 9.7): ≈ |(1,1)−(5,9.7)| + |(5,9.7)−(9,1)| = 2 · 9.58.
        assert!(d > 18.5 && d < 20.0, "{d}");
        // With a 0.35 m clearance requirement the gap (0.6 m wide at best) closes.
        let closed = DistanceField::new(&map, goal, 0.35, 0.05, FieldMethod::FastMarching);
        assert!(closed.distance(Vector2::new(1.0, 1.0)).is_infinite());
    }
}
