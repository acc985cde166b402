//! `tracker run`: the per-robot process on the bus.

use crate::control::EPUCK;
use crate::desired::{self, Desired};
use crate::follow::{Follower, MAX_POSE_AGE};
use crate::spacing;
use anyhow::{Result, anyhow, bail};
use bus::rt::Realtime;
use bus::{Assignment, Bus, PlanHeader, PlanSegment, PoseFrame, Topic, WheelCommand, now_ns};
use iceoryx2::prelude::*;
use region::Boundary;
use region::guard::GuardProfile;
use std::sync::{Arc, mpsc};
use std::time::Duration;

/// Runs robot `robot`'s tracker until SIGINT/SIGTERM, sharing the boundary as each plan says,
/// with the real-time setup `rt`.
pub fn run(robot: u32, namespace: &str, rt: &Realtime) -> Result<()> {
    let bus = Bus::new(namespace, &format!("tracker-{robot}"))?;
    let poses = bus.subscriber::<PoseFrame>(Topic::Poses)?;
    let plans = bus.plan_subscriber()?;
    let guards = bus.guard_subscriber()?;
    let commands = bus.publisher::<WheelCommand>(Topic::Command(robot))?;
    rt.setup(&format!("tracker {robot}"))?;
    let mut follower = Follower::new(robot, EPUCK);
    let mut sequence = 0u64;
    let mut last_frame: Option<PoseFrame> = None;

    let waiter = bus::Waiter::new()?;
    // No pose for MAX_POSE_AGE: the deadline fires and the robot is told to hold.
    let pose_guard =
        waiter.on_event_or_after(poses.listener(), Duration::from_secs_f64(MAX_POSE_AGE))?;
    let plan_guard = waiter.on_event(plans.listener())?;
    let guard_event = waiter.on_event(guards.listener())?;
    let mut failure: Option<anyhow::Error> = None;
    let mut pending: Option<Pending> = None;
    // The newest guard profile (open spacing), with its plan id.
    let mut guard: Option<(u64, Arc<GuardProfile>)> = None;
    // A new open-spacing plan whose guard profile has not come yet (the robot holds).
    let mut awaiting: Option<(PlanHeader, Vec<PlanSegment>)> = None;
    let mut bad_guards = 0u64;
    let mut send =
        |follower: &mut Follower, frame: Option<&PoseFrame>, received: u64| -> Result<()> {
            sequence += 1;
            commands.send(follower.answer(sequence, frame, received, now_ns))?;
            Ok(())
        };
    bus::say!("tracker {robot}: waiting for a plan (namespace {namespace})");
    let result = waiter.run(|id| {
        let received = now_ns();
        let step = (|| -> Result<()> {
            if id.has_event_from(&guard_event)
                && let Some((h, values)) = guards.latest()?
            {
                match region::wire::guard_from_wire(&h, &values) {
                    Ok(p) => guard = Some((h.plan_id, Arc::new(p))),
                    Err(e) => {
                        // Counted and said; an open plan waiting for it keeps the robot held.
                        bad_guards += 1;
                        bus::say!(
                            "tracker {robot}: guard profile for plan {} refused ({bad_guards} so far): {e}",
                            h.plan_id
                        );
                    }
                }
            }
            let plan = if id.has_event_from(&plan_guard) {
                plans.latest()?
            } else {
                None
            };
            if let Some((header, _)) = &plan
                && let Err(e) = header.state()
            {
                // Followed as a stop (Follower::command), and said once per header received.
                bus::say!(
                    "tracker {robot}: plan {}: {e}; stopping the robot",
                    header.plan_id
                );
            }
            if let Some((header, segments)) = plan {
                match &mut pending {
                    // The plan being computed, newer header (state, start stamp): kept for it.
                    Some(p) if p.header.plan_id == header.plan_id => p.header = header,
                    _ if follower.update_header(header) => {}
                    _ => match &mut awaiting {
                        Some((h, _)) if h.plan_id == header.plan_id => *h = header,
                        _ => {
                            // A new plan: held until it can be followed.
                            follower.clear_plan();
                            pending = None;
                            awaiting = Some((header, segments));
                        }
                    },
                }
            }
            if let Some((header, _)) = &awaiting {
                let open = header.spacing() == Ok(bus::SpacingKind::Open);
                let profile = guard
                    .as_ref()
                    .filter(|(id, _)| *id == header.plan_id)
                    .map(|(_, p)| p.clone());
                if !open || profile.is_some() {
                    let (header, segments) = awaiting.take().expect("checked above");
                    // Its trajectory is computed on a thread of its own (~0.1 s in even
                    // spacing, four trackers sharing the CPUs), while this loop keeps answering
                    // every frame — with a hold until it is ready — so the driver never sees
                    // the tracker fall silent.
                    pending = Some(Pending::start(robot, header, segments, profile)?);
                }
            }
            if let Some(p) = &pending
                && let Some(done) = p.poll()?
            {
                let header = p.header;
                pending = None;
                bus::say!(
                    "tracker {robot}: plan {} ({} segments, {} spacing), start s0 = {:.4}",
                    header.plan_id,
                    done.boundary().segments().len(),
                    match header.spacing() {
                        Ok(bus::SpacingKind::Even) => "even",
                        Ok(bus::SpacingKind::Open) => "open",
                        _ => "constant-speed",
                    },
                    done.s0()
                );
                follower.set_plan(header, done);
                // A header that came meanwhile may carry a re-spacing window.
                follower.update_header(header);
            }
            if id.has_event_from(&pose_guard) {
                if let Some(frame) = poses.latest()? {
                    last_frame = Some(frame);
                }
                send(&mut follower, last_frame.as_ref(), received)?;
            } else if id.has_missed_deadline(&pose_guard) {
                send(&mut follower, last_frame.as_ref(), received)?;
            }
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
    // Leaving, for whatever reason: the last word to the driver is a stop.
    sequence += 1;
    let _ = commands.send(follower.farewell(sequence, now_ns()));
    if let Some(e) = failure {
        return Err(e);
    }
    result?;
    bus::say!("tracker {robot}: stopped");
    Ok(())
}

/// A plan whose trajectory is being computed, with the newest header received for it.
struct Pending {
    header: PlanHeader,
    result: mpsc::Receiver<Result<Desired>>,
}

impl Pending {
    fn start(
        robot: u32,
        header: PlanHeader,
        segments: Vec<PlanSegment>,
        guard: Option<Arc<GuardProfile>>,
    ) -> Result<Pending> {
        let boundary = region::wire::from_wire(header.model, header.area, &segments)
            .map_err(|e| anyhow!("plan {}: {e}", header.plan_id))?;
        let assignment = *header
            .assigned()
            .iter()
            .find(|a| a.robot_id == robot)
            .ok_or_else(|| {
                anyhow!(
                    "plan {} has no start point for robot {robot}",
                    header.plan_id
                )
            })?;
        let (tx, result) = mpsc::channel();
        std::thread::Builder::new()
            .name(format!("trajectory-{robot}"))
            .spawn(move || {
                // Behind the hot path: the thread would inherit the tracker's (real-time)
                // priority, and four trackers computing at once would starve the camera.
                bus::rt::into_background();
                let _ = tx.send(trajectory_for(
                    Arc::new(boundary),
                    &header,
                    &assignment,
                    guard.as_ref(),
                ));
            })?;
        Ok(Pending { header, result })
    }

    /// The trajectory once computed; an error if it could not be.
    fn poll(&self) -> Result<Option<Desired>> {
        match self.result.try_recv() {
            Ok(r) => r.map(Some),
            Err(mpsc::TryRecvError::Empty) => Ok(None),
            Err(mpsc::TryRecvError::Disconnected) => Err(anyhow!(
                "plan {}: the trajectory thread died",
                self.header.plan_id
            )),
        }
    }
}

/// This robot's trajectory under the plan's way of sharing the boundary (`guard`: its guard
/// profile, open spacing). In even and open spacing it is checked against the robots' top speed
/// (the planner bounds it; a plan made for constant speed or for faster robots is refused here,
/// with the robot, the time and the speed).
fn trajectory_for(
    boundary: Arc<Boundary>,
    header: &PlanHeader,
    assignment: &Assignment,
    guard: Option<&Arc<GuardProfile>>,
) -> Result<Desired> {
    let phase = desired::fleet_phase(&boundary, header, guard);
    let desired = Desired::new(&boundary, header, assignment, phase.as_ref())
        .map_err(|e| anyhow!("plan {}: {e}", header.plan_id))?;
    if let Desired::Even(e) = &desired {
        let (speed, t) = e.fastest(spacing::SPEED_CHECK_DT);
        // The planner keeps (1 − ε) × top speed; the sampling here may land a little off its
        // peak, never above the top speed itself.
        if speed > header.top_speed {
            bail!(
                "plan {}: {} spacing needs robot {} to move at {speed:.4} m/s at t = {t:.3} s, above the robots' top speed {:.4} m/s",
                header.plan_id,
                if phase.as_ref().is_some_and(|p| p.guard().is_some()) {
                    "open"
                } else {
                    "even"
                },
                assignment.robot_id,
                header.top_speed
            );
        }
    }
    Ok(desired)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::drifting_ellipse;
    use crate::spacing::SpacingMode;
    use crate::trajectory::Trajectory;
    use bus::SpacingKind;

    /// Each tracker, alone, builds the even-spacing trajectory of its own share of the perimeter:
    /// together they are the fleet's, at equal arc length at every time.
    #[test]
    fn each_tracker_takes_the_fleet_trajectory_of_its_share() {
        let b = drifting_ellipse();
        let n = 4;
        let starts = spacing::equal_arc_starts(&b, n, 0.0);
        let mut header = PlanHeader {
            speed: 0.1,
            top_speed: 0.2,
            spacing: SpacingKind::Even.code(),
            robot_count: n as u32,
            ..Default::default()
        };
        // Robots assigned out of order, as the bottleneck assignment may.
        for (k, robot) in [2u32, 0, 3, 1].into_iter().enumerate() {
            header.assignments[k] = Assignment {
                robot_id: robot,
                s0: starts[k],
                offset_from: k as f64 / n as f64,
                offset_to: k as f64 / n as f64,
                ..Default::default()
            };
        }
        let mode = SpacingMode::EvenSpacing {
            min_speed: 0.0,
            max_speed: 0.2,
        };
        let fleet = spacing::fleet(b.clone(), n, 0.1, mode).unwrap();
        for k in 0..n {
            let own = trajectory_for(b.clone(), &header, &header.assignments[k], None).unwrap();
            assert!((own.s0() - starts[k]).abs() < 1e-9);
            for t in [b.t_start(), 3.0, 7.5, b.t_end() + 5.0] {
                assert_eq!(own.sample(t), fleet[k].sample(t), "slot {k} at t = {t}");
            }
        }
        // Robots slower than the plan asks: refused, naming the robot.
        header.top_speed = 0.1;
        let e = trajectory_for(b.clone(), &header, &header.assignments[1], None).unwrap_err();
        assert!(e.to_string().contains("robot 0"), "{e}");
        // Constant speed: the trajectory from s0 at the plan's speed.
        header.spacing = SpacingKind::ConstantSpeed.code();
        let own = trajectory_for(b.clone(), &header, &header.assignments[1], None).unwrap();
        let expected = Trajectory::constant_speed(b.clone(), 0.1, starts[1]).unwrap();
        assert_eq!(own.sample(5.0), expected.sample(5.0));
        // Open spacing: refused without its guard profile; with it, the fleet's trajectory in
        // the profile's weighted length.
        header.spacing = SpacingKind::Open.code();
        header.top_speed = 0.3;
        let e = trajectory_for(b.clone(), &header, &header.assignments[1], None).unwrap_err();
        assert!(e.to_string().contains("guard profile"), "{e}");
        let guard = Arc::new(region::guard::GuardProfile {
            speedup: 1.5,
            t0: b.t_start(),
            dt: 1.0,
            cells: 4,
            values: vec![1.0, 0.0, 0.0, 0.0],
        });
        let mode = SpacingMode::Open {
            min_speed: 0.0,
            max_speed: 0.3,
            guard: guard.clone(),
        };
        let fleet = spacing::fleet(b.clone(), n, 0.1, mode).unwrap();
        for (k, (a, expected)) in header.assignments.iter().zip(&fleet).enumerate() {
            let own = trajectory_for(b.clone(), &header, a, Some(&guard)).unwrap();
            for t in [3.0, 7.5, b.t_end() + 5.0] {
                assert_eq!(own.sample(t), expected.sample(t), "slot {k} at t = {t}");
            }
        }
    }
}
