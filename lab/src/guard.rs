//! How well the robots guarded the boundary, measured from the camera: the gaps between
//! neighbours along the boundary, as fractions of their share L(t)/N, and the revisit time —
//! the longest any point of the boundary waited between two robots passing it.
//!
//! A point of the boundary is a perimeter fraction λ = σ/L (the frame even spacing circulates
//! in); each robot's λ comes from the boundary point nearest its controlled point. A point waits
//! from one robot's pass to the next; against it stands what even spacing at v gives, a share
//! of the perimeter at v: L̄/(N v) with L̄ the mean perimeter over that wait, so the ratio is 1
//! for ideal guarding whatever the shape does. Only robots that escort count: a robot the plan
//! retired leaves its share to the others from its retirement on.
//!
//! Some of the boundary may run along a wall or an obstacle, too close for anything to pass
//! (`planner::protect`): the open boundary is the rest. Its length over time and the longest wait
//! of an open point are measured too, against L̄_open/(N v), what robots spread over the open
//! boundary alone would give, and against ideal even spacing on the same plan: robots exactly at
//! their even shares, taken at the same samples, the escorting robots only — what the walls
//! gain in open spacing.
//!
//! In open spacing a robot's share is of the guard profile's weighted length (docs/math.md, "Open
//! spacing"), so the gaps are measured in it: 1 for robots exactly at their shares.

use crate::series::{self, Series};
use bus::{PlanHeader, PoseFrame};
use planner::map::Map;
use planner::protect::{Protected, Protection};
use region::Boundary;
use region::arclength::ArcLength;
use region::guard::GuardProfile;
use serde::Serialize;
use std::sync::Arc;
use tracker::even::{Offset, Phase};
use tracker::placement::{arc_position, offset_point, plan_time};

/// Perimeter points whose waits are measured.
const POINTS: usize = 256;
/// Every how many frames the gaps are sampled.
const EVERY: usize = 5;

/// What was measured.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Guard {
    /// (capture stamp, smallest gap, largest gap) at each sample while the plan ran, as
    /// fractions of L(t)/N (N the robots escorting then).
    pub gap_range: Series<(u64, f64, f64)>,
    /// The longest wait of any boundary point between two robots (s); 0 before any.
    pub revisit_time_s: f64,
    /// The largest wait divided by its ideal L̄/(N v).
    pub revisit_ratio: f64,
    /// L̄/(N v) over the whole escort (s), for comparison.
    pub ideal_revisit_s: f64,
    /// (capture stamp at the end of the wait, wait in s, wait / ideal): the longest wait
    /// ending in each second.
    pub revisits: Series<(u64, f64, f64)>,
    /// (capture stamp, open length in m) at each sample: the boundary no wall guards.
    pub open_length: Series<(u64, f64)>,
    /// The mean open length over the escort (m).
    pub open_mean_length_m: f64,
    /// The longest wait of a boundary point open when it ended (s).
    pub open_revisit_time_s: f64,
    /// L̄_open/(N v) over the escort (s): the open boundary's share at v, what robots spread
    /// over it alone would give.
    pub open_ideal_revisit_s: f64,
    /// The longest wait of an open point had the same robots kept ideal even spacing on the
    /// same plan (s), at the same samples.
    pub even_open_revisit_time_s: f64,
    /// `open_revisit_time_s` / `even_open_revisit_time_s` (below 1: the walls helped); 0
    /// before any.
    pub open_revisit_vs_even: f64,
}

impl Default for Guard {
    fn default() -> Self {
        Guard {
            gap_range: Series::new(series::widest),
            revisit_time_s: 0.0,
            revisit_ratio: 0.0,
            ideal_revisit_s: 0.0,
            revisits: Series::new(series::longer),
            open_length: Series::new(series::later),
            open_mean_length_m: 0.0,
            open_revisit_time_s: 0.0,
            open_ideal_revisit_s: 0.0,
            even_open_revisit_time_s: 0.0,
            open_revisit_vs_even: 0.0,
        }
    }
}

/// One sample of the gaps.
pub struct GapSample {
    /// Capture stamp.
    pub ns: u64,
    /// Smallest and largest gap (× L(t)/N; in open spacing, × the weighted length over N).
    pub range: (f64, f64),
    /// Per robot: the gap to the next robot ahead (as `range`).
    pub gaps: Vec<(u32, f64)>,
}

/// Whether robot `id` escorts at plan time t under `header` (a lost one until it was lost).
fn escorts(header: &PlanHeader, id: u32, t: f64) -> bool {
    header
        .assigned()
        .iter()
        .any(|a| a.robot_id == id && a.escorts_at(t))
}

/// The measure as the frames come, taken after the plan started; `d` is the controlled
/// point's offset. Its state does not grow with the run.
pub struct Measure {
    d: f64,
    protection: Protection,
    /// Sum of the open lengths over the samples.
    open_sum: f64,
    /// Frames taken so far (every [`EVERY`]th is sampled).
    taken: usize,
    waits: Waits,
    g: Guard,
    /// Ideal even spacing on the same plan: its phase (with the plan's id) and waits.
    even: Option<(u64, Arc<Phase>)>,
    even_waits: Waits,
    even_g: Guard,
}

impl Measure {
    /// A measure for controlled points `d` ahead of the robots' centres, with the boundary
    /// protected as `protection` says.
    pub fn new(d: f64, protection: Protection) -> Measure {
        Measure {
            d,
            protection,
            open_sum: 0.0,
            taken: 0,
            waits: Waits::default(),
            g: Guard::default(),
            even: None,
            even_waits: Waits::default(),
            even_g: Guard::default(),
        }
    }

    /// Takes a frame captured before the plan stopped, in `map`'s room, on a plan whose guard
    /// profile (open spacing) is `guard`; a gap sample when it was one.
    pub fn frame(
        &mut self,
        f: &PoseFrame,
        header: &PlanHeader,
        boundary: &Arc<Boundary>,
        map: &Map,
        guard: Option<&GuardProfile>,
    ) -> Option<GapSample> {
        if header.start_ns == 0 || f.capture_ns < header.start_ns {
            return None;
        }
        self.taken += 1;
        if !(self.taken - 1).is_multiple_of(EVERY) {
            return None;
        }
        let t = plan_time(header, boundary, f.capture_ns);
        let ids: Vec<u32> = header
            .assigned()
            .iter()
            .map(|a| a.robot_id)
            .filter(|&id| escorts(header, id, t))
            .collect();
        let pts: Option<Vec<_>> = ids
            .iter()
            .map(|&id| f.visible(id).map(|p| offset_point(p, self.d)))
            .collect();
        let pts = pts.filter(|p| !p.is_empty())?;
        let arc = ArcLength::new(boundary, t);
        let len = arc.length();
        let mut pos: Vec<(f64, u32)> = pts
            .iter()
            .zip(&ids)
            .map(|(&p, &id)| (arc_position(boundary, &arc, t, p) / len, id))
            .collect();
        let protected = self.protection.at(map, boundary, t);
        let open = protected.open_length();
        self.open_sum += open;
        self.g.open_length.push((f.capture_ns, open));
        self.waits.step(
            &mut self.g,
            f.capture_ns,
            len,
            &pos,
            header.speed,
            &protected,
        );
        self.even_step(f.capture_ns, header, boundary, t, &ids, len, &protected);
        // Shares of the weighted length in open spacing, of the perimeter otherwise.
        if let Some(g) = guard.filter(|g| !g.is_open()) {
            let g = g.at(t);
            let total = g.total().0;
            for p in &mut pos {
                p.0 = g.omega(p.0).0 / total;
            }
        }
        pos.sort_by(|a, b| a.0.total_cmp(&b.0));
        let n = pos.len();
        let (mut small, mut large) = (f64::INFINITY, 0.0f64);
        let mut gaps = Vec::with_capacity(n);
        for i in 0..n {
            let gap = if i + 1 < n {
                pos[i + 1].0 - pos[i].0
            } else {
                pos[0].0 + 1.0 - pos[i].0
            };
            let ratio = gap * n as f64;
            small = small.min(ratio);
            large = large.max(ratio);
            gaps.push((pos[i].1, ratio));
        }
        self.g.gap_range.push((f.capture_ns, small, large));
        Some(GapSample {
            ns: f.capture_ns,
            range: (small, large),
            gaps,
        })
    }

    /// The same sample for ideal even spacing: robots `ids` at their even shares.
    #[allow(clippy::too_many_arguments)]
    fn even_step(
        &mut self,
        ns: u64,
        header: &PlanHeader,
        boundary: &Arc<Boundary>,
        t: f64,
        ids: &[u32],
        len: f64,
        protected: &Protected,
    ) {
        if self
            .even
            .as_ref()
            .is_none_or(|(id, _)| *id != header.plan_id)
        {
            let phase = Phase::new(boundary.clone(), header.speed);
            self.even = Some((header.plan_id, Arc::new(phase)));
        }
        let Some((_, phase)) = &self.even else {
            return;
        };
        let lam_c = phase.at(t).0;
        let pos: Vec<(f64, u32)> = header
            .assigned()
            .iter()
            .filter(|a| ids.contains(&a.robot_id))
            .map(|a| {
                let o = Offset {
                    from: a.offset_from,
                    to: a.offset_to,
                    t0: header.respace_t0,
                    duration: header.respace_duration,
                };
                let lam = o.at(t).0 + lam_c;
                (lam - lam.floor(), a.robot_id)
            })
            .collect();
        self.even_waits
            .step(&mut self.even_g, ns, len, &pos, header.speed, protected);
    }

    /// What was measured.
    pub fn finish(mut self) -> Guard {
        self.waits.finish(&mut self.g);
        self.even_waits.finish(&mut self.even_g);
        self.g.even_open_revisit_time_s = self.even_g.open_revisit_time_s;
        if self.g.even_open_revisit_time_s > 0.0 {
            self.g.open_revisit_vs_even =
                self.g.open_revisit_time_s / self.g.even_open_revisit_time_s;
        }
        if self.waits.samples > 0 {
            self.g.open_mean_length_m = self.open_sum / self.waits.samples as f64;
            self.g.open_ideal_revisit_s =
                self.g.open_mean_length_m / (self.waits.most.max(1) as f64 * self.waits.v);
        }
        self.g
    }
}

/// The waits of every perimeter point between robots' passes, as the samples come. A pass is
/// where a robot's perimeter fraction crossed a point between two samples (forward motion,
/// interpolated in time); each wait's ideal is a share of the mean perimeter over the wait at
/// v among the robots escorting when it ends (fewer after a robot is lost). A robot's motion
/// is followed from one sample to the next it escorted in: none across a stretch it did not.
#[derive(Default)]
struct Waits {
    /// Each robot's perimeter fraction at the previous sample.
    last: Vec<(u32, u64, f64)>,
    /// Per point: (time of its latest pass, cumulative perimeter sum and count then).
    passes: Vec<Option<(u64, f64, u64)>>,
    /// Cumulative perimeter over the samples, and their count.
    sum_len: f64,
    samples: u64,
    /// The most robots escorting at once.
    most: usize,
    /// The longest wait ending in the second being filled.
    second: Option<(u64, f64, f64)>,
    /// The circulation speed.
    v: f64,
}

impl Waits {
    /// A sample at `ns`: the perimeter `len`, the escorting robots' perimeter fractions and the
    /// protected part of the boundary then.
    fn step(
        &mut self,
        g: &mut Guard,
        ns: u64,
        len: f64,
        pos: &[(f64, u32)],
        v: f64,
        protected: &Protected,
    ) {
        self.v = v;
        if self.passes.is_empty() {
            self.passes = vec![None; POINTS];
        }
        self.sum_len += len;
        self.samples += 1;
        self.most = self.most.max(pos.len());
        let mut crossed: Vec<(u64, usize)> = Vec::new();
        for &(lb, id) in pos {
            let Some(&(_, ta, la)) = self.last.iter().find(|l| l.0 == id) else {
                continue;
            };
            for (x, k) in planner::guard::crossings(la, lb, POINTS) {
                let t = ta as f64 + x * (ns - ta) as f64;
                crossed.push((t as u64, k));
            }
        }
        self.last = pos.iter().map(|&(lam, id)| (id, ns, lam)).collect();
        crossed.sort_unstable();
        let robots = pos.len().max(1) as f64;
        let mut ended = Vec::new();
        for (t, k) in crossed {
            if let Some((t0, sum0, n0)) = self.passes[k] {
                let mean = if self.samples > n0 {
                    (self.sum_len - sum0) / (self.samples - n0) as f64
                } else {
                    len
                };
                let wait = t.saturating_sub(t0) as f64 * 1e-9;
                ended.push((t, wait, wait / (mean / (robots * v))));
                if !protected.contains(k as f64 / POINTS as f64) {
                    g.open_revisit_time_s = g.open_revisit_time_s.max(wait);
                }
            }
            self.passes[k] = Some((t, self.sum_len, self.samples));
        }
        ended.sort_by_key(|w| w.0);
        for w in ended {
            g.revisit_time_s = g.revisit_time_s.max(w.1);
            g.revisit_ratio = g.revisit_ratio.max(w.2);
            match &mut self.second {
                Some(s) if s.0 / 1_000_000_000 == w.0 / 1_000_000_000 => {
                    if w.1 > s.1 {
                        *s = w;
                    }
                }
                Some(s) => {
                    g.revisits.push(*s);
                    *s = w;
                }
                None => self.second = Some(w),
            }
        }
        if self.samples > 0 {
            g.ideal_revisit_s = self.sum_len / self.samples as f64 / (self.most.max(1) as f64 * v);
        }
    }

    fn finish(&mut self, g: &mut Guard) {
        if let Some(s) = self.second.take() {
            g.revisits.push(s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// N robots circulating evenly at v on a fixed circle, fed as samples 0.1 s apart, with
    /// robots `from..` seen (the others gone) and the boundary's `arcs` protected.
    fn circulate(n: usize, from: usize, arcs: &[(f64, f64)]) -> Guard {
        let (v, r) = (0.05, 0.2);
        let length = 2.0 * std::f64::consts::PI * r;
        let mut g = Guard::default();
        let mut w = Waits::default();
        for k in 0..600u64 {
            let t = k as f64 * 0.1;
            let pos: Vec<(f64, u32)> = (from..n)
                .map(|i| {
                    let lam = i as f64 / n as f64 + v * t / length;
                    (lam - lam.floor(), i as u32)
                })
                .collect();
            let open = Protected {
                length,
                arcs: arcs.to_vec(),
            };
            w.step(&mut g, k * 100_000_000, length, &pos, v, &open);
        }
        w.finish(&mut g);
        g
    }

    #[test]
    fn even_circulation_on_a_circle_waits_its_share() {
        let (n, v, r) = (4usize, 0.05, 0.2);
        let length = 2.0 * std::f64::consts::PI * r;
        let ideal = length / (n as f64 * v);
        let g = circulate(n, 0, &[]);
        assert!((g.ideal_revisit_s - ideal).abs() < 1e-9);
        assert!(
            (g.revisit_time_s - ideal).abs() < 0.01,
            "{} vs {ideal}",
            g.revisit_time_s
        );
        assert!((g.revisit_ratio - 1.0).abs() < 0.01);
        // One robot gone: the point behind its place waits twice as long, and against the
        // three escorting that is 1.5 × their share.
        let g = circulate(n, 1, &[]);
        assert!((g.revisit_time_s - 2.0 * ideal).abs() < 0.01);
        assert!((g.revisit_ratio - 1.5).abs() < 0.02, "{}", g.revisit_ratio);
        // With nothing protected every point is open; with everything, none is.
        assert_eq!(g.open_revisit_time_s, g.revisit_time_s);
        assert_eq!(circulate(n, 0, &[(0.0, 1.0)]).open_revisit_time_s, 0.0);
        // One entry per second of waits, in order.
        assert!(
            g.revisits
                .iter()
                .zip(g.revisits.iter().skip(1))
                .all(|(a, b)| a.0 / 1_000_000_000 < b.0 / 1_000_000_000)
        );
    }
}
