//! The default search: bidirectional RRT-Connect (Kuffner & LaValle 2000) with exact steering,
//! guided by the room's geodesic.
//!
//! Why not the paper's Algorithm 1 (`rrt`): random constant controls only explore as far as
//! random accelerations carry a vertex, and in a room of 10 m with rates of a few tenths most
//! random controls soon break the boundary speed limit, so its trees stall before the first
//! obstacle. The shape's configuration follows a fully actuated double integrator, so any
//! collision-free path of configurations can be flown exactly: this search connects
//! configurations at rest by straight rest-to-rest moves (`steer::straight_limited`, slowed
//! where the boundary would outrun the robots), each checked whole by `Checker::check_path`.
//! Every vertex is at rest, so any chain of vertices is a valid motion, and the goal tree's
//! moves can be flown backwards.
//!
//! Narrow passages are found by sampling where they are: half the samples lie on the centroid's
//! geodesic to the goal (the heuristic's thinnest field, which only passes corridors some
//! admissible shape fits through), jittered, with the shape lined up with the geodesic's
//! direction — long axis along it for ellipses, the form narrowest across it for the egg —
//! and the rest are uniform over the configuration bounds. Every length (extension step, jitter)
//! follows from the region's size, so the same settings work from 1 m to 20 m rooms.

use crate::heuristic::Heuristic;
use crate::nearest::NearestIndex;
use crate::rrt::{Budget, Progress, SearchResult, SearchSettings, Termination, Vertex};
use crate::scenario::Scenario;
use crate::steer::{self, State};
use crate::validity::Checker;
use nalgebra::Vector2;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use region::boundary::Segment;
use region::shapes::{Config, MAX_DOF, ShapeModel};
use std::f64::consts::PI;

/// Directions tabulated for the egg's narrowest form.
const DIRECTIONS: usize = 72;

/// Share of samples taken on the geodesic.
const GUIDED: f64 = 0.5;

/// One search tree: configurations at rest and their parents.
struct Tree {
    q: Vec<Config>,
    parent: Vec<Option<usize>>,
    /// The goal tree is flown from child to parent, so its moves are checked that way.
    towards_root: bool,
    index: NearestIndex,
}

impl Tree {
    fn new(space: &Space, towards_root: bool) -> Tree {
        let (ci, cj) = space.model.centre_indices();
        let weight = space.weight[ci].min(space.weight[cj]);
        Tree {
            q: Vec::new(),
            parent: Vec::new(),
            towards_root,
            index: NearestIndex::new((ci, cj), &space.lo, &space.hi, space.step / weight, weight),
        }
    }

    fn push(&mut self, q: Config, parent: Option<usize>) -> usize {
        self.q.push(q);
        self.parent.push(parent);
        let id = self.q.len() - 1;
        self.index.insert(id, &q);
        id
    }
}

enum Extend {
    Reached(usize),
    Advanced(usize),
    Trapped,
}

/// The planner's view of the scenario: bounds, metric, samplers.
struct Space<'a> {
    scenario: &'a Scenario,
    model: ShapeModel,
    dof: usize,
    lo: Config,
    hi: Config,
    /// Per-coordinate bound on boundary displacement per unit change (the metric's weights).
    weight: Config,
    /// Extension step (m of boundary displacement).
    step: f64,
    /// Geodesic points and unit tangents.
    guide: Vec<(Vector2<f64>, Vector2<f64>)>,
    /// Egg: the form narrowest across each tabulated direction.
    egg_narrowest: Vec<f64>,
}

impl<'a> Space<'a> {
    fn new(scenario: &'a Scenario, heuristic: &Heuristic) -> Space<'a> {
        let model = scenario.shape.model;
        let dof = model.dof();
        let (lo, hi) = (scenario.shape.lower, scenario.shape.upper);
        let mut weight = [0.0; MAX_DOF];
        for j in 0..dof {
            let mut unit = [0.0; MAX_DOF];
            unit[j] = 1.0;
            weight[j] = model.speed_bound(&lo, &hi, &unit);
        }
        // The radius of the disc of the region's area: its size, whatever the room's.
        let step = (model.area(&scenario.start) / PI).sqrt();
        let path = heuristic
            .thinnest()
            .descend(model.centroid(&scenario.start));
        let guide = resample(&path, step / 2.0);
        let egg_narrowest = match model {
            ShapeModel::CrookedEgg { .. } => narrowest_forms(&model),
            _ => Vec::new(),
        };
        Space {
            scenario,
            model,
            dof,
            lo,
            hi,
            weight,
            step,
            guide,
            egg_narrowest,
        }
    }

    fn distance(&self, a: &Config, b: &Config) -> f64 {
        (0..self.dof)
            .map(|j| self.weight[j] * (a[j] - b[j]).abs())
            .sum()
    }

    fn uniform(&self, rng: &mut ChaCha8Rng) -> Config {
        let mut q = [0.0; MAX_DOF];
        for j in 0..self.dof {
            q[j] = if self.hi[j] > self.lo[j] {
                rng.random_range(self.lo[j]..self.hi[j])
            } else {
                self.lo[j]
            };
        }
        q
    }

    /// A form lined up with direction `t`, its centroid placed at `c`.
    fn aligned(&self, rng: &mut ChaCha8Rng, c: Vector2<f64>, t: Vector2<f64>) -> Config {
        let mut q = self.uniform(rng);
        let along_x = t.x.abs() >= t.y.abs();
        let area = self.model.area(&self.scenario.start);
        let round = (area / PI).sqrt();
        let pick = |rng: &mut ChaCha8Rng, lo: f64, hi: f64| {
            let (lo, hi) = (lo.min(hi), lo.max(hi));
            if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            }
        };
        match self.model {
            ShapeModel::RotatedEllipse { .. } => {
                // Half the samples at the thinnest: a corridor just wider than it leaves
                // no room for anything rounder.
                q[0] = if rng.random_bool(0.5) {
                    self.hi[0]
                } else {
                    pick(rng, round.clamp(self.lo[0], self.hi[0]), self.hi[0])
                };
                // The long axis along t, turned by half turns into the bounds; the jitter is
                // mostly small, for the same reason.
                let base = t.y.atan2(t.x) + 0.15 * rng.random_range(-1.0f64..1.0).powi(3);
                let options: Vec<f64> = (-4..=4)
                    .map(|k| base + k as f64 * PI)
                    .filter(|p| *p >= self.lo[3] && *p <= self.hi[3])
                    .collect();
                if !options.is_empty() {
                    q[3] = options[rng.random_range(0..options.len())];
                }
            }
            ShapeModel::ConstantAreaEllipse { .. } => {
                let mid = round.clamp(self.lo[0], self.hi[0]);
                q[0] = if along_x {
                    pick(rng, mid, self.hi[0])
                } else {
                    pick(rng, self.lo[0], mid)
                };
            }
            ShapeModel::Ellipse => {
                let (ma, mb) = (
                    (self.lo[0] + self.hi[0]) / 2.0,
                    (self.lo[1] + self.hi[1]) / 2.0,
                );
                (q[0], q[1]) = if along_x {
                    (pick(rng, ma, self.hi[0]), pick(rng, self.lo[1], mb))
                } else {
                    (pick(rng, self.lo[0], ma), pick(rng, mb, self.hi[1]))
                };
            }
            ShapeModel::CrookedEgg { .. } => {
                let angle = t.y.atan2(t.x).rem_euclid(PI);
                let k = ((angle / PI * DIRECTIONS as f64).round() as usize) % DIRECTIONS;
                q[0] = (self.egg_narrowest[k] + rng.random_range(-0.3..0.3))
                    .clamp(self.lo[0], self.hi[0]);
            }
        }
        self.place(q, c)
    }

    /// q with its centre coordinates moved so that its centroid is at c (None outside bounds).
    fn place(&self, mut q: Config, c: Vector2<f64>) -> Config {
        let (ci, cj) = self.model.centre_indices();
        let now = self.model.centroid(&q);
        q[ci] = (q[ci] + c.x - now.x).clamp(self.lo[ci], self.hi[ci]);
        q[cj] = (q[cj] + c.y - now.y).clamp(self.lo[cj], self.hi[cj]);
        q
    }

    /// A sample, and whether it lies on the guide.
    fn sample(&self, rng: &mut ChaCha8Rng) -> (Config, bool) {
        if self.guide.is_empty() || !rng.random_bool(GUIDED) {
            return (self.uniform(rng), false);
        }
        let (p, t) = self.guide[rng.random_range(0..self.guide.len())];
        let jitter = Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
            * (0.5 * self.step);
        (self.aligned(rng, p + jitter, t), true)
    }

    /// A goal candidate: the full goal configuration when every coordinate has one; else a
    /// form lined up with the geodesic's last direction (or any form) at the goal point, with
    /// the coordinates that have goals set inside their tolerance. The caller keeps it only if
    /// it meets the whole goal and is free.
    fn goal(&self, rng: &mut ChaCha8Rng) -> Config {
        let goal = &self.scenario.goal;
        if let Some(q) = goal.full(&self.model) {
            return q;
        }
        let [x, y] = goal.point(&self.model);
        let c = Vector2::new(x, y);
        let mut q = match self.guide.last() {
            Some(&(_, t)) if rng.random_bool(0.5) => self.aligned(rng, c, t),
            _ => self.place(self.uniform(rng), c),
        };
        for (j, g) in goal.coordinates.iter().enumerate().take(self.dof) {
            if let Some((v, tol)) = *g {
                q[j] = if tol > 0.0 {
                    v + rng.random_range(-tol..tol)
                } else {
                    v
                };
            }
        }
        // Fixing a form coordinate moves the centroid: put it back on its goal.
        let (ci, cj) = self.model.centre_indices();
        if goal.centroid.is_some()
            && goal.coordinates[ci].is_none()
            && goal.coordinates[cj].is_none()
        {
            q = self.place(q, c);
        }
        q
    }

    fn in_bounds(&self, q: &Config) -> bool {
        (0..self.dof).all(|j| q[j] >= self.lo[j] && q[j] <= self.hi[j])
    }

    /// The move between two configurations at rest, if valid.
    fn motion(&self, checker: &mut Checker, a: &Config, b: &Config) -> Option<Vec<Segment>> {
        let sc = self.scenario;
        let segs =
            steer::straight_limited(&self.model, a, b, &sc.u_max, &sc.v_max, checker.motion())?;
        checker.check_path(&segs).then_some(segs)
    }

    /// One step of at most `step` from the tree's nearest vertex towards `target`; with `slide`,
    /// a blocked step may move the centre alone instead.
    fn extend(
        &self,
        checker: &mut Checker,
        tree: &mut Tree,
        target: &Config,
        slide: bool,
    ) -> Extend {
        let (near, d) = tree
            .index
            .nearest(&tree.q, target, |a, b| self.distance(a, b))
            .expect("trees are never empty");
        let from = tree.q[near];
        let (to, reached) = if d <= self.step {
            (*target, true)
        } else {
            let f = self.step / d;
            let mut q = from;
            for j in 0..self.dof {
                q[j] += (target[j] - from[j]) * f;
            }
            (q, false)
        };
        let (to, reached) = match self.step_valid(checker, tree, &from, &to) {
            true => (to, reached),
            false if !slide => return Extend::Trapped,
            false => {
                // A form that fits a corridor rarely fits halfway to a random one: carry the
                // form along and move its centre alone towards the target's. (Not in the greedy
                // connect: a slide never reaches its target, so it would run on to the wall.)
                let Some(slid) = self.slide(&from, target, d) else {
                    return Extend::Trapped;
                };
                if !self.step_valid(checker, tree, &from, &slid) {
                    return Extend::Trapped;
                }
                (slid, false)
            }
        };
        let id = tree.push(to, Some(near));
        if reached {
            Extend::Reached(id)
        } else {
            Extend::Advanced(id)
        }
    }
}

impl Space<'_> {
    /// Whether the move between `from` (in the tree) and `to` is valid in the direction the
    /// tree's moves are flown.
    fn step_valid(&self, checker: &mut Checker, tree: &Tree, from: &Config, to: &Config) -> bool {
        let (a, b) = if tree.towards_root {
            (to, from)
        } else {
            (from, to)
        };
        self.motion(checker, a, b).is_some()
    }

    /// `from` with its form kept and its centroid moved by up to one step towards `target`'s
    /// (`d`: the metric distance between the two); None when the centroids coincide.
    fn slide(&self, from: &Config, target: &Config, d: f64) -> Option<Config> {
        let (a, b) = (self.model.centroid(from), self.model.centroid(target));
        let gap = b - a;
        let (ci, cj) = self.model.centre_indices();
        let weight = self.weight[ci].max(self.weight[cj]);
        let len = gap.norm() * weight;
        if len <= 1e-12 || d <= 0.0 {
            return None;
        }
        let c = a + gap * (self.step / len).min(1.0);
        let q = self.place(*from, c);
        (q != *from).then_some(q)
    }
}

/// Points along a polyline, `spacing` apart, each with the local direction of travel.
fn resample(path: &[Vector2<f64>], spacing: f64) -> Vec<(Vector2<f64>, Vector2<f64>)> {
    if path.len() < 2 {
        return Vec::new();
    }
    let mut out = Vec::new();
    let mut carry = 0.0;
    for w in path.windows(2) {
        let d = w[1] - w[0];
        let len = d.norm();
        if len == 0.0 {
            continue;
        }
        let mut s = carry;
        while s < len {
            out.push((w[0] + d * (s / len), d / len));
            s += spacing;
        }
        carry = s - len;
    }
    // Directions from a wider window: the 8-neighbour steps zig-zag at cell scale.
    let k = 3;
    (0..out.len())
        .map(|i| {
            let (a, b) = (
                out[i.saturating_sub(k)].0,
                out[(i + k).min(out.len() - 1)].0,
            );
            let t = b - a;
            let t = if t.norm() > 0.0 {
                t / t.norm()
            } else {
                out[i].1
            };
            (out[i].0, t)
        })
        .collect()
}

/// For each of `DIRECTIONS` directions over a half turn, the egg form whose width across it is
/// smallest.
fn narrowest_forms(model: &ShapeModel) -> Vec<f64> {
    let forms: Vec<(f64, Vec<Vector2<f64>>)> = (0..=160)
        .map(|i| {
            let q0 = -4.0 + 8.0 * i as f64 / 160.0;
            (q0, model.polygon(&[q0, 0.0, 0.0, 0.0], 96))
        })
        .collect();
    (0..DIRECTIONS)
        .map(|k| {
            let a = PI * k as f64 / DIRECTIONS as f64;
            let across = Vector2::new(-a.sin(), a.cos());
            let width = |poly: &Vec<Vector2<f64>>| {
                let (lo, hi) = poly
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                        (l.min(p.dot(&across)), h.max(p.dot(&across)))
                    });
                hi - lo
            };
            forms
                .iter()
                .min_by(|x, y| width(&x.1).total_cmp(&width(&y.1)))
                .map(|f| f.0)
                .expect("forms are tabulated")
        })
        .collect()
}

fn path_to_root(tree: &Tree, mut v: usize) -> Vec<Config> {
    let mut out = vec![tree.q[v]];
    while let Some(p) = tree.parent[v] {
        out.push(tree.q[p]);
        v = p;
    }
    out
}

/// Drops intermediate vertices where a direct move between two of them is valid (random
/// pairs, as OMPL's `reduceVertices`).
fn reduce(
    space: &Space,
    checker: &mut Checker,
    rng: &mut ChaCha8Rng,
    mut path: Vec<Config>,
) -> Vec<Config> {
    let attempts = 2 * path.len();
    for _ in 0..attempts {
        if path.len() < 3 {
            break;
        }
        let i = rng.random_range(0..path.len() - 2);
        let j = rng.random_range(i + 2..path.len());
        if space.motion(checker, &path[i], &path[j]).is_some() {
            path.drain(i + 1..j);
        }
    }
    path
}

/// Runs the search from the scenario's start (assumed free).
pub fn search(
    scenario: &Scenario,
    checker: &mut Checker,
    heuristic: &Heuristic,
    settings: &SearchSettings,
    progress: &mut dyn FnMut(&Progress),
) -> SearchResult {
    let space = Space::new(scenario, heuristic);
    let model = space.model;
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let mut start = Tree::new(&space, false);
    start.push(scenario.start, None);
    let mut goal = Tree::new(&space, true);
    let mut budget = Budget::new(settings);
    let mut iterations = 0;
    let mut best = (scenario.goal.distance(&model, &scenario.start), 0usize);
    // (start-tree vertex, goal-tree vertex) where the trees met.
    let mut met: Option<(usize, usize)> = None;
    let termination = loop {
        if met.is_some() {
            break Termination::Solved;
        }
        let size = start.q.len() + goal.q.len();
        if let Some(t) = budget.exhausted(iterations, size, best.0, progress) {
            break t;
        }
        iterations += 1;
        // Goal roots: until one is free, and now and then another (a different form may be
        // the one the start tree can reach).
        if goal.q.is_empty() || (goal.q.len() < 50 && iterations % 50 == 0) {
            let q = space.goal(&mut rng);
            if space.in_bounds(&q)
                && scenario.goal.contains(&model, &q)
                && checker.check_config(&q).is_ok()
            {
                goal.push(q, None);
            }
            if goal.q.is_empty() {
                continue;
            }
        }
        let from_start = iterations % 2 == 0;
        let (a, b) = if from_start {
            (&mut start, &mut goal)
        } else {
            (&mut goal, &mut start)
        };
        // Only guided samples slide: they lie along the corridors, and slides towards uniform
        // ones flood the tree with copies of one form (a cluttered egg room with a turn-radius
        // limit grew 30 000 vertices in 2 s and never connected, against 53 without).
        let (target, guided) = space.sample(&mut rng);
        let new = match space.extend(checker, a, &target, guided) {
            Extend::Reached(i) | Extend::Advanced(i) => i,
            Extend::Trapped => continue,
        };
        if from_start {
            let d = scenario.goal.distance(&model, &a.q[new]);
            if d < best.0 {
                best = (d, new);
            }
        }
        let towards = a.q[new];
        // The greedy connect can take many steps across a large room: the clock is read before
        // each, so the time budget holds within an iteration too.
        while !budget.out_of_time() {
            match space.extend(checker, b, &towards, false) {
                Extend::Advanced(_) => continue,
                Extend::Trapped => break,
                Extend::Reached(j) => {
                    met = Some(if from_start { (new, j) } else { (j, new) });
                    break;
                }
            }
        }
    };

    let (waypoints, goal_dist) = match met {
        Some((s, g)) => {
            let mut path = path_to_root(&start, s);
            path.reverse();
            path.extend(path_to_root(&goal, g).into_iter().skip(1));
            (reduce(&space, checker, &mut rng, path), 0.0)
        }
        None => {
            let mut path = path_to_root(&start, best.1);
            path.reverse();
            (path, best.0)
        }
    };
    let mut segments: Vec<Segment> = Vec::new();
    for w in waypoints.windows(2) {
        let t0 = segments.last().map_or(0.0, |s| s.t1());
        let moves = space
            .motion(checker, &w[0], &w[1])
            .expect("every move of the path was checked in the direction it is flown");
        segments.extend(moves.into_iter().map(|mut s| {
            s.t0 += t0;
            s
        }));
    }
    let mut tree: Vec<Vertex> = Vec::with_capacity(start.q.len() + goal.q.len());
    let offset = start.q.len();
    for (t, shift) in [(&start, 0), (&goal, offset)] {
        for (q, p) in t.q.iter().zip(&t.parent) {
            tree.push(Vertex {
                state: State {
                    q: *q,
                    qd: [0.0; MAX_DOF],
                },
                parent: p.map(|p| p + shift),
                edge: None,
                heuristic: heuristic.value(q),
            });
        }
    }
    SearchResult {
        segments,
        termination,
        goal_distance: goal_dist,
        iterations,
        tree,
    }
}
