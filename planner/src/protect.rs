//! The protected boundary: where the region's boundary γ(t, ·) runs so close to an obstacle or
//! the arena wall that nothing can get in between, a wall guards it and robots are wasted on it
//! (the paper's future work: "using obstacles as an aid to protect the internal agents").
//!
//! A boundary point is protected when the room's distance to it is at most `protect_within`
//! (`[safety]`, default the robot's diameter plus the tracking allowance: a gap no robot-sized
//! intruder passes). Stretches shorter than `protect_min_length` (default two robot diameters)
//! count as open, so that a boundary grazing a pillar is not cut into slivers. The boundary is
//! sampled at [`SAMPLES`] points evenly spaced in arc length; each stands for its cell of the
//! perimeter, so arcs are known to a cell (L/512: under 3 mm on the lab's 1.1 m boundary).
//! docs/math.md, "The protected boundary".

use crate::map::Map;
use crate::scenario::Scenario;
use region::Boundary;
use region::arclength::ArcLength;

/// Boundary samples per evaluation.
pub const SAMPLES: usize = 512;

/// What counts as protected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Protection {
    /// A boundary point this close to an obstacle or wall is protected (m).
    pub within: f64,
    /// Protected stretches shorter than this count as open (m).
    pub min_length: f64,
}

/// The protected part of the boundary at one time.
#[derive(Debug, Clone, PartialEq)]
pub struct Protected {
    /// Perimeter L(t) (m).
    pub length: f64,
    /// Protected arcs as [start, end) perimeter fractions λ = σ/L from s = 0, in order,
    /// 0 ≤ start < end ≤ start + 1 (an arc past λ = 1 wraps round).
    pub arcs: Vec<(f64, f64)>,
}

impl Protected {
    /// The protected length (m).
    pub fn protected_length(&self) -> f64 {
        self.arcs.iter().map(|(a, b)| b - a).sum::<f64>() * self.length
    }

    /// The open length (m).
    pub fn open_length(&self) -> f64 {
        self.length - self.protected_length()
    }

    /// Whether the point at perimeter fraction `lam` is protected.
    pub fn contains(&self, lam: f64) -> bool {
        self.arcs.iter().any(|&(a, b)| {
            let x = lam - a;
            x - x.floor() < b - a
        })
    }
}

impl Protection {
    /// The scenario's, with the defaults from its robots.
    pub fn of(scenario: &Scenario) -> Protection {
        let s = &scenario.safety;
        let diameter = 2.0 * scenario.robots.radius;
        Protection {
            within: s.protect_within.unwrap_or(diameter + s.tracking_allowance),
            min_length: s.protect_min_length.unwrap_or(2.0 * diameter),
        }
    }

    /// The protected arcs of `boundary` at plan time `t` in `map`'s room.
    pub fn at(&self, map: &Map, boundary: &Boundary, t: f64) -> Protected {
        let arc = ArcLength::new(boundary, t);
        let length = arc.length();
        let near: Vec<bool> = (0..SAMPLES)
            .map(|k| {
                let s = arc.inverse((k as f64 + 0.5) / SAMPLES as f64 * length);
                map.point_distance(boundary.eval(t, s).p) <= self.within
            })
            .collect();
        Protected {
            length,
            arcs: arcs(&near, self.min_length / length.max(f64::MIN_POSITIVE)),
        }
    }
}

/// The runs of `near` (cyclic, cell k covering [k/N, (k+1)/N)) at least `min_fraction` of the
/// perimeter long, as [start, end) fractions.
pub fn arcs(near: &[bool], min_fraction: f64) -> Vec<(f64, f64)> {
    let n = near.len();
    if n == 0 || !near.contains(&true) {
        return Vec::new();
    }
    if near.iter().all(|&x| x) {
        return vec![(0.0, 1.0)];
    }
    // Start the scan just after an open cell, so that no run is split by the wrap.
    let first_open = near.iter().position(|&x| !x).unwrap_or(0);
    let mut out = Vec::new();
    let mut run: Option<usize> = None;
    for i in 1..=n {
        let k = (first_open + i) % n;
        match (near[k], run) {
            (true, None) => run = Some(first_open + i),
            (false, Some(start)) => {
                let (a, cells) = (start % n, first_open + i - start);
                if cells as f64 / n as f64 >= min_fraction - 1e-12 {
                    out.push((a as f64 / n as f64, (a + cells) as f64 / n as f64));
                }
                run = None;
            }
            _ => {}
        }
    }
    out.sort_by(|x, y| x.0.total_cmp(&y.0));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::Outline;
    use nalgebra::Vector2;

    #[test]
    fn runs_wrap_round_and_short_ones_are_open() {
        let cells = |s: &str| s.chars().map(|c| c == '#').collect::<Vec<bool>>();
        // Ten cells: a run across the wrap (cells 8, 9, 0, 1), one of three, one of one.
        let near = cells("##..###.##");
        assert_eq!(arcs(&near, 0.2), vec![(0.4, 0.7), (0.8, 1.2)]);
        assert_eq!(arcs(&near, 0.35), vec![(0.8, 1.2)]);
        assert_eq!(arcs(&cells("....#....."), 0.0), vec![(0.4, 0.5)]);
        assert_eq!(arcs(&cells(".........."), 0.0), Vec::<(f64, f64)>::new());
        assert_eq!(arcs(&cells("##########"), 5.0), vec![(0.0, 1.0)]);
        let p = Protected {
            length: 2.0,
            arcs: vec![(0.8, 1.2)],
        };
        assert!(p.contains(0.1) && p.contains(0.85) && !p.contains(0.5));
        assert!((p.protected_length() - 0.8).abs() < 1e-12);
        assert!((p.open_length() - 1.2).abs() < 1e-12);
    }

    /// The arcs against a brute-force distance: each obstacle's outline and the arena's edges
    /// as dense point sets, at 21 times of a plan; only cells within a millimetre of the
    /// threshold may differ (the point sets' own resolution), and points in an obstacle or out
    /// of the arena (where the outlines' distance is not the room's) are left out. Whether any cell was
    /// protected.
    fn agrees_with_brute_force(sc: &Scenario, b: &Boundary) -> bool {
        let map = Map::new(sc);
        // Dense outlines: every 0.5 mm.
        let mut dots: Vec<Vector2<f64>> = Vec::new();
        let segment = |dots: &mut Vec<Vector2<f64>>, p: Vector2<f64>, q: Vector2<f64>| {
            let n = ((q - p).norm() / 5e-4).ceil() as usize;
            dots.extend((0..n).map(|i| p + (q - p) * (i as f64 / n as f64)));
        };
        let corners = sc.arena.corners();
        for i in 0..4 {
            segment(&mut dots, corners[i], corners[(i + 1) % 4]);
        }
        for o in map.outlines() {
            match o {
                Outline::Polygon(pts) => {
                    for i in 0..pts.len() {
                        segment(&mut dots, pts[i], pts[(i + 1) % pts.len()]);
                    }
                }
                Outline::Circle(c, r) => {
                    let n = (std::f64::consts::TAU * r / 5e-4).ceil() as usize;
                    dots.extend((0..n).map(|i| {
                        let th = std::f64::consts::TAU * i as f64 / n as f64;
                        c + Vector2::new(th.cos(), th.sin()) * *r
                    }));
                }
            }
        }
        // In an obstacle or out of the arena the room's distance is 0, the outlines' not.
        let inside = |p: Vector2<f64>| {
            let a = &sc.arena;
            !(a.min[0]..=a.max[0]).contains(&p.x)
                || !(a.min[1]..=a.max[1]).contains(&p.y)
                || map.outlines().iter().any(|o| match o {
                    Outline::Polygon(pts) => crate::polygon::winding_number(pts, p) != 0,
                    Outline::Circle(c, r) => (p - c).norm() <= *r,
                })
        };
        let protection = Protection::of(sc);
        let (t0, t1) = (b.t_start(), b.t_end());
        let mut protected_somewhere = false;
        for i in 0..=20 {
            let t = t0 + (t1 - t0) * i as f64 / 20.0;
            let got = protection.at(&map, b, t);
            let arc = ArcLength::new(b, t);
            let mut unsure = vec![false; SAMPLES];
            let near: Vec<bool> = (0..SAMPLES)
                .map(|k| {
                    let s = arc.inverse((k as f64 + 0.5) / SAMPLES as f64 * arc.length());
                    let p = b.eval(t, s).p;
                    if inside(p) {
                        unsure[k] = true;
                        return true;
                    }
                    let d = dots
                        .iter()
                        .map(|q| (q - p).norm())
                        .fold(f64::INFINITY, f64::min);
                    unsure[k] = (d - protection.within).abs() < 1e-3;
                    d <= protection.within
                })
                .collect();
            let want = arcs(&near, protection.min_length / arc.length());
            protected_somewhere |= !want.is_empty();
            for k in 0..SAMPLES {
                let lam = (k as f64 + 0.5) / SAMPLES as f64;
                // A cell next to an unsure one may fall either side of the minimum length.
                let shaky = (0..3).any(|d| unsure[(k + SAMPLES - 1 + d) % SAMPLES]);
                if !shaky
                    && got.contains(lam)
                        != want.iter().any(|&(a, b)| {
                            let x = lam - a;
                            x - x.floor() < b - a
                        })
                {
                    panic!("t {t}: cell {k} differs: {:?} vs {want:?}", got.arcs);
                }
            }
        }
        protected_somewhere
    }

    #[test]
    fn arcs_follow_a_brute_force_distance_on_a_plan() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let sc = Scenario::load(&root.join("scenarios/epuck_lab.toml")).unwrap();
        let plan = region::plan_file::Plan::load(
            &root.join("scenarios/ellipse_translate_rotate_shrink.plan.json"),
        )
        .unwrap();
        assert!(
            agrees_with_brute_force(&sc, &plan.boundary),
            "the plan never comes near a wall: a weak test"
        );
    }

    /// The same on random motions through the lab (walls, a crate, a bin): chains of constant
    /// accelerations, C¹ by construction, to random places and orientations.
    #[test]
    fn arcs_follow_a_brute_force_distance_on_random_plans() {
        use rand::{RngExt, SeedableRng};
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let sc = Scenario::load(&root.join("scenarios/epuck_lab.toml")).unwrap();
        let model = sc.shape.model;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut near_walls = 0;
        for _ in 0..4 {
            // The form stays (a random one); centre and orientation wander.
            let mut q = [
                rng.random_range(0.1..0.2),
                rng.random_range(0.3..1.2),
                rng.random_range(0.3..0.95),
                rng.random_range(-3.0..3.0),
            ];
            let mut qd = [0.0; 4];
            let mut segments = Vec::new();
            for k in 0..3 {
                let duration = 3.0;
                let mut u = [0.0; 4];
                for j in 1..4 {
                    let target = [0.0, 0.75, 0.62, 0.0][j]
                        + rng.random_range(-1.0..1.0) * [0.0, 0.6, 0.45, 3.0][j];
                    u[j] = 2.0 * (target - q[j] - qd[j] * duration) / (duration * duration);
                }
                let seg = region::Segment {
                    t0: 3.0 * k as f64,
                    duration,
                    q,
                    qd,
                    u,
                };
                (q, qd) = seg.end_state();
                segments.push(seg);
            }
            let b = Boundary::new(model, segments).unwrap();
            near_walls += usize::from(agrees_with_brute_force(&sc, &b));
        }
        assert!(
            near_walls >= 2,
            "{near_walls} of 4 random plans came near a wall"
        );
    }
}
