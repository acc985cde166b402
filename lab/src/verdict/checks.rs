//! The verdict's checks, one limit each, over a finished run: what the recording, the arena's
//! true poses and the processes' exits say against the limits.

use super::watch::Watch;
use super::{Violation, drops};
use crate::degradation::SPACING_SETTLE_S;
use crate::launch::Launcher;
use crate::metrics::Metrics;
use crate::record::Recording;
use bus::{LinkState, PlanHeader};
use camera_bridge::bridge::Counters;
use nalgebra::Vector2;
use planner::map::Map;
use planner::scenario::Scenario;
use region::Boundary;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use tracker::follow::MAX_POSE_AGE;

/// A finished run as the checks see it.
pub(super) struct Run<'a> {
    watch: &'a Watch,
    pub(super) lim: super::Limits,
    pub(super) sc: &'a Scenario,
    pub(super) rec: &'a Recording,
    pub(super) m: &'a Metrics,
    /// The running plan: lost robots are judged until their loss began to show.
    pub(super) running: Option<(PlanHeader, Arc<Boundary>)>,
    /// When supervision stopped (monotonic ns).
    pub(super) stop_ns: u64,
    /// The camera bridge's counters at its exit.
    pub(super) bridge: Option<Counters>,
    /// Stretches (ns) in which a loss is handled: from when it shows until the re-spacing
    /// settled the robots may brake before the lost one's body, recorded with the loss and not
    /// judged.
    excused: Vec<(u64, u64)>,
    pub(super) robots: u32,
    pub(super) replay: bool,
    pub(super) start_ns: u64,
    pub(super) dir: &'a Path,
    pub(super) died: &'a [(String, std::process::ExitStatus)],
    pub(super) escort_stopped: Option<&'a (u64, String)>,
}

impl<'a> Run<'a> {
    #[allow(clippy::too_many_arguments)]
    pub(super) fn new(
        watch: &'a Watch,
        sc: &'a Scenario,
        rec: &'a Recording,
        m: &'a Metrics,
        stop_ns: u64,
        bridge: Option<Counters>,
    ) -> Run<'a> {
        let running = rec
            .plan
            .as_ref()
            .filter(|(h, _)| h.start_ns > 0)
            .and_then(|(h, segs)| {
                region::wire::from_wire(h.model, h.area, segs)
                    .ok()
                    .map(|b| (*h, Arc::new(b)))
            });
        let excused = running
            .as_ref()
            .map(|(h, b)| {
                crate::degradation::excused(rec, h, b, watch.loss_lead_s(), SPACING_SETTLE_S)
            })
            .unwrap_or_default();
        Run {
            watch,
            lim: watch.limits,
            sc,
            rec,
            m,
            running,
            stop_ns,
            bridge,
            excused,
            robots: watch.robots(),
            replay: watch.replay(),
            start_ns: watch.start_ns(),
            dir: watch.dir(),
            died: watch.died_processes(),
            escort_stopped: watch.escort_stopped_at(),
        }
    }

    /// Seconds since supervision began.
    pub(super) fn secs(&self, ns: u64) -> f64 {
        self.watch.secs(ns)
    }

    /// When robot `id`'s loss began to show (u64::MAX if it was never lost).
    pub(super) fn failing(&self, id: u32) -> u64 {
        self.running
            .as_ref()
            .and_then(|(h, b)| crate::degradation::failing_from(h, b, id, self.watch.loss_lead_s()))
            .unwrap_or(u64::MAX)
    }

    /// When robot `id`, back after a loss, drove onto its place: None if it never rejoined,
    /// Some(None) if it rejoined and never got there.
    pub(super) fn on_place(&self, id: u32) -> Option<Option<u64>> {
        self.running.as_ref().and_then(|(h, b)| {
            crate::degradation::on_place(h, b, self.m, id, self.lim.max_tracking_error_m)
        })
    }

    /// A lost robot's own tracking is not judged from when its loss began to show until, back,
    /// it has driven onto its place.
    pub(super) fn absent(&self, id: u32, ns: u64) -> bool {
        let back = self.on_place(id).flatten().unwrap_or(u64::MAX);
        ns >= self.failing(id) && ns < back
    }

    /// Whether `ns` falls in a stretch where a loss is handled.
    pub(super) fn is_excused(&self, ns: u64) -> bool {
        self.excused.iter().any(|&(a, b)| ns >= a && ns <= b)
    }
}

/// The median interval between frames (s); 1/30 s without enough frames.
pub(super) fn frame_period(rec: &Recording) -> f64 {
    let mut d: Vec<u64> = rec
        .frames
        .windows(2)
        .map(|w| w[1].capture_ns.saturating_sub(w[0].capture_ns))
        .collect();
    if d.is_empty() {
        return 1.0 / 30.0;
    }
    d.sort_unstable();
    d[d.len() / 2] as f64 * 1e-9
}

/// A true (or measured) pose: stamp, robot, position.
type Sample = (u64, u32, Vector2<f64>);

/// `truth.csv` rows, if the arena wrote any.
fn truth(dir: &Path) -> Option<Vec<Sample>> {
    let text = std::fs::read_to_string(dir.join("truth.csv")).ok()?;
    let rows: Vec<Sample> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut f = l.split(',');
            let t = f.next()?.parse().ok()?;
            let id = f.next()?.parse().ok()?;
            let x = f.next()?.parse().ok()?;
            let y = f.next()?.parse().ok()?;
            Some((t, id, Vector2::new(x, y)))
        })
        .collect();
    (!rows.is_empty()).then_some(rows)
}

/// The position of robot `id` at stamp `t` among `samples`.
fn samples_at(samples: &[Sample], id: u32, t: u64) -> Vector2<f64> {
    samples
        .iter()
        .find(|s| s.0 == t && s.1 == id)
        .map(|s| s.2)
        .unwrap_or_default()
}

/// A robot that rejoined must come onto its place.
pub(super) fn rejoin(r: &Run) -> Vec<Violation> {
    let mut v = Vec::new();
    for id in 0..r.robots {
        if r.on_place(id) == Some(None) {
            v.push(Violation::new(
                "rejoin",
                vec![id],
                format!(
                    "robot {id} rejoined but never came within {:.1} cm of its place",
                    r.lim.max_tracking_error_m * 100.0
                ),
            ));
        }
    }
    v
}

/// Tracking error, from the camera (what the trackers saw).
pub(super) fn tracking(r: &Run) -> Vec<Violation> {
    let mut v = Vec::new();
    for rm in &r.m.robots {
        let above: Vec<&(u64, f64)> = rm
            .tracking_errors
            .iter()
            .filter(|e| e.1 > r.lim.max_tracking_error_m && !r.absent(rm.robot, e.0))
            .filter(|e| !r.is_excused(e.0))
            .collect();
        let (Some(first), Some(worst)) = (
            above.first(),
            above.iter().max_by(|a, b| a.1.total_cmp(&b.1)),
        ) else {
            continue;
        };
        // Time above the limit: samples above it, each standing for its frame period.
        let period = frame_period(r.rec);
        let mut x = Violation::new(
            "tracking_error",
            vec![rm.robot],
            format!(
                "robot {}: tracking error {:.1} cm > {:.1} cm at {:.1} s (above the limit from {:.1} s, for about {:.1} s)",
                rm.robot,
                worst.1 * 100.0,
                r.lim.max_tracking_error_m * 100.0,
                r.secs(worst.0),
                r.secs(first.0),
                above.len() as f64 * period
            ),
        );
        x.value = Some(worst.1);
        x.limit = Some(r.lim.max_tracking_error_m);
        x.t_s = Some(r.secs(worst.0));
        x.duration_s = Some(above.len() as f64 * period);
        v.push(x);
    }
    v
}

/// Spacing: every neighbour gap within its limits once the plan has settled; also the gaps
/// judged (smallest, largest).
pub(super) fn spacing(r: &Run) -> (Option<(f64, f64)>, Vec<Violation>) {
    let mut v = Vec::new();
    let mut judged_gaps = None;
    if let (Some((lo, hi)), Some((start, _))) = (r.lim.gaps, r.running.as_ref()) {
        let settle = (SPACING_SETTLE_S * 1e9) as u64;
        // A loss, from when it began to show until the re-spacing settled, is recorded as
        // a degradation, not judged.
        let judged: Vec<&(u64, f64, f64)> =
            r.m.guard
                .gap_range
                .iter()
                .filter(|g| g.0 >= start.start_ns + settle)
                .filter(|g| !r.is_excused(g.0))
                .collect();
        let small = judged.iter().min_by(|a, b| a.1.total_cmp(&b.1));
        let large = judged.iter().max_by(|a, b| a.2.total_cmp(&b.2));
        if let (Some(small), Some(large)) = (small, large) {
            judged_gaps = Some((small.1, large.2));
            for (bad, value, limit, t, what) in [
                (small.1 < lo, small.1, lo, small.0, "smallest"),
                (large.2 > hi, large.2, hi, large.0, "largest"),
            ] {
                if !bad {
                    continue;
                }
                let above = judged.iter().filter(|g| g.1 < lo || g.2 > hi).count();
                let mut x = Violation::new(
                    "spacing",
                    Vec::new(),
                    format!(
                        "{what} neighbour gap {value:.2} × L/N at {:.1} s, outside [{lo:.2}, {hi:.2}] ({above} of {} samples outside)",
                        r.secs(t),
                        judged.len()
                    ),
                );
                x.value = Some(value);
                x.limit = Some(limit);
                x.t_s = Some(r.secs(t));
                v.push(x);
            }
        }
    }
    (judged_gaps, v)
}

/// Distances to obstacles, walls and each other: the arena's true poses, else the camera's.
/// Also whose poses they were and the closest approaches (obstacle or wall, robot).
pub(super) fn distances(r: &Run) -> (&'static str, f64, f64, Vec<Violation>) {
    let mut v = Vec::new();
    let (source, samples) = match truth(r.dir) {
        Some(t) => ("truth", t),
        None => (
            "camera",
            r.rec
                .frames
                .iter()
                .flat_map(|f| {
                    f.poses()
                        .iter()
                        .filter(|p| p.visible != 0)
                        .map(|p| (f.capture_ns, p.id, Vector2::new(p.x, p.y)))
                })
                .collect(),
        ),
    };
    let map = Map::new(r.sc);
    let a = r.sc.arena;
    let mut min_obstacle = f64::INFINITY;
    // Per robot: (closest distance, when) and (farthest outside, first time outside).
    type Extremes = ((f64, u64), Option<(f64, u64)>);
    let mut by_robot: BTreeMap<u32, Extremes> = BTreeMap::new();
    for &(t, id, p) in &samples {
        let d = map.point_distance(p);
        min_obstacle = min_obstacle.min(d);
        let e = by_robot.entry(id).or_insert(((f64::INFINITY, 0), None));
        if d < e.0.0 {
            e.0 = (d, t);
        }
        let out = (a.min[0] - p.x)
            .max(p.x - a.max[0])
            .max(a.min[1] - p.y)
            .max(p.y - a.max[1]);
        if out > 0.0 {
            // (farthest beyond the edge, first time outside)
            e.1 = Some(match e.1 {
                None => (out, t),
                Some((w, first)) => (w.max(out), first),
            });
        }
    }
    for (&id, &((d, t), outside)) in &by_robot {
        if d < r.lim.min_obstacle_distance_m {
            let what = if map.point_distance_wall(samples_at(&samples, id, t)) <= d + 1e-9 {
                "a wall"
            } else {
                "an obstacle"
            };
            let mut x = Violation::new(
                "obstacle_distance",
                vec![id],
                format!(
                    "robot {id}: centre {:.1} cm from {what} at {:.1} s (limit {:.1} cm)",
                    d * 100.0,
                    r.secs(t),
                    r.lim.min_obstacle_distance_m * 100.0
                ),
            );
            x.value = Some(d);
            x.limit = Some(r.lim.min_obstacle_distance_m);
            x.t_s = Some(r.secs(t));
            v.push(x);
        }
        if let Some((w, first)) = outside {
            let mut x = Violation::new(
                "outside_arena",
                vec![id],
                format!(
                    "robot {id}: left the arena at {:.1} s, up to {:.1} cm beyond its edge",
                    r.secs(first),
                    w * 100.0
                ),
            );
            x.value = Some(w);
            x.limit = Some(0.0);
            x.t_s = Some(r.secs(first));
            v.push(x);
        }
    }
    // Robot pairs at equal stamps (one camera frame / one truth row per robot).
    let mut at: BTreeMap<u64, Vec<(u32, Vector2<f64>)>> = BTreeMap::new();
    for &(t, id, p) in &samples {
        at.entry(t).or_default().push((id, p));
    }
    let mut pairs: BTreeMap<(u32, u32), (f64, u64)> = BTreeMap::new();
    let mut min_robot = f64::INFINITY;
    for (&t, row) in &at {
        for i in 0..row.len() {
            for j in i + 1..row.len() {
                let (a, b) = (row[i].0.min(row[j].0), row[i].0.max(row[j].0));
                let d = (row[i].1 - row[j].1).norm();
                min_robot = min_robot.min(d);
                let e = pairs.entry((a, b)).or_insert((f64::INFINITY, 0));
                if d < e.0 {
                    *e = (d, t);
                }
            }
        }
    }
    for (&(i, j), &(d, t)) in &pairs {
        if d < r.lim.min_robot_distance_m {
            let mut x = Violation::new(
                "robot_distance",
                vec![i, j],
                format!(
                    "robots {i} and {j}: centres {:.1} cm apart at {:.1} s (limit {:.1} cm)",
                    d * 100.0,
                    r.secs(t),
                    r.lim.min_robot_distance_m * 100.0
                ),
            );
            x.value = Some(d);
            x.limit = Some(r.lim.min_robot_distance_m);
            x.t_s = Some(r.secs(t));
            v.push(x);
        }
    }

    (source, min_obstacle, min_robot, v)
}

/// Fresh poses: visible, at most MAX_POSE_AGE old when the bridge published them. Also the
/// longest time any robot went without one.
pub(super) fn fresh_poses(r: &Run) -> (f64, Vec<Violation>) {
    let mut v = Vec::new();
    let mut longest_unseen = 0.0f64;
    let first_frame = r.rec.frames.first().map(|f| f.capture_ns.max(r.start_ns));
    for id in 0..r.robots {
        // A lost robot's stretch unseen is part of its loss.
        let stop_ns = r.stop_ns.min(r.failing(id));
        let fresh: Vec<u64> = r
            .rec
            .frames
            .iter()
            .filter(|f| {
                f.visible(id).is_some()
                    && f.publish_ns.saturating_sub(f.capture_ns) as f64 * 1e-9 <= MAX_POSE_AGE
            })
            .map(|f| f.capture_ns)
            .filter(|&t| t <= stop_ns)
            .collect();
        // From the first frame (in a replay, the recording starts after a lead), or from the
        // start when none came at all.
        let from = first_frame.unwrap_or(r.start_ns);
        let mut gap = (0.0, from);
        let mut prev = from;
        for &t in fresh.iter().chain(std::iter::once(&stop_ns)) {
            let g = t.saturating_sub(prev) as f64 * 1e-9;
            if g > gap.0 {
                gap = (g, prev);
            }
            prev = prev.max(t);
        }
        longest_unseen = longest_unseen.max(gap.0);
        if gap.0 > r.lim.max_unseen_s {
            let stale = r
                .rec
                .frames
                .iter()
                .filter(|f| f.visible(id).is_some())
                .map(|f| f.publish_ns.saturating_sub(f.capture_ns))
                .max();
            let reason = if r.rec.frames.is_empty() {
                format!("no pose frame reached the lab{}", drops(r.bridge))
            } else if fresh.is_empty() && stale.is_some() {
                format!(
                    "its poses were up to {:.0} ms old, beyond the trackers' {:.0} ms",
                    stale.unwrap_or(0) as f64 * 1e-6,
                    MAX_POSE_AGE * 1e3
                )
            } else if fresh.is_empty() {
                "never seen by the camera".to_string()
            } else {
                format!("not visible or poses too old{}", drops(r.bridge))
            };
            let mut x = Violation::new(
                "no_fresh_pose",
                vec![id],
                format!(
                    "robot {id}: no fresh pose for {:.1} s from {:.1} s (limit {:.1} s): {reason}; its tracker and the driver held it",
                    gap.0,
                    r.secs(gap.1),
                    r.lim.max_unseen_s
                ),
            );
            x.value = Some(gap.0);
            x.limit = Some(r.lim.max_unseen_s);
            x.t_s = Some(r.secs(gap.1));
            x.duration_s = Some(gap.0);
            v.push(x);
        }
    }

    (longest_unseen, v)
}

/// Links and stop-and-go, from the driver's statuses before shutdown. Also the totals of
/// stale stops, errors and reconnects.
pub(super) fn links(r: &Run) -> ((u64, u64, u64), Vec<Violation>) {
    let mut v = Vec::new();
    let (mut stale_total, mut errors_total, mut reconnects_total) = (0, 0, 0);
    if !r.replay {
        for id in 0..r.robots {
            // A lost robot's link is judged until its loss began to show (a dead link's
            // statuses carry its last good write, from about then).
            let until = r.stop_ns.min(r.failing(id));
            let links: Vec<_> = r
                .rec
                .links
                .iter()
                .filter(|l| l.robot_id == id && l.wire_write_ns <= until)
                .collect();
            let Some(last) = links.last() else {
                v.push(Violation::new(
                    "link",
                    vec![id],
                    format!("robot {id}: the driver never reported its link"),
                ));
                continue;
            };
            errors_total += last.errors;
            reconnects_total += last.reconnects;
            stale_total += last.stale_stops;
            if let Some(bad) = links
                .iter()
                .find(|l| l.errors > 0 || l.state() == Ok(LinkState::Disconnected))
            {
                let mut x = Violation::new(
                    "link",
                    vec![id],
                    format!(
                        "robot {id}: link failed (first around {:.1} s): {} errors, {} reconnects",
                        r.secs(bad.wire_write_ns.max(r.start_ns)),
                        last.errors,
                        last.reconnects
                    ),
                );
                x.value = Some(last.errors as f64);
                x.limit = Some(0.0);
                x.t_s = Some(r.secs(bad.wire_write_ns.max(r.start_ns)));
                v.push(x);
            }
            if last.refused > 0 {
                // A tracker that sends modes the driver does not know, or commands for
                // another robot, is broken even though the driver kept the robot stopped.
                let mut x = Violation::new(
                    "link",
                    vec![id],
                    format!(
                        "robot {id}: the driver refused {} of its commands (unknown mode or another robot's id) and held the robot",
                        last.refused
                    ),
                );
                x.value = Some(last.refused as f64);
                x.limit = Some(0.0);
                v.push(x);
            }
            if last.stale_stops > 0 {
                let mut x = Violation::new(
                    "stop_and_go",
                    vec![id],
                    format!(
                        "robot {id}: the driver stopped it {} times because its commands or poses went stale",
                        last.stale_stops
                    ),
                );
                x.value = Some(last.stale_stops as f64);
                x.limit = Some(0.0);
                v.push(x);
            }
        }
    }

    ((stale_total, errors_total, reconnects_total), v)
}

/// Processes: none may die during the run, be killed at shutdown or exit with an error; and
/// the planner must not have stopped the escort.
pub(super) fn processes(r: &Run, launcher: &Launcher) -> Vec<Violation> {
    let mut v = Vec::new();
    for (name, status) in r.died {
        if r.replay && name == "camera_bridge" && status.success() {
            continue;
        }
        let mut x = Violation::new(
            "process",
            Vec::new(),
            format!("{name} exited during the run ({status})"),
        );
        x.process = Some(name.clone());
        v.push(x);
    }
    for p in &launcher.processes {
        if r.died.iter().any(|(n, _)| *n == p.name) {
            continue;
        }
        let message = if launcher.killed.contains(&p.name) {
            format!(
                "{} was killed by lab run: it did not stop after SIGTERM",
                p.name
            )
        } else {
            match p.status {
                Some(s) if s.success() => continue,
                Some(s) => format!("{} exited at shutdown with {s}", p.name),
                None => format!("{} was still running after shutdown", p.name),
            }
        };
        let mut x = Violation::new("process", Vec::new(), message);
        x.process = Some(p.name.clone());
        v.push(x);
    }

    if let Some((ns, why)) = &r.escort_stopped {
        let mut x = Violation::new(
            "escort_stopped",
            Vec::new(),
            format!(
                "the planner stopped every robot at {:.1} s: {why}",
                r.secs(*ns)
            ),
        );
        x.t_s = Some(r.secs(*ns));
        x.process = Some("planner".into());
        v.push(x);
    }
    v
}
