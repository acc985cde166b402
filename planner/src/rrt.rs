//! Algorithm 1: the kinodynamic RRT of the paper, with sound edges and exact goal connection.
//!
//! Each iteration picks a vertex — with probability α uniformly from the tree, otherwise
//! uniformly among the k vertices nearest the goal by geodesic distance — applies a random
//! constant acceleration u for one step (closed form: q + q̇t + ut²/2) and keeps the new vertex if
//! the whole edge is valid (`validity`). As in KPIECE's goal bias, a vertex picked from the
//! nearest set is penalised so the search does not hammer one dead end. A vertex that comes
//! within `connect_radius` of the goal tries exact steering to the goal state at rest
//! (`steer`); the first steering that is valid ends the search.

use crate::heuristic::Heuristic;
use crate::scenario::Scenario;
use crate::steer::{self, State};
use crate::validity::Checker;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use region::boundary::Segment;
use region::shapes::{Config, MAX_DOF};
use std::time::Instant;

/// How many nearest-to-goal vertices are kept for goal-biased selection (KPIECE's
/// max_close_samples).
const CLOSE_SET: usize = 30;

/// One tree vertex.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vertex {
    /// State.
    pub state: State,
    /// Parent vertex.
    pub parent: Option<usize>,
    /// The edge from the parent (t0 = 0).
    pub edge: Option<Segment>,
    /// Geodesic distance of the centroid to the goal.
    pub heuristic: f64,
}

/// Why the search stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// Connected exactly to the goal.
    Solved,
    /// The scenario's iteration cap was reached.
    Iterations,
    /// Time budget used up.
    Time,
}

impl Termination {
    /// The name recorded in a plan's `metadata.stats.termination`.
    pub fn name(self) -> &'static str {
        match self {
            Termination::Solved => "solved",
            Termination::Iterations => "iterations",
            Termination::Time => "time",
        }
    }
}

/// What the search produced.
#[derive(Debug, Clone)]
pub struct SearchResult {
    /// The path: tree edges from the start, then the steering into the goal (or to rest).
    pub segments: Vec<Segment>,
    /// Why it stopped.
    pub termination: Termination,
    /// Centroid distance to the goal centre at the path's end (m).
    pub goal_distance: f64,
    /// Iterations run.
    pub iterations: usize,
    /// The tree (for pictures).
    pub tree: Vec<Vertex>,
}

/// Search settings that benchmarks vary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchSettings {
    /// Seed.
    pub seed: u64,
    /// α.
    pub alpha: f64,
    /// k.
    pub k: usize,
    /// Iteration cap (None: only the time budget ends the search).
    pub max_iterations: Option<usize>,
    /// Time budget (s).
    pub max_time: f64,
    /// Random controls sampled per expansion (1: the paper).
    pub controls: usize,
}

/// A progress report, sent about twice a second while the search runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Iterations so far.
    pub iterations: usize,
    /// Tree size.
    pub tree_size: usize,
    /// Smallest centroid distance to the goal so far (m).
    pub best_distance: f64,
    /// Seconds since the search started.
    pub elapsed: f64,
}

/// The search budget (wall-clock time, and iterations when the scenario caps them) and the
/// progress reports twice a second, shared by both searches.
///
/// The clock is read before every extension (`exhausted` once per iteration, `out_of_time`
/// inside RRT-Connect's greedy connect loop), so a search overshoots its budget by at most one
/// extension: a clock read costs tens of nanoseconds, an extension's edge check microseconds to
/// milliseconds.
pub(crate) struct Budget<'a> {
    settings: &'a SearchSettings,
    started: Instant,
    next_report: f64,
}

impl<'a> Budget<'a> {
    pub(crate) fn new(settings: &'a SearchSettings) -> Budget<'a> {
        Budget {
            settings,
            started: Instant::now(),
            next_report: 0.5,
        }
    }

    /// Why the search must stop now, if it must; reports progress when due.
    pub(crate) fn exhausted(
        &mut self,
        iterations: usize,
        tree_size: usize,
        best_distance: f64,
        progress: &mut dyn FnMut(&Progress),
    ) -> Option<Termination> {
        if self
            .settings
            .max_iterations
            .is_some_and(|cap| iterations >= cap)
        {
            return Some(Termination::Iterations);
        }
        let elapsed = self.started.elapsed().as_secs_f64();
        if elapsed >= self.settings.max_time {
            return Some(Termination::Time);
        }
        if elapsed >= self.next_report {
            self.next_report += 0.5;
            progress(&Progress {
                iterations,
                tree_size,
                best_distance,
                elapsed,
            });
        }
        None
    }

    /// Whether the time budget is used up (checked between extensions within an iteration).
    pub(crate) fn out_of_time(&self) -> bool {
        self.started.elapsed().as_secs_f64() >= self.settings.max_time
    }
}

/// The goal state a vertex would steer to: at rest, with every coordinate that has a goal set
/// to it and, for a centroid goal, the centre moved so the centroid is on it.
pub fn goal_state(scenario: &Scenario, q: &Config) -> State {
    let model = scenario.shape.model;
    let goal = &scenario.goal;
    let mut g = *q;
    for (j, c) in goal.coordinates.iter().enumerate() {
        if let Some((v, _)) = c {
            g[j] = *v;
        }
    }
    let (ci, cj) = model.centre_indices();
    if let Some(centre) = goal.centroid
        && goal.coordinates[ci].is_none()
        && goal.coordinates[cj].is_none()
    {
        let c = model.centroid(&g);
        g[ci] += centre[0] - c.x;
        g[cj] += centre[1] - c.y;
    }
    State {
        q: g,
        qd: [0.0; MAX_DOF],
    }
}

/// Exact steering from `state` to the goal at rest, if it is valid.
fn connect(scenario: &Scenario, checker: &mut Checker, state: &State) -> Option<Vec<Segment>> {
    let goal = goal_state(scenario, &state.q);
    if !checker.in_bounds(&goal.q) || !scenario.goal.contains(&scenario.shape.model, &goal.q) {
        return None;
    }
    let tail = steer::steer(
        state,
        &goal,
        &scenario.u_max,
        &scenario.v_max,
        scenario.shape.model.dof(),
    )?;
    checker.check_path(&tail).then_some(tail)
}

/// A single segment that brakes every coordinate to rest with the same duration.
fn brake(state: &State, u_max: &Config, dof: usize) -> Option<Segment> {
    let t = (0..dof)
        .map(|j| {
            if state.qd[j] == 0.0 {
                Some(0.0)
            } else if u_max[j] > 0.0 {
                Some(state.qd[j].abs() / u_max[j])
            } else {
                None
            }
        })
        .try_fold(0.0f64, |acc, x| x.map(|x| acc.max(x)))?;
    if t == 0.0 {
        return None;
    }
    let mut u = [0.0; MAX_DOF];
    for (uj, qd) in u.iter_mut().zip(&state.qd).take(dof) {
        *uj = -qd / t;
    }
    Some(Segment {
        t0: 0.0,
        duration: t,
        q: state.q,
        qd: state.qd,
        u,
    })
}

/// Runs Algorithm 1 from the scenario's start (assumed free).
pub fn search(
    scenario: &Scenario,
    checker: &mut Checker,
    heuristic: &Heuristic,
    settings: &SearchSettings,
    progress: &mut dyn FnMut(&Progress),
) -> SearchResult {
    let model = scenario.shape.model;
    let dof = model.dof();
    let step = scenario.planner.step;
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let start = State {
        q: scenario.start,
        qd: [0.0; MAX_DOF],
    };
    let h0 = heuristic.value(&start.q);
    let mut tree = vec![Vertex {
        state: start,
        parent: None,
        edge: None,
        heuristic: h0,
    }];
    let mut close: Vec<(f64, usize)> = if h0.is_finite() {
        vec![(h0, 0)]
    } else {
        Vec::new()
    };
    let mut best = (scenario.goal.distance(&model, &start.q), 0usize);
    let mut budget = Budget::new(settings);
    let mut iterations = 0;
    // The start itself may already be close enough to connect.
    let mut finish: Option<(usize, Vec<Segment>)> = if best.0 <= scenario.connect_radius() {
        connect(scenario, checker, &start).map(|tail| (0, tail))
    } else {
        None
    };
    let mut candidates: Vec<(f64, Segment)> = Vec::with_capacity(settings.controls);
    let termination = loop {
        if finish.is_some() {
            break Termination::Solved;
        }
        if let Some(t) = budget.exhausted(iterations, tree.len(), best.0, progress) {
            break t;
        }
        iterations += 1;

        let from = if close.is_empty() || rng.random_bool(settings.alpha) {
            rng.random_range(0..tree.len())
        } else {
            let r = rng.random_range(0..settings.k.min(close.len()));
            let picked = close[r].1;
            // KPIECE-style penalty: move the picked vertex down the ranking.
            let (first, last) = (close[0].0, close[close.len() - 1].0);
            let score = (close[r].0 * 1.1).max((first + last) / 2.0 * 1.1);
            close.remove(r);
            insert_close(&mut close, score, picked);
            picked
        };
        let parent = tree[from].state;

        // Random constant controls, drawn from the accelerations that keep |q̇| ≤ v_max. With
        // more than one per expansion (OMPL's directed control sampling) the candidates are
        // tried best heuristic first, and the first valid one is kept.
        candidates.clear();
        for _ in 0..settings.controls {
            let mut u = [0.0; MAX_DOF];
            for j in 0..dof {
                let (lo, hi) = (
                    (-scenario.u_max[j]).max((-scenario.v_max[j] - parent.qd[j]) / step),
                    scenario.u_max[j].min((scenario.v_max[j] - parent.qd[j]) / step),
                );
                u[j] = if hi > lo {
                    rng.random_range(lo..hi)
                } else {
                    0.5 * (lo + hi)
                };
            }
            let edge = Segment {
                t0: 0.0,
                duration: step,
                q: parent.q,
                qd: parent.qd,
                u,
            };
            let h = heuristic.value(&edge.end_state().0);
            candidates.push((h, edge));
        }
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
        let Some(&(h, edge)) = candidates.iter().find(|(_, e)| checker.check_segment(e)) else {
            continue;
        };
        let (q, qd) = edge.end_state();
        let state = State { q, qd };
        let id = tree.len();
        tree.push(Vertex {
            state,
            parent: Some(from),
            edge: Some(edge),
            heuristic: h,
        });
        if h.is_finite() {
            insert_close(&mut close, h, id);
        }
        let d = scenario.goal.distance(&model, &q);
        if d < best.0 {
            best = (d, id);
        }
        if d <= scenario.connect_radius()
            && let Some(tail) = connect(scenario, checker, &state)
        {
            finish = Some((id, tail));
            break Termination::Solved;
        }
    };

    let (end, tail, goal_dist) = match finish {
        Some((id, tail)) => (id, tail, 0.0),
        None => {
            // Approximate: the vertex nearest the goal, braked to rest when that is valid.
            let state = tree[best.1].state;
            let tail: Vec<Segment> = brake(&state, &scenario.u_max, dof)
                .filter(|s| checker.check_segment(s))
                .into_iter()
                .collect();
            let q_end = tail.last().map(|s| s.end_state().0).unwrap_or(state.q);
            (best.1, tail, scenario.goal.distance(&model, &q_end))
        }
    };
    let mut edges = Vec::new();
    let mut v = end;
    while let Some(p) = tree[v].parent {
        edges.push(tree[v].edge.expect("non-root vertices have an edge"));
        v = p;
    }
    edges.reverse();
    edges.extend(tail);
    let mut t = 0.0;
    for e in edges.iter_mut() {
        e.t0 = t;
        t += e.duration;
    }
    SearchResult {
        segments: edges,
        termination,
        goal_distance: goal_dist,
        iterations,
        tree,
    }
}

fn insert_close(close: &mut Vec<(f64, usize)>, score: f64, id: usize) {
    if close.len() >= CLOSE_SET && score >= close[close.len() - 1].0 {
        return;
    }
    let at = close.partition_point(|&(s, _)| s <= score);
    close.insert(at, (score, id));
    close.truncate(CLOSE_SET);
}
