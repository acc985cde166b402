//! Robots lost during a run, as the verdict records them instead of failing the run: who, when,
//! why, how the others re-spaced (the window, the fastest any of them was asked to go) and how
//! long after the loss the gaps were even again. Also the stretches of the run a loss excuses:
//! from a little before the planner declared the robot lost (it was already failing while the
//! loss timeout ran) until the re-spacing has settled, and, for a robot back, from its rejoin
//! until the window that made room for it has settled (it drives onto its place meanwhile).
//! Only a robot's latest loss and rejoin are kept in the plan header.

use crate::followed::Followed;
use crate::metrics::Sample;
use crate::record::Recording;
use bus::{LossCause, PlanHeader};
use region::Boundary;
use serde::Serialize;
use std::sync::Arc;

/// Seconds after the plan clock starts (and after a re-spacing window ends) before the spacing
/// limit applies: four time constants of the k = 2/s feedback.
pub const SPACING_SETTLE_S: f64 = 2.0;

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
    /// Plan time it came back and rejoined (s); none if it did not.
    pub rejoined_t_s: Option<f64>,
    /// From the rejoin until every gap was within [0.9, 1.1] × L/N for 2 s (s).
    pub even_after_rejoin_s: Option<f64>,
    /// From the rejoin until its tracking error was within the verdict's limit: it drove onto
    /// its place (s).
    pub on_place_after_s: Option<f64>,
}

/// The losses of the running plan `header` (the latest) on `boundary`, with what `tally`
/// gathered of the samples.
pub fn degradations(
    rec: &Recording,
    header: &PlanHeader,
    boundary: &Arc<Boundary>,
    tally: &Tally,
) -> Vec<Degradation> {
    let followed = Followed::new(rec, header, boundary);
    let mut lost: Vec<_> = header.assigned().iter().filter(|a| a.was_lost()).collect();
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
            let worst = tally.worst_while_lost(a.robot_id, a.lost_t);
            Degradation {
                robot: a.robot_id,
                // Back, its entry says it escorts: the cause is in the headers from its loss.
                cause: rec
                    .headers
                    .iter()
                    .rev()
                    .filter_map(|h| h.assigned().iter().find(|b| b.robot_id == a.robot_id))
                    .find(|b| b.retired != 0)
                    .unwrap_or(a)
                    .cause()
                    .map_or("unknown", LossCause::word)
                    .to_string(),
                lost_t_s: a.lost_t - boundary.t_start(),
                lost_ns,
                robots_left: left,
                respace_t0_s: window.map(|w| w.0 - boundary.t_start()),
                respace_duration_s: window.map(|w| w.1),
                even_again_after_s: tally.even_again(lost_ns),
                max_speed_asked_mps: max_speed,
                max_tracking_error_m: worst,
                rejoined_t_s: a.rejoined().then(|| a.rejoined_t - boundary.t_start()),
                even_after_rejoin_s: a
                    .rejoined()
                    .then(|| tally.even_again(ns_at(header, boundary, a.rejoined_t)))
                    .flatten(),
                on_place_after_s: tally.on_place(header, a.robot_id).flatten().map(|ns| {
                    ns.saturating_sub(ns_at(header, boundary, a.rejoined_t)) as f64 * 1e-9
                }),
            }
        })
        .collect()
}

/// The stretches (monotonic ns) that the losses of `header` excuse from the spacing and tracking
/// checks: from `lead_s` before each loss until its window has ended and settled (`settle_s`),
/// or `settle_s` after the loss when none followed (constant speed; an escort stopped is not
/// judged from the stop on anyway), and from each rejoin until its window has settled.
pub fn excused(
    rec: &Recording,
    header: &PlanHeader,
    boundary: &Boundary,
    lead_s: f64,
    settle_s: f64,
) -> Vec<(u64, u64)> {
    let mut out = Vec::new();
    for a in header.assigned().iter().filter(|a| a.was_lost()) {
        out.push((
            ns_at(header, boundary, a.lost_t - lead_s),
            settled(rec, header, boundary, a.lost_t, settle_s),
        ));
        if a.rejoined() {
            out.push((
                ns_at(header, boundary, a.rejoined_t),
                settled(rec, header, boundary, a.rejoined_t, settle_s),
            ));
        }
    }
    out
}

/// When the first window opened at or after plan time `t` has ended and settled (monotonic ns);
/// `settle_s` after `t` when none did.
fn settled(
    rec: &Recording,
    header: &PlanHeader,
    boundary: &Boundary,
    t: f64,
    settle_s: f64,
) -> u64 {
    rec.headers
        .iter()
        .find(|h| h.respace_duration > 0.0 && h.respace_t0 >= t)
        .map_or(ns_at(header, boundary, t + settle_s), |h| {
            ns_at(
                header,
                boundary,
                h.respace_t0 + h.respace_duration + settle_s,
            )
        })
}

/// When robot `id`'s loss began to show, with `lead_s` before it was declared (monotonic ns),
/// if it was ever lost.
pub fn failing_from(header: &PlanHeader, boundary: &Boundary, id: u32, lead_s: f64) -> Option<u64> {
    let a = header
        .assigned()
        .iter()
        .find(|a| a.robot_id == id && a.was_lost())?;
    Some(ns_at(header, boundary, a.lost_t - lead_s))
}

/// Monotonic ns of plan time `t`.
fn ns_at(header: &PlanHeader, boundary: &Boundary, t: f64) -> u64 {
    let ns = header.start_ns as f64 + (t - boundary.t_start()) * 1e9;
    ns.max(0.0) as u64
}

/// What the degradations need of the samples, gathered as they stream by against the plan
/// headers known then (a loss is declared before its lead's samples come through the delay;
/// see `record::Delay`): per loss, the worst tracking error of the others while it was handled;
/// per loss and rejoin, when the gaps were even again; per rejoin, when the robot was on its
/// place.
pub struct Tally {
    lead_s: f64,
    limit: f64,
    /// ((robot, lost_t bits), worst error of the others).
    worst: Vec<((u32, u64), f64)>,
    /// Per loss and rejoin (monotonic ns): when the gaps were even again.
    even: Vec<EvenAgain>,
    /// (robot, rejoined_t bits, the first sample on its place).
    on_place: Vec<(u32, u64, Option<u64>)>,
}

impl Tally {
    /// A loss shows `lead_s` before it is declared; a robot back is on its place once its
    /// tracking error is within `tracking_limit`.
    pub fn new(lead_s: f64, tracking_limit: f64) -> Tally {
        Tally {
            lead_s,
            limit: tracking_limit,
            worst: Vec::new(),
            even: Vec::new(),
            on_place: Vec::new(),
        }
    }

    /// One frame's sample under the running plan `header` on `boundary`.
    pub fn sample(
        &mut self,
        s: &Sample,
        rec: &Recording,
        header: &PlanHeader,
        boundary: &Boundary,
    ) {
        for a in header.assigned().iter().filter(|a| a.was_lost()) {
            let from = ns_at(header, boundary, a.lost_t - self.lead_s);
            let to = settled(rec, header, boundary, a.lost_t, SPACING_SETTLE_S);
            if (from..=to).contains(&s.ns) {
                let key = (a.robot_id, a.lost_t.to_bits());
                let e = s
                    .errors
                    .iter()
                    .filter(|e| e.0 != a.robot_id)
                    .map(|e| e.1)
                    .fold(0.0, f64::max);
                match self.worst.iter_mut().find(|w| w.0 == key) {
                    Some(w) => w.1 = w.1.max(e),
                    None => self.worst.push((key, e)),
                }
            }
            let mut events = vec![ns_at(header, boundary, a.lost_t)];
            if a.rejoined() {
                let back = ns_at(header, boundary, a.rejoined_t);
                events.push(back);
                let bits = a.rejoined_t.to_bits();
                let i = match self.on_place.iter().position(|p| p.0 == a.robot_id) {
                    Some(i) => i,
                    None => {
                        self.on_place.push((a.robot_id, bits, None));
                        self.on_place.len() - 1
                    }
                };
                let p = &mut self.on_place[i];
                if p.1 != bits {
                    *p = (a.robot_id, bits, None);
                }
                if p.2.is_none()
                    && s.ns >= back
                    && s.errors
                        .iter()
                        .any(|e| e.0 == a.robot_id && e.1 <= self.limit)
                {
                    p.2 = Some(s.ns);
                }
            }
            if let Some(g) = &s.gaps {
                for from in events {
                    let i = match self.even.iter().position(|e| e.from == from) {
                        Some(i) => i,
                        None => {
                            self.even.push(EvenAgain::new(from));
                            self.even.len() - 1
                        }
                    };
                    self.even[i].gap(g.ns, g.range);
                }
            }
        }
    }

    /// The worst tracking error of the others while robot `id`'s loss at plan time `lost_t`
    /// was handled (m).
    pub fn worst_while_lost(&self, id: u32, lost_t: f64) -> f64 {
        self.worst
            .iter()
            .find(|w| w.0 == (id, lost_t.to_bits()))
            .map_or(0.0, |w| w.1)
    }

    /// Seconds from `from_ns` until the gaps were even again for good, if they were.
    pub fn even_again(&self, from_ns: u64) -> Option<f64> {
        self.even
            .iter()
            .find(|e| e.from == from_ns)
            .and_then(|e| e.found)
            .map(|ns| (ns - from_ns) as f64 * 1e-9)
    }

    /// When robot `id`, lost and back under `header`, was on its place again: the first sample
    /// of its tracking error at or after its rejoin within the limit (monotonic ns). None: it
    /// did not rejoin; Some(None): it rejoined but never got there.
    pub fn on_place(&self, header: &PlanHeader, id: u32) -> Option<Option<u64>> {
        let a = header
            .assigned()
            .iter()
            .find(|a| a.robot_id == id && a.rejoined())?;
        Some(
            self.on_place
                .iter()
                .find(|p| p.0 == id && p.1 == a.rejoined_t.to_bits())
                .and_then(|p| p.2),
        )
    }
}

/// The first gap sample from `from` on after which every gap stays within [`EVEN_AGAIN`] for
/// [`EVEN_FOR_S`], found as the samples come.
struct EvenAgain {
    from: u64,
    /// The first sample of the current even stretch.
    candidate: Option<u64>,
    found: Option<u64>,
}

impl EvenAgain {
    fn new(from: u64) -> EvenAgain {
        EvenAgain {
            from,
            candidate: None,
            found: None,
        }
    }

    /// A gap sample at `ns` with its (smallest, largest) gap.
    fn gap(&mut self, ns: u64, (small, large): (f64, f64)) {
        if self.found.is_some() || ns < self.from {
            return;
        }
        let hold = (EVEN_FOR_S * 1e9) as u64;
        if let Some(c) = self.candidate
            && ns > c + hold
        {
            self.found = Some(c);
            return;
        }
        if small >= EVEN_AGAIN.0 && large <= EVEN_AGAIN.1 {
            let c = *self.candidate.get_or_insert(ns);
            if ns >= c + hold {
                self.found = Some(c);
            }
        } else {
            self.candidate = None;
        }
    }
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
        let even_again = |g: &[(u64, f64, f64)]| {
            let mut e = EvenAgain::new(10 * S);
            g.iter().for_each(|x| e.gap(x.0, (x.1, x.2)));
            e.found.map(|ns| (ns - 10 * S) as f64 * 1e-9)
        };
        assert_eq!(even_again(&g), Some(4.0));
        // Never for two seconds before the run ends.
        assert_eq!(even_again(&g[..45]), None);
    }
}
