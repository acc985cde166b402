//! A lower bound on the duration of any plan for a scenario, derived in docs/planner.md ("A lower
//! bound on a plan's duration").
//!
//! The region's centre point p = (q_cx, q_cy) (the ellipses' centre, the egg's pole) moves from
//! rest to rest with |ṗ_x| ≤ v_cx, |p̈_x| ≤ u_cx (likewise y), and never faster than the
//! boundary speed limit S: an ellipse's centre is the mean of two antipodal boundary points, and
//! the egg's pole moves exactly as the boundary point where ∂Φ/∂q0 vanishes. So its way takes at
//! least its length in the norm N(d) = max(|d_x|/v_cx, |d_y|/v_cy, |d|/S) (seconds at full
//! speed), which a grid geodesic never exceeds (`geodesic`), plus what accelerating from and
//! braking to rest cost; and at least the straight line's bang-bang time at the Euclidean limits.
//! Every coordinate with a goal adds its own one-dimensional bang-bang bound.

use crate::cells::CellClearances;
use crate::field::Item;
use crate::inscribed;
use crate::scenario::Scenario;
use nalgebra::Vector2;
use region::shapes::ShapeModel;
use std::collections::BinaryHeap;

/// Chebyshev radius (in cells) of one step of the geodesic's graph: a larger one loses less to
/// the cells' extent (at most one cell per step, 1/RING of the way), a smaller one is quicker.
const RING: i64 = 8;

/// The bound and what it rests on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DurationBound {
    /// Seconds no plan can beat.
    pub seconds: f64,
    /// How long the binding limit's way takes at full speed, accelerations left out (s): the
    /// centre point's path, the egg's centroid's or one coordinate's.
    pub cruise: f64,
    /// Which limit gives the bound: "path" (the centre's path at its speed and acceleration
    /// limits), "centroid" (the egg's centroid path at its speed limit) or the name of one
    /// coordinate's own limits.
    pub limit: &'static str,
}

/// Least time to move a distance `d` from rest to rest with speed ≤ `v` and acceleration ≤ `u`:
/// accelerate, cruise, brake (a triangle when the cruise speed is not reached). 0 when a limit is
/// not positive: such a coordinate cannot move, and the planner reports that itself.
pub fn rest_to_rest(d: f64, v: f64, u: f64) -> f64 {
    if d <= 0.0 || v <= 0.0 || u <= 0.0 {
        0.0
    } else if d >= v * v / u {
        d / v + v / u
    } else {
        2.0 * (d / u).sqrt()
    }
}

/// The lower bound on the duration of any valid plan for `scenario` in the room whose cells'
/// clearances are `room`.
pub fn duration_bound(scenario: &Scenario, room: &CellClearances) -> DurationBound {
    let model = scenario.shape.model;
    let (ci, cj) = model.centre_indices();
    let goal = &scenario.goal;
    let [gx, gy] = goal.point(&model);
    let target = Vector2::new(gx, gy);
    // Where the centre point may end: discs (centre, radius) whose union holds every admissible
    // end.
    let ends: Vec<(Vector2<f64>, f64)> = match (goal.centroid, model) {
        (Some(_), ShapeModel::CrookedEgg { .. }) => egg_pole_ends(scenario, target),
        (Some(_), _) => vec![(target, goal.tolerance)],
        (None, _) => {
            let tol = |j: usize| goal.coordinates[j].map_or(f64::INFINITY, |(_, t)| t);
            vec![(target, tol(ci).hypot(tol(cj)))]
        }
    };
    // The clearance the centre point keeps from obstacles and walls: a boundary point keeps the
    // margin; an ellipse's centre is its centroid, which has the inscribed disc around it inside
    // the region, and the boundary beyond that.
    let clearance = match model {
        ShapeModel::CrookedEgg { .. } => scenario.margin(),
        _ => {
            inscribed::min_radius(&model, &scenario.shape.lower, &scenario.shape.upper)
                + scenario.margin()
        }
    };
    let start = Vector2::new(scenario.start[ci], scenario.start[cj]);
    let nearest = |gap: &dyn Fn(Vector2<f64>) -> f64| {
        ends.iter()
            .map(|&(c, r)| gap(c) - r)
            .fold(f64::INFINITY, f64::min)
            .max(0.0)
    };
    let euclid = nearest(&|c| (start - c).norm());
    let (u, v) = (&scenario.u_max, &scenario.v_max);
    let s_max = scenario.speed_limit();
    let speed = s_max.min(v[ci].hypot(v[cj]));
    let accel = u[ci].hypot(u[cj]);
    // The straight line at the Euclidean limits.
    let mut best = DurationBound {
        seconds: rest_to_rest(euclid, speed, accel),
        cruise: if speed > 0.0 { euclid / speed } else { 0.0 },
        limit: "path",
    };
    if speed > 0.0 && v[ci] > 0.0 && v[cj] > 0.0 {
        // The path in time: the centre's velocity keeps N(ṗ) ≤ 1 for the norm
        // N(d) = max(|d_x|/v_x, |d_y|/v_y, |d|/S), so any path takes at least its N-length, the
        // geodesic below, and N(ṗ) grows no faster than Ã = sup N(p̈) (the triangle inequality),
        // from rest and back to rest.
        let norm = |dx: f64, dy: f64| (dx / v[ci]).max(dy / v[cj]).max(dx.hypot(dy) / s_max);
        let time_length = geodesic(room, start, &ends, clearance, &norm, speed);
        let a_norm = (u[ci] / v[ci]).max(u[cj] / v[cj]).max(accel / s_max);
        let seconds = rest_to_rest(time_length, 1.0, a_norm);
        if seconds > best.seconds {
            best = DurationBound {
                seconds,
                cruise: time_length,
                limit: "path",
            };
        }
    }
    if let (Some(_), ShapeModel::CrookedEgg { .. }) = (goal.centroid, model) {
        // The pole may end anywhere within √2 k of the goal, which in a narrow room can lie
        // across a wall: the centroid's own path is the better bound there.
        if let Some(c) = egg_centroid_bound(scenario, room, target)
            && c.seconds > best.seconds
        {
            best = c;
        }
    }
    let names = model.parameter_names();
    for j in 0..model.dof() {
        // Each centre coordinate on its own: it must cover its share of the way to the goal set.
        let axis = if j == ci {
            Some(nearest(&|c| (start.x - c.x).abs()))
        } else if j == cj {
            Some(nearest(&|c| (start.y - c.y).abs()))
        } else {
            None
        };
        let own = goal.coordinates[j].map(|(value, tol)| (scenario.start[j] - value).abs() - tol);
        let Some(d) = [axis, own].into_iter().flatten().reduce(f64::max) else {
            continue;
        };
        let rate = if axis.is_some() {
            v[j].min(scenario.speed_limit())
        } else {
            v[j]
        };
        let t = rest_to_rest(d, rate, u[j]);
        if t > best.seconds {
            best = DurationBound {
                seconds: t,
                cruise: d / rate,
                limit: names[j],
            };
        }
    }
    best
}

/// Egg forms scanned for where the pole ends and how fast the centroid moves against it.
const EGG_FORMS: usize = 801;

/// The centroid's offset from the pole, o(q0) = centroid − pole, over the form's bounds, and
/// the scan's step in q0.
fn egg_offsets(scenario: &Scenario) -> (Vec<Vector2<f64>>, f64) {
    let model = scenario.shape.model;
    let (lo, hi) = (scenario.shape.lower[0], scenario.shape.upper[0]);
    let h = (hi - lo) / (EGG_FORMS - 1) as f64;
    let offsets = (0..EGG_FORMS)
        .map(|i| model.centroid(&[lo + h * i as f64, 0.0, 0.0, 0.0]))
        .collect();
    (offsets, h)
}

/// Where the egg's pole may end when its centroid must end within the tolerance of `target`:
/// for each admissible form q0 the pole lies at target − o(q0), give or take the tolerance.
/// Scanned over the form's bounds, each disc grown by the largest chord between neighbouring
/// offsets, so that the union also holds the forms between the scanned ones (no point of an arc
/// this short is farther from its nearer end than a chord). Much tighter than the disc of
/// √2 k (the largest |o|) around the goal, which a narrow room's wall may cross.
fn egg_pole_ends(scenario: &Scenario, target: Vector2<f64>) -> Vec<(Vector2<f64>, f64)> {
    let (offsets, _) = egg_offsets(scenario);
    let chord = offsets
        .windows(2)
        .map(|w| (w[1] - w[0]).norm())
        .fold(0.0, f64::max);
    let radius = scenario.goal.tolerance + chord;
    // Every fourth form is enough once the discs are grown by four chords.
    offsets
        .iter()
        .step_by(4)
        .chain(offsets.last())
        .map(|o| (target - o, radius + 3.0 * chord))
        .collect()
}

/// The egg's centroid path at the centroid's own speed limit, when every admissible form holds
/// a disc of radius ρ > 0 around its centroid (else the centroid may lie outside the region, or
/// even in an obstacle, and nothing bounds its path). The centroid then keeps the margin plus ρ
/// from obstacles and walls and must end within the tolerance of the goal; it moves at
/// ċ = ṗ + o'(q0) q̇0, with o = centroid − pole, so |ċ| ≤ S + L v_q0 where L bounds |o'| (the
/// largest chord over a scan of the form's bounds, times 1.1 for the arcs between). The time is
/// at least D / (S + L v_q0), with no acceleration term (o' need not be smooth).
fn egg_centroid_bound(
    scenario: &Scenario,
    room: &CellClearances,
    target: Vector2<f64>,
) -> Option<DurationBound> {
    let model = scenario.shape.model;
    let (lo, hi) = (&scenario.shape.lower, &scenario.shape.upper);
    let rho = inscribed::min_radius(&model, lo, hi);
    if rho <= 0.0 {
        return None;
    }
    let (offsets, h) = egg_offsets(scenario);
    let lipschitz = if h > 0.0 {
        1.1 * offsets
            .windows(2)
            .map(|w| (w[1] - w[0]).norm() / h)
            .fold(0.0, f64::max)
    } else {
        0.0
    };
    let speed = scenario.speed_limit() + lipschitz * scenario.v_max[0];
    let from = model.centroid(&scenario.start);
    let tolerance = scenario.goal.tolerance;
    let euclid = ((from - target).norm() - tolerance).max(0.0);
    let distance =
        euclidean_geodesic(room, from, &[(target, tolerance)], scenario.margin() + rho).max(euclid);
    (speed > 0.0).then(|| DurationBound {
        seconds: distance / speed,
        cruise: distance / speed,
        limit: "centroid",
    })
}

/// [`geodesic`] in metres.
pub fn euclidean_geodesic(
    room: &CellClearances,
    from: Vector2<f64>,
    ends: &[(Vector2<f64>, f64)],
    clearance: f64,
) -> f64 {
    geodesic(room, from, ends, clearance, &f64::hypot, 1.0)
}

/// A lower bound on the length under `norm` of any path from `from` to the union of the discs
/// `ends` through the points at least `clearance` from every obstacle and wall (the set F).
/// `norm(|d_x|, |d_y|)` is a norm that grows with each of |d_x| and |d_y| (the Euclidean one, or
/// a time per metre), and `norm(d) ≥ |d| / tail_speed` for every d.
///
/// Why it is never above the true length: clearance is 1-Lipschitz, so a cell whose centre has
/// less than `clearance` − half its diagonal holds no point of F, and a path in F only visits
/// the other cells ("open"). Follow a path from x₀ = `from`; let x_{k+1} be its first point in a
/// cell at Chebyshev distance exactly RING from x_k's cell. Up to x_{k+1} the path stays among
/// open cells nearer than RING to x_k's cell, 8-connected, so the graph below has the edge, and
/// N(x_{k+1} − x_k) is at least its weight, N of the gap between the two squares (the
/// difference vectors of two squares form a box, and N grows with each coordinate's size, so the
/// box's point nearest the origin is the least). Past the last x_m the path stays nearer than
/// RING to x_m's cell, so the disc meets that box, and it needs at least the distance from x_m's
/// square to the disc, over `tail_speed`. So the cheapest graph path plus that tail, minimised
/// over the cells whose box the disc meets, is below the path's length.
fn geodesic(
    room: &CellClearances,
    from: Vector2<f64>,
    ends: &[(Vector2<f64>, f64)],
    clearance: f64,
    norm: &dyn Fn(f64, f64) -> f64,
    tail_speed: f64,
) -> f64 {
    geodesic_search(room, from, ends, clearance, norm, tail_speed, true)
}

/// [`geodesic`], by A* (`guided`) or by plain Dijkstra (to check the A* against).
fn geodesic_search(
    room: &CellClearances,
    from: Vector2<f64>,
    ends: &[(Vector2<f64>, f64)],
    clearance: f64,
    norm: &dyn Fn(f64, f64) -> f64,
    tail_speed: f64,
    guided: bool,
) -> f64 {
    let (origin, cell, nx, ny) = (room.origin, room.cell, room.nx, room.ny);
    let open = room.open(clearance);
    let index = |p: Vector2<f64>| {
        let i = ((p.x - origin.x) / cell)
            .floor()
            .clamp(0.0, (nx - 1) as f64) as usize;
        let j = ((p.y - origin.y) / cell)
            .floor()
            .clamp(0.0, (ny - 1) as f64) as usize;
        j * nx + i
    };
    // Distance from `to` to the square of the cells within Chebyshev distance `reach` of k.
    let away = |k: usize, reach: f64, to: Vector2<f64>| {
        let (i, j) = ((k % nx) as f64, (k / nx) as f64);
        let lo = origin + Vector2::new((i - reach) * cell, (j - reach) * cell);
        let size = (2.0 * reach + 1.0) * cell;
        let nearest = Vector2::new(to.x.clamp(lo.x, lo.x + size), to.y.clamp(lo.y, lo.y + size));
        (nearest - to).norm()
    };
    // The rest of the way from the last x_m, in cell k: it stays nearer than RING to k, so it can
    // end in a disc only if the disc meets that box, and it is at least the distance from k's
    // square to the disc.
    // One disc round them all, to skip the cells far from every end at once (the egg's pole has
    // about two hundred).
    let (hub, hub_radius) = {
        let hub = ends.iter().map(|&(c, _)| c).sum::<Vector2<f64>>() / ends.len().max(1) as f64;
        let radius = ends
            .iter()
            .map(|&(c, r)| (c - hub).norm() + r)
            .fold(0.0, f64::max);
        (hub, radius)
    };
    let tail = |k: usize| {
        if away(k, (RING - 1) as f64, hub) > hub_radius {
            return f64::INFINITY;
        }
        ends.iter()
            .filter(|&&(to, radius)| away(k, (RING - 1) as f64, to) <= radius)
            .map(|&(to, radius)| (away(k, 0.0, to) - radius).max(0.0) / tail_speed)
            .fold(f64::INFINITY, f64::min)
    };
    let source = index(from);
    if !open[source] {
        // Only when `from` itself is not in F (a start the planner refuses anyway).
        return 0.0;
    }
    // Blocked cells per box in O(1): a summed-area table.
    let mut blocked = vec![0u32; (nx + 1) * (ny + 1)];
    for j in 0..ny {
        for i in 0..nx {
            let b = u32::from(!open[j * nx + i]);
            blocked[(j + 1) * (nx + 1) + i + 1] =
                b + blocked[j * (nx + 1) + i + 1] + blocked[(j + 1) * (nx + 1) + i]
                    - blocked[j * (nx + 1) + i];
        }
    }
    let blocked_in = |i0: usize, j0: usize, i1: usize, j1: usize| {
        blocked[(j1 + 1) * (nx + 1) + i1 + 1] + blocked[j0 * (nx + 1) + i0]
            - blocked[j0 * (nx + 1) + i1 + 1]
            - blocked[(j1 + 1) * (nx + 1) + i0]
    };
    // The steps to the cells at Chebyshev distance RING, each weighing the norm of its offset
    // less a cell on each axis.
    let gap = |d: i64| (d.abs() - 1).max(0) as f64;
    let ring: Vec<(i64, i64, f64)> = (-RING..=RING)
        .flat_map(|dj| (-RING..=RING).map(move |di| (di, dj)))
        .filter(|&(di, dj)| di.abs().max(dj.abs()) == RING)
        .map(|(di, dj)| (di, dj, norm(cell * gap(di), cell * gap(dj))))
        .collect();
    let rows = OpenRows::new(&open, nx, ny);
    let mut dist = vec![f64::INFINITY; nx * ny];
    let mut done = vec![false; nx * ny];
    // A* towards the ends, with h = λ (distance from the cell's square to the hub's disc): h
    // changes by at most λ |offset| along a step, which λ keeps below the step's weight, and
    // it is below every tail (1 / tail_speed ≥ λ). So h is consistent, the search settles
    // each cell at its Dijkstra distance, and it may stop once d + h reaches the best: the
    // same bound as Dijkstra's, from far fewer cells.
    let lambda = if guided {
        ring.iter()
            .map(|&(di, dj, weight)| weight / (cell * (di as f64).hypot(dj as f64)))
            .fold(1.0 / tail_speed, f64::min)
    } else {
        0.0
    };
    let reach = |k: usize| {
        let centre = origin
            + Vector2::new(
                ((k % nx) as f64 + 0.5) * cell,
                ((k / nx) as f64 + 0.5) * cell,
            );
        // Half a diagonal: the cell's centre may be that far from the path's point in it.
        let slack = cell * std::f64::consts::FRAC_1_SQRT_2;
        lambda * ((centre - hub).norm() - hub_radius - slack).max(0.0)
    };
    let mut heap = BinaryHeap::new();
    dist[source] = 0.0;
    heap.push(Item(reach(source), source));
    let mut best = f64::INFINITY;
    while let Some(Item(f, k)) = heap.pop() {
        if done[k] {
            continue;
        }
        // Weights and tails are never negative: nothing left can beat the best.
        if f >= best {
            break;
        }
        let d = dist[k];
        done[k] = true;
        best = best.min(d + tail(k));
        let (i, j) = ((k % nx) as i64, (k / nx) as i64);
        let inside = |a: i64, b: i64| a >= 0 && b >= 0 && a < nx as i64 && b < ny as i64;
        let (i0, j0) = ((i - RING).max(0), (j - RING).max(0));
        let (i1, j1) = ((i + RING).min(nx as i64 - 1), (j + RING).min(ny as i64 - 1));
        let clear = blocked_in(i0 as usize, j0 as usize, i1 as usize, j1 as usize) == 0;
        // Which ring cells the cell reaches without leaving its box (all when the box is clear).
        let linked = if clear {
            [u32::MAX; SIDE]
        } else {
            linked_ring(&rows.around(i, j))
        };
        for &(di, dj, weight) in &ring {
            let (a, b) = (i + di, j + dj);
            if !inside(a, b)
                || !open[b as usize * nx + a as usize]
                || linked[(dj + RING) as usize] >> (di + RING) & 1 == 0
            {
                continue;
            }
            let n = b as usize * nx + a as usize;
            let candidate = d + weight;
            if candidate < dist[n] {
                dist[n] = candidate;
                heap.push(Item(candidate + reach(n), n));
            }
        }
    }
    // Infinite only when no open cells join start and goal, which the planner's own reachability
    // check refuses first; the straight line then stands in.
    if best.is_finite() { best } else { 0.0 }
}

/// Cells across a step's box: the ring and what lies inside it.
const SIDE: usize = (2 * RING + 1) as usize;

/// The open cells as bits, a row at a time, padded with RING closed cells on either side, so
/// that a box's rows are a shift each.
struct OpenRows {
    words: usize,
    bits: Vec<u64>,
    ny: usize,
}

impl OpenRows {
    fn new(open: &[bool], nx: usize, ny: usize) -> OpenRows {
        // One spare word per row, read by a shift that straddles two.
        let words = (nx + 2 * RING as usize).div_ceil(64) + 1;
        let mut bits = vec![0u64; words * ny];
        for (k, _) in open.iter().enumerate().filter(|(_, o)| **o) {
            let x = k % nx + RING as usize;
            bits[(k / nx) * words + x / 64] |= 1 << (x % 64);
        }
        OpenRows { words, bits, ny }
    }

    /// The box of cells within Chebyshev distance RING of (i, j): row b, bit a for the cell
    /// (i − RING + a, j − RING + b); cells outside the room are closed.
    fn around(&self, i: i64, j: i64) -> [u32; SIDE] {
        let mut out = [0u32; SIDE];
        // Cell i − RING sits at padded bit i.
        let (word, shift) = (i as usize / 64, i as usize % 64);
        for (b, row) in out.iter_mut().enumerate() {
            let y = j - RING + b as i64;
            if y < 0 || y >= self.ny as i64 {
                continue;
            }
            let w = &self.bits[y as usize * self.words + word..];
            let mut v = w[0] >> shift;
            if shift > 0 {
                v |= w[1] << (64 - shift);
            }
            *row = (v & ((1 << SIDE) - 1)) as u32;
        }
        out
    }
}

/// The ring cells of a box (`open` as from [`OpenRows::around`]) that the centre reaches
/// through open cells nearer than RING, stepping to the 8 neighbours: bit a of row b set when
/// ring cell (a, b) is next to such a cell. The box's inside fills by dilating the centre's
/// row masks until nothing grows (the same cells a flood fill visits, tested against one).
fn linked_ring(open: &[u32; SIDE]) -> [u32; SIDE] {
    let grow = |x: u32| x | (x << 1) | (x >> 1);
    // Cells nearer than RING: rows and columns 1 to SIDE − 2.
    let inner = ((1u32 << (SIDE - 2)) - 1) << 1;
    let mut reached = [0u32; SIDE];
    reached[RING as usize] = 1 << RING;
    loop {
        let mut changed = false;
        for b in 1..SIDE - 1 {
            let next =
                (reached[b] | grow(reached[b - 1]) | grow(reached[b]) | grow(reached[b + 1]))
                    & open[b]
                    & inner;
            if next != reached[b] {
                reached[b] = next;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    std::array::from_fn(|b| {
        let above = if b > 0 { reached[b - 1] } else { 0 };
        let below = if b + 1 < SIDE { reached[b + 1] } else { 0 };
        grow(above) | grow(reached[b]) | grow(below)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::NEIGHBOURS;

    use crate::test_room::room;

    #[test]
    fn the_geodesic_bound_is_close_below_the_straight_line_in_an_empty_room() {
        let map = room("");
        let (from, to) = (Vector2::new(1.0, 1.0), Vector2::new(8.0, 6.0));
        for radius in [0.0, 0.5] {
            let d = euclidean_geodesic(
                &CellClearances::new(&map, 0.05, f64::INFINITY),
                from,
                &[(to, radius)],
                0.1,
            );
            let straight = (to - from).norm() - radius;
            assert!(d <= straight && d > 0.85 * straight, "{d} for {straight}");
        }
    }

    /// In the time norm, an empty room's geodesic is close below N of the straight line: along
    /// an axis that axis's own rate binds, diagonally the speed limit S.
    #[test]
    fn the_time_geodesic_is_close_below_the_straight_lines_time() {
        let map = room("");
        let (vx, vy, s): (f64, f64, f64) = (0.1, 0.2, 0.15);
        let norm = |dx: f64, dy: f64| (dx / vx).max(dy / vy).max(dx.hypot(dy) / s);
        let from = Vector2::new(1.0, 1.0);
        for to in [
            Vector2::new(8.0, 1.0),
            Vector2::new(1.0, 8.0),
            Vector2::new(6.0, 6.0),
        ] {
            let d: Vector2<f64> = to - from;
            let exact = norm(d.x.abs(), d.y.abs());
            let t = geodesic(
                &CellClearances::new(&map, 0.05, f64::INFINITY),
                from,
                &[(to, 0.0)],
                0.1,
                &norm,
                s.min(vx.hypot(vy)),
            );
            assert!(t <= exact && t > 0.85 * exact, "{t} for {exact} to {to:?}");
        }
        // Along x at v_x = 0.1: 70 s, where the Euclidean way at min(S, |v|) = 0.15 takes 46.7 s.
        let along = geodesic(
            &CellClearances::new(&map, 0.05, f64::INFINITY),
            from,
            &[(Vector2::new(8.0, 1.0), 0.0)],
            0.1,
            &norm,
            0.15,
        );
        assert!(along > 60.0, "{along}");
    }

    #[test]
    fn the_geodesic_bound_sees_the_detour_round_a_wall_and_stays_below_it() {
        // A wall from the floor to y = 9.4 at x = 5: from (1, 1) to (9, 1) keeping 0.1 m, the
        // shortest path goes over its top, 2 · |(1, 1) − (4.9, 9.4)| + 0.2 m ≈ 18.72 m or more.
        let map =
            room("[[obstacle]]\ntype = \"rectangle\"\ncenter = [5.0, 4.7]\nsize = [0.2, 9.4]\n");
        let d = euclidean_geodesic(
            &CellClearances::new(&map, 0.05, f64::INFINITY),
            Vector2::new(1.0, 1.0),
            &[(Vector2::new(9.0, 1.0), 0.0)],
            0.1,
        );
        let shortest = 2.0 * 3.9f64.hypot(8.4) + 0.2;
        assert!(d > 15.0 && d < shortest, "{d} for {shortest}");
    }

    /// The A* settles the same distances as Dijkstra, so the bound is the same, in rooms of
    /// random pillars, in both norms, to one end or to many.
    #[test]
    fn the_guided_geodesic_equals_dijkstras() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (vx, vy, s): (f64, f64, f64) = (0.1, 0.03, 0.08);
        let time = |dx: f64, dy: f64| (dx / vx).max(dy / vy).max(dx.hypot(dy) / s);
        for _ in 0..6 {
            let pillars: String = (0..25)
                .map(|_| {
                    format!(
                        "[[obstacle]]\ntype = \"circle\"\ncenter = [{:.3}, {:.3}]\nradius = {:.3}\n",
                        rng.random_range(1.5..8.5),
                        rng.random_range(1.5..8.5),
                        rng.random_range(0.1..0.6)
                    )
                })
                .collect();
            let cells = CellClearances::new(&room(&pillars), 0.05, f64::INFINITY);
            let from = Vector2::new(0.5, 0.5);
            let ends: Vec<(Vector2<f64>, f64)> = (0..rng.random_range(1..40))
                .map(|_| {
                    let c = Vector2::new(rng.random_range(8.8..9.5), rng.random_range(8.8..9.5));
                    (c, rng.random_range(0.0..0.3))
                })
                .collect();
            for (norm, tail_speed) in [
                (&f64::hypot as &dyn Fn(f64, f64) -> f64, 1.0),
                (&time, s.min(vx.hypot(vy))),
            ] {
                let guided = geodesic_search(&cells, from, &ends, 0.1, norm, tail_speed, true);
                let plain = geodesic_search(&cells, from, &ends, 0.1, norm, tail_speed, false);
                assert!(plain > 0.0, "a way exists");
                assert!(
                    (guided - plain).abs() <= 1e-9 * plain,
                    "A* {guided} against Dijkstra {plain}"
                );
            }
        }
    }

    /// The bit rows of a box are the room's cells, closed beyond its edges, for boxes that
    /// straddle words and edges.
    #[test]
    fn open_rows_give_each_boxs_cells() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (nx, ny) in [(5, 7), (100, 40), (130, 9), (64, 64)] {
            let open: Vec<bool> = (0..nx * ny).map(|_| rng.random_bool(0.6)).collect();
            let rows = OpenRows::new(&open, nx, ny);
            for j in 0..ny as i64 {
                for i in 0..nx as i64 {
                    let got = rows.around(i, j);
                    for b in 0..SIDE as i64 {
                        for a in 0..SIDE as i64 {
                            let (x, y) = (i - RING + a, j - RING + b);
                            let want = x >= 0
                                && y >= 0
                                && x < nx as i64
                                && y < ny as i64
                                && open[y as usize * nx + x as usize];
                            assert_eq!(got[b as usize] >> a & 1 == 1, want, "({x}, {y})");
                        }
                    }
                }
            }
        }
    }

    /// The dilation links the same ring cells as a flood fill from the centre through open
    /// cells nearer than RING, on random boxes from nearly empty to nearly full.
    #[test]
    fn the_ring_is_linked_as_a_flood_fill_links_it() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let r = RING as usize;
        for round in 0..2000 {
            let density = 0.3 + 0.7 * (round % 10) as f64 / 10.0;
            let mut open = [0u32; SIDE];
            for (b, row) in open.iter_mut().enumerate() {
                for a in 0..SIDE {
                    if (a, b) == (r, r) || rng.random_bool(density) {
                        *row |= 1 << a;
                    }
                }
            }
            let is_open = |a: usize, b: usize| open[b] >> a & 1 == 1;
            let mut reached = [[false; SIDE]; SIDE];
            reached[r][r] = true;
            let mut stack = vec![(r, r)];
            while let Some((a, b)) = stack.pop() {
                for (da, db) in NEIGHBOURS {
                    let (x, y) = (a as i64 + da, b as i64 + db);
                    if x < 1 || y < 1 || x > SIDE as i64 - 2 || y > SIDE as i64 - 2 {
                        continue;
                    }
                    let (x, y) = (x as usize, y as usize);
                    if !reached[y][x] && is_open(x, y) {
                        reached[y][x] = true;
                        stack.push((x, y));
                    }
                }
            }
            let linked = linked_ring(&open);
            for b in 0..SIDE {
                for a in 0..SIDE {
                    if a.abs_diff(r).max(b.abs_diff(r)) != r {
                        continue;
                    }
                    let want = NEIGHBOURS.iter().any(|&(da, db)| {
                        let (x, y) = (a as i64 + da, b as i64 + db);
                        (0..SIDE as i64).contains(&x)
                            && (0..SIDE as i64).contains(&y)
                            && reached[y as usize][x as usize]
                    });
                    assert_eq!(linked[b] >> a & 1 == 1, want, "ring cell ({a}, {b})");
                }
            }
        }
    }

    #[test]
    fn rest_to_rest_is_the_bang_bang_time() {
        // 1 m at a = 1 without reaching v = 10: 2 s; with v = 0.5: 0.5 + 1.5 + 0.5 s.
        assert!((rest_to_rest(1.0, 10.0, 1.0) - 2.0).abs() < 1e-12);
        assert!((rest_to_rest(1.0, 0.5, 1.0) - 2.5).abs() < 1e-12);
        assert_eq!(rest_to_rest(0.0, 1.0, 1.0), 0.0);
        assert_eq!(rest_to_rest(1.0, 0.0, 1.0), 0.0);
    }
}
