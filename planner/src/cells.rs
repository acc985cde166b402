//! The room's clearance at every cell centre of its grid, for the heuristic's fields and the
//! duration bound's geodesics.
//!
//! They only ask whether a cell keeps a given clearance ([`CellClearances::open`]), and never
//! more than the largest admissible shape's inscribed radius plus the margin. So the grid is
//! drawn obstacle by obstacle rather than queried cell by cell: each outline is measured only
//! at the cells that far from its bounding box, with the exact distance of a point to a circle
//! or to a polygon's edges, and the walls everywhere (a box). That is the distance
//! [`Map::point_distance`] gives wherever it is below what is asked, at a fraction of the cost
//! of a query through the room's bounding-volume tree per cell (`cells_are_the_maps_distances`
//! compares them).

use crate::map::{Map, Outline};
use crate::polygon;
use nalgebra::Vector2;

/// The clearance of every grid cell's centre, as far as anyone asks: computed once per plan
/// and shared by the fields of every dilation radius (the heuristic builds up to five) and the
/// duration bound's geodesics.
pub struct CellClearances {
    pub(crate) origin: Vector2<f64>,
    pub(crate) cell: f64,
    pub(crate) nx: usize,
    pub(crate) ny: usize,
    /// Row-major, cell (i, j) at j · nx + i: the clearance where it is below `exact_below`, a
    /// value of at least `exact_below` elsewhere.
    values: Vec<f64>,
    exact_below: f64,
}

impl CellClearances {
    /// Cells of size `cell` over the map's arena, exact where their clearance is below
    /// `exact_below` (infinity: everywhere).
    pub fn new(map: &Map, cell: f64, exact_below: f64) -> CellClearances {
        let arena = map.arena();
        let origin = Vector2::new(arena.min[0], arena.min[1]);
        let nx = (((arena.max[0] - arena.min[0]) / cell).ceil() as usize).max(2);
        let ny = (((arena.max[1] - arena.min[1]) / cell).ceil() as usize).max(2);
        let centre = |i: usize, j: usize| {
            origin + Vector2::new((i as f64 + 0.5) * cell, (j as f64 + 0.5) * cell)
        };
        let mut values: Vec<f64> = (0..nx * ny)
            .map(|k| map.point_distance_wall(centre(k % nx, k / nx)))
            .collect();
        // The cells whose centre lies within `exact_below` of [lo, hi] (and one more on each
        // side), if any.
        let span = |lo: f64, hi: f64, o: f64, n: usize| {
            let first = ((lo - exact_below - o) / cell - 1.5).floor().max(0.0);
            let last = ((hi + exact_below - o) / cell + 0.5)
                .ceil()
                .min((n - 1) as f64);
            (first <= last).then_some((first as usize, last as usize))
        };
        for outline in map.outlines() {
            let (lo, hi) = outline.bounding_box();
            let (Some((i0, i1)), Some((j0, j1))) = (
                span(lo.x, hi.x, origin.x, nx),
                span(lo.y, hi.y, origin.y, ny),
            ) else {
                continue;
            };
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let k = j * nx + i;
                    values[k] = values[k].min(outline.distance(centre(i, j)));
                }
            }
        }
        CellClearances {
            origin,
            cell,
            nx,
            ny,
            values,
            exact_below,
        }
    }

    /// Which cells are open to a centre that keeps `clearance`: those some point of which may
    /// keep it (the cell's centre is within half a diagonal of every point of it), so a passage
    /// narrower than a cell still shows and "unreachable" is only said when nothing can pass.
    pub(crate) fn open(&self, clearance: f64) -> Vec<bool> {
        let threshold = clearance - self.cell * std::f64::consts::FRAC_1_SQRT_2;
        // A value at or above the threshold opens its cell as the exact clearance would.
        assert!(
            threshold <= self.exact_below,
            "a clearance of {clearance} m asked of cells measured up to {} m",
            self.exact_below
        );
        self.values.iter().map(|&d| d >= threshold).collect()
    }
}

impl Outline {
    /// The outline's bounding box (lower, upper corner).
    fn bounding_box(&self) -> (Vector2<f64>, Vector2<f64>) {
        match self {
            Outline::Circle(c, r) => (c.add_scalar(-r), c.add_scalar(*r)),
            Outline::Polygon(points) => points.iter().fold(
                (
                    Vector2::repeat(f64::INFINITY),
                    Vector2::repeat(f64::NEG_INFINITY),
                ),
                |(lo, hi), p| (lo.inf(p), hi.sup(p)),
            ),
        }
    }

    /// Distance from `p` to the solid obstacle (0 inside it).
    fn distance(&self, p: Vector2<f64>) -> f64 {
        match self {
            Outline::Circle(c, r) => ((p - c).norm() - r).max(0.0),
            Outline::Polygon(points) => {
                if polygon::winding_number(points, p) != 0 {
                    return 0.0;
                }
                let n = points.len();
                (0..n)
                    .map(|i| {
                        let (a, b) = (points[i], points[(i + 1) % n]);
                        let (ab, ap) = (b - a, p - a);
                        let t = (ap.dot(&ab) / ab.norm_squared().max(f64::MIN_POSITIVE))
                            .clamp(0.0, 1.0);
                        (ap - ab * t).norm_squared()
                    })
                    .fold(f64::INFINITY, f64::min)
                    .sqrt()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_room::room;
    use rand::{RngExt, SeedableRng};

    /// Rooms of random discs, turned rectangles and star-shaped (non-convex) polygons, some
    /// across the walls: every cell is the map's own point distance where that is below what
    /// was asked, at least what was asked elsewhere, and opens as the map's distance would.
    #[test]
    fn cells_are_the_maps_distances() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..8 {
            let mut text = String::new();
            for _ in 0..rng.random_range(1..9) {
                let (x, y) = (rng.random_range(-0.5..10.5), rng.random_range(-0.5..10.5));
                text += &match rng.random_range(0..3) {
                    0 => format!(
                        "[[obstacle]]\ntype = \"circle\"\ncenter = [{x}, {y}]\nradius = {}\n",
                        rng.random_range(0.05..1.0)
                    ),
                    1 => format!(
                        "[[obstacle]]\ntype = \"rectangle\"\ncenter = [{x}, {y}]\nsize = [{}, {}]\nangle_deg = {}\n",
                        rng.random_range(0.05..2.0),
                        rng.random_range(0.05..2.0),
                        rng.random_range(-90.0..90.0)
                    ),
                    _ => {
                        let n = rng.random_range(5..12);
                        let points: Vec<String> = (0..n)
                            .map(|k| {
                                let angle = std::f64::consts::TAU * k as f64 / n as f64;
                                let r = rng.random_range(0.1..1.2);
                                format!("[{}, {}]", x + r * angle.cos(), y + r * angle.sin())
                            })
                            .collect();
                        format!(
                            "[[obstacle]]\ntype = \"polygon\"\npoints = [{}]\n",
                            points.join(", ")
                        )
                    }
                };
            }
            let map = room(&text);
            let cell = rng.random_range(0.03..0.2);
            let asked = rng.random_range(0.1..1.5);
            let cells = CellClearances::new(&map, cell, asked);
            let everywhere = CellClearances::new(&map, cell, f64::INFINITY);
            for (k, (&got, &all)) in cells.values.iter().zip(&everywhere.values).enumerate() {
                let p = cells.origin
                    + Vector2::new(
                        ((k % cells.nx) as f64 + 0.5) * cell,
                        ((k / cells.nx) as f64 + 0.5) * cell,
                    );
                let exact = map.point_distance(p);
                assert!((all - exact).abs() < 1e-9, "{all} against {exact} at {p:?}");
                if exact < asked {
                    assert!((got - exact).abs() < 1e-9, "{got} against {exact} at {p:?}");
                } else {
                    assert!(got >= asked, "{got} for a clearance of {exact} ≥ {asked}");
                }
            }
            for k in 0..=20 {
                let clearance = asked * k as f64 / 20.0;
                assert_eq!(cells.open(clearance), everywhere.open(clearance));
            }
        }
    }
}
