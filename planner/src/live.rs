//! `planner run`: the planner as a process of the pipeline. Waits until the camera sees every
//! robot, plans, assigns robots to start points on the initial boundary minimising the longest
//! walk, publishes the armed plan, waits until every robot has gathered, then starts the plan
//! clock. It stays up (the plan's history serves late-joining trackers; lost robots are handled
//! by [`crate::escort`]) until SIGINT/SIGTERM, when it publishes a stop.

use crate::assign;
use crate::planning::{self, PlanOptions};
use crate::scenario::Scenario;
use anyhow::{Result, bail};
use bus::{Assignment, Bus, MAX_ROBOTS, PlanHeader, PlanState, PoseFrame, Topic, now_ns};
use nalgebra::Vector2;
use region::arclength::ArcLength;
use region::wire;
use std::time::{Duration, Instant};

/// Offset point within this of its start point counts as gathered (m).
pub const GATHER_TOLERANCE: f64 = 0.03;
/// Lead time between "everyone gathered" and plan time t0 (s).
const START_LEAD: f64 = 0.5;

/// Settings of `planner run`.
#[derive(Debug, Clone)]
pub struct LiveSettings {
    /// How long to wait for every robot to be seen (s).
    pub see_timeout: f64,
    /// How long robots may take to gather (s).
    pub gather_timeout: f64,
    /// Where to write the search tree once planned (JSON, [`crate::plot::tree_json`]).
    pub tree: Option<std::path::PathBuf>,
    /// What happens when a robot is lost while the plan runs.
    pub escort: crate::escort::EscortSettings,
}

fn offset_point(p: &bus::RobotPose, d: f64) -> Vector2<f64> {
    Vector2::new(p.x + d * p.theta.cos(), p.y + d * p.theta.sin())
}

/// Runs the planner process.
pub fn run(scenario: &Scenario, namespace: &str, settings: LiveSettings) -> Result<()> {
    let n = scenario.robots.count;
    if n > MAX_ROBOTS {
        bail!("{n} robots: the bus carries at most {MAX_ROBOTS}");
    }
    let bus = Bus::new(namespace, "planner")?;
    let poses = bus.subscriber::<PoseFrame>(Topic::Poses)?;
    let plan_pub = bus.plan_publisher()?;
    let guard_pub = bus.guard_publisher()?;
    let ids: Vec<u32> = (0..n as u32).collect();
    let d = scenario.robots.d;

    // 1. Every robot in view.
    bus::say!("planner: waiting for the camera to see robots {ids:?}");
    let deadline = Instant::now() + Duration::from_secs_f64(settings.see_timeout);
    let frame = loop {
        if !bus.pause(Duration::from_millis(20)) {
            return Ok(());
        }
        let mut seen = Vec::new();
        poses.all(&mut seen)?;
        if let Some(f) = seen
            .into_iter()
            .find(|f| ids.iter().all(|&id| f.visible(id).is_some()))
        {
            break f;
        }
        if Instant::now() > deadline {
            bail!(
                "the camera did not see every robot ({ids:?}) within {} s",
                settings.see_timeout
            );
        }
    };

    // 2. Plan.
    bus::say!("planner: planning {}", scenario.name);
    let outcome = planning::plan(scenario, &PlanOptions::default(), &mut |p| {
        bus::say!(
            "planner: {:.1} s, {} iterations, best {:.3} m from the goal",
            p.elapsed,
            p.iterations,
            p.best_distance
        )
    })?;
    if outcome.plan.metadata.approximate {
        bail!(
            "no plan reaches the goal (the search ended by {}; the best stops {:.3} m short)",
            outcome.ending(),
            outcome.plan.metadata.goal_distance.unwrap_or(f64::NAN)
        );
    }
    if let Some(path) = &settings.tree {
        // A picture for the report, not part of the plan: failing to write it stops nothing.
        let json = crate::plot::tree_json(&scenario.shape.model, &outcome.tree);
        if let Err(e) = std::fs::write(path, json.to_string()) {
            bus::say!(
                "planner: warning: cannot write the tree to {}: {e}",
                path.display()
            );
        }
    }
    let boundary = &outcome.plan.boundary;
    bus::say!(
        "planner: plan of {} segments, {:.1} s, in {:.2} s; search ended: {}",
        boundary.segments().len(),
        boundary.t_end() - boundary.t_start(),
        outcome.planning_time,
        outcome.ending()
    );
    if let Some(g) = &outcome.guard {
        bus::say!(
            "planner: open spacing: {}",
            g.describe(scenario.robots.speed)
        );
    }

    // 3. Start points at equal arc length, robots assigned to minimise the longest walk.
    let arc = ArcLength::new(boundary, boundary.t_start());
    let s0: Vec<f64> = (0..n)
        .map(|i| arc.inverse(i as f64 * arc.length() / n as f64))
        .collect();
    let starts: Vec<Vector2<f64>> = s0
        .iter()
        .map(|&s| boundary.point(boundary.t_start(), s))
        .collect();
    let robots: Vec<Vector2<f64>> = ids
        .iter()
        .map(|&id| offset_point(frame.visible(id).expect("seen"), d))
        .collect();
    let (assignment, longest) = assign::bottleneck(&robots, &starts);
    let (model, area) = wire::model_code(boundary.model());
    let mut header = PlanHeader {
        plan_id: now_ns(),
        start_ns: 0,
        state: PlanState::Armed.code(),
        model,
        area,
        speed: scenario.robots.speed,
        k: scenario.robots.k,
        d,
        top_speed: scenario.robots.top_speed,
        wheel_base: scenario.robots.wheel_base,
        spacing: scenario.robots.spacing.kind().code(),
        robot_count: n as u32,
        ..Default::default()
    };
    for (i, &k) in assignment.iter().enumerate() {
        // Start point k is at arc length k L/N: its share of the perimeter starts at k/N.
        let offset = k as f64 / n as f64;
        header.assignments[i] = Assignment {
            robot_id: ids[i],
            retired: 0,
            s0: s0[k],
            offset_from: offset,
            offset_to: offset,
            lost_t: 0.0,
            rejoined_t: 0.0,
        };
    }
    let segments = wire::to_wire(boundary);
    // The guard profile first: a tracker holds an open-spacing plan until its profile is there.
    let guard = outcome.plan.guard.clone().map(std::sync::Arc::new);
    if let Some(g) = &guard {
        let (gh, values) = wire::guard_to_wire(g, header.plan_id);
        guard_pub.send(&gh, &values)?;
    }
    plan_pub.send(&header, &segments)?;
    bus::say!("planner: plan armed; robots gathering (longest walk {longest:.2} m)");

    // 4. Gather, then start the clock.
    let deadline = Instant::now() + Duration::from_secs_f64(settings.gather_timeout);
    let mut last = frame;
    let mut pending = Vec::new();
    let missing_of = |f: &PoseFrame| -> Vec<String> {
        assignment
            .iter()
            .enumerate()
            .filter_map(|(i, &k)| {
                match f
                    .visible(ids[i])
                    .map(|p| (offset_point(p, d) - starts[k]).norm())
                {
                    Some(x) if x <= GATHER_TOLERANCE => None,
                    Some(x) => Some(format!("robot {} is {x:.3} m away", ids[i])),
                    None => Some(format!("robot {} is not visible", ids[i])),
                }
            })
            .collect()
    };
    'gather: loop {
        if !bus.pause(Duration::from_millis(20)) {
            header.state = PlanState::Stop.code();
            plan_pub.send(&header, &segments)?;
            return Ok(());
        }
        // Every frame in order, not just the newest: the clock starts at the first frame that
        // shows everyone gathered, whatever the scheduling (a replay then starts it identically).
        pending.clear();
        poses.all(&mut pending)?;
        for f in &pending {
            last = *f;
            if missing_of(f).is_empty() {
                break 'gather;
            }
        }
        if Instant::now() > deadline {
            header.state = PlanState::Stop.code();
            plan_pub.send(&header, &segments)?;
            bail!(
                "robots did not gather within {} s: {}",
                settings.gather_timeout,
                missing_of(&last).join(", ")
            );
        }
    }
    header.state = PlanState::Running.code();
    // On the camera's clock: the plan starts a fixed lead after the frame that showed everyone
    // gathered, so a replay of the same frames starts it at the same frame.
    header.start_ns = last.capture_ns + (START_LEAD * 1e9) as u64;
    plan_pub.send(&header, &segments)?;
    bus::say!("planner: every robot gathered; plan running");

    // 5. Serve the plan until told to stop, handling lost robots.
    crate::escort::serve(
        &bus,
        scenario,
        &poses,
        &plan_pub,
        &guard_pub,
        crate::escort::Running {
            header,
            segments: &segments,
            boundary: std::sync::Arc::new(boundary.clone()),
            guard,
        },
        settings.escort,
    )
}
