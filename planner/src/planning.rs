//! From a scenario to a verified plan: pre-checks (start, goal, reachability), the distance
//! field and the lower bound on a plan's duration, the search, shortcut smoothing, the anytime
//! improvement with the rest of the budget, and independent verification.

use crate::cells::CellClearances;
use crate::connect;
use crate::duration_bound::{self, DurationBound};
use crate::field::FieldMethod;
use crate::fit;
use crate::guard;
use crate::heuristic::Heuristic;
use crate::inscribed;
use crate::rrt::{self, SearchSettings, Termination, Vertex};
use crate::scenario::{Algorithm, Scenario, Spacing};
use crate::shortcut::{self, Improvement, Smoothed};
use crate::validity::{Checker, Collision};
use crate::verify::{self, VerifyReport};
use crate::walls::Preference;
use nalgebra::Vector2;
use region::boundary::{Boundary, Segment};
use region::plan_file::{Plan, PlanMetadata, PlanStats};
use std::time::{Duration, Instant};

/// Knobs that benchmarks and the command line override.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanOptions {
    /// Seed (default: the scenario's).
    pub seed: Option<u64>,
    /// α (default: the scenario's).
    pub alpha: Option<f64>,
    /// Heuristic field solver.
    pub field: FieldMethod,
    /// Run shortcut smoothing.
    pub smooth: bool,
    /// Time budget of the search (default: the scenario's).
    pub max_time: Option<f64>,
    /// Search algorithm (default: the scenario's `planner.algorithm`).
    pub algorithm: Option<Algorithm>,
    /// Return the first solution, smoothed by `planner.shortcut_iterations` attempts, without
    /// spending the rest of the budget on improving it (deterministic for a seed).
    pub first: bool,
    /// Ignore an iteration cap the scenario sets: only the time budget ends the search
    /// (benchmarks compare planners on time).
    pub unlimited_iterations: bool,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            seed: None,
            alpha: None,
            field: FieldMethod::FastMarching,
            smooth: true,
            max_time: None,
            algorithm: None,
            first: false,
            unlimited_iterations: false,
        }
    }
}

/// A finished planning run.
#[derive(Debug, Clone)]
pub struct PlanOutcome {
    /// The plan (metadata filled in).
    pub plan: Plan,
    /// Independent verification of it.
    pub verification: VerifyReport,
    /// Open spacing: the guard profile chosen, and what it gives.
    pub guard: Option<guard::Choice>,
    /// Wall-clock time of the whole run (s).
    pub planning_time: f64,
    /// The search tree, for pictures.
    pub tree: Vec<Vertex>,
    /// Wall-clock seconds spent in: distance fields (and the duration bound), tree search,
    /// smoothing of the first solution, anytime improvement, verification.
    pub phase_times: [f64; 5],
    /// The plan's duration after the first solution's smoothing, before improvement (s).
    pub first_duration: f64,
    /// Shortcuts the anytime improvement accepted.
    pub improvements: usize,
    /// Attempts the anytime improvement made.
    pub improvement_attempts: usize,
    /// The searches run anew after the first solution.
    pub restarts: Restarts,
    /// With a wall preference: what the improvement traded.
    pub walls: Option<WallsTradeOff>,
    /// Why the search stopped.
    pub termination: Termination,
    /// The lower bound on any plan's duration for the scenario.
    pub bound: DurationBound,
    /// The search settings in force (seed and budget, after the options' overrides).
    pub settings: SearchSettings,
}

/// What a wall preference traded: the first solution's smoothed plan against the improved one.
#[derive(Debug, Clone, PartialEq)]
pub struct WallsTradeOff {
    /// β (`[planner] wall_preference`).
    pub weight: f64,
    /// The smoothed first solution's duration (s).
    pub first_duration: f64,
    /// Its mean open fraction of the boundary.
    pub first_open: f64,
    /// The plan's duration (s).
    pub duration: f64,
    /// Its mean open fraction.
    pub open: f64,
}

impl WallsTradeOff {
    /// The trade in one sentence.
    pub fn describe(&self) -> String {
        let cost = |t: f64, o: f64| t * (1.0 + self.weight * o);
        format!(
            "wall_preference {}: mean open fraction {:.3} -> {:.3}, duration {:.2} -> {:.2} s (J = T + β ∫ o dt: {:.2} -> {:.2} s)",
            self.weight,
            self.first_open,
            self.open,
            self.first_duration,
            self.duration,
            cost(self.first_duration, self.first_open),
            cost(self.duration, self.open)
        )
    }
}

impl PlanOutcome {
    /// Which limit ended the search, in words: "solved", or the budget that ran out.
    pub fn ending(&self) -> String {
        let cap = match self.settings.max_iterations {
            Some(n) => format!("an iteration cap of {n}"),
            None => "no iteration cap".into(),
        };
        let budget = self.settings.max_time;
        match self.termination {
            Termination::Solved => format!("solved (within the {budget} s budget, {cap})"),
            Termination::Time => format!("time: the {budget} s budget ran out ({cap})"),
            Termination::Iterations => format!(
                "iterations: the scenario's cap of {} was reached (before the {budget} s budget)",
                self.settings.max_iterations.unwrap_or_default()
            ),
        }
    }
}

/// Shortcuts cannot change which way round the obstacles a plan goes, nor how it threads a
/// gap; a new search can. So once the first solution is improved, the rest of the budget runs
/// new searches (each with its own random stream, each smoothed and improved the same way) and
/// keeps the fastest plan. They stop when the budget ends, when the plan is within
/// `CLOSE_ENOUGH` × the lower bound on any plan's duration, or after `RESTARTS_STALE` in a row
/// that were not `RESTART_GAIN` faster.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Restarts {
    /// Searches run after the first.
    pub run: usize,
    /// Which of them gave the plan (none: the first search's).
    pub best: Option<usize>,
    /// Wall-clock seconds they took, with their smoothing and improvement.
    pub time: f64,
}

/// A plan this close to the lower bound is not worth another search.
const CLOSE_ENOUGH: f64 = 1.1;
/// Restarts in a row that found nothing faster before the search gives up.
const RESTARTS_STALE: usize = 8;
/// A restart's plan must be this much shorter to replace the plan.
const RESTART_GAIN: f64 = 0.99;

/// The seed of the `n`-th restart: a stream of its own, the same on every machine.
fn restart_seed(seed: u64, n: usize) -> u64 {
    (seed ^ 0x5245_5354_4152_5400).wrapping_add((n as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

/// Why no plan could be made.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The start configuration is not free.
    #[error("the start configuration {0}")]
    Start(String),
    /// The goal cannot hold any admissible shape.
    #[error("the goal {0}")]
    Goal(String),
    /// No corridor wide enough connects start and goal.
    #[error(
        "the goal is unreachable: no corridor wide enough for any admissible shape connects start and goal (the centroid must keep {0:.3} m from obstacles and walls)"
    )]
    Unreachable(f64),
    /// The plan failed independent verification (a planner bug: it is not written).
    #[error("the plan failed verification: {}", .0.failures.join("; "))]
    Verification(Box<VerifyReport>),
    /// The robots cannot stand side by side on the region's boundary.
    #[error("the robots do not fit: {0}")]
    RobotsDoNotFit(String),
    /// The chain of segments did not form a valid boundary (a planner bug).
    #[error("internal error: {0}")]
    Internal(String),
}

fn describe(checker: &Checker, c: Collision) -> String {
    match c {
        Collision::TooClose { blocker, clearance } => {
            format!(
                "collides with {} (clearance {clearance:.3} m, margin needed)",
                checker.map().describe(blocker)
            )
        }
        Collision::Encloses(i) => format!("encloses obstacle '{}'", checker.map().names()[i]),
        Collision::TooSharp(r) => {
            format!("turns with a radius of {r:.4} m, below the scenario's min_turn_radius")
        }
    }
}

/// The cell of the room's grids (the heuristic's fields, the duration bound's geodesic):
/// `[planner] grid_cell`, or 1/200 of the arena's longer side.
fn grid_cell(scenario: &Scenario) -> f64 {
    let arena = scenario.arena;
    scenario
        .planner
        .grid_cell
        .unwrap_or((arena.max[0] - arena.min[0]).max(arena.max[1] - arena.min[1]) / 200.0)
}

/// The room's cell clearances, exact as far as the heuristic's fields and the duration bound
/// ask: the largest admissible shape's inscribed radius plus the margin.
fn room_clearances(scenario: &Scenario, map: &crate::map::Map) -> CellClearances {
    let (lo, hi) = (&scenario.shape.lower, &scenario.shape.upper);
    let r_max = inscribed::radius_range(&scenario.shape.model, lo, hi).1;
    CellClearances::new(map, grid_cell(scenario), r_max + scenario.margin())
}

/// The lower bound on any plan's duration for `scenario` (as `plan` computes it).
pub fn duration_bound_of(scenario: &Scenario) -> DurationBound {
    let map = crate::map::Map::new(scenario);
    duration_bound::duration_bound(scenario, &room_clearances(scenario, &map))
}

/// Plans a scenario.
pub fn plan(
    scenario: &Scenario,
    options: &PlanOptions,
    progress: &mut dyn FnMut(&rrt::Progress),
) -> Result<PlanOutcome, PlanError> {
    let started = Instant::now();
    let model = scenario.shape.model;
    let margin = scenario.margin();
    if let Some(why) = fit::check_scenario(scenario) {
        return Err(PlanError::RobotsDoNotFit(why));
    }
    let mut checker = Checker::new(scenario);
    checker
        .check_config(&scenario.start)
        .map_err(|c| PlanError::Start(describe(&checker, c)))?;

    // The goal must have room for the smallest admissible shape.
    let r_in = inscribed::min_radius(&model, &scenario.shape.lower, &scenario.shape.upper);
    let need = r_in + margin;
    let [gx, gy] = scenario.goal.point(&model);
    let goal = Vector2::new(gx, gy);
    if let Some(qg) = scenario.goal.full(&model) {
        checker
            .check_config(&qg)
            .map_err(|c| PlanError::Goal(format!("configuration {}", describe(&checker, c))))?;
    } else if scenario.goal.centroid.is_some() {
        let room = checker.map().point_distance(goal);
        if room < need {
            let (_, blocker) = checker.map().nearest(goal);
            return Err(PlanError::Goal(format!(
                "centre ({:.3}, {:.3}) is {room:.3} m from {}: no admissible shape fits there (needs {need:.3} m)",
                goal.x,
                goal.y,
                checker.map().describe(blocker)
            )));
        }
    }
    let t_field = Instant::now();
    let (lo, hi) = (&scenario.shape.lower, &scenario.shape.upper);
    let clearances = room_clearances(scenario, checker.map());
    let heuristic = Heuristic::new(&clearances, goal, model, lo, hi, margin, options.field);
    let bound = duration_bound::duration_bound(scenario, &clearances);
    let field_time = t_field.elapsed().as_secs_f64();
    if heuristic
        .thinnest()
        .distance(model.centroid(&scenario.start))
        .is_infinite()
    {
        return Err(PlanError::Unreachable(need));
    }

    let p = &scenario.planner;
    let settings = SearchSettings {
        seed: options.seed.unwrap_or(p.seed),
        alpha: options.alpha.unwrap_or(p.alpha),
        k: p.k,
        max_iterations: if options.unlimited_iterations {
            None
        } else {
            p.max_iterations
        },
        max_time: options.max_time.unwrap_or(p.max_time),
        controls: p.controls,
    };
    let t_search = Instant::now();
    let algorithm = options.algorithm.unwrap_or(p.algorithm);
    let search = |checker: &mut Checker,
                  settings: &SearchSettings,
                  progress: &mut dyn FnMut(&rrt::Progress)| match algorithm {
        Algorithm::Connect => connect::search(scenario, checker, &heuristic, settings, progress),
        Algorithm::Paper => rrt::search(scenario, checker, &heuristic, settings, progress),
    };
    let result = search(&mut checker, &settings, progress);
    let search_time = t_search.elapsed().as_secs_f64();
    let t_smooth = Instant::now();
    let raw = result.segments;
    let duration_before = shortcut::duration(&raw);
    let solved = result.termination == Termination::Solved;
    let deadline = t_search + Duration::from_secs_f64(settings.max_time);
    // The anytime improvement has what is left of the search's budget; a wall preference is
    // its cost, so `--first` never sees it.
    let walls = Preference::of(scenario).filter(|_| !options.first);
    let improve = |checker: &mut Checker, raw: Vec<Segment>, seed: u64| {
        let improvement = if options.first {
            Improvement::None
        } else {
            Improvement::Until {
                deadline,
                stall: p.shortcut_iterations,
                walls: walls.as_ref(),
            }
        };
        shortcut::shortcut(
            raw,
            checker,
            scenario,
            p.shortcut_iterations,
            improvement,
            seed,
        )
    };
    let mut smoothed = if solved && options.smooth && raw.len() > 1 {
        improve(&mut checker, raw, settings.seed)
    } else {
        Smoothed {
            first_duration: duration_before,
            first_open_time: None,
            open_time: None,
            segments: raw,
            improvements: 0,
            improvement_attempts: 0,
            improvement_time: 0.0,
        }
    };
    let mut restarts = Restarts::default();
    if solved && options.smooth && !options.first {
        let t_restarts = Instant::now();
        let first_duration = smoothed.first_duration;
        let mut stale = 0;
        while stale < RESTARTS_STALE
            && shortcut::duration(&smoothed.segments) > CLOSE_ENOUGH * bound.seconds
        {
            let left = deadline
                .saturating_duration_since(Instant::now())
                .as_secs_f64();
            if left <= 0.0 {
                break;
            }
            restarts.run += 1;
            let again = SearchSettings {
                seed: restart_seed(settings.seed, restarts.run),
                max_time: left,
                ..settings
            };
            let found = search(&mut checker, &again, &mut |_| {});
            if found.termination != Termination::Solved || found.segments.len() < 2 {
                break;
            }
            let candidate = improve(&mut checker, found.segments, again.seed);
            // Kept when 1 % faster, or with a wall preference when J falls by 1 % of the
            // duration.
            let (current, next) = (
                shortcut::duration(&smoothed.segments),
                shortcut::duration(&candidate.segments),
            );
            let gains = match (&walls, smoothed.open_time, candidate.open_time) {
                (Some(w), Some(open), Some(next_open)) => {
                    w.cost(next, next_open) < w.cost(current, open) - (1.0 - RESTART_GAIN) * current
                }
                _ => next < RESTART_GAIN * current,
            };
            if gains {
                restarts.best = Some(restarts.run);
                stale = 0;
                smoothed = Smoothed {
                    first_duration,
                    first_open_time: smoothed.first_open_time,
                    open_time: candidate.open_time,
                    improvements: smoothed.improvements + candidate.improvements,
                    improvement_attempts: smoothed.improvement_attempts
                        + candidate.improvement_attempts,
                    // The first search's own improvement; the restarts' time is counted apart.
                    improvement_time: smoothed.improvement_time,
                    segments: candidate.segments,
                };
            } else {
                stale += 1;
                smoothed.improvements += candidate.improvements;
                smoothed.improvement_attempts += candidate.improvement_attempts;
            }
        }
        restarts.time = t_restarts.elapsed().as_secs_f64();
    }
    let segments = smoothed.segments;
    if segments.is_empty() {
        return Err(PlanError::Internal(
            "the search returned an empty path".into(),
        ));
    }
    let improvement_time = smoothed.improvement_time + restarts.time;
    let smooth_time = t_smooth.elapsed().as_secs_f64() - improvement_time;
    let t_verify = Instant::now();
    // An approximate plan misses the goal by construction; anything else is a real failure.
    let passes = |v: &VerifyReport| {
        v.failures.iter().all(|f| {
            !solved
                && (f.contains("from the goal centre")
                    || f.contains("goal ")
                    || f.contains("at rest"))
        })
    };
    let (verification, guard) = if scenario.robots.spacing == Spacing::Open {
        // The walls' best use the verifier passes; the open profile (even spacing) comes last.
        let b = Boundary::new(model, segments.clone())
            .map_err(|e| PlanError::Internal(e.to_string()))?;
        let mut outcome = None;
        for choice in guard::choose(scenario, checker.map(), &b) {
            let v = verify::verify_guarded(scenario, &segments, Some(&choice.profile));
            let ok = passes(&v);
            outcome = Some((v, Some(choice)));
            if ok {
                break;
            }
        }
        outcome.expect("the open profile is always a choice")
    } else {
        (verify::verify(scenario, &segments), None)
    };
    let verify_time = t_verify.elapsed().as_secs_f64();
    if !passes(&verification) {
        return Err(PlanError::Verification(Box::new(verification)));
    }
    // The robots fit on every shape of the plan: they fit on the shortest boundary any shape
    // within the parameter bounds can have (checked before the search) and verification found
    // every sample within the bounds.
    let walls = match (&walls, smoothed.first_open_time) {
        (Some(w), Some(first_open_time)) => {
            // The plan's open time afresh, not as the moves' sums left it.
            let duration = shortcut::duration(&segments);
            let open = w.total_open_time(checker.map(), &segments) / duration;
            Some(WallsTradeOff {
                weight: w.weight,
                first_duration: smoothed.first_duration,
                first_open: first_open_time / smoothed.first_duration,
                duration,
                open,
            })
        }
        _ => None,
    };
    let boundary =
        Boundary::new(model, segments).map_err(|e| PlanError::Internal(e.to_string()))?;
    let stats = PlanStats {
        iterations: result.iterations,
        tree_size: result.tree.len(),
        validity_checks: checker.stats.configurations,
        edges_checked: checker.stats.edges,
        edges_valid: checker.stats.valid_edges,
        termination: result.termination.name().into(),
        duration_before_smoothing: duration_before,
        duration_first: (!options.first && solved && options.smooth)
            .then_some(smoothed.first_duration),
        duration: boundary.t_end() - boundary.t_start(),
        min_clearance: verification.min_clearance,
        max_boundary_speed: verification.max_boundary_speed,
        max_robot_speed: verification.max_robot_speed,
        duration_bound: (bound.seconds > 0.0).then_some(bound.seconds),
        duration_over_bound: (bound.seconds > 0.0)
            .then(|| (boundary.t_end() - boundary.t_start()) / bound.seconds),
    };
    let metadata = PlanMetadata {
        generator: format!("planner {}", env!("CARGO_PKG_VERSION")),
        description: Some(format!(
            "{} robots at {} m/s",
            scenario.robots.count, scenario.robots.speed
        )),
        scenario: Some(scenario.name.clone()),
        seed: Some(settings.seed),
        approximate: !solved,
        goal_distance: (!solved).then_some(result.goal_distance),
        scenario_hash: Some(scenario.hash.clone()),
        spacing: Some(scenario.robots.spacing.name().into()),
        stats: Some(stats),
    };
    Ok(PlanOutcome {
        plan: Plan {
            boundary,
            metadata,
            guard: guard.as_ref().map(|c| c.profile.clone()),
        },
        verification,
        guard,
        planning_time: started.elapsed().as_secs_f64(),
        tree: result.tree,
        phase_times: [
            field_time,
            search_time,
            smooth_time,
            improvement_time,
            verify_time,
        ],
        first_duration: smoothed.first_duration,
        improvements: smoothed.improvements,
        improvement_attempts: smoothed.improvement_attempts,
        restarts,
        walls,
        termination: result.termination,
        bound,
        settings,
    })
}
