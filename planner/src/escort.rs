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
//!
//! A lost robot that is back ([`Watch::back`]) rejoins at a largest gap when it stands within
//! reach of the boundary ([`crate::rejoin`]): its header entry escorts again from that moment,
//! and the fleet re-spaces to equal shares with it in a window of the same header. One window
//! runs at a time, and no rejoin while a loss waits for its confirmation.

use crate::loss::{BODY_DRIFT, LossSettings, Stopped, Watch};
use crate::map::Map;
use crate::rejoin::{self, Rules};
use crate::respace::{self, Body, Respacing};
use crate::scenario::Scenario;
use anyhow::Result;
use bus::{
    Bus, GuardPublisher, LinkStatus, LossCause, PlanHeader, PlanPublisher, PlanSegment, PlanState,
    PoseFrame, RetireRequest, Subscriber, Topic, now_ns,
};
use iceoryx2::prelude::*;
use region::Boundary;
use region::guard::GuardProfile;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;
use tracker::even::Phase;

/// Default of `planner run --rejoin-reach` (m): a drive of a few seconds at an e-puck's top
/// speed, on one side of the boundary (the nearest point's segment crosses it nowhere).
pub const DEFAULT_REJOIN_REACH: f64 = 0.3;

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
    /// A robot back rejoins within this of the boundary (m; 0: never).
    pub rejoin_reach: f64,
}

impl Default for EscortSettings {
    fn default() -> Self {
        EscortSettings {
            on_loss: OnLoss::Respace,
            loss: LossSettings::default(),
            rejoin_reach: DEFAULT_REJOIN_REACH,
        }
    }
}

/// A lost robot waiting for its stop to be confirmed.
struct Unconfirmed {
    robot: u32,
    cause: LossCause,
    lost_ns: u64,
}

/// The running plan's decisions, free of I/O: headers to publish go to `outbox`.
struct Escort {
    header: PlanHeader,
    outbox: Vec<PlanHeader>,
    boundary: Arc<Boundary>,
    phase: Option<Phase>,
    settings: EscortSettings,
    /// Controlled point to body centre the re-spaced fleet keeps (m).
    clearance: f64,
    bodies: Vec<Body>,
    unconfirmed: Vec<Unconfirmed>,
    /// A loss the offsets do not account for yet.
    unspaced: bool,
    /// The room, for a rejoining robot's drive.
    map: Map,
    rules: Rules,
    /// Robots back but not rejoining yet, with why (said once per reason).
    waiting: BTreeMap<u32, String>,
}

/// The plan as it started running.
pub struct Running<'a> {
    /// Its header (state running, clock started).
    pub header: PlanHeader,
    /// Its segments as published.
    pub segments: &'a [PlanSegment],
    /// Its boundary.
    pub boundary: Arc<Boundary>,
    /// Open spacing: its guard profile, by which the robots share the boundary.
    pub guard: Option<Arc<GuardProfile>>,
}

/// Serves the running plan until SIGINT/SIGTERM, handling lost robots; then publishes a stop.
pub fn serve(
    bus: &Bus,
    scenario: &Scenario,
    poses: &Subscriber<PoseFrame>,
    plan_pub: &PlanPublisher,
    guard_pub: &GuardPublisher,
    plan: Running<'_>,
    settings: EscortSettings,
) -> Result<()> {
    let Running {
        header,
        segments,
        boundary,
        guard,
    } = plan;
    let links = bus.subscriber::<LinkStatus>(Topic::Link)?;
    let retire = bus.subscriber::<RetireRequest>(Topic::Retire)?;
    let ids: Vec<u32> = header.assigned().iter().map(|a| a.robot_id).collect();
    let mut watch = Watch::new(&ids, settings.loss, scenario.arena, header.start_ns);
    let mut escort = Escort::new(header, boundary, guard, settings, scenario);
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
                if r.rejoin != 0 {
                    if watch.allow_back(r.robot_id) {
                        bus::say!("planner: robot {}: allowed back", r.robot_id);
                    } else {
                        bus::say!(
                            "planner: rejoin request for robot {}, which no operator retired: ignored",
                            r.robot_id
                        );
                    }
                } else if watch.retire(r.robot_id) {
                    bus::say!("planner: robot {}: retire requested", r.robot_id);
                } else {
                    bus::say!(
                        "planner: retire request for robot {}, which does not escort: ignored",
                        r.robot_id
                    );
                }
            }
            if escort.header.state() == Ok(PlanState::Running) {
                escort.step(&mut watch, now);
            }
            for h in escort.outbox.drain(..) {
                plan_pub.send(&h, segments)?;
            }
            // History reaches late joiners (a restarted tracker) only when the publisher acts.
            plan_pub.update_connections()?;
            guard_pub.update_connections()?;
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

impl Escort {
    fn new(
        header: PlanHeader,
        boundary: Arc<Boundary>,
        guard: Option<Arc<GuardProfile>>,
        settings: EscortSettings,
        scenario: &Scenario,
    ) -> Escort {
        // Even and open spacing keep shares of the perimeter (of the guard profile's weighted
        // length, in open spacing), which re-spacing moves.
        let phase = match header.spacing() {
            Ok(bus::SpacingKind::Even) => Some(Phase::new(boundary.clone(), header.speed)),
            Ok(bus::SpacingKind::Open) => {
                Some(Phase::guarded(boundary.clone(), header.speed, guard))
            }
            _ => None,
        };
        Escort {
            header,
            outbox: Vec::new(),
            phase,
            boundary,
            settings,
            clearance: 2.0 * scenario.robots.radius
                + scenario.robots.d
                + scenario.safety.tracking_allowance,
            bodies: Vec::new(),
            unconfirmed: Vec::new(),
            unspaced: false,
            map: Map::new(scenario),
            rules: Rules {
                reach: settings.rejoin_reach,
                radius: scenario.robots.radius,
                clearance: 2.0 * scenario.robots.radius
                    + scenario.robots.d
                    + scenario.safety.tracking_allowance,
                d: scenario.robots.d,
            },
            waiting: BTreeMap::new(),
        }
    }

    fn plan_time(&self, now_ns: u64) -> f64 {
        self.boundary.t_start() + (now_ns as f64 - self.header.start_ns as f64) * 1e-9
    }

    fn publish(&mut self) {
        self.outbox.push(self.header);
    }

    fn stop_all(&mut self, why: &str) {
        bus::say!("planner: stopping every robot: {why}");
        self.header.state = PlanState::Stop.code();
        self.publish();
    }

    fn escorting(&self) -> usize {
        self.header
            .assigned()
            .iter()
            .filter(|a| a.retired == 0)
            .count()
    }

    /// One tick of the running plan at monotonic `now`.
    fn step(&mut self, watch: &mut Watch, now: u64) {
        let t = self.plan_time(now);
        let back = watch.back(now);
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
            self.publish();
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
        // A body the fleet steers clear of must stay where it stopped. One the driver can reach
        // is held by its stop (moved by hand, it is the operator's); one it cannot may be
        // creeping on its last wheel speeds, below what the camera told from standing still.
        for b in &self.bodies {
            if self.unconfirmed.iter().any(|u| u.robot == b.robot) || watch.linked(b.robot, now) {
                continue;
            }
            if let Some(p) = watch.settled_position(b.robot)
                && (p - b.at).norm() > BODY_DRIFT
            {
                let why = format!(
                    "robot {}, stopped at ({:.3}, {:.3}) m with no link to stop it again, has moved {:.3} m since",
                    b.robot,
                    b.at.x,
                    b.at.y,
                    (p - b.at).norm()
                );
                return self.stop_all(&why);
            }
        }
        // One window at a time: a loss during one is re-spaced when it ends.
        let window_over = t >= self.header.respace_t0 + self.header.respace_duration;
        if !window_over || self.phase.is_none() {
            // Constant speed stopped everyone at the loss.
            return;
        }
        if self.unspaced {
            self.unspaced = false;
            self.respace(t, None);
            return;
        }
        if self.unconfirmed.is_empty() && self.rules.reach > 0.0 {
            for (robot, pose) in back {
                if self.rejoin(robot, &pose, t) {
                    watch.rejoined(robot);
                    return;
                }
            }
        }
    }

    /// Re-spaces the escorting robots (and `joining`, its offset) to equal shares, or stops
    /// everyone when they cannot; false when it did not re-space.
    fn respace(&mut self, t: f64, joining: Option<(u32, f64)>) -> bool {
        let phase = self.phase.as_ref().expect("even spacing");
        let bodies: Vec<Body> = self
            .bodies
            .iter()
            .filter(|b| joining.is_none_or(|j| j.0 != b.robot))
            .copied()
            .collect();
        match respace::respace(
            &self.boundary,
            phase,
            &self.header,
            t,
            &bodies,
            self.clearance,
            joining,
        ) {
            Ok(x) => {
                if let Some((robot, _)) = joining
                    && let Some(a) = self
                        .header
                        .assignments
                        .iter_mut()
                        .find(|a| a.robot_id == robot)
                {
                    a.retired = 0;
                    a.rejoined_t = t;
                    bus::say!(
                        "planner: robot {robot} is back and rejoins at t = {t:.2} s at a largest gap"
                    );
                }
                self.apply(&x);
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
                self.publish();
                true
            }
            // A robot that cannot rejoin stays out: the escort goes on as it was.
            Err(e) if joining.is_some() => {
                self.wait(joining.expect("joining").0, e.to_string());
                false
            }
            Err(e) => {
                self.stop_all(&e.to_string());
                false
            }
        }
    }

    /// Robot `robot`, back at `pose`, rejoins when it can; true when it did.
    fn rejoin(&mut self, robot: u32, pose: &bus::RobotPose, t: f64) -> bool {
        let phase = self.phase.as_ref().expect("even spacing");
        let t0 = respace::window_start(&self.boundary, t);
        let offset = match rejoin::slot(
            &self.boundary,
            phase,
            &self.header,
            &self.map,
            t0,
            pose,
            self.rules,
        ) {
            Ok(o) => o,
            Err(why) => {
                self.wait(robot, why.to_string());
                return false;
            }
        };
        if !self.respace(t, Some((robot, offset))) {
            return false;
        }
        self.bodies.retain(|b| b.robot != robot);
        self.waiting.remove(&robot);
        true
    }

    /// Says once why robot `robot`, back, does not rejoin yet.
    fn wait(&mut self, robot: u32, why: String) {
        // The numbers change every tick: the reason is its words before them.
        let kind: String = why.chars().take_while(|c| !c.is_ascii_digit()).collect();
        if self.waiting.get(&robot) != Some(&kind) {
            bus::say!("planner: robot {robot} is back but waits to rejoin: {why}");
            self.waiting.insert(robot, kind);
        }
    }

    fn apply(&mut self, x: &Respacing) {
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
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::{Assignment, LinkState, RobotPose, SpacingKind};
    use nalgebra::Vector2;
    use region::{Segment, ShapeModel};
    use std::path::Path;
    use tracker::even::{EvenTrajectory, Offset};

    const S: u64 = 1_000_000_000;
    /// Plan time 0 on the monotonic clock.
    const START: u64 = 10 * S;

    fn scenario() -> Scenario {
        Scenario::parse(
            r#"
[arena]
max = [3.0, 2.0]
[shape]
model = "ellipse"
bounds = { a = [0.1, 0.5], b = [0.1, 0.5] }
[start]
q = [0.3, 0.3, 0.6, 1.0]
[goal]
center = [2.0, 1.0]
tolerance = 0.05
[dynamics]
u_max = [0.1, 0.1, 0.1, 0.1]
v_max = [0.1, 0.1, 0.1, 0.1]
[robots]
count = 4
speed = 0.06
"#,
            Path::new("escort.toml"),
        )
        .unwrap()
    }

    /// A circle of radius 0.3 m drifting along +x at 2 cm/s for 40 s, N robots at i/N.
    fn plan(n: usize, spacing: SpacingKind) -> (PlanHeader, Arc<Boundary>) {
        let boundary = Arc::new(
            Boundary::new(
                ShapeModel::Ellipse,
                vec![Segment {
                    t0: 0.0,
                    duration: 40.0,
                    q: [0.3, 0.3, 0.6, 1.0],
                    qd: [0.0, 0.0, 0.02, 0.0],
                    u: [0.0; 4],
                }],
            )
            .unwrap(),
        );
        let mut h = PlanHeader {
            plan_id: 1,
            start_ns: START,
            state: PlanState::Running.code(),
            speed: 0.06,
            k: 2.0,
            d: 0.02,
            top_speed: 0.1288,
            wheel_base: 0.053,
            spacing: spacing.code(),
            robot_count: n as u32,
            ..Default::default()
        };
        for i in 0..n {
            let o = i as f64 / n as f64;
            h.assignments[i] = Assignment {
                robot_id: i as u32,
                offset_from: o,
                offset_to: o,
                ..Default::default()
            };
        }
        (h, boundary)
    }

    /// How robot 1 is lost at plan time 5 s.
    #[derive(Clone, Copy, PartialEq)]
    enum Fault {
        /// Wheels stop, radio dead.
        PowerOff,
        /// Radio dead, wheels turning on.
        LinkDown,
        /// Wheels stop, radio dead for 3 s; then it answers again, standing where it stopped.
        Reboot,
        /// Radio dead, the wheels creeping on at 4 mm/s: slower than the camera tells from
        /// standing still over a second.
        Creep,
    }

    /// Runs the escort for `seconds` with robots on their even-spacing places (robot 1 lost
    /// as `fault` says at 5 s), ticking every 50 ms; every header it published, in order.
    fn run(
        n: usize,
        spacing: SpacingKind,
        settings: EscortSettings,
        fault: Fault,
        seconds: f64,
    ) -> Vec<PlanHeader> {
        let sc = scenario();
        let (header, boundary) = plan(n, spacing);
        let phase = Arc::new(Phase::new(boundary.clone(), header.speed));
        let ids: Vec<u32> = (0..n as u32).collect();
        let mut watch = Watch::new(&ids, settings.loss, sc.arena, START);
        let mut escort = Escort::new(header, boundary, None, settings, &sc);
        let mut published = Vec::new();
        let mut frozen: Option<Vector2<f64>> = None;
        let steps = (seconds / 0.05) as u64;
        for k in 0..steps {
            let now = START + k * S / 20;
            let t = k as f64 * 0.05;
            // The robots where the latest header puts them.
            let h = escort.header;
            let mut f = PoseFrame {
                sequence: k,
                capture_ns: now,
                count: n as u32,
                ..Default::default()
            };
            for (i, a) in h.assigned().iter().enumerate() {
                let traj = EvenTrajectory::new(
                    phase.clone(),
                    Offset {
                        from: a.offset_from,
                        to: a.offset_to,
                        t0: h.respace_t0,
                        duration: h.respace_duration,
                    },
                );
                let mut p = traj.sample(t).position;
                let failed = a.robot_id == 1 && t >= 5.0;
                let back = fault == Fault::Reboot && t >= 8.0;
                let lost = failed && !back;
                // Stopped until it escorts again (a robot back stands still until it rejoins).
                let standing = match fault {
                    Fault::PowerOff | Fault::Creep => failed,
                    Fault::Reboot => failed && (a.retired != 0 || a.rejoined_t == 0.0),
                    Fault::LinkDown => false,
                };
                if standing {
                    p = *frozen.get_or_insert(p);
                    if fault == Fault::Creep {
                        p.x += 0.004 * (t - 5.0);
                    }
                }
                f.robots[i] = RobotPose {
                    id: a.robot_id,
                    visible: 1,
                    x: p.x,
                    y: p.y,
                    quality: 1.0,
                    ..Default::default()
                };
                if !lost {
                    let wheels = if standing { 0 } else { 300 };
                    let status = LinkStatus {
                        robot_id: a.robot_id,
                        state: LinkState::Active.code(),
                        left: wheels,
                        right: wheels,
                        wire_write_ns: now,
                        ..Default::default()
                    };
                    watch.link(&status, now);
                }
            }
            watch.frame(&f);
            if escort.header.state() == Ok(PlanState::Running) {
                escort.step(&mut watch, now);
            }
            published.append(&mut escort.outbox);
        }
        published
    }

    /// A robot that powers off: retired at once, the others re-spaced to thirds in order
    /// (nobody speeding up), its stop confirmed by the camera, the escort running on.
    #[test]
    fn a_robot_that_powers_off_is_retired_and_the_others_respace() {
        let out = run(
            4,
            SpacingKind::Even,
            EscortSettings::default(),
            Fault::PowerOff,
            15.0,
        );
        let last = out.last().unwrap();
        assert_eq!(last.state(), Ok(PlanState::Running), "{out:?}");
        let lost = last.assigned()[1];
        assert_eq!(lost.cause(), Ok(LossCause::Link));
        // Link down at 5 s, lost a second later (the timeout), within a tick.
        assert!((lost.lost_t - 6.0).abs() <= 0.06, "{}", lost.lost_t);
        assert!(last.respace_duration > 0.0);
        assert!((last.respace_t0 - lost.lost_t - respace::RESPACE_LEAD).abs() < 1e-9);
        let to: Vec<f64> = [0, 2, 3]
            .iter()
            .map(|&i| last.assignments[i].offset_to)
            .collect();
        for w in to.windows(2) {
            assert!((w[1] - w[0] - 1.0 / 3.0).abs() < 1e-12, "{to:?}");
        }
        for &i in &[0usize, 2, 3] {
            let a = last.assignments[i];
            assert!(a.offset_to <= a.offset_from + 1e-12);
        }
        // Retired first (its tracker stops it), the window in the same tick's second header.
        assert_eq!(out[0].assignments[1].retired, LossCause::Link.code());
        assert_eq!(out.len(), 2, "{out:?}");
    }

    /// The radio dies while the wheels turn: not confirmed stopped 3 s after the loss, so
    /// everyone stops.
    #[test]
    fn a_robot_still_moving_after_its_link_died_stops_everyone() {
        let out = run(
            4,
            SpacingKind::Even,
            EscortSettings::default(),
            Fault::LinkDown,
            12.0,
        );
        let last = out.last().unwrap();
        assert_eq!(last.state(), Ok(PlanState::Stop));
        // 5 s fault + 1 s loss timeout + 3 s confirmation.
        let stops = out
            .iter()
            .filter(|h| h.state() == Ok(PlanState::Stop))
            .count();
        assert_eq!(stops, 1);
    }

    /// A lost robot creeping at 4 mm/s passes for standing still and the others re-space round
    /// it; once it is 2 cm from where it stopped (5 s after the fault), everyone stops.
    #[test]
    fn a_lost_robot_creeping_away_from_its_stop_stops_everyone() {
        let out = run(
            4,
            SpacingKind::Even,
            EscortSettings::default(),
            Fault::Creep,
            15.0,
        );
        let stop = out
            .iter()
            .position(|h| h.state() == Ok(PlanState::Stop))
            .expect("everyone stopped");
        // Re-spaced first: the camera took it for standing still.
        assert!(
            out[..stop].iter().any(|h| h.respace_duration > 0.0),
            "{out:?}"
        );
        assert_eq!(out.len(), stop + 1);
        // The same robot standing still (powered off) runs on.
        let still = run(
            4,
            SpacingKind::Even,
            EscortSettings::default(),
            Fault::PowerOff,
            15.0,
        );
        assert_eq!(still.last().unwrap().state(), Ok(PlanState::Running));
    }

    /// Two robots losing one, a plan at constant speed, and `--on-robot-loss stop`: the loss
    /// stops everyone at once.
    #[test]
    fn no_escort_goes_on_with_one_robot_at_constant_speed_or_when_told_to_stop() {
        let stop_at_once = |out: Vec<PlanHeader>| {
            let last = out.last().unwrap();
            assert_eq!(last.state(), Ok(PlanState::Stop));
            assert_eq!(last.respace_duration, 0.0);
            assert!((last.assignments[1].lost_t - 6.0).abs() <= 0.06);
        };
        stop_at_once(run(
            2,
            SpacingKind::Even,
            EscortSettings::default(),
            Fault::PowerOff,
            8.0,
        ));
        stop_at_once(run(
            4,
            SpacingKind::ConstantSpeed,
            EscortSettings::default(),
            Fault::PowerOff,
            8.0,
        ));
        let told = EscortSettings {
            on_loss: OnLoss::Stop,
            ..EscortSettings::default()
        };
        stop_at_once(run(4, SpacingKind::Even, told, Fault::PowerOff, 8.0));
    }

    /// A robot that reboots: lost on its link, confirmed stopped by the camera, back 3 s later;
    /// once the boundary beside it is in the middle of a gap it rejoins, and the four re-space
    /// to quarters in order, nobody speeding up.
    #[test]
    fn a_robot_back_from_a_reboot_rejoins_and_the_fleet_makes_room() {
        let out = run(
            4,
            SpacingKind::Even,
            EscortSettings::default(),
            Fault::Reboot,
            40.0,
        );
        let last = out.last().unwrap();
        assert_eq!(last.state(), Ok(PlanState::Running), "{out:?}");
        let one = last.assignments[1];
        assert_eq!(one.retired, 0, "{out:?}");
        assert!(one.rejoined(), "{one:?}");
        // Back at 8 s, healthy for 2 s, and not before the first window is over.
        let first = out.iter().find(|h| h.respace_duration > 0.0).unwrap();
        assert!(one.rejoined_t >= (first.respace_t0 + first.respace_duration).max(10.0) - 1e-9);
        assert!((last.respace_t0 - one.rejoined_t - respace::RESPACE_LEAD).abs() < 1e-9);
        let mut to: Vec<f64> = last.assigned().iter().map(|a| a.offset_to).collect();
        to.sort_by(f64::total_cmp);
        for w in to.windows(2) {
            assert!((w[1] - w[0] - 0.25).abs() < 1e-12, "{to:?}");
        }
        for a in last.assigned() {
            assert!(a.offset_to <= a.offset_from + 1e-12, "{a:?}");
        }
        // Lost once, back once.
        assert_eq!(
            out.iter()
                .filter(|h| h.respace_duration > 0.0)
                .map(|h| h.respace_t0.to_bits())
                .collect::<std::collections::BTreeSet<_>>()
                .len(),
            2
        );
    }
}
