//! What a run's recording says, in figures: tracking error, speeds, clearances, how evenly the
//! robots guarded the boundary, latency and what was lost. Computed from the recording alone;
//! the verdict judges them and the report draws them.

use crate::placement::{offset_point, plan_time};
use crate::record::Recording;
use bus::{PlanState, PoseFrame};
use nalgebra::Vector2;
use planner::map::Map;
use planner::scenario::Scenario;
use serde::Serialize;
use std::sync::Arc;

/// One robot's figures.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RobotMetrics {
    /// Robot id.
    pub robot: u32,
    /// Pose samples while the plan ran.
    pub samples: usize,
    /// Mean distance of the controlled point from S_i(t) (m).
    pub mean_tracking_error_m: f64,
    /// Largest such distance (m).
    pub max_tracking_error_m: f64,
    /// Mean measured speed (m/s).
    pub mean_speed: f64,
    /// Largest measured speed over 0.2 s windows (m/s).
    pub max_speed: f64,
    /// Closest approach of the robot's centre to an obstacle or wall (m).
    pub min_obstacle_distance_m: f64,
    /// Commands published by its tracker.
    pub commands: usize,
    /// Packets the driver wrote to it.
    pub packets_sent: u64,
    /// Link errors.
    pub link_errors: u64,
    /// Stops for stale commands or poses.
    pub stale_stops: u64,
    /// Last wheel speeds written (steps/s).
    pub last_wheels: [i16; 2],
    /// (capture stamp, tracking error in m) of every sample, for the verdict.
    #[serde(skip)]
    pub tracking_errors: Vec<(u64, f64)>,
    /// (capture stamp, speed in m/s over the 0.2 s from it), for the report's plot.
    #[serde(skip)]
    pub speeds: Vec<(u64, f64)>,
    /// (capture stamp, gap to the next robot along the boundary as a fraction of L(t)/N) while
    /// the plan ran, for the report's plot.
    #[serde(skip)]
    pub gaps: Vec<(u64, f64)>,
}

/// The whole run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Metrics {
    /// Scenario name.
    pub scenario: String,
    /// Phase reached: planning, gathering, escorting, patrolling.
    pub phase: String,
    /// How the run ended.
    pub ending: String,
    /// Plan duration (s), 0 without a plan.
    pub plan_duration_s: f64,
    /// Seconds from the armed plan to the start of the plan clock.
    pub gather_time_s: f64,
    /// Seconds of plan time covered by the run.
    pub plan_time_covered_s: f64,
    /// Per robot.
    pub robots: Vec<RobotMetrics>,
    /// Mean tracking error over all robots (m).
    pub mean_tracking_error_m: f64,
    /// Largest tracking error of any robot (m).
    pub max_tracking_error_m: f64,
    /// Largest gap between neighbouring robots along the boundary, as a fraction of L(t)/N.
    pub largest_gap: f64,
    /// Smallest gap (fraction of L(t)/N).
    pub smallest_gap: f64,
    /// Gaps and revisit times over the escort.
    pub guard: crate::guard::Guard,
    /// Closest approach of any robot's centre to an obstacle or wall (m).
    pub min_obstacle_distance_m: f64,
    /// Robot body radius (m).
    pub body_radius_m: f64,
    /// Latency per hop, capture to wire (as `lab latency` reports it).
    pub latency: crate::latency::Summary,
    /// The camera the run used (metric detections, rendered frames, a replay, a real one).
    pub camera: String,
    /// How the robots shared the boundary: `even` or `constant-speed`.
    pub spacing: String,
    /// Pose frames received by the lab.
    pub frames_received: usize,
    /// Gaps in the frame sequence (frames the camera dropped or nobody received).
    pub frames_dropped: u64,
    /// Commands published by all trackers.
    pub commands_published: usize,
    /// Published commands whose bytes never reached a link (superseded by a newer one before
    /// the driver wrote it, or lost).
    pub commands_not_written: usize,
    /// The camera bridge's counters at its exit (from its log), when it ran live.
    pub camera_bridge: Option<camera_bridge::bridge::Counters>,
}

/// Computes the metrics of a run.
pub fn metrics(scenario: &Scenario, rec: &Recording, phase: &str, ending: &str) -> Metrics {
    let n = scenario.robots.count as u32;
    let map = Map::new(scenario);
    let d = scenario.robots.d;
    let mut robots = Vec::new();
    let plan = rec.plan.as_ref().and_then(|(h, segs)| {
        region::wire::from_wire(h.model, h.area, segs)
            .ok()
            .map(|b| (*h, Arc::new(b)))
    });
    let running = plan
        .as_ref()
        .filter(|(h, _)| h.start_ns > 0 && h.state() != Ok(PlanState::Armed));
    // What the trackers followed: each header's spacing and window, the same computation; a
    // lost robot is not judged against a trajectory once lost.
    let followed = running.map(|(h, b)| crate::followed::Followed::new(rec, h, b));
    let (mut all_sum, mut all_n, mut all_max) = (0.0, 0usize, 0.0f64);
    for id in 0..n {
        let mut errs = Vec::new();
        let mut stamped = Vec::new();
        let mut track: Vec<(u64, Vector2<f64>)> = Vec::new();
        let mut min_obstacle = f64::INFINITY;
        for f in &rec.frames {
            let Some(p) = f.visible(id) else { continue };
            let c = Vector2::new(p.x, p.y);
            min_obstacle = min_obstacle.min(map.point_distance(c));
            track.push((f.capture_ns, c));
            if let (Some((h, b)), Some(followed)) = (running, &followed) {
                let t = plan_time(h, b, f.capture_ns);
                if let Some(traj) = followed.at(id, t)
                    && f.capture_ns < rec.stopped_ns.unwrap_or(u64::MAX)
                    && f.capture_ns >= h.start_ns
                    && t >= b.t_start()
                {
                    let e = (traj.sample(t).position - offset_point(p, d)).norm();
                    errs.push(e);
                    stamped.push((f.capture_ns, e));
                }
            }
        }
        // Speed over 0.2 s windows (camera noise makes frame-to-frame differences meaningless).
        let mut speeds = Vec::new();
        let mut j = 0;
        for i in 0..track.len() {
            while j < track.len() && track[j].0 < track[i].0 + 200_000_000 {
                j += 1;
            }
            if j < track.len() {
                let dt = (track[j].0 - track[i].0) as f64 * 1e-9;
                speeds.push((track[i].0, (track[j].1 - track[i].1).norm() / dt));
            }
        }
        let links: Vec<_> = rec.links.iter().filter(|l| l.robot_id == id).collect();
        let last = links.last();
        let mean = if errs.is_empty() {
            f64::NAN
        } else {
            errs.iter().sum::<f64>() / errs.len() as f64
        };
        let max = errs.iter().copied().fold(0.0, f64::max);
        all_sum += errs.iter().sum::<f64>();
        all_n += errs.len();
        all_max = all_max.max(max);
        robots.push(RobotMetrics {
            robot: id,
            samples: errs.len(),
            mean_tracking_error_m: mean,
            max_tracking_error_m: max,
            mean_speed: if speeds.is_empty() {
                0.0
            } else {
                speeds.iter().map(|s| s.1).sum::<f64>() / speeds.len() as f64
            },
            max_speed: speeds.iter().map(|s| s.1).fold(0.0, f64::max),
            min_obstacle_distance_m: min_obstacle,
            commands: rec.commands.iter().filter(|c| c.robot_id == id).count(),
            packets_sent: last.map(|l| l.sent).unwrap_or(0),
            link_errors: last.map(|l| l.errors).unwrap_or(0),
            stale_stops: last.map(|l| l.stale_stops).unwrap_or(0),
            last_wheels: last.map(|l| [l.left, l.right]).unwrap_or([0, 0]),
            tracking_errors: stamped,
            speeds,
            gaps: Vec::new(),
        });
    }

    // How evenly they guarded the boundary.
    let guard = running
        .map(|(h, b)| {
            let until = rec.stopped_ns.unwrap_or(u64::MAX);
            let frames: Vec<PoseFrame> = rec
                .frames
                .iter()
                .filter(|f| f.capture_ns < until)
                .copied()
                .collect();
            crate::guard::measure(&frames, h, b, d)
        })
        .unwrap_or_default();
    for &(id, ns, ratio) in &guard.gaps {
        if let Some(r) = robots.iter_mut().find(|r| r.robot == id) {
            r.gaps.push((ns, ratio));
        }
    }
    let largest = guard.gap_range.iter().map(|g| g.2).fold(0.0, f64::max);
    let smallest = guard
        .gap_range
        .iter()
        .map(|g| g.1)
        .fold(f64::INFINITY, f64::min);

    let written: std::collections::HashSet<(u32, u64)> =
        rec.links.iter().map(|l| (l.robot_id, l.sequence)).collect();
    let lat = latency_of(rec);
    let mut dropped = 0;
    for w in rec.frames.windows(2) {
        dropped += w[1].sequence.saturating_sub(w[0].sequence + 1);
    }
    Metrics {
        scenario: scenario.name.clone(),
        phase: phase.to_string(),
        ending: ending.to_string(),
        plan_duration_s: plan
            .as_ref()
            .map(|(_, b)| b.t_end() - b.t_start())
            .unwrap_or(0.0),
        gather_time_s: running
            .map(|(h, _)| (h.start_ns as f64 - h.plan_id as f64) * 1e-9)
            .unwrap_or(0.0),
        plan_time_covered_s: running
            .and_then(|(h, b)| {
                rec.frames
                    .last()
                    .map(|f| (plan_time(h, b, f.capture_ns) - b.t_start()).max(0.0))
            })
            .unwrap_or(0.0),
        mean_tracking_error_m: if all_n > 0 {
            all_sum / all_n as f64
        } else {
            f64::NAN
        },
        max_tracking_error_m: all_max,
        robots,
        largest_gap: largest,
        smallest_gap: if smallest.is_finite() { smallest } else { 0.0 },
        guard,
        min_obstacle_distance_m: rec
            .frames
            .iter()
            .flat_map(|f| {
                f.poses()
                    .iter()
                    .filter(|p| p.visible != 0)
                    .map(|p| map.point_distance(Vector2::new(p.x, p.y)))
            })
            .fold(f64::INFINITY, f64::min),
        body_radius_m: scenario.robots.radius,
        latency: lat.summary(),
        frames_received: rec.frames.len(),
        frames_dropped: dropped,
        commands_published: rec.commands.len(),
        commands_not_written: rec
            .commands
            .iter()
            .filter(|c| !written.contains(&(c.robot_id, c.sequence)))
            .count(),
        camera: String::new(),
        spacing: String::new(),
        camera_bridge: None,
    }
}

/// The latency analysis of everything recorded: pose frames, commands, link statuses.
pub fn latency_of(rec: &Recording) -> crate::latency::Analysis {
    let mut lat = crate::latency::Analysis::default();
    rec.frames.iter().for_each(|f| lat.frame(f));
    rec.commands.iter().for_each(|c| {
        lat.command(c);
    });
    rec.links.iter().for_each(|l| {
        lat.link(l);
    });
    lat
}
