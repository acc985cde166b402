//! What the checks need of a run, counted as its messages stream by, so that a patrol of hours
//! is judged from state that does not grow with it: samples above the tracking limit, the
//! gaps judged, closest approaches, the longest stretch without a fresh pose, the links' last
//! statuses. Each message is judged against the plan headers known when it comes through the
//! delay (`record::Delay`), which are the run's final ones for that moment: a loss is declared
//! `loss_lead_s` after it began to show, and the delay is longer.

use super::Limits;
use crate::degradation::{self, SPACING_SETTLE_S};
use crate::metrics::Sample;
use crate::record::Recording;
use bus::{LinkState, LinkStatus, PlanHeader, PoseFrame};
use nalgebra::Vector2;
use planner::map::Map;
use planner::scenario::{Arena, Scenario};
use region::Boundary;
use std::collections::BTreeMap;
use std::io::BufRead;
use std::path::Path;
use tracker::follow::MAX_POSE_AGE;

/// Samples of one robot's tracking error above the limit, where judged.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Above {
    pub count: usize,
    pub first: Option<u64>,
    pub worst: Option<(u64, f64)>,
}

/// The gap samples judged by the spacing limit.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Spacing {
    pub judged: usize,
    pub outside: usize,
    /// (stamp, smallest gap) and (stamp, largest gap).
    pub small: Option<(u64, f64)>,
    pub large: Option<(u64, f64)>,
}

/// A robot's closest approach and its time outside the arena.
#[derive(Debug, Clone, Copy)]
pub(super) struct Near {
    /// (distance, stamp, where).
    pub closest: (f64, u64, Vector2<f64>),
    /// (farthest beyond the edge, first time outside).
    pub outside: Option<(f64, u64)>,
}

/// Distances to obstacles, walls and each other over a stream of (stamp, robot, position),
/// rows of one stamp together.
pub(super) struct Distances {
    pub min_obstacle: f64,
    pub min_robot: f64,
    pub by_robot: BTreeMap<u32, Near>,
    pub pairs: BTreeMap<(u32, u32), (f64, u64)>,
    row: (u64, Vec<(u32, Vector2<f64>)>),
}

impl Distances {
    fn new() -> Distances {
        Distances {
            min_obstacle: f64::INFINITY,
            min_robot: f64::INFINITY,
            by_robot: BTreeMap::new(),
            pairs: BTreeMap::new(),
            row: (0, Vec::new()),
        }
    }

    fn add(&mut self, map: &Map, a: &Arena, t: u64, id: u32, p: Vector2<f64>) {
        if t != self.row.0 {
            self.end_row();
            self.row.0 = t;
        }
        let d = map.point_distance(p);
        self.min_obstacle = self.min_obstacle.min(d);
        let e = self.by_robot.entry(id).or_insert(Near {
            closest: (f64::INFINITY, 0, p),
            outside: None,
        });
        if d < e.closest.0 {
            e.closest = (d, t, p);
        }
        let out = (a.min[0] - p.x)
            .max(p.x - a.max[0])
            .max(a.min[1] - p.y)
            .max(p.y - a.max[1]);
        if out > 0.0 {
            e.outside = Some(match e.outside {
                None => (out, t),
                Some((w, first)) => (w.max(out), first),
            });
        }
        self.row.1.push((id, p));
    }

    /// Robot pairs at one stamp (one camera frame, one truth row per robot).
    fn end_row(&mut self) {
        let (t, row) = (self.row.0, &self.row.1);
        for i in 0..row.len() {
            for j in i + 1..row.len() {
                let key = (row[i].0.min(row[j].0), row[i].0.max(row[j].0));
                let d = (row[i].1 - row[j].1).norm();
                self.min_robot = self.min_robot.min(d);
                let e = self.pairs.entry(key).or_insert((f64::INFINITY, 0));
                if d < e.0 {
                    *e = (d, t);
                }
            }
        }
        self.row.1.clear();
    }
}

/// One robot's fresh poses: the longest stretch without one.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Fresh {
    /// The latest fresh pose (or the start).
    prev: Option<u64>,
    /// (longest stretch in s, from when).
    pub gap: (f64, u64),
    pub any: bool,
    /// The oldest pose of it the bridge published (publish − capture, ns).
    pub stale: Option<u64>,
}

/// One robot's link statuses up to its loss: the last, and the first that failed.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Links {
    pub last: Option<LinkStatus>,
    pub first_bad: Option<LinkStatus>,
}

/// The checks' counts.
pub struct Tally {
    lim: Limits,
    lead_s: f64,
    start_ns: u64,
    map: Map,
    arena: Arena,
    pub(super) tracking: Vec<Above>,
    pub(super) spacing: Spacing,
    pub(super) camera: Distances,
    pub(super) fresh: Vec<Fresh>,
    pub(super) links: Vec<Links>,
    first_frame: Option<u64>,
    pub(super) frames: u64,
    stop_ns: Option<u64>,
}

impl Tally {
    /// Counts for `robots` robots of `sc` against `lim`; a loss shows `lead_s` before it is
    /// declared; unseen stretches count from `start_ns`.
    pub(super) fn new(
        sc: &Scenario,
        lim: Limits,
        robots: u32,
        lead_s: f64,
        start_ns: u64,
    ) -> Tally {
        let n = robots as usize;
        Tally {
            lim,
            lead_s,
            start_ns,
            map: Map::new(sc),
            arena: sc.arena,
            tracking: vec![Above::default(); n],
            spacing: Spacing::default(),
            camera: Distances::new(),
            fresh: vec![Fresh::default(); n],
            links: vec![Links::default(); n],
            first_frame: None,
            frames: 0,
            stop_ns: None,
        }
    }

    /// From now on messages stamped after `ns` (supervision stopped) are not judged.
    pub fn stopped(&mut self, ns: u64) {
        self.stop_ns = Some(ns);
    }

    /// When robot `id`'s loss began to show under `running` (u64::MAX if never lost).
    fn failing(&self, running: Option<(&PlanHeader, &Boundary)>, id: u32) -> u64 {
        running
            .and_then(|(h, b)| degradation::failing_from(h, b, id, self.lead_s))
            .unwrap_or(u64::MAX)
    }

    /// A pose frame and what the figures made of it, under the running plan; `losses` tells
    /// when a robot back was on its place.
    pub fn frame(
        &mut self,
        f: &PoseFrame,
        s: &Sample,
        rec: &Recording,
        running: Option<(&PlanHeader, &Boundary)>,
        losses: &degradation::Tally,
    ) {
        self.frames += 1;
        let from = *self
            .first_frame
            .get_or_insert(f.capture_ns.max(self.start_ns));
        for p in f.poses().iter().filter(|p| p.visible != 0) {
            let pos = Vector2::new(p.x, p.y);
            self.camera
                .add(&self.map, &self.arena, f.capture_ns, p.id, pos);
        }
        self.camera.end_row();
        let age = f.publish_ns.saturating_sub(f.capture_ns);
        let stop = self.stop_ns.unwrap_or(u64::MAX);
        for id in 0..self.fresh.len() as u32 {
            if f.visible(id).is_none() {
                continue;
            }
            let until = stop.min(self.failing(running, id));
            let fr = &mut self.fresh[id as usize];
            fr.stale = fr.stale.max(Some(age));
            if age as f64 * 1e-9 > MAX_POSE_AGE || f.capture_ns > until {
                continue;
            }
            fr.any = true;
            let prev = *fr.prev.get_or_insert(from);
            let g = f.capture_ns.saturating_sub(prev) as f64 * 1e-9;
            if g > fr.gap.0 {
                fr.gap = (g, prev);
            }
            fr.prev = Some(prev.max(f.capture_ns));
        }
        let Some((h, b)) = running else { return };
        let excused = degradation::excused(rec, h, b, self.lead_s, SPACING_SETTLE_S);
        let is_excused = |ns: u64| excused.iter().any(|&(a, b)| ns >= a && ns <= b);
        // A lost robot's own tracking is not judged from when its loss began to show until,
        // back, it has driven onto its place.
        for &(id, e) in &s.errors {
            let back = losses.on_place(h, id).flatten().unwrap_or(u64::MAX);
            let absent = s.ns >= self.failing(running, id) && s.ns < back;
            if e <= self.lim.max_tracking_error_m || absent || is_excused(s.ns) {
                continue;
            }
            if let Some(a) = self.tracking.get_mut(id as usize) {
                a.count += 1;
                a.first.get_or_insert(s.ns);
                if a.worst.is_none_or(|w| e > w.1) {
                    a.worst = Some((s.ns, e));
                }
            }
        }
        // Spacing, once the plan has settled; a loss, from when it began to show until the
        // re-spacing settled, is recorded as a degradation, not judged.
        if let (Some((lo, hi)), Some(g)) = (self.lim.gaps, &s.gaps) {
            let settle = (SPACING_SETTLE_S * 1e9) as u64;
            if g.ns >= h.start_ns + settle && !is_excused(g.ns) {
                let sp = &mut self.spacing;
                sp.judged += 1;
                if g.range.0 < lo || g.range.1 > hi {
                    sp.outside += 1;
                }
                if sp.small.is_none_or(|x| g.range.0 < x.1) {
                    sp.small = Some((g.ns, g.range.0));
                }
                if sp.large.is_none_or(|x| g.range.1 > x.1) {
                    sp.large = Some((g.ns, g.range.1));
                }
            }
        }
    }

    /// A link status (a lost robot's link is judged until its loss began to show: a dead
    /// link's statuses carry its last good write, from about then).
    pub fn link(&mut self, l: &LinkStatus, running: Option<(&PlanHeader, &Boundary)>) {
        let until = self
            .stop_ns
            .unwrap_or(u64::MAX)
            .min(self.failing(running, l.robot_id));
        let Some(x) = self.links.get_mut(l.robot_id as usize) else {
            return;
        };
        if l.wire_write_ns > until {
            return;
        }
        x.last = Some(*l);
        if x.first_bad.is_none() && (l.errors > 0 || l.state() == Ok(LinkState::Disconnected)) {
            x.first_bad = Some(*l);
        }
    }

    /// The longest unseen stretch of robot `id` up to `stop_ns` (or its loss): (s, from when).
    pub(super) fn unseen(
        &self,
        id: u32,
        stop_ns: u64,
        running: Option<(&PlanHeader, &Boundary)>,
    ) -> (f64, u64) {
        let stop = stop_ns.min(self.failing(running, id));
        let fr = &self.fresh[id as usize];
        let prev = fr.prev.or(self.first_frame).unwrap_or(self.start_ns);
        let last = stop.saturating_sub(prev) as f64 * 1e-9;
        if last > fr.gap.0 {
            (last, prev)
        } else {
            fr.gap
        }
    }
}

/// The distances in `truth.csv` (time, robot, x, y, … rows, one time's rows together), if the
/// arena wrote any; read as a stream.
pub(super) fn truth_distances(dir: &Path, sc: &Scenario) -> Option<Distances> {
    let file = std::fs::File::open(dir.join("truth.csv")).ok()?;
    let map = Map::new(sc);
    let mut d = Distances::new();
    let mut rows = 0usize;
    for line in std::io::BufReader::new(file).lines().skip(1) {
        let Ok(line) = line else { break };
        let mut f = line.split(',');
        let t = f.next().and_then(|x| x.parse::<u64>().ok());
        let id = f.next().and_then(|x| x.parse::<u32>().ok());
        let mut coord = || f.next().and_then(|x| x.parse::<f64>().ok());
        let (Some(t), Some(id), Some(x), Some(y)) = (t, id, coord(), coord()) else {
            continue;
        };
        d.add(&map, &sc.arena, t, id, Vector2::new(x, y));
        rows += 1;
    }
    d.end_row();
    (rows > 0).then_some(d)
}
