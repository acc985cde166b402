//! Supervision: the lab records every channel (into `run.mcap` and through the analysis as the
//! run goes; the messages are not kept), watches the safety limits, prints the phase and progress, and
//! ends the run when the plan and the patrol are done, at `--duration`, on a signal or when a
//! process dies — stopping the robots itself at once when the driver is the one that died.

use super::{RunSettings, shutdown};
use crate::launch::Launcher;
use crate::mcap_file::Written;
use crate::record::{Recorder, Recording};
use crate::verdict::{Limits, Watch};
use anyhow::Result;
use bus::{Bus, PlanState, now_ns};
use iceoryx2::prelude::*;
use planner::scenario::Scenario;
use std::path::Path;
use std::time::{Duration, Instant};

/// What a supervised run leaves for the report.
pub(super) struct Supervised {
    /// The plan and what was seen of the messages.
    pub rec: Recording,
    /// The analysis, still holding the last batches.
    pub analysis: super::stream::Analysis,
    /// The phase the run ended in.
    pub phase: String,
    /// Why it ended.
    pub ending: String,
    /// Whether it ended as planned (plan done, `--duration`, the replay finished).
    pub ok: bool,
    /// The safety watch, to judge the run.
    pub watch: Watch,
    /// The recording's figures, or why it could not be finished.
    pub written: Result<Written>,
    /// Across hosts: the network stalls the bridges said during the run.
    pub network_stalls: Option<u64>,
}

/// Supervises the launched processes until the run ends, then stops them in order and
/// finishes the recording.
pub(super) fn supervise(
    settings: &RunSettings,
    sc: &Scenario,
    dir: &Path,
    limits: Limits,
    launcher: &mut Launcher,
    driven_fleet: Option<&shutdown::Driven>,
    stopped_directly: &mut bool,
) -> Result<Supervised> {
    let n = sc.robots.count;
    let bus = Bus::new(&settings.namespace, "lab")?;
    let recorder = Recorder::new(&bus, n as u32)?;
    let mut rec = Recording::default();
    // Written as the run goes (a chunk at least every second), so a killed lab leaves it.
    let mut live = crate::mcap_file::Live::create(&dir.join("run.mcap"))?.with_view(
        sc,
        n as u32,
        settings.view_rate,
    );
    let waiter = bus::Waiter::new()?;
    let mut guards = vec![
        waiter.on_event(recorder.tap().poses.listener())?,
        waiter.on_event(recorder.tap().plan.listener())?,
        waiter.on_event(recorder.tap().links.listener())?,
    ];
    for c in &recorder.tap().commands {
        guards.push(waiter.on_event(c.listener())?);
    }
    let tick = waiter.every(Duration::from_millis(100))?;
    let started = Instant::now();
    let facts = crate::verdict::RunFacts {
        replay: settings.replay.is_some(),
        fleet: settings.fleet.clone(),
        loss_timeout: settings.loss_timeout,
    };
    let mut watch = crate::verdict::Watch::new(n, dir, limits, &facts);
    let mut analysis = super::stream::Analysis::new(sc, &watch);
    let mut last_print = Instant::now();
    let mut ending = String::from("interrupted");
    let mut ok = false;
    let mut failure: Option<anyhow::Error> = None;
    let mut losses = Losses::default();
    let result = waiter.run(|_| {
        match live.take(&recorder, &mut rec) {
            Ok(batch) => analysis.push(batch, &rec),
            Err(e) => {
                failure = Some(e);
                return CallbackProgression::Stop;
            }
        }
        watch.observe(&rec);
        if let Some((name, status)) = launcher.poll() {
            watch.died(&name, status);
            if settings.replay.is_some() && name == "camera_bridge" && status.success() {
                ending = "the replay finished".into();
                ok = true;
            } else {
                ending = format!("{name} exited unexpectedly ({status})");
            }
            if name == "robot_driver" {
                // Its robots keep their last speeds: stop them before anything else.
                if let Some(f) = driven_fleet {
                    shutdown::stop_directly(f);
                    *stopped_directly = true;
                }
            }
            // Its own account of why (after the robots are safe), not only in its log file.
            if !ok && let Some(tail) = launcher.log_tail(&name, 8) {
                eprintln!("lab: the end of {name}'s log:\n{tail}");
            }
            return CallbackProgression::Stop;
        }
        if let Some((h, _)) = &rec.plan {
            losses.tell(h);
            // The planner stopped everyone (a loss it could not re-space): its reason is in its
            // log; the run ends, failed.
            if h.state() == Ok(PlanState::Stop)
                && let Some(why) = launcher.log_tail("planner", 20).and_then(|t| {
                    t.lines().rev().find_map(|l| {
                        l.split_once("stopping every robot: ")
                            .map(|x| x.1.to_string())
                    })
                })
            {
                ending = format!("the planner stopped every robot: {why}");
                watch.escort_stopped(why);
                return CallbackProgression::Stop;
            }
        }
        let (ph, progress) = phase(&rec);
        if last_print.elapsed() > Duration::from_secs(1) {
            last_print = Instant::now();
            match progress {
                Some((t, total)) => eprintln!(
                    "lab: [{ph}] plan time {t:.1} / {total:.1} s, {} frames{}",
                    rec.frames,
                    watch.note(&rec)
                ),
                None => eprintln!(
                    "lab: [{ph}] {:.0} s, {} frames{}",
                    started.elapsed().as_secs_f64(),
                    rec.frames,
                    watch.note(&rec)
                ),
            }
        }
        if progress.is_some_and(|(t, total)| t >= total + settings.patrol) {
            ending = format!("completed the plan and {} s of patrolling", settings.patrol);
            ok = true;
            return CallbackProgression::Stop;
        }
        if settings
            .duration
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d)
        {
            ending = format!(
                "reached --duration {} s",
                settings.duration.unwrap_or_default()
            );
            ok = true;
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    if let Ok(iceoryx2::waitset::WaitSetRunResult::TerminationRequest) = result {
        ending = "stopped by the operator (signal)".into();
    }
    let (ph, _) = phase(&rec);
    watch.stopping();
    // From here the robots are stopped by decision: their deceleration is not judged against
    // trajectories that go on (the distance checks still see every frame).
    rec.stopped_ns.get_or_insert(watch.stop_ns());
    eprintln!("lab: {ending}; stopping the robots and shutting down");
    // Across hosts the count of network stalls waits a deadline: the recording goes on meanwhile
    // (the subscribers keep only a few samples).
    let mut drained: Result<()> = Ok(());
    let network_stalls = match &settings.hosts {
        Some(file) => {
            let deadline_ms = crate::hosts::Hosts::load(file)?.deadline_ms;
            let mut drain = || {
                if drained.is_ok() {
                    drained = live
                        .take(&recorder, &mut rec)
                        .map(|batch| analysis.push(batch, &rec));
                }
            };
            Some(shutdown::stop_command_sources_across_hosts(
                launcher,
                deadline_ms,
                dir,
                &mut drain,
            ))
        }
        None => {
            shutdown::stop_command_sources(launcher);
            None
        }
    };
    // The last commands and link statuses are still on their way.
    std::thread::sleep(Duration::from_millis(100));
    let written = match drained.and_then(|()| live.take(&recorder, &mut rec)) {
        Ok(batch) => {
            analysis.push(batch, &rec);
            live.finish()
        }
        Err(e) => Err(e),
    };
    launcher.stop(&[], Duration::from_secs(3));
    drop(tick);
    drop(guards);
    drop(waiter);
    drop(recorder);
    drop(bus);
    if let Some(e) = failure {
        return Err(e);
    }
    Ok(Supervised {
        rec,
        analysis,
        phase: ph,
        ending,
        ok,
        watch,
        written,
        network_stalls,
    })
}

fn phase(rec: &Recording) -> (String, Option<(f64, f64)>) {
    let Some((h, segs)) = &rec.plan else {
        return ("planning".into(), None);
    };
    let Ok(b) = region::wire::from_wire(h.model, h.area, segs) else {
        return ("planning".into(), None);
    };
    match h.state() {
        Ok(PlanState::Armed) => ("gathering".into(), None),
        // The trackers stop on a state they do not know.
        Ok(PlanState::Stop) | Err(_) => ("stopped".into(), None),
        Ok(PlanState::Running) => {
            let t = b.t_start() + (now_ns() as f64 - h.start_ns as f64) * 1e-9;
            let phase = if t < b.t_start() {
                "starting"
            } else if t <= b.t_end() {
                "escorting"
            } else {
                "patrolling"
            };
            (
                phase.into(),
                Some((t - b.t_start(), b.t_end() - b.t_start())),
            )
        }
    }
}

/// What the lab has said about lost robots, so each loss and window is said once.
#[derive(Default)]
struct Losses {
    lost: Vec<u32>,
    windows: Vec<(u64, u64)>,
}

impl Losses {
    /// Says what is new in plan header `h`.
    fn tell(&mut self, h: &bus::PlanHeader) {
        for a in h.assigned() {
            if a.retired == 0 && self.lost.contains(&a.robot_id) {
                self.lost.retain(|&r| r != a.robot_id);
                eprintln!(
                    "lab: robot {} is back and rejoins the escort at plan time {:.1} s",
                    a.robot_id, a.rejoined_t
                );
            }
            if a.retired != 0 && !self.lost.contains(&a.robot_id) {
                self.lost.push(a.robot_id);
                eprintln!(
                    "lab: robot {} lost ({}) at plan time {:.1} s; it is stopped, the planner decides what follows",
                    a.robot_id,
                    a.cause().map_or("unknown cause", bus::LossCause::word),
                    a.lost_t
                );
            }
        }
        let window = (h.respace_t0.to_bits(), h.respace_duration.to_bits());
        if h.respace_duration > 0.0 && !self.windows.contains(&window) {
            self.windows.push(window);
            let left = h.assigned().iter().filter(|a| a.retired == 0).count();
            eprintln!(
                "lab: the {left} robots escorting re-space to 1/{left} of the boundary each, from plan time {:.1} s over {:.1} s",
                h.respace_t0, h.respace_duration
            );
        }
    }
}
