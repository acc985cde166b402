//! `planner run` once the plan clock runs: serving the plan, and deciding what happens when a
//! robot is lost (docs/pipeline.md, "A robot lost").
//!
//! A lost robot is retired in the plan header at once (its tracker stops it). With
//! `--on-robot-loss respace` (the default) and at least two robots left, the others re-space to
//! equal shares in a window of the next header at once ([`crate::respace`]), steering clear of
//! its body where the camera last saw it: the robot behind it is only a share away, and waiting
//! for the stop's confirmation would bring it within reach. The stop must then be confirmed (the
//! driver or the camera, or the robot is out of the arena) within the confirmation timeout. A
//! robot that is not, a fleet reduced to one robot, a body the re-spaced fleet could not pass,
//! a plan at constant speed (no shares to re-space) or `--on-robot-loss stop` stop every robot,
//! as before losses were handled at all.

use crate::loss::{LossSettings, Stopped, Watch};
use crate::respace::{self, Body};
use crate::scenario::Scenario;
use anyhow::Result;
use bus::{
    Bus, LinkStatus, LossCause, PlanHeader, PlanPublisher, PlanSegment, PlanState, PoseFrame,
    RetireRequest, Subscriber, Topic, now_ns,
};
use iceoryx2::prelude::*;
use region::Boundary;
use std::sync::Arc;
use std::time::Duration;
use tracker::even::Phase;

/// What to do when a robot is lost.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum OnLoss {
    /// Re-space the others when it is safe, else stop everyone.
    #[default]
    Respace,
    /// Stop every robot.
    Stop,
}

/// Settings of the escort.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EscortSettings {
    /// What a loss leads to.
    pub on_loss: OnLoss,
    /// Timeouts of loss and confirmation.
    pub loss: LossSettings,
}

impl Default for EscortSettings {
    fn default() -> Self {
        EscortSettings {
            on_loss: OnLoss::Respace,
            loss: LossSettings::default(),
        }
    }
}

/// A lost robot waiting for its stop to be confirmed.
struct Unconfirmed {
    robot: u32,
    cause: LossCause,
    lost_ns: u64,
}

/// The running plan and its publisher.
struct Escort<'a> {
    header: PlanHeader,
    segments: &'a [PlanSegment],
    plan_pub: &'a PlanPublisher,
    boundary: Arc<Boundary>,
    phase: Option<Phase>,
    settings: EscortSettings,
    /// Controlled point to body centre the re-spaced fleet keeps (m).
    clearance: f64,
    bodies: Vec<Body>,
    unconfirmed: Vec<Unconfirmed>,
    /// A loss the offsets do not account for yet.
    unspaced: bool,
}

/// The plan as it started running.
pub struct Running<'a> {
    /// Its header (state running, clock started).
    pub header: PlanHeader,
    /// Its segments as published.
    pub segments: &'a [PlanSegment],
    /// Its boundary.
    pub boundary: Arc<Boundary>,
}

/// Serves the running plan until SIGINT/SIGTERM, handling lost robots; then publishes a stop.
pub fn serve(
    bus: &Bus,
    scenario: &Scenario,
    poses: &Subscriber<PoseFrame>,
    plan_pub: &PlanPublisher,
    plan: Running<'_>,
    settings: EscortSettings,
) -> Result<()> {
    let Running {
        header,
        segments,
        boundary,
    } = plan;
    let links = bus.subscriber::<LinkStatus>(Topic::Link)?;
    let retire = bus.subscriber::<RetireRequest>(Topic::Retire)?;
    let ids: Vec<u32> = header.assigned().iter().map(|a| a.robot_id).collect();
    let mut watch = Watch::new(&ids, settings.loss, scenario.arena, header.start_ns);
    let even = header.spacing() == Ok(bus::SpacingKind::Even);
    let mut escort = Escort {
        header,
        segments,
        plan_pub,
        phase: even.then(|| Phase::new(boundary.clone(), header.speed)),
        boundary,
        settings,
        clearance: 2.0 * scenario.robots.radius
            + scenario.robots.d
            + scenario.safety.tracking_allowance,
        bodies: Vec::new(),
        unconfirmed: Vec::new(),
        unspaced: false,
    };
    let (mut frames, mut statuses, mut requests) = (Vec::new(), Vec::new(), Vec::new());
    let waiter = bus::Waiter::new()?;
    let _tick = waiter.every(Duration::from_millis(50))?;
    let mut failure = None;
    let _ = waiter.run(|_| {
        let step = (|| -> Result<()> {
            let now = now_ns();
            frames.clear();
            poses.all(&mut frames)?;
            for f in &frames {
                watch.frame(f);
            }
            statuses.clear();
            links.all(&mut statuses)?;
            for l in &statuses {
                watch.link(l, now);
            }
            requests.clear();
            retire.all(&mut requests)?;
            for r in &requests {
                if watch.retire(r.robot_id) {
                    bus::say!("planner: robot {}: retire requested", r.robot_id);
                } else {
                    bus::say!(
                        "planner: retire request for robot {}, which does not escort: ignored",
                        r.robot_id
                    );
                }
            }
            if escort.header.state() == Ok(PlanState::Running) {
                escort.step(&mut watch, now)?;
            }
            // History reaches late joiners (a restarted tracker) only when the publisher acts.
            plan_pub.update_connections()?;
            Ok(())
        })();
        match step {
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                failure = Some(e);
                CallbackProgression::Stop
            }
        }
    });
    escort.header.state = PlanState::Stop.code();
    plan_pub.send(&escort.header, segments)?;
    bus::say!("planner: plan stopped");
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

impl Escort<'_> {
    fn plan_time(&self, now_ns: u64) -> f64 {
        self.boundary.t_start() + (now_ns as f64 - self.header.start_ns as f64) * 1e-9
    }

    fn publish(&self) -> Result<()> {
        self.plan_pub.send(&self.header, self.segments)?;
        Ok(())
    }

    fn stop_all(&mut self, why: &str) -> Result<()> {
        bus::say!("planner: stopping every robot: {why}");
        self.header.state = PlanState::Stop.code();
        self.publish()
    }

    fn escorting(&self) -> usize {
        self.header
            .assigned()
            .iter()
            .filter(|a| a.retired == 0)
            .count()
    }

    /// One tick of the running plan at monotonic `now`.
    fn step(&mut self, watch: &mut Watch, now: u64) -> Result<()> {
        let t = self.plan_time(now);
        for loss in watch.losses(now) {
            let Some(a) = self
                .header
                .assignments
                .iter_mut()
                .take(self.header.robot_count as usize)
                .find(|a| a.robot_id == loss.robot)
            else {
                continue;
            };
            a.retired = loss.cause.code();
            a.lost_t = t;
            bus::say!(
                "planner: robot {} lost at t = {t:.2} s: {}; stopping it",
                loss.robot,
                loss.why
            );
            self.publish()?;
            self.unconfirmed.push(Unconfirmed {
                robot: loss.robot,
                cause: loss.cause,
                lost_ns: now,
            });
            // Its body, where the camera last saw it: the others must not wait for the stop
            // to be confirmed to steer clear of it (the next one behind is a share away).
            if let Some(at) = watch.last_position(loss.robot) {
                self.bodies.push(Body {
                    robot: loss.robot,
                    at,
                });
            }
            self.unspaced = true;
            if self.settings.on_loss == OnLoss::Stop {
                return self.stop_all(&format!(
                    "robot {} lost and --on-robot-loss stop",
                    loss.robot
                ));
            }
            if self.escorting() < 2 {
                return self.stop_all(&format!(
                    "{} robot(s) left after losing robot {}: an escort needs at least 2",
                    self.escorting(),
                    loss.robot
                ));
            }
            if self.phase.is_none() {
                return self.stop_all(&format!(
                    "robot {} lost at constant speed, where every robot's place follows from \
                     eq. 5 and the others cannot re-space round its body",
                    loss.robot
                ));
            }
        }
        let confirm_ns = (self.settings.loss.confirm_timeout * 1e9) as u64;
        let mut i = 0;
        while i < self.unconfirmed.len() {
            let u = &self.unconfirmed[i];
            let robot = u.robot;
            match watch.stopped(robot, u.lost_ns) {
                Some(Stopped::At(at, how)) => {
                    bus::say!("planner: robot {robot} stopped: {how}");
                    if let Some(at) = at {
                        self.bodies.retain(|b| b.robot != robot);
                        self.bodies.push(Body { robot, at });
                    }
                    self.unconfirmed.remove(i);
                }
                Some(Stopped::Outside(how)) => {
                    bus::say!("planner: robot {robot} is gone: {how}");
                    self.bodies.retain(|b| b.robot != robot);
                    self.unconfirmed.remove(i);
                }
                None if now.saturating_sub(u.lost_ns) > confirm_ns => {
                    let moved = watch
                        .travel_since(robot, u.lost_ns)
                        .map_or("the camera does not see it".to_string(), |d| {
                            format!("the camera saw it move {d:.3} m since")
                        });
                    let why = format!(
                        "robot {robot} (lost: {}) is not confirmed stopped {} s after the loss ({moved})",
                        u.cause.word(),
                        self.settings.loss.confirm_timeout
                    );
                    return self.stop_all(&why);
                }
                None => i += 1,
            }
        }
        // One window at a time: a loss during one is re-spaced when it ends.
        let window_over = t >= self.header.respace_t0 + self.header.respace_duration;
        if !(self.unspaced && window_over) {
            return Ok(());
        }
        self.unspaced = false;
        let Some(phase) = &self.phase else {
            // Constant speed stopped everyone at the loss.
            return Ok(());
        };
        match respace::respace(
            &self.boundary,
            phase,
            &self.header,
            t,
            &self.bodies,
            self.clearance,
        ) {
            Ok(x) => {
                for &(robot, from, to) in &x.offsets {
                    if let Some(a) = self
                        .header
                        .assignments
                        .iter_mut()
                        .find(|a| a.robot_id == robot)
                    {
                        a.offset_from = from;
                        a.offset_to = to;
                    }
                }
                self.header.respace_t0 = x.t0;
                self.header.respace_duration = x.duration;
                let clear = if x.clearance.is_finite() {
                    format!(", passing stopped robots {:.3} m off", x.clearance)
                } else {
                    String::new()
                };
                bus::say!(
                    "planner: re-spacing {} robots to 1/{} of the perimeter each from t = {:.2} s over {:.2} s (largest move {:.3} of the perimeter{clear})",
                    x.offsets.len(),
                    x.offsets.len(),
                    x.t0,
                    x.duration,
                    x.largest_move
                );
                self.publish()
            }
            Err(e) => self.stop_all(&e.to_string()),
        }
    }
}
