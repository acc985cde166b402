//! Shortcut smoothing (Hauser & Ng-Thow-Hing 2010): replace the piece of the path between two
//! random times by the time-optimal steering between the states there, when that is valid and
//! faster. Steering is piecewise constant-acceleration, so τ stays piecewise quadratic and C¹.
//!
//! After the fixed number of attempts (`planner.shortcut_iterations`, the first solution's
//! smoothing) the anytime improvement goes on with the rest of the search's budget, re-timing
//! each bridge to the bounds: time-optimal steering at full rates often moves the boundary faster
//! than the robots can follow, so a bridge the speed limit rejects is steered again with the
//! rates scaled down to what the limit allows. Every accepted shortcut is strictly faster, so
//! improvement never lengthens a plan, and it starts from the first solution's smoothed plan
//! with the same random sequence, so it never ends longer than `--first` does for that seed. A
//! quarter of its attempts try a new end instead (`new_end`): the search's goal configuration
//! fixes whatever form it sampled, and a plan may deform only to reach it. With a wall
//! preference ([`crate::walls`]) every move must lower J = T + β ∫ o dt instead, a share of them
//! steer through configurations nearer walls (`toward_walls`), and the plan may grow longer.

use crate::rrt;
use crate::scenario::Scenario;
use crate::steer::{self, State};
use crate::validity::{Checker, segment_box};
use crate::walls::Preference;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use region::boundary::Segment;
use region::shapes::MAX_DOF;
use std::time::Instant;

/// Total duration of a chain.
pub fn duration(segments: &[Segment]) -> f64 {
    segments
        .last()
        .map(|s| s.t1() - segments[0].t0)
        .unwrap_or(0.0)
}

/// State at time t of a chain starting at t = 0, and the index of its segment.
fn state_at(segments: &[Segment], t: f64) -> (usize, State) {
    let i = segments
        .partition_point(|s| s.t0 <= t)
        .clamp(1, segments.len())
        - 1;
    let (q, qd) = segments[i].state_after(t - segments[i].t0);
    (i, State { q, qd })
}

/// The part of segment `s` from absolute time `a` to `b`, starting at time `start`.
fn cut(s: &Segment, a: f64, b: f64, start: f64) -> Option<Segment> {
    let (q, qd) = s.state_after(a - s.t0);
    (b - a > 1e-9).then_some(Segment {
        t0: start,
        duration: b - a,
        q,
        qd,
        u: s.u,
    })
}

/// How long to go on after the fixed attempts.
#[derive(Debug, Clone, Copy)]
pub enum Improvement<'a> {
    /// Stop after the fixed attempts (`--first`).
    None,
    /// Go on, re-timing bridges to the bounds, until `deadline` or until `stall` attempts in a
    /// row have found nothing better.
    Until {
        /// When the search's budget ends.
        deadline: Instant,
        /// Attempts in a row without a better plan that count as converged.
        stall: usize,
        /// With a wall preference, better is a lower J, not a shorter duration.
        walls: Option<&'a Preference>,
    },
}

/// What smoothing and improvement did.
#[derive(Debug, Clone, PartialEq)]
pub struct Smoothed {
    /// The chain (t0 = 0).
    pub segments: Vec<Segment>,
    /// Its duration after the fixed attempts, before improvement (s).
    pub first_duration: f64,
    /// With a wall preference, the plan's open time ∫ o dt after the fixed attempts (s).
    pub first_open_time: Option<f64>,
    /// With a wall preference, the returned chain's open time, as the improvement tallied it
    /// (s).
    pub open_time: Option<f64>,
    /// Shortcuts accepted during improvement.
    pub improvements: usize,
    /// Attempts made during improvement.
    pub improvement_attempts: usize,
    /// Wall-clock seconds of the improvement.
    pub improvement_time: f64,
}

/// Runs `iterations` shortcut attempts, then improves as `improvement` says.
pub fn shortcut(
    segments: Vec<Segment>,
    checker: &mut Checker,
    scenario: &Scenario,
    iterations: usize,
    improvement: Improvement<'_>,
    seed: u64,
) -> Smoothed {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5348_4f52_5443_5554);
    let mut segments = segments;
    for _ in 0..iterations {
        if let Attempt::Stop = attempt(&mut segments, checker, scenario, &mut rng, None) {
            break;
        }
    }
    let first_duration = duration(&segments);
    let (mut improvements, mut attempts) = (0, 0);
    let started = Instant::now();
    let (mut first_open_time, mut open_time) = (None, None);
    if let Improvement::Until {
        deadline,
        stall,
        walls,
    } = improvement
    {
        let mut tally = walls.map(|w| Tally {
            walls: w,
            open_time: w.total_open_time(checker.map(), &segments),
        });
        first_open_time = tally.as_ref().map(|t| t.open_time);
        let mut idle = 0;
        while idle < stall && Instant::now() < deadline {
            attempts += 1;
            match attempt(
                &mut segments,
                checker,
                scenario,
                &mut rng,
                Some(tally.as_mut()),
            ) {
                Attempt::Better => {
                    improvements += 1;
                    idle = 0;
                }
                Attempt::Same => idle += 1,
                Attempt::Stop => break,
            }
        }
        open_time = tally.map(|t| t.open_time);
    }
    Smoothed {
        segments,
        first_duration,
        first_open_time,
        open_time,
        improvements,
        improvement_attempts: attempts,
        improvement_time: started.elapsed().as_secs_f64(),
    }
}

enum Attempt {
    /// Shorter, or with a wall preference of lower cost J.
    Better,
    Same,
    /// Nothing left to shortcut (a single segment or no duration).
    Stop,
}

/// With a wall preference: the preference and the current chain's open time ∫ o dt, kept up to
/// date by adding each accepted move's change over the part it replaces.
struct Tally<'a> {
    walls: &'a Preference,
    open_time: f64,
}

/// One shortcut attempt between two random times. While `improving` (`Some`, with the wall
/// tally if the scenario prefers walls), a bridge too fast for the boundary speed limit is
/// steered again with slower rates, a share of the attempts end the plan anew, and with a wall
/// preference another share pull it towards walls.
fn attempt(
    segments: &mut Vec<Segment>,
    checker: &mut Checker,
    scenario: &Scenario,
    rng: &mut ChaCha8Rng,
    improving: Option<Option<&mut Tally>>,
) -> Attempt {
    let total = duration(segments);
    if segments.len() < 2 || total <= 0.0 {
        return Attempt::Stop;
    }
    let retime = improving.is_some();
    let tally = improving.flatten();
    if retime && rng.random_bool(NEW_END) {
        return new_end(segments, checker, scenario, rng, tally);
    }
    let tally = match tally {
        Some(t) if rng.random_bool(TOWARD_WALLS) => {
            return toward_walls(segments, checker, scenario, rng, t);
        }
        other => other,
    };
    let (mut ta, mut tb) = (rng.random_range(0.0..total), rng.random_range(0.0..total));
    if ta > tb {
        std::mem::swap(&mut ta, &mut tb);
    }
    if tb - ta < 1e-3 * total {
        return Attempt::Same;
    }
    let ((ia, a), (ib, b)) = (state_at(segments, ta), state_at(segments, tb));
    let Some(bridge) = bridge(&a, &b, tb - ta, checker, scenario, retime) else {
        return Attempt::Same;
    };
    let out = splice(segments, ia, ta, bridge, Some((ib, tb)));
    if retime && !still_ends_well(&out, segments, scenario) {
        return Attempt::Same;
    }
    accept(segments, out, ta, tb, checker, tally)
}

/// The chain `segments` up to time `ta`, then `bridge`, then (if `rest` = (segment, time)
/// tb) the chain from tb on, shifted to follow the bridge; re-anchored.
fn splice(
    segments: &[Segment],
    ia: usize,
    ta: f64,
    bridge: Vec<Segment>,
    rest: Option<(usize, f64)>,
) -> Vec<Segment> {
    let mut out: Vec<Segment> = segments[..ia].to_vec();
    out.extend(cut(&segments[ia], segments[ia].t0, ta, segments[ia].t0));
    let end = ta + duration(&bridge);
    out.extend(bridge.into_iter().map(|mut s| {
        s.t0 += ta;
        s
    }));
    if let Some((ib, tb)) = rest {
        let shift = end - tb;
        out.extend(cut(&segments[ib], tb, segments[ib].t1(), end));
        out.extend(segments[ib + 1..].iter().map(|s| Segment {
            t0: s.t0 + shift,
            ..*s
        }));
    }
    reanchor(&mut out);
    out
}

/// Takes `out` for `segments` if it is better. They differ from `ta` on: `segments` up to
/// `tb`, `out` up to where that part ends in it. Without a wall preference every candidate is
/// faster (its bridge is, or it is a new end checked by the caller); with one, J must fall, its
/// open time changed by the two parts' difference.
fn accept(
    segments: &mut Vec<Segment>,
    out: Vec<Segment>,
    ta: f64,
    tb: f64,
    checker: &Checker,
    tally: Option<&mut Tally>,
) -> Attempt {
    let (before, after) = (duration(segments), duration(&out));
    let better = match tally {
        None => after < before,
        Some(t) => {
            let (w, map) = (t.walls, checker.map());
            let open_time = t.open_time - w.open_time(map, segments, ta, tb)
                + w.open_time(map, &out, ta, tb - (before - after));
            let better = w.cost(after, open_time) < w.cost(before, t.open_time);
            if better {
                t.open_time = open_time;
            }
            better
        }
    };
    if !better {
        return Attempt::Same;
    }
    *segments = out;
    Attempt::Better
}

/// Share of improvement attempts that try a new end instead of a shortcut between two times.
const NEW_END: f64 = 0.25;
/// Share of the other improvement attempts that pull the plan towards walls, with a wall
/// preference.
const TOWARD_WALLS: f64 = 0.3;

/// An improvement attempt that ends the plan elsewhere in the goal: from the state at a random
/// time straight to the goal at rest in the form it has then (`rrt::goal_state`: the goal's
/// coordinates set, the centroid moved onto the goal point). The search's goal configuration
/// fixes the free coordinates (form, angle) it happened to sample, and a shortcut between two
/// times keeps that end, so a plan that deforms only to reach the sampled form sheds it this way.
fn new_end(
    segments: &mut Vec<Segment>,
    checker: &mut Checker,
    scenario: &Scenario,
    rng: &mut ChaCha8Rng,
    tally: Option<&mut Tally>,
) -> Attempt {
    let total = duration(segments);
    let ta = rng.random_range(0.0..total);
    let (ia, a) = state_at(segments, ta);
    let goal = rrt::goal_state(scenario, &a.q);
    if !checker.in_bounds(&goal.q) || !scenario.goal.contains(&scenario.shape.model, &goal.q) {
        return Attempt::Same;
    }
    let Some(bridge) = bridge(&a, &goal, total - ta, checker, scenario, true) else {
        return Attempt::Same;
    };
    let out = splice(segments, ia, ta, bridge, None);
    if !still_ends_well(&out, segments, scenario) {
        return Attempt::Same;
    }
    accept(segments, out, ta, total, checker, tally)
}

/// An improvement attempt towards walls: around a random time tm, from tm − w to tm + w
/// (w ∈ [0.5, 3] s, within the plan), steers through a configuration near the one at tm that
/// leaves less of the boundary open (`Preference::propose`), with the velocity the plan has at
/// tm; kept when J falls.
fn toward_walls(
    segments: &mut Vec<Segment>,
    checker: &mut Checker,
    scenario: &Scenario,
    rng: &mut ChaCha8Rng,
    tally: &mut Tally,
) -> Attempt {
    let walls = tally.walls;
    let total = duration(segments);
    let tm = rng.random_range(0.0..total);
    let half = rng.random_range(0.5..3.0);
    let (ta, tb) = ((tm - half).max(0.0), (tm + half).min(total));
    let ((ia, a), (_, m), (ib, b)) = (
        state_at(segments, ta),
        state_at(segments, tm),
        state_at(segments, tb),
    );
    let Some(q) = walls.propose(checker, &m.q, (tm - ta).min(tb - tm), rng) else {
        return Attempt::Same;
    };
    let via = State { q, qd: m.qd };
    let Some(mut there) = bridge(&a, &via, f64::INFINITY, checker, scenario, true) else {
        return Attempt::Same;
    };
    let Some(back) = bridge(&via, &b, f64::INFINITY, checker, scenario, true) else {
        return Attempt::Same;
    };
    let arrive = duration(&there);
    there.extend(back.into_iter().map(|mut s| {
        s.t0 += arrive;
        s
    }));
    let out = splice(segments, ia, ta, there, Some((ib, tb)));
    if !still_ends_well(&out, segments, scenario) {
        return Attempt::Same;
    }
    accept(segments, out, ta, tb, checker, Some(tally))
}

/// Re-anchors every knot on the previous segment's end so the chain stays exactly C¹.
fn reanchor(out: &mut [Segment]) {
    for i in 1..out.len() {
        let (q, qd) = out[i - 1].end_state();
        out[i].t0 = out[i - 1].t1();
        out[i].q = q;
        out[i].qd = qd;
    }
}

/// Belt and braces for verification's checks of the end (see `land_on`): an improved chain still
/// ends in the goal, and the rounding left in its end rates has not grown.
fn still_ends_well(out: &[Segment], before: &[Segment], scenario: &Scenario) -> bool {
    let Some(last) = out.last() else {
        return false;
    };
    scenario
        .goal
        .contains(&scenario.shape.model, &last.end_state().0)
        && end_rate(out) <= end_rate(before).max(1e-10)
}

/// The largest rate left at the end of a chain (0 for a plan that ends exactly at rest).
fn end_rate(segments: &[Segment]) -> f64 {
    segments.last().map_or(0.0, |s| {
        s.end_state().1.iter().fold(0.0, |m: f64, v| m.max(v.abs()))
    })
}

/// Makes the bridge's last piece end exactly at b's rates. Steering lands within ~1e-10 of them
/// (its ramps' switch times are merged within 1e-9 s), and the chain after the bridge is
/// re-anchored on its end, so over thousands of improvement shortcuts those errors would add up
/// to a plan that no longer ends at rest (verification allows 1e-9). The piece's acceleration
/// takes up the difference; the validity check that follows sees the corrected piece.
fn land_on(bridge: &mut [Segment], b: &State, dof: usize) {
    if let Some(last) = bridge.last_mut() {
        for j in 0..dof {
            last.u[j] = (b.qd[j] - last.qd[j]) / last.duration;
        }
    }
}

/// Steering from a to b, valid and faster than `within`; with `retime`, when the time-optimal
/// one breaks the motion limit (`MotionLimit`: what the robots can follow), up to three slower
/// ones: the bound is linear in the
/// rates, so scaling every rate limit by limit / speed brings it under the limit, except where
/// the end states' own rates (which the plan already flies) keep a floor.
fn bridge(
    a: &State,
    b: &State,
    within: f64,
    checker: &mut Checker,
    scenario: &Scenario,
    retime: bool,
) -> Option<Vec<Segment>> {
    let model = scenario.shape.model;
    let dof = model.dof();
    let mut v_max = scenario.v_max;
    for round in 0..4 {
        let mut candidate = steer::steer(a, b, &scenario.u_max, &v_max, dof)?;
        if retime {
            land_on(&mut candidate, b, dof);
        }
        if duration(&candidate) >= within - 1e-6 {
            return None;
        }
        if checker.check_path(&candidate) {
            return Some(candidate);
        }
        if !retime {
            return None;
        }
        let speed = candidate
            .iter()
            .map(|s| {
                let (lo, hi) = segment_box(s, dof);
                let (_, qd_end) = s.end_state();
                let mut rate = [0.0; MAX_DOF];
                for j in 0..dof {
                    rate[j] = s.qd[j].abs().max(qd_end[j].abs());
                }
                checker.motion().bound(&lo, &hi, &rate)
            })
            .fold(0.0, f64::max);
        let limit = checker.motion().limit();
        if speed <= limit {
            // Rejected for clearance or bounds, not speed: slower steering would not help.
            return None;
        }
        // Each round asks for a little more headroom, in case the floor kept it too fast.
        let scale = limit / speed * 0.9f64.powi(round);
        for j in 0..dof {
            v_max[j] = (v_max[j] * scale).max(a.qd[j].abs()).max(b.qd[j].abs());
        }
    }
    None
}
