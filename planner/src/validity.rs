//! Validity of configurations and of whole tree edges (the paper checks only end states and
//! misses obstacles inside the region: errata E7).
//!
//! A configuration is free when (a) its region contains no obstacle and (b) its boundary keeps at
//! least `margin` from every obstacle and wall. (b) is measured on an n-point polygon; the true
//! curve lies within the chord error δ = max|Φ_ss| / (8 n²) of it, so the clearance used is the
//! polygon's minus δ.
//!
//! An edge (one segment of constant acceleration) is valid when its configurations stay inside
//! the parameter bounds, its rates inside v_max, the motion within what the robots can follow
//! (`MotionLimit`: the boundary speed below (1 − ε) v for constant speed; in even spacing, every
//! robot below (1 − ε) × its top speed) and every intermediate configuration is free. The last part is conservative advancement: with V an
//! upper bound on the speed of every boundary point over the edge, if the clearance at t_k is
//! c_k ≥ margin + η then no boundary point can come closer than margin to any obstacle before
//! t_k + (c_k − margin)/V, so the next check is taken there. Because the boundary never touches
//! an obstacle in between, no obstacle point can cross into the region, and "no obstacle inside"
//! checked at t_k holds throughout. Clearances below margin + η end the edge as invalid, which
//! only rejects motions that graze the margin.

use crate::map::{Blocker, Map};
use crate::motion::MotionLimit;
use crate::outline;
use crate::scenario::Scenario;
use nalgebra::Vector2;
use region::boundary::Segment;
use region::shapes::{Config, MAX_DOF, ShapeModel};

/// Smallest excess clearance over the margin that lets conservative advancement move on (m).
const ETA: f64 = 1e-3;

/// Why a configuration is not free.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Collision {
    /// The boundary comes closer than the margin to something.
    TooClose {
        /// What.
        blocker: Blocker,
        /// Clearance found (m), chord error taken off.
        clearance: f64,
    },
    /// An obstacle lies inside the region.
    Encloses(usize),
    /// The boundary turns tighter than the scenario's `min_turn_radius` (radius found, m).
    TooSharp(f64),
}

/// The scenario's `min_turn_radius`, with what it takes to bound the radius over a box.
struct TurnLimit {
    radius: f64,
    /// Crooked egg: the smallest radius of curvature tabulated over q0 ∈ [−4, 4].
    egg: Vec<f64>,
}

/// Entries of the egg's table.
const EGG_TURNS: usize = 801;

impl TurnLimit {
    /// `lo`, `hi`: the scenario's bounds. The egg's table is filled only over its q0 range and
    /// the two entries beyond either end that `smallest` reads (the rest is never read).
    fn new(model: &ShapeModel, radius: f64, lo: &Config, hi: &Config) -> TurnLimit {
        let egg = match model {
            ShapeModel::CrookedEgg { .. } => {
                let h = 8.0 / (EGG_TURNS - 1) as f64;
                let first = (((lo[0] + 4.0) / h).floor() as usize).saturating_sub(2);
                let last = (((hi[0] + 4.0) / h).ceil() as usize + 2).min(EGG_TURNS - 1);
                (0..EGG_TURNS)
                    .map(|i| {
                        let q0 = -4.0 + h * i as f64;
                        if (first..=last).contains(&i) {
                            model.curvature_radius(&[q0, 0.0, 0.0, 0.0])
                        } else {
                            0.0
                        }
                    })
                    .collect()
            }
            _ => Vec::new(),
        };
        TurnLimit { radius, egg }
    }

    /// The smallest radius of curvature over the box [lo, hi]. Ellipses: min(a, b)²/max(a, b)
    /// grows with the shorter axis and shrinks with the longer, so the extremes are at the
    /// box's corners. Egg: the table's entries over the q0 range and one on either side.
    fn smallest(&self, model: &ShapeModel, lo: &Config, hi: &Config) -> f64 {
        match model {
            ShapeModel::CrookedEgg { .. } => {
                let h = 8.0 / (EGG_TURNS - 1) as f64;
                let i0 = (((lo[0] + 4.0) / h).floor() as usize).saturating_sub(1);
                let i1 = (((hi[0] + 4.0) / h).ceil() as usize + 1).min(EGG_TURNS - 1);
                self.egg[i0.min(i1)..=i1]
                    .iter()
                    .copied()
                    .fold(f64::INFINITY, f64::min)
            }
            ShapeModel::Ellipse => [
                (lo[0], hi[1]),
                (hi[0], lo[1]),
                (lo[0], lo[1]),
                (hi[0], hi[1]),
            ]
            .iter()
            .map(|&(a, b)| model.curvature_radius(&[a, b, 0.0, 0.0]))
            .fold(f64::INFINITY, f64::min),
            _ => model
                .curvature_radius(&[lo[0], 0.0, 0.0, 0.0])
                .min(model.curvature_radius(&[hi[0], 0.0, 0.0, 0.0])),
        }
    }
}

/// Counters of the work done, for planner statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CheckStats {
    /// Configuration clearance evaluations.
    pub configurations: u64,
    /// Edges checked.
    pub edges: u64,
    /// Edges found valid.
    pub valid_edges: u64,
}

/// The planner's validity checker for one scenario.
pub struct Checker {
    map: Map,
    model: ShapeModel,
    lower: Config,
    upper: Config,
    u_max: Config,
    v_max: Config,
    margin: f64,
    motion: MotionLimit,
    n: usize,
    /// The model's `ring(n)`: boundary points without trigonometry per point.
    ring: Vec<(f64, f64)>,
    polygon: Vec<Vector2<f64>>,
    turn: Option<TurnLimit>,
    /// Work counters.
    pub stats: CheckStats,
}

/// Per-coordinate extremes of a quadratic segment.
pub fn segment_box(seg: &Segment, dof: usize) -> (Config, Config) {
    let (mut lo, mut hi) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
    let (end, _) = seg.end_state();
    for j in 0..dof {
        let (mut a, mut b) = (seg.q[j].min(end[j]), seg.q[j].max(end[j]));
        if seg.u[j] != 0.0 {
            let tv = -seg.qd[j] / seg.u[j];
            if tv > 0.0 && tv < seg.duration {
                let x = seg.q[j] + tv * (seg.qd[j] + 0.5 * tv * seg.u[j]);
                a = a.min(x);
                b = b.max(x);
            }
        }
        (lo[j], hi[j]) = (a, b);
    }
    (lo, hi)
}

impl Checker {
    /// A checker for the scenario's room, shape and limits.
    pub fn new(scenario: &Scenario) -> Checker {
        Checker {
            map: Map::new(scenario),
            model: scenario.shape.model,
            lower: scenario.shape.lower,
            upper: scenario.shape.upper,
            u_max: scenario.u_max,
            v_max: scenario.v_max,
            margin: scenario.margin(),
            motion: MotionLimit::new(scenario),
            n: scenario.planner.polygon_points,
            ring: outline::ring(&scenario.shape.model, scenario.planner.polygon_points),
            polygon: Vec::with_capacity(scenario.planner.polygon_points),
            turn: (scenario.min_turn_radius() > 0.0).then(|| {
                TurnLimit::new(
                    &scenario.shape.model,
                    scenario.min_turn_radius(),
                    &scenario.shape.lower,
                    &scenario.shape.upper,
                )
            }),
            stats: CheckStats::default(),
        }
    }

    /// The room.
    pub fn map(&self) -> &Map {
        &self.map
    }

    /// The bound on motions the robots can follow.
    pub fn motion(&self) -> &MotionLimit {
        &self.motion
    }

    /// Clearance of configuration q (chord error `chord` taken off) and whether it encloses an
    /// obstacle.
    fn clearance(&mut self, q: &Config, chord: f64) -> (f64, Blocker, Option<usize>) {
        self.stats.configurations += 1;
        outline::trace(&self.model, q, &self.ring, &mut self.polygon);
        let convex = !matches!(self.model, ShapeModel::CrookedEgg { .. });
        let c = self.map.clearance(&self.polygon, convex);
        (c.distance - chord, c.nearest, c.contains)
    }

    fn chord_error(&self, lo: &Config, hi: &Config) -> f64 {
        self.model.curvature_bound(lo, hi) / (8.0 * (self.n * self.n) as f64)
    }

    /// Is q free (margin kept, nothing enclosed)? Also checks the parameter bounds' domain.
    pub fn check_config(&mut self, q: &Config) -> Result<f64, Collision> {
        if let Some(turn) = &self.turn {
            let r = turn.smallest(&self.model, q, q);
            if r < turn.radius {
                return Err(Collision::TooSharp(r));
            }
        }
        let chord = self.chord_error(q, q);
        let (c, blocker, contains) = self.clearance(q, chord);
        if let Some(i) = contains {
            return Err(Collision::Encloses(i));
        }
        if c < self.margin {
            return Err(Collision::TooClose {
                blocker,
                clearance: c,
            });
        }
        Ok(c)
    }

    /// Whether q lies inside the scenario's parameter bounds.
    pub fn in_bounds(&self, q: &Config) -> bool {
        (0..self.model.dof()).all(|j| q[j] >= self.lower[j] && q[j] <= self.upper[j])
    }

    /// Validity of a whole edge (see the module comment for why this is sound).
    pub fn check_segment(&mut self, seg: &Segment) -> bool {
        self.stats.edges += 1;
        let dof = self.model.dof();
        let (lo, hi) = segment_box(seg, dof);
        if !self.in_bounds(&lo) || !self.in_bounds(&hi) {
            return false;
        }
        let (_, qd_end) = seg.end_state();
        let mut rate = [0.0; MAX_DOF];
        for j in 0..dof {
            rate[j] = seg.qd[j].abs().max(qd_end[j].abs());
            let slack = 1e-9 * (1.0 + self.v_max[j]);
            if rate[j] > self.v_max[j] + slack
                || seg.u[j].abs() > self.u_max[j] * (1.0 + 1e-9) + 1e-12
            {
                return false;
            }
        }
        if !self.motion.allows(&lo, &hi, &rate) {
            return false;
        }
        // Conservative advancement needs how fast the boundary itself moves.
        let speed = self.model.speed_bound(&lo, &hi, &rate);
        if let Some(turn) = &self.turn
            && turn.smallest(&self.model, &lo, &hi) < turn.radius
        {
            return false;
        }
        let chord = self.chord_error(&lo, &hi);
        let mut t = 0.0;
        loop {
            let (q, _) = seg.state_after(t);
            let (c, _, contains) = self.clearance(&q, chord);
            if contains.is_some() || c < self.margin + ETA {
                return false;
            }
            if t >= seg.duration || speed == 0.0 {
                break;
            }
            t = (t + (c - self.margin) / speed).min(seg.duration);
        }
        self.stats.valid_edges += 1;
        true
    }

    /// Validity of a chain of segments.
    pub fn check_path(&mut self, segments: &[Segment]) -> bool {
        segments.iter().all(|s| self.check_segment(s))
    }
}
