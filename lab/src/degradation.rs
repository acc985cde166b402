//! Robots lost during a run, as the verdict records them instead of failing the run: who, when,
//! why, how the others re-spaced (the window, the fastest any of them was asked to go) and how
//! long after the loss the gaps were even again. Also the stretches of the run a loss excuses:
//! from a little before the planner declared the robot lost (it was already failing while the
//! loss timeout ran) until the re-spacing has settled.

use crate::followed::Followed;
use crate::record::Recording;
use crate::report::Metrics;
use bus::{LossCause, PlanHeader};
use region::Boundary;
use serde::Serialize;
use std::sync::Arc;

/// Gaps count as even again within these (× L/M), as the measure asks.
pub const EVEN_AGAIN: (f64, f64) = (0.9, 1.1);
/// ... for this long without leaving them (s).
const EVEN_FOR_S: f64 = 2.0;
/// Time step of the speed survey over a window (s).
const SPEED_DT: f64 = 0.05;

/// One robot lost.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Degradation {
    /// Robot id.
    pub robot: u32,
    /// Why (`link`, `camera`, `battery`, `operator`).
    pub cause: String,
    /// Plan time the planner declared it lost (s).
    pub lost_t_s: f64,
    /// The same moment on the monotonic clock every stamp and `truth.csv` use (ns).
    pub lost_ns: u64,
    /// Robots escorting after it.
    pub robots_left: usize,
    /// The re-spacing window that followed: plan time it opened and its length (s); none when
    /// the escort was stopped instead, or at constant speed.
    pub respace_t0_s: Option<f64>,
    /// Its length (s).
    pub respace_duration_s: Option<f64>,
    /// From the loss until every gap was within [0.9, 1.1] × L/M for 2 s (s); none if never.
    pub even_again_after_s: Option<f64>,
    /// The fastest any robot left was asked to move during the window (m/s).
    pub max_speed_asked_mps: Option<f64>,
    /// The largest tracking error of a robot left while the loss was handled (m): from when
    /// it showed until the re-spacing settled, the ones behind may brake before the body.
    pub max_tracking_error_m: f64,
}

/// The losses of the running plan `header` (the latest) on `boundary`, with the run's metrics
/// `m`; a loss shows `lead_s` before it is declared.
pub fn degradations(
    rec: &Recording,
    header: &PlanHeader,
    boundary: &Arc<Boundary>,
    m: &Metrics,
    lead_s: f64,
) -> Vec<Degradation> {
    let followed = Followed::new(rec, header, boundary);
    let excused = excused(
        rec,
        header,
        boundary,
        lead_s,
        crate::verdict::SPACING_SETTLE_S,
    );
    let mut lost: Vec<_> = header
        .assigned()
        .iter()
        .filter(|a| a.retired != 0)
        .collect();
    lost.sort_by(|a, b| a.lost_t.total_cmp(&b.lost_t));
    lost.iter()
        .map(|a| {
            let window = rec
                .headers
                .iter()
                .find(|h| h.respace_duration > 0.0 && h.respace_t0 >= a.lost_t)
                .map(|h| (h.respace_t0, h.respace_duration));
            let left = header
                .assigned()
                .iter()
                .filter(|b| b.escorts_at(a.lost_t + 1e-9))
                .count();
            let max_speed = window.map(|(t0, dur)| {
                let mut fastest = 0.0f64;
                let mut t = t0;
                while t <= t0 + dur {
                    for b in header.assigned() {
                        if let Some(d) = followed.at(b.robot_id, t) {
                            fastest = fastest.max(d.sample(t).velocity.norm());
                        }
                    }
                    t += SPEED_DT;
                }
                fastest
            });
            let lost_ns = ns_at(header, boundary, a.lost_t);
            let (from, to) = excused
                .iter()
                .find(|x| x.0 == ns_at(header, boundary, a.lost_t - lead_s))
                .copied()
                .unwrap_or((lost_ns, lost_ns));
            let worst = m
                .robots
                .iter()
                .filter(|r| r.robot != a.robot_id)
                .flat_map(|r| r.tracking_errors.iter())
                .filter(|e| e.0 >= from && e.0 <= to)
                .map(|e| e.1)
                .fold(0.0, f64::max);
            Degradation {
                robot: a.robot_id,
                cause: a.cause().map_or("unknown", LossCause::word).to_string(),
                lost_t_s: a.lost_t - boundary.t_start(),
                lost_ns,
                robots_left: left,
                respace_t0_s: window.map(|w| w.0 - boundary.t_start()),
                respace_duration_s: window.map(|w| w.1),
                even_again_after_s: even_again(&m.guard.gap_range, lost_ns),
                max_speed_asked_mps: max_speed,
                max_tracking_error_m: worst,
            }
        })
        .collect()
}

/// The stretches (monotonic ns) that the losses of `header` excuse from the spacing and tracking
/// checks: from `lead_s` before each loss until its window has ended and settled (`settle_s`),
/// or `settle_s` after the loss when none followed (constant speed; an escort stopped is not
/// judged from the stop on anyway).
pub fn excused(
    rec: &Recording,
    header: &PlanHeader,
    boundary: &Boundary,
    lead_s: f64,
    settle_s: f64,
) -> Vec<(u64, u64)> {
    header
        .assigned()
        .iter()
        .filter(|a| a.retired != 0)
        .map(|a| {
            let end = rec
                .headers
                .iter()
                .find(|h| h.respace_duration > 0.0 && h.respace_t0 >= a.lost_t)
                .map_or(ns_at(header, boundary, a.lost_t + settle_s), |h| {
                    ns_at(
                        header,
                        boundary,
                        h.respace_t0 + h.respace_duration + settle_s,
                    )
                });
            (ns_at(header, boundary, a.lost_t - lead_s), end)
        })
        .collect()
}

/// When robot `id`'s loss began to show, with `lead_s` before it was declared (monotonic ns),
/// if it was lost.
pub fn failing_from(header: &PlanHeader, boundary: &Boundary, id: u32, lead_s: f64) -> Option<u64> {
    let a = header
        .assigned()
        .iter()
        .find(|a| a.robot_id == id && a.retired != 0)?;
    Some(ns_at(header, boundary, a.lost_t - lead_s))
}

/// Monotonic ns of plan time `t`.
fn ns_at(header: &PlanHeader, boundary: &Boundary, t: f64) -> u64 {
    let ns = header.start_ns as f64 + (t - boundary.t_start()) * 1e9;
    ns.max(0.0) as u64
}

/// Seconds from `from_ns` to the first gap sample after which every gap stays within
/// [`EVEN_AGAIN`] for [`EVEN_FOR_S`].
fn even_again(gap_range: &[(u64, f64, f64)], from_ns: u64) -> Option<f64> {
    let after: Vec<&(u64, f64, f64)> = gap_range.iter().filter(|g| g.0 >= from_ns).collect();
    let hold = (EVEN_FOR_S * 1e9) as u64;
    let even = |g: &(u64, f64, f64)| g.1 >= EVEN_AGAIN.0 && g.2 <= EVEN_AGAIN.1;
    for (i, g) in after.iter().enumerate() {
        if !even(g) {
            continue;
        }
        let rest = &after[i..];
        let spans = rest.last().is_some_and(|l| l.0 >= g.0 + hold);
        if spans
            && rest
                .iter()
                .take_while(|x| x.0 <= g.0 + hold)
                .all(|x| even(x))
        {
            return Some((g.0 - from_ns) as f64 * 1e-9);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn even_again_is_the_first_sample_that_stays_even_for_two_seconds() {
        // Loss at 10 s; gaps settle at 13 s but wander out once at 13.5 s, for good from 14 s.
        let g: Vec<(u64, f64, f64)> = (0..100)
            .map(|k| {
                let t = 10 * S + k * S / 10;
                let out = t < 13 * S || (13 * S + S / 2..14 * S).contains(&t);
                (
                    t,
                    if out { 0.7 } else { 0.95 },
                    if out { 1.6 } else { 1.05 },
                )
            })
            .collect();
        assert_eq!(even_again(&g, 10 * S), Some(4.0));
        // Never for two seconds before the run ends.
        assert_eq!(even_again(&g[..45], 10 * S), None);
    }
}
