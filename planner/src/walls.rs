//! Plans that use walls: `[planner] wall_preference = β` makes the anytime improvement trade
//! duration for protected boundary. It minimises
//!
//!   J = T + β ∫ o(t) dt = ∫ (1 + β o(t)) dt,
//!
//! T the plan's duration and o(t) the boundary's open fraction at t (what no wall guards, as
//! [`crate::protect`] counts it): a second of plan costs 1 + β where nothing is guarded and 1
//! where everything is, so β = 0.2 lets a plan whose boundary walls guard throughout be up to
//! 20 % longer. Every second costs at least 1, so a plan never gains by waiting beside a wall
//! (a cost on the *mean* open fraction did: it rewarded parking the region where walls guard
//! it). Every improvement move is accepted only when J falls, and a move of its own pulls the
//! plan towards walls ([`Preference::propose`]): at a random time it tries a few nearby
//! configurations and, if one leaves less of the boundary open, steers through it.
//! docs/planner.md, "Plans that use walls".

use crate::map::Map;
use crate::outline;
use crate::protect::Protection;
use crate::scenario::Scenario;
use crate::validity::Checker;
use nalgebra::Vector2;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use region::boundary::Segment;
use region::shapes::{Config, ShapeModel};

/// Boundary points per configuration: cells of L/256 (4 mm on the corridor's 1 m boundary),
/// coarser than the guard profile's 512 arc-length samples but cheap enough for every move.
const POINTS: usize = 256;
/// Time step of the open-time integral (s), the guard profile's row spacing.
const STEP: f64 = 0.25;
/// Configurations tried per move.
const TRIES: usize = 6;
/// How far a try moves the form and angle, as a share of their range.
const REACH: f64 = 0.15;
/// How far a try moves any coordinate at most, as a share of how far its top rate takes it
/// in the time the move has (the plan must get there and back).
const RATE_SHARE: f64 = 0.3;

/// The scenario's trade of duration for protected boundary.
#[derive(Debug, Clone)]
pub struct Preference {
    /// β.
    pub weight: f64,
    protection: Protection,
    model: ShapeModel,
    margin: f64,
    lower: Config,
    upper: Config,
    v_max: Config,
    ring: Vec<(f64, f64)>,
}

impl Preference {
    /// The scenario's, or `None` when it sets no `wall_preference` (or 0).
    pub fn of(scenario: &Scenario) -> Option<Preference> {
        let weight = scenario.planner.wall_preference;
        let model = scenario.shape.model;
        (weight > 0.0).then(|| Preference {
            weight,
            protection: Protection::of(scenario),
            model,
            margin: scenario.margin(),
            lower: scenario.shape.lower,
            upper: scenario.shape.upper,
            v_max: scenario.v_max,
            ring: outline::ring(&model, POINTS),
        })
    }

    /// The open fraction of the boundary of configuration `q`: one minus the share of runs of
    /// points within `protect_within` of a wall at least `protect_min_length` long, each point
    /// counting half of each chord beside it.
    pub fn open_fraction(&self, map: &Map, q: &Config) -> f64 {
        let mut poly = Vec::with_capacity(POINTS);
        outline::trace(&self.model, q, &self.ring, &mut poly);
        let chord = |i: usize| (poly[(i + 1) % POINTS] - poly[i]).norm();
        let cells: Vec<f64> = (0..POINTS)
            .map(|i| 0.5 * (chord((i + POINTS - 1) % POINTS) + chord(i)))
            .collect();
        let length: f64 = cells.iter().sum();
        let near: Vec<bool> = poly
            .iter()
            .map(|&p| map.point_distance(p) <= self.protection.within)
            .collect();
        let Some(first_open) = near.iter().position(|&x| !x) else {
            return 0.0;
        };
        // Runs of near points, scanned from an open one so that none is split by the wrap.
        let (mut protected, mut run) = (0.0, 0.0);
        for i in 1..=POINTS {
            let k = (first_open + i) % POINTS;
            if near[k] {
                run += cells[k];
            } else {
                if run >= self.protection.min_length {
                    protected += run;
                }
                run = 0.0;
            }
        }
        1.0 - protected / length
    }

    /// ∫ o(t) dt over [from, to] of the chain `segments` (trapezoids at most [`STEP`] wide).
    pub fn open_time(&self, map: &Map, segments: &[Segment], from: f64, to: f64) -> f64 {
        if to <= from {
            return 0.0;
        }
        let n = ((to - from) / STEP).ceil().max(1.0) as usize;
        let h = (to - from) / n as f64;
        let at = |t: f64| {
            let i = segments
                .partition_point(|s| s.t0 <= t)
                .clamp(1, segments.len())
                - 1;
            self.open_fraction(map, &segments[i].state_after(t - segments[i].t0).0)
        };
        (0..=n)
            .map(|k| {
                let w = if k == 0 || k == n { 0.5 } else { 1.0 };
                w * at(from + k as f64 * h)
            })
            .sum::<f64>()
            * h
    }

    /// ∫ o dt over a whole chain.
    pub fn total_open_time(&self, map: &Map, segments: &[Segment]) -> f64 {
        match (segments.first(), segments.last()) {
            (Some(a), Some(b)) => self.open_time(map, segments, a.t0, b.t1()),
            _ => 0.0,
        }
    }

    /// J of a chain of duration `duration` whose open time ∫ o dt is `open_time`.
    pub fn cost(&self, duration: f64, open_time: f64) -> f64 {
        duration + self.weight * open_time
    }

    /// A valid configuration near `q`, reachable from the plan within `time` seconds either
    /// side, with less of its boundary open, if one of [`TRIES`] is. Each try moves every
    /// coordinate but the centre by up to [`REACH`] of its range; then half the tries move the
    /// centre in a random direction by up to the clearance the region has beyond the margin,
    /// and half move it straight at the nearest wall (down the room's distance gradient at the
    /// boundary's nearest point) until that point is a quarter of the way into the protected
    /// band, [margin, `protect_within`]: the band is a robot's radius wide, so a random move
    /// rarely lands in it. No coordinate moves farther than [`RATE_SHARE`] of what its top rate
    /// covers in `time`: a detour the plan cannot afford is not worth steering.
    pub fn propose(
        &self,
        checker: &mut Checker,
        q: &Config,
        time: f64,
        rng: &mut ChaCha8Rng,
    ) -> Option<Config> {
        checker.check_config(q).ok()?;
        let (cx, cy) = self.model.centre_indices();
        let afford = |j: usize| RATE_SHARE * self.v_max[j] * time;
        let centre_reach = afford(cx).min(afford(cy));
        let mut best = (self.open_fraction(checker.map(), q), None);
        for k in 0..TRIES {
            let mut c = *q;
            for j in (0..self.model.dof()).filter(|&j| j != cx && j != cy) {
                let reach = (REACH * (self.upper[j] - self.lower[j])).min(afford(j));
                c[j] = (c[j] + rng.random_range(-1.0..=1.0) * reach)
                    .clamp(self.lower[j], self.upper[j]);
            }
            let Ok(clearance) = checker.check_config(&c) else {
                continue;
            };
            let shift = if k % 2 == 0 {
                let (angle, reach) = (
                    rng.random_range(0.0..std::f64::consts::TAU),
                    rng.random_range(0.0..=1.0)
                        * (clearance - self.margin).max(0.0).min(centre_reach),
                );
                Vector2::new(angle.cos(), angle.sin()) * reach
            } else {
                self.flush(checker.map(), &c)
            };
            if shift.norm() > centre_reach {
                continue;
            }
            c[cx] += shift.x;
            c[cy] += shift.y;
            if !checker.in_bounds(&c) || checker.check_config(&c).is_err() {
                continue;
            }
            let open = self.open_fraction(checker.map(), &c);
            if open < best.0 {
                best = (open, Some(c));
            }
        }
        best.1
    }

    /// The move of the centre that brings the boundary's point nearest a wall a quarter of the
    /// way into the protected band, along the distance gradient there.
    fn flush(&self, map: &Map, q: &Config) -> Vector2<f64> {
        let mut poly = Vec::with_capacity(POINTS);
        outline::trace(&self.model, q, &self.ring, &mut poly);
        let (p, d) = poly.iter().map(|&p| (p, map.point_distance(p))).fold(
            (poly[0], f64::INFINITY),
            |a, b| if b.1 < a.1 { b } else { a },
        );
        let h = 1e-4 * (self.protection.within - self.margin).max(1e-6);
        let gradient = Vector2::new(
            map.point_distance(p + Vector2::new(h, 0.0))
                - map.point_distance(p - Vector2::new(h, 0.0)),
            map.point_distance(p + Vector2::new(0.0, h))
                - map.point_distance(p - Vector2::new(0.0, h)),
        ) / (2.0 * h);
        let target = self.margin + 0.25 * (self.protection.within - self.margin);
        match gradient.try_normalize(1e-9) {
            Some(g) if d > target => -g * (d - target),
            _ => Vector2::zeros(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protect::Protection;
    use region::Boundary;

    fn corridor() -> Scenario {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut sc = Scenario::load(&root.join("scenarios/epuck_corridor.toml")).unwrap();
        sc.planner.wall_preference = 1.0;
        sc
    }

    /// The open fraction of one configuration against the protected arcs `Protection::at`
    /// finds on the same boundary (512 points evenly in arc length): within a few cells, on
    /// configurations across the corridor, near its walls and away from them.
    #[test]
    fn open_fraction_agrees_with_the_protected_arcs() {
        let sc = corridor();
        let pref = Preference::of(&sc).unwrap();
        let checker = Checker::new(&sc);
        let map = checker.map();
        let mut seen = (f64::INFINITY, 0.0f64);
        for (a, y, phi) in [
            (0.2, 0.14, 0.0),
            (0.32, 0.14, 0.0),
            (0.25, 0.125, 0.1),
            (0.3, 0.15, -0.3),
            (0.2, 0.13, 0.4),
        ] {
            let q = [a, 0.6, y, phi];
            let seg = Segment {
                t0: 0.0,
                duration: 1.0,
                q,
                qd: [0.0; 4],
                u: [0.0; 4],
            };
            let b = Boundary::new(sc.shape.model, vec![seg]).unwrap();
            let arcs = Protection::of(&sc).at(map, &b, 0.5);
            let exact = arcs.open_length() / arcs.length;
            let ours = pref.open_fraction(map, &q);
            assert!(
                (ours - exact).abs() < 0.02,
                "a = {a}, y = {y}, φ = {phi}: {ours} against {exact}"
            );
            seen = (seen.0.min(exact), seen.1.max(exact));
        }
        // Not vacuous: some configurations are mostly guarded, some mostly open.
        assert!(seen.0 < 0.5 && seen.1 > 0.5, "{seen:?}");
    }

    /// The trapezoidal open time of a still configuration is its open fraction times the
    /// duration, and J adds β times it.
    #[test]
    fn open_time_and_cost() {
        let sc = corridor();
        let pref = Preference::of(&sc).unwrap();
        let checker = Checker::new(&sc);
        let q = [0.22, 0.6, 0.12, 0.2];
        let still = vec![Segment {
            t0: 0.0,
            duration: 3.3,
            q,
            qd: [0.0; 4],
            u: [0.0; 4],
        }];
        let open = pref.open_fraction(checker.map(), &q);
        let time = pref.open_time(checker.map(), &still, 0.0, 3.3);
        assert!(
            (time - open * 3.3).abs() < 1e-12,
            "{time} against {}",
            open * 3.3
        );
        assert_eq!(pref.total_open_time(checker.map(), &still), time);
        assert!((pref.cost(3.3, time) - (3.3 + 3.3 * open)).abs() < 1e-12);
    }

    /// Waiting never pays: a chain that ends by standing still where walls guard most of the
    /// boundary costs more than the same chain without the wait, whatever the wait's length,
    /// though its mean open fraction is lower. (A cost on the mean made the maze's plans park
    /// beside a wall for a minute.)
    #[test]
    fn waiting_beside_a_wall_never_lowers_the_cost() {
        let sc = corridor();
        let pref = Preference::of(&sc).unwrap();
        let checker = Checker::new(&sc);
        let still = |q: Config, t0: f64, duration: f64| Segment {
            t0,
            duration,
            q,
            qd: [0.0; 4],
            u: [0.0; 4],
        };
        // The corridor's longest form leaves most of its boundary open (its ends); its roundest
        // fills the corridor from wall to wall.
        let (open_q, guarded_q) = ([0.32, 0.6, 0.14, 0.0], [0.2, 0.6, 0.14, 0.0]);
        let (open, guarded) = (
            pref.open_fraction(checker.map(), &open_q),
            pref.open_fraction(checker.map(), &guarded_q),
        );
        assert!(guarded < 0.5 && open > guarded + 0.2, "{open} {guarded}");
        let chain = vec![still(open_q, 0.0, 4.0)];
        let base = pref.cost(4.0, pref.total_open_time(checker.map(), &chain));
        for wait in [0.5, 5.0, 60.0] {
            let mut parked = chain.clone();
            parked.push(still(guarded_q, 4.0, wait));
            let time = pref.total_open_time(checker.map(), &parked);
            assert!(time / (4.0 + wait) < open, "the mean open fraction falls");
            assert!(
                pref.cost(4.0 + wait, time) > base,
                "a {wait} s wait lowered J"
            );
        }
    }

    /// Proposals in the lab, from valid configurations all over the room: every one is valid,
    /// in bounds, within what the rates allow in the time given, and leaves less open; from
    /// places near a wall some are found.
    #[test]
    fn proposals_are_valid_reachable_and_less_open() {
        use rand::{RngExt, SeedableRng};
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut sc = Scenario::load(&root.join("scenarios/epuck_lab.toml")).unwrap();
        sc.planner.wall_preference = 1.0;
        let pref = Preference::of(&sc).unwrap();
        let mut checker = Checker::new(&sc);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (mut tried, mut found) = (0, 0);
        while tried < 60 {
            let q = [
                rng.random_range(0.1..0.2),
                rng.random_range(0.0..1.5),
                rng.random_range(0.0..1.25),
                rng.random_range(-3.0..3.0),
            ];
            if checker.check_config(&q).is_err() {
                continue;
            }
            tried += 1;
            let time = 3.0;
            let Some(c) = pref.propose(&mut checker, &q, time, &mut rng) else {
                continue;
            };
            found += 1;
            assert!(checker.check_config(&c).is_ok() && checker.in_bounds(&c));
            assert!(pref.open_fraction(checker.map(), &c) < pref.open_fraction(checker.map(), &q));
            for j in 0..4 {
                assert!(
                    (c[j] - q[j]).abs() <= RATE_SHARE * sc.v_max[j] * time * (1.0 + 1e-9),
                    "coordinate {j} moved {} in {time} s",
                    (c[j] - q[j]).abs()
                );
            }
        }
        assert!(found >= 5, "{found} of {tried} proposals");
    }
}
