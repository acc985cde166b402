//! What a run's recording says, in figures: tracking error, speeds, clearances, how evenly the
//! robots guarded the boundary, latency and what was lost. Computed as the messages stream by
//! ([`Figures`]), from state that does not grow with the run's length; the verdict judges them
//! and the report draws them.

use crate::followed::Followed;
use crate::guard::{GapSample, Measure};
use crate::record::Recording;
use crate::series::{self, Series};
use bus::{LinkStatus, PlanHeader, PlanState, PoseFrame, WheelCommand};
use latency::Analysis;
use nalgebra::Vector2;
use planner::map::Map;
use planner::scenario::Scenario;
use region::Boundary;
use region::guard::GuardProfile;
use serde::Serialize;
use std::collections::{HashSet, VecDeque};
use std::sync::Arc;
use tracker::placement::{offset_point, plan_time};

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
    /// (capture stamp, tracking error in m), for the report's plot.
    #[serde(skip)]
    pub tracking_errors: Series<(u64, f64)>,
    /// (capture stamp, speed in m/s over the 0.2 s from it), for the report's plot.
    #[serde(skip)]
    pub speeds: Series<(u64, f64)>,
    /// (capture stamp, gap to the next robot along the boundary as a fraction of L(t)/N) while
    /// the plan ran, for the report's plot.
    #[serde(skip)]
    pub gaps: Series<(u64, f64)>,
    /// (capture stamp, x, y) of its centre, for the report's picture.
    #[serde(skip)]
    pub track: Series<(u64, f64, f64)>,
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
    pub latency: latency::Summary,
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
    /// Across hosts (`lab run --hosts`): times a bridge lost another host for its deadline
    /// during the run (its robots were stopped); None on one host.
    pub network_stalls: Option<u64>,
}

/// What one frame gave the figures, for the checks downstream.
pub struct Sample {
    /// Capture stamp.
    pub ns: u64,
    /// (robot, tracking error in m) of the robots judged against a trajectory.
    pub errors: Vec<(u32, f64)>,
    /// The gaps, when the frame was a gap sample.
    pub gaps: Option<GapSample>,
}

/// The running plan as the figures use it: its latest header, boundary and what every robot
/// follows, rebuilt when a header changes.
struct Plan {
    key: (u64, usize),
    header: PlanHeader,
    boundary: Arc<Boundary>,
    followed: Followed,
    /// Open spacing: its guard profile.
    guard: Option<Arc<GuardProfile>>,
}

/// A robot's figures as they accumulate.
struct Robot {
    m: RobotMetrics,
    errors_sum: f64,
    /// Positions of the last 0.2 s, waiting for the one that closes their speed window.
    window: VecDeque<(u64, Vector2<f64>)>,
    speeds_sum: f64,
    speeds_n: usize,
    last_link: Option<LinkStatus>,
}

/// How long a command may wait for the link status that says it was written (s of stamps).
const WRITTEN_WITHIN_NS: u64 = 2_000_000_000;

/// The figures of a run, computed as its messages come: feed every frame, command and link
/// status in arrival order, then [`Figures::finish`].
pub struct Figures {
    name: String,
    map: Map,
    d: f64,
    radius: f64,
    plan: Option<Plan>,
    robots: Vec<Robot>,
    min_obstacle: f64,
    frames: usize,
    last_sequence: Option<u64>,
    dropped: u64,
    last_capture: Option<u64>,
    commands: usize,
    /// Commands waiting for their write: (robot, sequence, publish stamp).
    waiting: VecDeque<(u32, u64, u64)>,
    /// (robot, sequence) written lately, with the stamps to forget them by.
    written: HashSet<(u32, u64)>,
    written_order: VecDeque<(u64, (u32, u64))>,
    newest_ns: u64,
    not_written: usize,
    latency: Analysis,
    guard: Measure,
}

impl Figures {
    /// Figures for a run of `scenario`.
    pub fn new(scenario: &Scenario) -> Figures {
        let n = scenario.robots.count as u32;
        Figures {
            name: scenario.name.clone(),
            map: Map::new(scenario),
            d: scenario.robots.d,
            radius: scenario.robots.radius,
            plan: None,
            robots: (0..n)
                .map(|id| Robot {
                    m: RobotMetrics {
                        robot: id,
                        samples: 0,
                        mean_tracking_error_m: f64::NAN,
                        max_tracking_error_m: 0.0,
                        mean_speed: 0.0,
                        max_speed: 0.0,
                        min_obstacle_distance_m: f64::INFINITY,
                        commands: 0,
                        packets_sent: 0,
                        link_errors: 0,
                        stale_stops: 0,
                        last_wheels: [0, 0],
                        tracking_errors: Series::new(series::larger),
                        speeds: Series::new(series::larger),
                        gaps: Series::new(series::farther_from_one),
                        track: Series::new(series::later),
                    },
                    errors_sum: 0.0,
                    window: VecDeque::new(),
                    speeds_sum: 0.0,
                    speeds_n: 0,
                    last_link: None,
                })
                .collect(),
            min_obstacle: f64::INFINITY,
            frames: 0,
            last_sequence: None,
            dropped: 0,
            last_capture: None,
            commands: 0,
            waiting: VecDeque::new(),
            written: HashSet::new(),
            written_order: VecDeque::new(),
            newest_ns: 0,
            not_written: 0,
            latency: Analysis::default(),
            guard: Measure::new(
                scenario.robots.d,
                planner::protect::Protection::of(scenario),
            ),
        }
    }

    /// The running plan of `rec` (started, not armed), rebuilt when its headers changed.
    fn refresh(&mut self, rec: &Recording) {
        let Some((h, segs)) = rec
            .plan
            .as_ref()
            .filter(|(h, _)| h.start_ns > 0 && h.state() != Ok(PlanState::Armed))
        else {
            self.plan = None;
            return;
        };
        let key = (h.plan_id, rec.headers.len());
        if self.plan.as_ref().is_some_and(|p| p.key == key) {
            return;
        }
        let boundary = match self.plan.take() {
            Some(p) if p.key.0 == h.plan_id => Some(p.boundary),
            _ => region::wire::from_wire(h.model, h.area, segs)
                .ok()
                .map(Arc::new),
        };
        self.plan = boundary.map(|b| Plan {
            key,
            header: *h,
            followed: Followed::new(rec, h, &b),
            guard: rec.guard_of(h.plan_id).cloned(),
            boundary: b,
        });
    }

    /// The running plan's latest header and boundary, as of the last message.
    pub fn running(&self) -> Option<(&PlanHeader, &Boundary)> {
        self.plan.as_ref().map(|p| (&p.header, &*p.boundary))
    }

    /// A pose frame.
    pub fn frame(&mut self, f: &PoseFrame, rec: &Recording) -> Sample {
        self.refresh(rec);
        self.frames += 1;
        if let Some(last) = self.last_sequence {
            self.dropped += f.sequence.saturating_sub(last + 1);
        }
        self.last_sequence = Some(f.sequence);
        self.last_capture = Some(f.capture_ns);
        self.latency.frame(f);
        for p in f.poses().iter().filter(|p| p.visible != 0) {
            self.min_obstacle = self
                .min_obstacle
                .min(self.map.point_distance(Vector2::new(p.x, p.y)));
        }
        let before_stop = f.capture_ns < rec.stopped_ns.unwrap_or(u64::MAX);
        let mut sample = Sample {
            ns: f.capture_ns,
            errors: Vec::new(),
            gaps: None,
        };
        for r in &mut self.robots {
            let id = r.m.robot;
            let Some(p) = f.visible(id) else { continue };
            let c = Vector2::new(p.x, p.y);
            r.m.min_obstacle_distance_m =
                r.m.min_obstacle_distance_m.min(self.map.point_distance(c));
            r.m.track.push((f.capture_ns, c.x, c.y));
            // Speed over 0.2 s windows (camera noise makes frame-to-frame differences
            // meaningless): each position's window closes at the first one 0.2 s later.
            while let Some(&(t0, c0)) = r.window.front() {
                if f.capture_ns < t0 + 200_000_000 {
                    break;
                }
                let v = (c - c0).norm() / ((f.capture_ns - t0) as f64 * 1e-9);
                r.m.speeds.push((t0, v));
                r.m.max_speed = r.m.max_speed.max(v);
                r.speeds_sum += v;
                r.speeds_n += 1;
                r.window.pop_front();
            }
            r.window.push_back((f.capture_ns, c));
            if let Some(plan) = &self.plan {
                let (h, b) = (&plan.header, &plan.boundary);
                let t = plan_time(h, b, f.capture_ns);
                if let Some(traj) = plan.followed.at(id, t)
                    && before_stop
                    && f.capture_ns >= h.start_ns
                    && t >= b.t_start()
                {
                    let e = (traj.sample(t).position - offset_point(p, self.d)).norm();
                    r.m.samples += 1;
                    r.errors_sum += e;
                    r.m.max_tracking_error_m = r.m.max_tracking_error_m.max(e);
                    r.m.tracking_errors.push((f.capture_ns, e));
                    sample.errors.push((id, e));
                }
            }
        }
        // How evenly they guarded the boundary.
        if let Some(plan) = &self.plan
            && before_stop
            && let Some(g) = self.guard.frame(
                f,
                &plan.header,
                &plan.boundary,
                &self.map,
                plan.guard.as_deref(),
            )
        {
            for &(id, ratio) in &g.gaps {
                if let Some(r) = self.robots.iter_mut().find(|r| r.m.robot == id) {
                    r.m.gaps.push((g.ns, ratio));
                }
            }
            sample.gaps = Some(g);
        }
        sample
    }

    /// A wheel command.
    pub fn command(&mut self, c: &WheelCommand) {
        self.commands += 1;
        self.latency.command(c);
        if let Some(r) = self.robots.iter_mut().find(|r| r.m.robot == c.robot_id) {
            r.m.commands += 1;
        }
        self.waiting
            .push_back((c.robot_id, c.sequence, c.stamps.tracker_publish_ns));
        self.newest_ns = self.newest_ns.max(c.stamps.tracker_publish_ns);
        self.settle_writes(false);
    }

    /// A link status.
    pub fn link(&mut self, l: &LinkStatus) {
        self.latency.link(l);
        if let Some(r) = self.robots.iter_mut().find(|r| r.m.robot == l.robot_id) {
            r.last_link = Some(*l);
        }
        if self.written.insert((l.robot_id, l.sequence)) {
            self.written_order
                .push_back((l.wire_write_ns, (l.robot_id, l.sequence)));
        }
        self.newest_ns = self.newest_ns.max(l.wire_write_ns);
        self.settle_writes(false);
    }

    /// Counts the commands whose write did not come in time (all waiting ones at the end), and
    /// forgets old writes.
    fn settle_writes(&mut self, all: bool) {
        while let Some(&(robot, seq, ns)) = self.waiting.front() {
            if !all && ns + WRITTEN_WITHIN_NS > self.newest_ns {
                break;
            }
            if !self.written.contains(&(robot, seq)) {
                self.not_written += 1;
            }
            self.waiting.pop_front();
        }
        while let Some(&(ns, key)) = self.written_order.front() {
            if all || ns + 2 * WRITTEN_WITHIN_NS > self.newest_ns {
                break;
            }
            self.written.remove(&key);
            self.written_order.pop_front();
        }
    }

    /// The figures, with the latency analysis for the report's histograms; `phase` and
    /// `ending` say how the run ended.
    pub fn finish(mut self, rec: &Recording, phase: &str, ending: &str) -> (Metrics, Analysis) {
        self.refresh(rec);
        self.settle_writes(true);
        let guard = self.guard.finish();
        let largest = guard.gap_range.iter().map(|g| g.2).fold(0.0, f64::max);
        let smallest = guard
            .gap_range
            .iter()
            .map(|g| g.1)
            .fold(f64::INFINITY, f64::min);
        let (mut all_sum, mut all_n, mut all_max) = (0.0, 0usize, 0.0f64);
        let robots: Vec<RobotMetrics> = self
            .robots
            .into_iter()
            .map(|r| {
                let mut m = r.m;
                all_sum += r.errors_sum;
                all_n += m.samples;
                all_max = all_max.max(m.max_tracking_error_m);
                if m.samples > 0 {
                    m.mean_tracking_error_m = r.errors_sum / m.samples as f64;
                }
                if r.speeds_n > 0 {
                    m.mean_speed = r.speeds_sum / r.speeds_n as f64;
                }
                if let Some(l) = r.last_link {
                    m.packets_sent = l.sent;
                    m.link_errors = l.errors;
                    m.stale_stops = l.stale_stops;
                    m.last_wheels = [l.left, l.right];
                }
                m
            })
            .collect();
        let plan = rec.plan.as_ref().and_then(|(h, segs)| {
            region::wire::from_wire(h.model, h.area, segs)
                .ok()
                .map(|b| (*h, b))
        });
        let running = self.plan.as_ref().map(|p| (&p.header, &p.boundary));
        let metrics = Metrics {
            scenario: self.name,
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
                    self.last_capture
                        .map(|ns| (plan_time(h, b, ns) - b.t_start()).max(0.0))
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
            min_obstacle_distance_m: self.min_obstacle,
            body_radius_m: self.radius,
            latency: self.latency.summary(),
            frames_received: self.frames,
            frames_dropped: self.dropped,
            commands_published: self.commands,
            commands_not_written: self.not_written,
            camera: String::new(),
            spacing: String::new(),
            camera_bridge: None,
            network_stalls: None,
        };
        (metrics, self.latency)
    }
}
