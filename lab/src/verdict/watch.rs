//! Watching a run as it goes: the progress line's explanation of a stall, the processes that
//! died, and, once every process was stopped, the verdict from the checks.

use super::checks::{self, Run};
use super::tally::Tally;
use super::{Limits, Measured, Verdict, bridge_counters, drops};
use crate::launch::Launcher;
use crate::metrics::Metrics;
use crate::record::Recording;
use bus::{LinkState, StampSource, now_ns};
use planner::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use tracker::follow::MAX_POSE_AGE;

/// Watches a run for the progress line and gathers what the verdict needs beyond the recording.
pub struct Watch {
    robots: u32,
    dir: PathBuf,
    replay: bool,
    /// The limits checked.
    pub limits: Limits,
    start_ns: u64,
    stop_ns: Option<u64>,
    died: Vec<(String, ExitStatus)>,
    stamps_checked: bool,
    /// The driver's command timeout settings, once the camera's rate is to be checked against
    /// them.
    cmd_timeout: Option<robot_driver::fleet::DriverSettings>,
    rate_checked: bool,
    /// A lost robot was already failing this long before the planner declared it lost (s):
    /// the loss timeout and half a second.
    loss_lead_s: f64,
    /// The planner stopped every robot while the run went on (monotonic ns, why).
    escort_stopped: Option<(u64, String)>,
}

/// What the watch needs to know of the run it watches.
#[derive(Debug, Clone, Default)]
pub struct RunFacts {
    /// Poses come from a recording, not a camera over the simulated arena.
    pub replay: bool,
    /// The fleet file the driver runs with (None: the one `lab run` writes into the run's
    /// directory).
    pub fleet: Option<PathBuf>,
    /// The trackers' and planner's loss timeout (s).
    pub loss_timeout: f64,
}

impl Watch {
    /// Starts watching the run described by `run`, writing to `dir`, now: times in the verdict
    /// count from here.
    pub fn new(robots: usize, dir: &Path, limits: Limits, run: &RunFacts) -> Watch {
        let replay = run.replay;
        // The fleet file the driver runs with (lab run writes one for the simulation): the
        // camera's measured rate is checked against its command timeout.
        let fleet = (!replay).then(|| run.fleet.clone().unwrap_or_else(|| dir.join("fleet.toml")));
        let cmd_timeout = fleet
            .and_then(|f| robot_driver::fleet::Fleet::load(&f).ok())
            .map(|f| f.driver);
        Watch {
            robots: robots as u32,
            dir: dir.to_path_buf(),
            replay,
            limits,
            start_ns: now_ns(),
            stop_ns: None,
            died: Vec::new(),
            stamps_checked: false,
            cmd_timeout,
            rate_checked: false,
            loss_lead_s: run.loss_timeout + 0.5,
            escort_stopped: None,
        }
    }

    /// The planner stopped every robot (a loss it could not re-space, `--on-robot-loss stop`).
    pub fn escort_stopped(&mut self, why: String) {
        self.escort_stopped.get_or_insert((now_ns(), why));
    }

    pub(super) fn secs(&self, ns: u64) -> f64 {
        (ns as f64 - self.start_ns as f64) * 1e-9
    }

    /// Warns once, at the first frame, when the detector sends no capture stamps, and once 30
    /// frames have come, when the camera is too slow for the driver's command timeout (a real
    /// camera's rate is known only once it runs).
    pub fn observe(&mut self, rec: &Recording) {
        if !self.rate_checked
            && rec.frames >= 30
            && let Some(d) = self.cmd_timeout
        {
            self.rate_checked = true;
            let period_ms = rec.frame_period() * 1e3;
            // The driver's timeout at this rate: its floor, or as many intervals as it follows,
            // up to its cap.
            let timeout = (f64::from(d.cmd_timeout_intervals) * period_ms)
                .min(d.max_cmd_timeout_ms.max(d.cmd_timeout_ms) as f64)
                .max(d.cmd_timeout_ms as f64);
            // Below two periods a single late frame stops every robot; lab run's own fleets
            // get three.
            if timeout < 2.0 * period_ms {
                eprintln!(
                    "lab: warning: the camera sends a frame every {period_ms:.0} ms but the driver \
                     stops a robot after {timeout:.0} ms without a command: robots stop whenever a \
                     frame is late (stop and go); set [driver] cmd_timeout_ms = {} in the fleet file",
                    // Up to the next 10 ms, not counting the measurement's last millisecond.
                    ((crate::timing::CMD_TIMEOUT_FRAMES * period_ms - 1.0) / 10.0).ceil() * 10.0
                );
            }
        }
        if self.stamps_checked {
            return;
        }
        if let Some(f) = &rec.first_frame {
            self.stamps_checked = true;
            if f.stamp_source() == Ok(StampSource::Receive) {
                eprintln!(
                    "lab: warning: the detector sends no capture stamps; frames carry the bridge's \
                     receive time, so every pose age (the trackers' and the driver's 0.3 s checks) \
                     excludes the detector's own latency"
                );
            }
        }
    }

    /// A process exited before shutdown.
    pub fn died(&mut self, name: &str, status: ExitStatus) {
        self.died.push((name.to_string(), status));
    }

    /// Shutdown begins: what happens from now on is the shutdown's.
    pub fn stopping(&mut self) {
        self.stop_ns.get_or_insert_with(now_ns);
    }

    /// Why robots are not moving, for the progress line: "" when nothing stalls, else
    /// " — " and the reasons.
    pub fn note(&self, rec: &Recording) -> String {
        let now = now_ns();
        let age = |ns: u64| now.saturating_sub(ns) as f64 * 1e-9;
        let mut why = Vec::new();
        match &rec.last_frame {
            None => {
                if age(self.start_ns) >= 1.0 {
                    why.push(format!(
                        "no pose frame in {:.1} s{}",
                        age(self.start_ns),
                        drops(bridge_counters(&self.dir))
                    ));
                }
            }
            Some(last) if age(last.publish_ns) > MAX_POSE_AGE => why.push(format!(
                "no pose frame for {:.1} s{}",
                age(last.publish_ns),
                drops(bridge_counters(&self.dir))
            )),
            Some(last) => {
                for id in 0..self.robots {
                    let link = rec.last_link(id);
                    let driver = match link.map(|l| l.state()) {
                        Some(Ok(LinkState::StaleStop)) => ", driver holding",
                        Some(Ok(LinkState::Disconnected)) => ", link down",
                        Some(Ok(LinkState::Estopped)) => ", e-stopped",
                        Some(Ok(LinkState::Refused)) => ", driver refusing its commands",
                        Some(Err(_)) => ", link state unknown",
                        Some(Ok(LinkState::Active)) | None => "",
                    };
                    let pose_age = last.publish_ns.saturating_sub(last.capture_ns) as f64 * 1e-9;
                    if last.visible(id).is_none() {
                        let seen = rec.last_seen.get(id as usize).copied().flatten();
                        why.push(match seen {
                            Some(ns) => format!("robot {id} not seen for {:.1} s{driver}", age(ns)),
                            None => format!("robot {id} never seen{driver}"),
                        });
                    } else if pose_age > MAX_POSE_AGE {
                        why.push(format!(
                            "robot {id}: poses {:.0} ms old{driver}",
                            pose_age * 1e3
                        ));
                    } else if !driver.is_empty() {
                        why.push(format!("robot {id}{driver}"));
                    }
                }
            }
        }
        if why.is_empty() {
            String::new()
        } else {
            format!(" — {}", why.join("; "))
        }
    }

    /// What the checks and the degradations count as the run's messages stream by.
    pub fn tallies(&self, sc: &Scenario) -> (Tally, crate::degradation::Tally) {
        (
            Tally::new(
                sc,
                self.limits,
                self.robots,
                self.loss_lead_s,
                self.start_ns,
            ),
            crate::degradation::Tally::new(self.loss_lead_s, self.limits.max_tracking_error_m),
        )
    }

    /// When supervision stopped (now if it has not).
    pub fn stop_ns(&self) -> u64 {
        self.stop_ns.unwrap_or_else(now_ns)
    }

    /// Checks every limit over the run from what `tally` and `losses` counted, and fills in
    /// `m.camera_bridge`. Call after every process was stopped.
    #[allow(clippy::too_many_arguments)]
    pub fn judge(
        &self,
        m: &mut Metrics,
        sc: &Scenario,
        rec: &Recording,
        tally: &Tally,
        losses: &crate::degradation::Tally,
        launcher: &Launcher,
    ) -> Verdict {
        let stop_ns = self.stop_ns.unwrap_or_else(now_ns);
        let bridge = if self.replay {
            None
        } else {
            bridge_counters(&self.dir)
        };
        m.camera_bridge = bridge;
        let m = &*m;
        let r = Run::new(self, sc, rec, m, tally, losses, stop_ns, bridge);
        let mut v = checks::rejoin(&r);
        v.extend(checks::tracking(&r));
        let (judged_gaps, spacing) = checks::spacing(&r);
        v.extend(spacing);
        let (source, min_obstacle, min_robot, distances) = checks::distances(&r);
        v.extend(distances);
        let (longest_unseen, unseen) = checks::fresh_poses(&r);
        v.extend(unseen);
        let ((stale_total, errors_total, reconnects_total), links) = checks::links(&r);
        v.extend(links);
        v.extend(checks::processes(&r, launcher));
        v.extend(checks::network(m));
        let degradations = r
            .running
            .as_ref()
            .map(|(h, b)| crate::degradation::degradations(rec, h, b, losses))
            .unwrap_or_default();
        Verdict {
            passed: v.is_empty(),
            limits: self.limits,
            poses: source.into(),
            measured: Measured {
                max_tracking_error_m: m.max_tracking_error_m,
                min_obstacle_distance_m: min_obstacle,
                min_robot_distance_m: min_robot,
                longest_unseen_s: longest_unseen,
                stale_stops: stale_total,
                link_errors: errors_total,
                reconnects: reconnects_total,
                gaps: judged_gaps,
                revisit_ratio: m.guard.revisit_ratio,
            },
            violations: v,
            degradations,
        }
    }

    pub(super) fn robots(&self) -> u32 {
        self.robots
    }

    pub(super) fn replay(&self) -> bool {
        self.replay
    }

    pub(super) fn start_ns(&self) -> u64 {
        self.start_ns
    }

    pub(super) fn dir(&self) -> &Path {
        &self.dir
    }

    pub(super) fn died_processes(&self) -> &[(String, ExitStatus)] {
        &self.died
    }

    pub(super) fn escort_stopped_at(&self) -> Option<&(u64, String)> {
        self.escort_stopped.as_ref()
    }

    /// A lost robot was already failing this long before it was declared lost (s).
    pub fn loss_lead_s(&self) -> f64 {
        self.loss_lead_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::verdict::LimitFlags;
    use bus::{LinkState, PoseFrame, RobotPose};
    use camera_bridge::bridge::Counters;

    #[test]
    fn a_late_robot_and_a_silent_camera_are_explained() {
        let dir = std::env::temp_dir().join(format!("lab-verdict-note-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let sc = crate::verdict::tests::scenario();
        let limits = Limits::new(&sc, &LimitFlags::default()).unwrap();
        let mut w = Watch::new(2, &dir, limits, &RunFacts::default());
        let mut rec = Recording::default();
        assert_eq!(w.note(&rec), "", "nothing to explain in the first second");
        w.start_ns = w.start_ns.saturating_sub(2_000_000_000);
        std::fs::write(
            dir.join("camera_bridge.log"),
            format!("camera_bridge: status {}\n", {
                Counters {
                    too_old: 45,
                    ..Default::default()
                }
                .status()
            }),
        )
        .unwrap();
        let note = w.note(&rec);
        assert!(
            note.starts_with(" — no pose frame in 2.")
                && note.ends_with("(camera_bridge dropped 45 frames with capture stamps too old)"),
            "{note}"
        );
        // A frame just published, robot 0 in it 0.4 s after capture, robot 1 not seen.
        let now = now_ns();
        let mut f = PoseFrame {
            sequence: 1,
            capture_ns: now - 400_000_000,
            publish_ns: now,
            count: 2,
            ..Default::default()
        };
        f.robots[0] = RobotPose {
            id: 0,
            visible: 1,
            ..Default::default()
        };
        f.robots[1] = RobotPose {
            id: 1,
            visible: 0,
            ..Default::default()
        };
        rec.saw(&crate::record::Batch {
            frames: vec![f],
            links: vec![bus::LinkStatus {
                robot_id: 0,
                state: LinkState::StaleStop.code(),
                ..Default::default()
            }],
            ..Default::default()
        });
        let note = w.note(&rec);
        assert!(
            note.contains("robot 0: poses 400 ms old, driver holding")
                && note.contains("robot 1 never seen"),
            "{note}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
