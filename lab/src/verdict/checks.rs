//! The verdict's checks, one limit each, over a finished run: what the recording, the arena's
//! true poses and the processes' exits say against the limits.

use super::tally::{Distances, Tally, truth_distances};
use super::watch::Watch;
use super::{Violation, drops};
use crate::launch::Launcher;
use crate::metrics::Metrics;
use crate::record::Recording;
use bus::PlanHeader;
use camera_bridge::bridge::Counters;
use planner::map::Map;
use planner::scenario::Scenario;
use region::Boundary;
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
    /// What the checks counted as the run streamed by.
    pub(super) tally: &'a Tally,
    /// What the degradations gathered.
    pub(super) losses: &'a crate::degradation::Tally,
    /// The running plan: lost robots are judged until their loss began to show.
    pub(super) running: Option<(PlanHeader, Arc<Boundary>)>,
    /// When supervision stopped (monotonic ns).
    pub(super) stop_ns: u64,
    /// The camera bridge's counters at its exit.
    pub(super) bridge: Option<Counters>,
    pub(super) robots: u32,
    pub(super) replay: bool,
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
        tally: &'a Tally,
        losses: &'a crate::degradation::Tally,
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
        Run {
            watch,
            lim: watch.limits,
            sc,
            rec,
            m,
            tally,
            losses,
            running,
            stop_ns,
            bridge,
            robots: watch.robots(),
            replay: watch.replay(),
            dir: watch.dir(),
            died: watch.died_processes(),
            escort_stopped: watch.escort_stopped_at(),
        }
    }

    /// Seconds since supervision began.
    pub(super) fn secs(&self, ns: u64) -> f64 {
        self.watch.secs(ns)
    }

    /// The running plan, borrowed.
    fn plan(&self) -> Option<(&PlanHeader, &Boundary)> {
        self.running.as_ref().map(|(h, b)| (h, &**b))
    }

    /// When robot `id`, back after a loss, drove onto its place: None if it never rejoined,
    /// Some(None) if it rejoined and never got there.
    pub(super) fn on_place(&self, id: u32) -> Option<Option<u64>> {
        self.running
            .as_ref()
            .and_then(|(h, _)| self.losses.on_place(h, id))
    }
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
        let Some(above) = r.tally.tracking.get(rm.robot as usize) else {
            continue;
        };
        let (Some(first), Some(worst)) = (above.first, above.worst) else {
            continue;
        };
        // Time above the limit: samples above it, each standing for its frame period.
        let period = r.rec.frame_period();
        let mut x = Violation::new(
            "tracking_error",
            vec![rm.robot],
            format!(
                "robot {}: tracking error {:.1} cm > {:.1} cm at {:.1} s (above the limit from {:.1} s, for about {:.1} s)",
                rm.robot,
                worst.1 * 100.0,
                r.lim.max_tracking_error_m * 100.0,
                r.secs(worst.0),
                r.secs(first),
                above.count as f64 * period
            ),
        );
        x.value = Some(worst.1);
        x.limit = Some(r.lim.max_tracking_error_m);
        x.t_s = Some(r.secs(worst.0));
        x.duration_s = Some(above.count as f64 * period);
        v.push(x);
    }
    v
}

/// Spacing: every neighbour gap within its limits once the plan has settled; also the gaps
/// judged (smallest, largest).
pub(super) fn spacing(r: &Run) -> (Option<(f64, f64)>, Vec<Violation>) {
    let mut v = Vec::new();
    let mut judged_gaps = None;
    let sp = &r.tally.spacing;
    if let (Some((lo, hi)), Some(small), Some(large)) = (r.lim.gaps, sp.small, sp.large) {
        judged_gaps = Some((small.1, large.1));
        for (bad, value, limit, t, what) in [
            (small.1 < lo, small.1, lo, small.0, "smallest"),
            (large.1 > hi, large.1, hi, large.0, "largest"),
        ] {
            if !bad {
                continue;
            }
            let mut x = Violation::new(
                "spacing",
                Vec::new(),
                format!(
                    "{what} neighbour gap {value:.2} × L/N at {:.1} s, outside [{lo:.2}, {hi:.2}] ({} of {} samples outside)",
                    r.secs(t),
                    sp.outside,
                    sp.judged
                ),
            );
            x.value = Some(value);
            x.limit = Some(limit);
            x.t_s = Some(r.secs(t));
            v.push(x);
        }
    }
    (judged_gaps, v)
}

/// Distances to obstacles, walls and each other: the arena's true poses, else the camera's.
/// Also whose poses they were and the closest approaches (obstacle or wall, robot).
pub(super) fn distances(r: &Run) -> (&'static str, f64, f64, Vec<Violation>) {
    let mut v = Vec::new();
    let truth = truth_distances(r.dir, r.sc);
    let (source, d): (&str, &Distances) = match &truth {
        Some(t) => ("truth", t),
        None => ("camera", &r.tally.camera),
    };
    let map = Map::new(r.sc);
    for (&id, near) in &d.by_robot {
        let (dist, t, p) = near.closest;
        if dist < r.lim.min_obstacle_distance_m {
            let what = if map.point_distance_wall(p) <= dist + 1e-9 {
                "a wall"
            } else {
                "an obstacle"
            };
            let mut x = Violation::new(
                "obstacle_distance",
                vec![id],
                format!(
                    "robot {id}: centre {:.1} cm from {what} at {:.1} s (limit {:.1} cm)",
                    dist * 100.0,
                    r.secs(t),
                    r.lim.min_obstacle_distance_m * 100.0
                ),
            );
            x.value = Some(dist);
            x.limit = Some(r.lim.min_obstacle_distance_m);
            x.t_s = Some(r.secs(t));
            v.push(x);
        }
        if let Some((w, first)) = near.outside {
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
    for (&(i, j), &(dist, t)) in &d.pairs {
        if dist < r.lim.min_robot_distance_m {
            let mut x = Violation::new(
                "robot_distance",
                vec![i, j],
                format!(
                    "robots {i} and {j}: centres {:.1} cm apart at {:.1} s (limit {:.1} cm)",
                    dist * 100.0,
                    r.secs(t),
                    r.lim.min_robot_distance_m * 100.0
                ),
            );
            x.value = Some(dist);
            x.limit = Some(r.lim.min_robot_distance_m);
            x.t_s = Some(r.secs(t));
            v.push(x);
        }
    }
    (source, d.min_obstacle, d.min_robot, v)
}

/// Fresh poses: visible, at most MAX_POSE_AGE old when the bridge published them. Also the
/// longest time any robot went without one.
pub(super) fn fresh_poses(r: &Run) -> (f64, Vec<Violation>) {
    let mut v = Vec::new();
    let mut longest_unseen = 0.0f64;
    for id in 0..r.robots {
        // A lost robot's stretch unseen is part of its loss.
        let gap = r.tally.unseen(id, r.stop_ns, r.plan());
        let fresh = r.tally.fresh[id as usize];
        longest_unseen = longest_unseen.max(gap.0);
        if gap.0 > r.lim.max_unseen_s {
            let reason = if r.tally.frames == 0 {
                format!("no pose frame reached the lab{}", drops(r.bridge))
            } else if !fresh.any && fresh.stale.is_some() {
                format!(
                    "its poses were up to {:.0} ms old, beyond the trackers' {:.0} ms",
                    fresh.stale.unwrap_or(0) as f64 * 1e-6,
                    MAX_POSE_AGE * 1e3
                )
            } else if !fresh.any {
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
            let links = r.tally.links[id as usize];
            let Some(last) = links.last else {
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
            if let Some(bad) = links.first_bad {
                let mut x = Violation::new(
                    "link",
                    vec![id],
                    format!(
                        "robot {id}: link failed (first around {:.1} s): {} errors, {} reconnects",
                        r.secs(bad.wire_write_ns.max(r.watch.start_ns())),
                        last.errors,
                        last.reconnects
                    ),
                );
                x.value = Some(last.errors as f64);
                x.limit = Some(0.0);
                x.t_s = Some(r.secs(bad.wire_write_ns.max(r.watch.start_ns())));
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
/// A host lost during the run stopped its robots: the escort did not go as planned.
pub(super) fn network(m: &crate::metrics::Metrics) -> Vec<Violation> {
    match m.network_stalls {
        Some(n) if n > 0 => {
            let mut x = Violation::new(
                "network",
                Vec::new(),
                format!(
                    "{n} network stall(s): a host went unheard for the bridges' deadline and the robots driven through it were stopped (perimeter_bridge.log)"
                ),
            );
            x.value = Some(n as f64);
            x.limit = Some(0.0);
            x.process = Some("perimeter_bridge".into());
            vec![x]
        }
        _ => Vec::new(),
    }
}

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
