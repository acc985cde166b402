//! Open spacing's guard profile for a plan (region::guard, docs/math.md "Open spacing"): where
//! walls and obstacles guard the boundary over the plan ([`crate::protect`]), averaged over a
//! window of time so that the robots have time to move where they are needed, with the speed-up
//! k and the window chosen to make the open boundary's longest wait shortest while every robot
//! stays below (1 − ε) × its top speed. Each candidate's robot speeds are checked on the plan by the
//! verifier's finite differences ([`RobotSpeeds`]); the planner then verifies the one chosen at
//! the verifier's own resolution.

use crate::map::Map;
use crate::protect::Protection;
use crate::scenario::Scenario;
use crate::verify::robot_speed::RobotSpeeds;
use region::Boundary;
use region::guard::GuardProfile;
use std::sync::Arc;
use tracker::even::{EvenTrajectory, Offset, Phase};

/// Control values around the boundary.
pub const CELLS: usize = 64;
/// Rows at most: a long plan gets rows further apart (the bus carries 64 × 1024 values).
const ROWS: usize = 1024;
/// Time between rows of a plan shorter than ROWS of them (s).
const ROW_DT: f64 = 0.25;
/// Averaging windows tried (s): a wall coming closer changes the robots' shares over that time.
const WINDOWS: [f64; 3] = [2.0, 4.0, 8.0];
/// Speed-ups tried, as fractions of the way from 1 to the largest, (1 − ε) V / v.
const SPEEDUPS: [f64; 4] = [1.0, 0.75, 0.5, 0.25];
/// Seconds between the times a candidate's robot speeds are checked.
const CHECK_DT: f64 = 0.1;

/// A guard profile for a plan, and what it gives.
#[derive(Debug, Clone)]
pub struct Choice {
    /// The profile.
    pub profile: GuardProfile,
    /// Its averaging window (s; 0 for the open profile).
    pub window: f64,
    /// Time mean of Ω̄, the weighted length over the perimeter: an open-boundary point waits
    /// about Ω̄ × as long between robots as in even spacing.
    pub mean_weight: f64,
    /// Time mean of the protected fraction of the boundary (the walls' share, unsmoothed).
    pub protected_fraction: f64,
    /// The fastest robot on the plan at the check's resolution (m/s), and when.
    pub fastest: (f64, f64),
    /// The longest an open point of the boundary waits between two robots, for the scenario's
    /// robots at their ideal shares over the plan and a lap after it (s).
    pub longest_open_wait: f64,
    /// The same in even spacing (s).
    pub even_longest_open_wait: f64,
    /// What no profile beats on this plan ([`goal_floor`]; 0 when walls guard the whole goal).
    pub floor: f64,
    /// The fewest robots whose open points, with this profile, wait no longer than the
    /// scenario's N in even spacing, and their longest wait (s); `None` for even spacing.
    pub fewest: Option<(usize, f64)>,
    /// The share of the goal's boundary walls guard.
    pub goal_protected: f64,
    /// The scenario's robot count N.
    pub robots: usize,
}

impl Choice {
    /// What it gives, in words, for robots circulating at `v`.
    pub fn describe(&self, v: f64) -> String {
        let walls = format!(
            "walls guard {:.1} % of the boundary on average",
            (100.0 * self.protected_fraction).max(0.0)
        );
        let floor = if self.floor > 0.0 && self.even_longest_open_wait > 0.0 {
            format!(
                "; the goal, {:.1} % guarded, keeps an open point waiting {:.2} s there whatever the profile ({:.2} × even spacing's longest)",
                // + 0.0 turns a −0 into 0.
                100.0 * self.goal_protected + 0.0,
                self.floor,
                self.floor / self.even_longest_open_wait
            )
        } else {
            String::new()
        };
        if self.profile.is_open() {
            return format!(
                "{walls}; no speed-up both keeps the robots below their top speed and shortens the open boundary's longest wait ({:.2} s): even spacing{floor}",
                self.longest_open_wait
            );
        }
        let fewest = match self.fewest {
            Some((m, wait)) => format!(
                "; {m} robots like these wait at most {wait:.2} s, no longer than the {} of even spacing",
                self.robots
            ),
            None => String::new(),
        };
        format!(
            "{walls}; robots run {:.2} × {v} m/s through it (shares averaged over {} s): waits {:.3} × as long as in even spacing on average, an open point's longest {:.2} s against {:.2} s{fewest}; fastest robot {:.4} m/s at t = {:.2} s{floor}",
            self.profile.speedup,
            self.window,
            self.mean_weight,
            self.longest_open_wait,
            self.even_longest_open_wait,
            self.fastest.0,
            self.fastest.1
        )
    }
}

/// Which part of the boundary is protected over the plan: (t0, dt, rows × CELLS coverage of
/// the cells centred at λ = j / CELLS).
fn coverage(map: &Map, boundary: &Boundary, protection: &Protection) -> (f64, f64, Vec<f64>) {
    let (t0, t1) = (boundary.t_start(), boundary.t_end());
    let rows = (((t1 - t0) / ROW_DT).ceil() as usize + 1).clamp(2, ROWS);
    let dt = ((t1 - t0) / (rows - 1) as f64).max(1e-6);
    let mut values = Vec::with_capacity(rows * CELLS);
    for r in 0..rows {
        let arcs = protection
            .at(map, boundary, (t0 + r as f64 * dt).min(t1))
            .arcs;
        values.extend(row(&arcs));
    }
    (t0, dt, values)
}

/// How much of each cell, centred at λ = j / CELLS, the arcs [a, b) cover.
fn row(arcs: &[(f64, f64)]) -> impl Iterator<Item = f64> + '_ {
    (0..CELLS).map(move |j| {
        let (lo, hi) = (
            (j as f64 - 0.5) / CELLS as f64,
            (j as f64 + 0.5) / CELLS as f64,
        );
        // Arcs may run past λ = 1 and the first cell starts below 0: compare every lap.
        let covered: f64 = arcs
            .iter()
            .flat_map(|&(a, b)| [-1.0, 0.0, 1.0].map(|lap| (a + lap, b + lap)))
            .map(|(a, b)| (b.min(hi) - a.max(lo)).max(0.0))
            .sum();
        (covered * CELLS as f64).min(1.0)
    })
}

/// Each row averaged with its neighbours within `window` / 2 (the first and last rows standing
/// for the still boundary before and after the plan), to f32 (how the bus carries them).
fn averaged(values: &[f64], dt: f64, window: f64) -> Vec<f64> {
    let rows = values.len() / CELLS;
    let reach = (0.5 * window / dt).round() as i64;
    let mut out = Vec::with_capacity(values.len());
    for r in 0..rows as i64 {
        for j in 0..CELLS {
            let sum: f64 = (r - reach..=r + reach)
                .map(|k| values[k.clamp(0, rows as i64 - 1) as usize * CELLS + j])
                .sum();
            let mean = sum / (2 * reach + 1) as f64;
            out.push(f64::from(mean.clamp(0.0, 1.0) as f32));
        }
    }
    out
}

/// Perimeter points whose waits the choice predicts.
const POINTS: usize = 256;

/// The perimeter points k / `points` a robot passed going from perimeter fraction `before` to
/// `after` (forward along the perimeter, unwrapped across λ = 0; none when it went back), each
/// with the fraction of the step at which it passed. The lab counts its passes the same way.
pub fn crossings(before: f64, after: f64, points: usize) -> impl Iterator<Item = (f64, usize)> {
    let step = (after - before) - (after - before + 0.5).floor();
    let n = points as f64;
    let (first, last) = if step > 0.0 {
        (
            (before * n).floor() as i64 + 1,
            ((before + step) * n).floor() as i64,
        )
    } else {
        (1, 0)
    };
    (first..=last).map(move |k| {
        (
            (k as f64 / n - before) / step,
            k.rem_euclid(points as i64) as usize,
        )
    })
}

/// The longest wait of an open point (one whose cell of `raw`'s nearest row is less than half
/// protected) between two passes of `n` robots at equal shares of `phase`, sampled every
/// CHECK_DT over the plan and one lap of the final shape after it: what the lab measures from
/// the camera ("Guarding the boundary"), predicted on the plan. A pass is a robot's perimeter
/// fraction crossing the point between two samples, interpolated in time.
fn longest_open_wait(phase: &Arc<Phase>, n: usize, t0: f64, dt: f64, raw: &[f64]) -> f64 {
    let b = phase.boundary().clone();
    let lap = EvenTrajectory::new(phase.clone(), Offset::fixed(0.0)).lap_period();
    let end = b.t_end() + lap;
    let rows = raw.len() / CELLS;
    let open = |t: f64, lam: f64| {
        let r = (((t - t0) / dt).round().max(0.0) as usize).min(rows - 1);
        let j = ((lam * CELLS as f64).round() as usize) % CELLS;
        raw[r * CELLS + j] < 0.5
    };
    let mut last = vec![f64::NAN; n];
    let mut passes = vec![f64::NAN; POINTS];
    let mut longest = 0.0f64;
    let steps = ((end - b.t_start()) / CHECK_DT).ceil() as usize;
    for k in 0..=steps {
        let t = (b.t_start() + k as f64 * CHECK_DT).min(end);
        // A robot's perimeter fraction is its share's, through the profile's weighted length
        // (the trackers' own computation, without the point on the curve).
        let lam_c = phase.at(t).0;
        let guard = phase.guard().map(|g| g.at(t));
        for i in 0..n {
            let share = i as f64 / n as f64 + lam_c;
            let lam = match &guard {
                Some(g) => g.inverse(share),
                None => share - share.floor(),
            };
            let before = last[i];
            last[i] = lam;
            if before.is_nan() {
                continue;
            }
            for (x, point) in crossings(before, lam, POINTS) {
                let when = t - CHECK_DT * (1.0 - x);
                let lam_p = point as f64 / POINTS as f64;
                if !passes[point].is_nan() && open(when, lam_p) {
                    longest = longest.max(when - passes[point]);
                }
                passes[point] = when;
            }
        }
    }
    longest
}

/// The shortest an open point's longest wait can be on a plan, whatever the profile, from the
/// patrol after it. The robots then circulate the goal's still shape, a lap of `lap` seconds at
/// v, of which walls guard a share `p`; `n` robots at v where walls do not guard it and at most
/// `k_max` × v where they do wait Ω̄ × lap / n at every point, Ω̄ ≥ 1 − (1 − 1/k_max) p. A goal
/// in the open (p = 0) holds the open boundary's longest wait at even spacing's for the goal's
/// perimeter, however well walls guard the way there. 0 when walls guard the whole goal (no
/// open point waits there).
pub fn goal_floor(lap: f64, n: usize, p: f64, k_max: f64) -> f64 {
    if p >= 1.0 {
        return 0.0;
    }
    lap / n as f64 * (1.0 - (1.0 - 1.0 / k_max.max(1.0)) * p.max(0.0))
}

/// The best two candidates for `boundary` in `scenario`'s room whose open points wait less than
/// in even spacing and whose robots stay below (1 − ε) × top speed at the check's resolution,
/// shortest longest wait first; the open profile (even spacing, which the planner has already
/// bounded) is always last.
pub fn choose(scenario: &Scenario, map: &Map, boundary: &Boundary) -> Vec<Choice> {
    let protection = Protection::of(scenario);
    let (t0, dt, raw) = coverage(map, boundary, &protection);
    let shared = Arc::new(boundary.clone());
    let n = scenario.robots.count.max(1);
    let even = Arc::new(Phase::new(shared.clone(), scenario.robots.speed));
    let even_wait = longest_open_wait(&even, n, t0, dt, &raw);
    let protected_fraction = (raw.iter().sum::<f64>() / raw.len() as f64).max(0.0);
    let robots = &scenario.robots;
    let top = (1.0 - scenario.safety.speed_margin) * robots.top_speed;
    let goal_protected = (raw[raw.len() - CELLS..].iter().sum::<f64>() / CELLS as f64).max(0.0);
    let floor = goal_floor(
        EvenTrajectory::new(even, Offset::fixed(0.0)).lap_period(),
        n,
        goal_protected,
        top / robots.speed.max(f64::MIN_POSITIVE),
    );
    let model = boundary.model();
    let segments = boundary.segments();
    let mut out = Vec::new();
    if raw.iter().any(|&v| v > 0.0) && robots.speed > 0.0 && top > robots.speed {
        // From what a still boundary leaves down towards 1, and the speed-up the plan left
        // headroom for, if the scenario asks for one.
        let largest = top / robots.speed;
        let mut speedups: Vec<f64> = SPEEDUPS.iter().map(|f| 1.0 + (largest - 1.0) * f).collect();
        speedups.extend(robots.protected_speedup.filter(|&k| k > 1.0));
        // Every candidate's predicted wait first (cheap); then the speed check, the dearer,
        // in order of the wait, for the best two that pass (the planner verifies the first and
        // falls back on the second, then on even spacing).
        let mut waiting = Vec::new();
        for window in WINDOWS {
            let values = averaged(&raw, dt, window);
            for &speedup in &speedups {
                let profile = GuardProfile {
                    speedup,
                    t0,
                    dt,
                    cells: CELLS,
                    values: values.clone(),
                };
                let phase = Phase::guarded(
                    shared.clone(),
                    robots.speed,
                    Some(Arc::new(profile.clone())),
                );
                let wait = longest_open_wait(&Arc::new(phase), n, t0, dt, &raw);
                // Walls that only shift the robots about (short stretches, coming and going)
                // can make the worst wait longer: even spacing is kept then.
                if wait < even_wait {
                    waiting.push((wait, window, profile));
                }
            }
        }
        waiting.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (longest_open_wait, window, profile) in waiting {
            if out.len() == 2 {
                break;
            }
            let fastest = RobotSpeeds::guarded(model, Some(profile.clone())).fastest(
                segments,
                robots.speed,
                CHECK_DT,
            );
            if fastest.0 > top {
                continue;
            }
            let rows = profile.values.len() / CELLS;
            let mean_weight = (0..rows)
                .map(|r| profile.at(t0 + r as f64 * dt).total().0)
                .sum::<f64>()
                / rows as f64;
            let fewest = fewest_robots(
                &shared,
                robots.speed,
                &profile,
                (n, longest_open_wait),
                even_wait,
                &raw,
            );
            out.push(Choice {
                profile,
                window,
                mean_weight,
                protected_fraction,
                fastest,
                longest_open_wait,
                even_longest_open_wait: even_wait,
                floor,
                fewest,
                goal_protected,
                robots: n,
            });
        }
    }
    out.push(Choice {
        profile: GuardProfile::open(t0),
        window: 0.0,
        mean_weight: 1.0,
        protected_fraction,
        fastest: RobotSpeeds::new(model).fastest(segments, robots.speed, CHECK_DT),
        longest_open_wait: even_wait,
        even_longest_open_wait: even_wait,
        floor,
        fewest: None,
        goal_protected,
        robots: n,
    });
    out
}

/// The fewest robots whose open points wait no longer with `profile` than the scenario's n do
/// in even spacing (`even_wait`), and their longest wait, from n's own (`(n, wait)`); `None`
/// when not even n do. Fewer robots wait longer, so the count is searched downwards from
/// n − 1 until one is too few. Each robot's speed does not depend on how many share the
/// boundary, so the candidate's speed check holds for any count.
fn fewest_robots(
    boundary: &Arc<Boundary>,
    v: f64,
    profile: &GuardProfile,
    (n, wait_n): (usize, f64),
    even_wait: f64,
    raw: &[f64],
) -> Option<(usize, f64)> {
    let phase = Arc::new(Phase::guarded(
        boundary.clone(),
        v,
        Some(Arc::new(profile.clone())),
    ));
    let mut best = (n, wait_n);
    for m in (1..n).rev() {
        let w = longest_open_wait(&phase, m, profile.t0, profile.dt, raw);
        if w > even_wait {
            break;
        }
        best = (m, w);
    }
    (best.1 <= even_wait).then_some(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossings_are_the_points_passed_forward_across_lambda_one() {
        // From 0.95 to 0.05 on 10 points: forward by 0.1, past point 0 (λ = 1) halfway.
        let c: Vec<(f64, usize)> = crossings(0.95, 0.05, 10).collect();
        assert_eq!(c.len(), 1);
        assert!((c[0].0 - 0.5).abs() < 1e-9 && c[0].1 == 0, "{c:?}");
        // Three points, at a quarter, half and three quarters of the step.
        let c: Vec<(f64, usize)> = crossings(0.05, 0.45, 10).collect();
        let want = [(0.125, 1), (0.375, 2), (0.625, 3), (0.875, 4)];
        assert_eq!(c.len(), 4);
        for ((x, k), (wx, wk)) in c.iter().zip(want) {
            assert!((x - wx).abs() < 1e-9 && *k == wk, "{c:?}");
        }
        // Backwards, or still: nothing passed.
        assert_eq!(crossings(0.45, 0.05, 10).count(), 0);
        assert_eq!(crossings(0.3, 0.3, 10).count(), 0);
    }

    #[test]
    fn cells_are_covered_by_their_share_of_the_arcs_across_lambda_one() {
        let h = 1.0 / CELLS as f64;
        // Cell 0 spans [−h/2, h/2): an arc from 1 − h/4 past 1 + h/4 covers half of it, from
        // both sides of λ = 1, and nothing of the last cell.
        let r: Vec<f64> = row(&[(1.0 - 0.25 * h, 1.0 + 0.25 * h), (0.25, 0.5)]).collect();
        assert!((r[0] - 0.5).abs() < 1e-12, "{}", r[0]);
        assert_eq!(r[CELLS - 1], 0.0);
        // [0.25, 0.5) is cells 16 … 32 at 64 cells: the ends half covered, the middle whole.
        assert!((r[16] - 0.5).abs() < 1e-12 && (r[32] - 0.5).abs() < 1e-12);
        assert!(r[17..32].iter().all(|&c| (c - 1.0).abs() < 1e-12));
        let total: f64 = r.iter().sum::<f64>() * h;
        assert!((total - (0.5 * h + 0.25)).abs() < 1e-12, "{total}");
    }

    #[test]
    fn averaging_keeps_a_steady_row_and_spreads_a_step_over_the_window() {
        // 8 rows 0.5 s apart: a cell protected from row 4 on.
        let mut raw = vec![0.0; 8 * CELLS];
        for r in 4..8 {
            raw[r * CELLS + 3] = 1.0;
        }
        let out = averaged(&raw, 0.5, 2.0);
        // Window 2 s = rows r − 2 … r + 2.
        let cell = |r: usize| out[r * CELLS + 3];
        assert_eq!(cell(0), 0.0);
        assert_eq!(cell(1), 0.0);
        assert!((cell(2) - 0.2).abs() < 1e-7);
        assert!((cell(4) - 0.6).abs() < 1e-7);
        assert_eq!(cell(7), 1.0);
        assert!(out.iter().all(|&v| v == f64::from(v as f32)));
    }
}
