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

use crate::placement::{arc_position, offset_point, plan_time};
use bus::{PlanHeader, PoseFrame};
use region::Boundary;
use region::arclength::ArcLength;
use serde::Serialize;

/// Perimeter points whose waits are measured.
const POINTS: usize = 256;
/// Every how many frames the gaps are sampled.
const EVERY: usize = 5;

/// What was measured.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Guard {
    /// (capture stamp, smallest gap, largest gap) at each sample while the plan ran, as
    /// fractions of L(t)/N (N the robots escorting then).
    pub gap_range: Vec<(u64, f64, f64)>,
    /// Per robot: (capture stamp, gap to the next robot ahead, fraction of L(t)/N).
    #[serde(skip)]
    pub gaps: Vec<(u32, u64, f64)>,
    /// The longest wait of any boundary point between two robots (s); 0 before any.
    pub revisit_time_s: f64,
    /// The largest wait divided by its ideal L̄/(N v).
    pub revisit_ratio: f64,
    /// L̄/(N v) over the whole escort (s), for comparison.
    pub ideal_revisit_s: f64,
    /// (capture stamp at the end of the wait, wait in s, wait / ideal): the longest wait
    /// ending in each second.
    pub revisits: Vec<(u64, f64, f64)>,
}

/// Whether robot `id` escorts at plan time t under `header` (a lost one until it was lost).
fn escorts(header: &PlanHeader, id: u32, t: f64) -> bool {
    header
        .assigned()
        .iter()
        .any(|a| a.robot_id == id && a.escorts_at(t))
}

/// Measures the frames taken after the plan started; `d` is the controlled point's offset.
pub fn measure(frames: &[PoseFrame], header: &PlanHeader, boundary: &Boundary, d: f64) -> Guard {
    let mut g = Guard::default();
    // (capture stamp, L, robots escorting) per sample, and per robot its (stamp, λ) track.
    let mut lengths: Vec<(u64, f64, usize)> = Vec::new();
    let mut tracks: Vec<(u32, Vec<(u64, f64)>)> = Vec::new();
    for f in frames
        .iter()
        .filter(|f| header.start_ns > 0 && f.capture_ns >= header.start_ns)
        .step_by(EVERY)
    {
        let t = plan_time(header, boundary, f.capture_ns);
        let ids: Vec<u32> = header
            .assigned()
            .iter()
            .map(|a| a.robot_id)
            .filter(|&id| escorts(header, id, t))
            .collect();
        let pts: Option<Vec<_>> = ids
            .iter()
            .map(|&id| f.visible(id).map(|p| offset_point(p, d)))
            .collect();
        let Some(pts) = pts else { continue };
        if pts.is_empty() {
            continue;
        }
        let arc = ArcLength::new(boundary, t);
        let len = arc.length();
        lengths.push((f.capture_ns, len, ids.len()));
        let mut pos: Vec<(f64, u32)> = pts
            .iter()
            .zip(&ids)
            .map(|(&p, &id)| (arc_position(boundary, &arc, t, p) / len, id))
            .collect();
        for &(lam, id) in &pos {
            match tracks.iter_mut().find(|(r, _)| *r == id) {
                Some((_, track)) => track.push((f.capture_ns, lam)),
                None => tracks.push((id, vec![(f.capture_ns, lam)])),
            }
        }
        pos.sort_by(|a, b| a.0.total_cmp(&b.0));
        let n = pos.len();
        let (mut small, mut large) = (f64::INFINITY, 0.0f64);
        for i in 0..n {
            let gap = if i + 1 < n {
                pos[i + 1].0 - pos[i].0
            } else {
                pos[0].0 + 1.0 - pos[i].0
            };
            let ratio = gap * n as f64;
            small = small.min(ratio);
            large = large.max(ratio);
            g.gaps.push((pos[i].1, f.capture_ns, ratio));
        }
        g.gap_range.push((f.capture_ns, small, large));
    }
    revisits(&mut g, &tracks, &lengths, header.speed);
    g
}

/// The waits of every perimeter point between robots' passes.
/// Each wait's ideal is a share of the mean perimeter at v among the robots escorting when it
/// ends (fewer after a robot is lost).
fn revisits(
    g: &mut Guard,
    tracks: &[(u32, Vec<(u64, f64)>)],
    lengths: &[(u64, f64, usize)],
    v: f64,
) {
    let mut passes: Vec<Vec<u64>> = vec![Vec::new(); POINTS];
    for (_, track) in tracks {
        for w in track.windows(2) {
            let ((ta, la), (tb, lb)) = (w[0], w[1]);
            // Forward motion along the perimeter, unwrapped across λ = 0.
            let step = (lb - la) - (lb - la + 0.5).floor();
            if step <= 0.0 {
                continue;
            }
            let first = (la * POINTS as f64).floor() as i64 + 1;
            let last = ((la + step) * POINTS as f64).floor() as i64;
            for k in first..=last {
                let x = (k as f64 / POINTS as f64 - la) / step;
                let t = ta as f64 + x * (tb - ta) as f64;
                passes[k.rem_euclid(POINTS as i64) as usize].push(t as u64);
            }
        }
    }
    let robots_at = |t: u64| {
        lengths
            .iter()
            .min_by_key(|x| x.0.abs_diff(t))
            .map_or(1, |x| x.2.max(1)) as f64
    };
    let mean_length = |a: u64, b: u64| {
        let inside: Vec<f64> = lengths
            .iter()
            .filter(|(t, _, _)| *t >= a && *t <= b)
            .map(|x| x.1)
            .collect();
        if inside.is_empty() {
            lengths
                .iter()
                .min_by_key(|(t, _, _)| t.abs_diff(a))
                .map_or(f64::NAN, |x| x.1)
        } else {
            inside.iter().sum::<f64>() / inside.len() as f64
        }
    };
    let mut waits: Vec<(u64, f64, f64)> = Vec::new();
    for p in &mut passes {
        p.sort_unstable();
        for w in p.windows(2) {
            let wait = (w[1] - w[0]) as f64 * 1e-9;
            let ideal = mean_length(w[0], w[1]) / (robots_at(w[1]) * v);
            waits.push((w[1], wait, wait / ideal));
        }
    }
    for &(end, wait, ratio) in &waits {
        g.revisit_time_s = g.revisit_time_s.max(wait);
        g.revisit_ratio = g.revisit_ratio.max(ratio);
        let second = end / 1_000_000_000;
        match g
            .revisits
            .iter_mut()
            .find(|r| r.0 / 1_000_000_000 == second)
        {
            Some(r) if r.1 < wait => *r = (end, wait, ratio),
            Some(_) => {}
            None => g.revisits.push((end, wait, ratio)),
        }
    }
    g.revisits.sort_by_key(|r| r.0);
    if !lengths.is_empty() {
        let mean = lengths.iter().map(|x| x.1).sum::<f64>() / lengths.len() as f64;
        let robots = lengths.iter().map(|x| x.2).max().unwrap_or(1).max(1) as f64;
        g.ideal_revisit_s = mean / (robots * v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// N robots circulating evenly at v on a fixed circle: every point waits exactly L/(N v).
    #[test]
    fn even_circulation_on_a_circle_waits_its_share() {
        let (n, v, r) = (4usize, 0.05, 0.2);
        let length = 2.0 * std::f64::consts::PI * r;
        let lengths: Vec<(u64, f64, usize)> =
            (0..600).map(|k| (k * 100_000_000, length, n)).collect();
        let tracks: Vec<(u32, Vec<(u64, f64)>)> = (0..n as u32)
            .map(|i| {
                let track = (0..600u64)
                    .map(|k| {
                        let t = k as f64 * 0.1;
                        let lam = i as f64 / n as f64 + v * t / length;
                        (k * 100_000_000, lam - lam.floor())
                    })
                    .collect();
                (i, track)
            })
            .collect();
        let mut g = Guard::default();
        revisits(&mut g, &tracks, &lengths, v);
        let ideal = length / (n as f64 * v);
        assert!((g.ideal_revisit_s - ideal).abs() < 1e-9);
        assert!(
            (g.revisit_time_s - ideal).abs() < 0.01,
            "{} vs {ideal}",
            g.revisit_time_s
        );
        assert!((g.revisit_ratio - 1.0).abs() < 0.01);
        // One robot missing: the point behind its place waits twice as long.
        let mut g = Guard::default();
        revisits(&mut g, &tracks[1..], &lengths, v);
        assert!((g.revisit_time_s - 2.0 * ideal).abs() < 0.01);
        assert!((g.revisit_ratio - 2.0).abs() < 0.02);
        // Judged against three robots' share, as after a loss, the same wait is 1.5 × ideal.
        let three: Vec<(u64, f64, usize)> = lengths.iter().map(|x| (x.0, x.1, 3)).collect();
        let mut g = Guard::default();
        revisits(&mut g, &tracks[1..], &three, v);
        assert!((g.revisit_ratio - 1.5).abs() < 0.02, "{}", g.revisit_ratio);
    }
}
