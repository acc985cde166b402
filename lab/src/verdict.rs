//! `lab run`'s verdict: the safety limits checked over the whole run against what really
//! happened — the arena's true poses when simulated (`truth.csv`), else the camera's — and the
//! explanation of a stall in the once-per-second progress line.
//!
//! A run passes only when nothing broke a limit; `lab run` then exits 0. Otherwise it exits 1
//! naming every violation, and `metrics.json` (`verdict`) and `report.html` list them with their
//! numbers and times (seconds since `lab run` began supervising the pipeline).

use crate::launch::Launcher;
use crate::record::Recording;
use crate::report::Metrics;
use crate::run::RunSettings;
use anyhow::{Result, bail};
use bus::{LinkState, StampSource, now_ns};
use camera_bridge::bridge::Counters;
use nalgebra::Vector2;
use planner::map::Map;
use planner::scenario::Scenario;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use tracker::follow::MAX_POSE_AGE;

/// Limits given on the command line; None: derived from the scenario.
#[derive(Debug, Clone, Copy, Default)]
pub struct LimitFlags {
    /// `--max-tracking-error` (m).
    pub max_tracking_error: Option<f64>,
    /// `--min-obstacle-distance` (m).
    pub min_obstacle_distance: Option<f64>,
    /// `--min-robot-distance` (m).
    pub min_robot_distance: Option<f64>,
    /// `--max-unseen` (s).
    pub max_unseen: Option<f64>,
    /// `--min-gap` (fraction of L(t)/N).
    pub min_gap: Option<f64>,
    /// `--max-gap` (fraction of L(t)/N).
    pub max_gap: Option<f64>,
}

/// Default spacing limits: every neighbour gap within [0.85, 1.15] × L(t)/N in even spacing.
/// The robots gather to within the planner's 3 cm of their start points and the feedback
/// (k = 2/s) pulls them onto S_i(t) within a few tenths of a second; what is left is tracking
/// error, a few millimetres on a share of ~20 cm.
pub const DEFAULT_GAPS: (f64, f64) = (0.85, 1.15);
/// Seconds after the plan clock starts (and after a re-spacing window ends) before the spacing
/// limit applies: four time constants of the k = 2/s feedback.
pub const SPACING_SETTLE_S: f64 = 2.0;

/// Default for `--max-unseen` (s): the trackers hold a robot after 0.3 s without a fresh pose;
/// a robot held for most of a second is a stall worth failing the run for, while a camera that
/// drops frames at random loses 30 in a row at 30 Hz only very rarely.
pub const DEFAULT_MAX_UNSEEN: f64 = 1.0;

/// The safety limits of a run.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Limits {
    /// Largest distance of a controlled point from S_i(t) (m). Default: the scenario's tracking
    /// allowance plus the planner's gather tolerance (3 cm), since the plan starts with every
    /// robot within that of its start point.
    pub max_tracking_error_m: f64,
    /// Smallest distance of a robot's centre from an obstacle or wall (m). Default: the robot
    /// radius (closer means the body touches).
    pub min_obstacle_distance_m: f64,
    /// Smallest distance between two robots' centres (m). Default: two radii.
    pub min_robot_distance_m: f64,
    /// Longest time a robot may go without a fresh pose (visible, at most 0.3 s old) (s).
    pub max_unseen_s: f64,
    /// Smallest and largest neighbour gap along the boundary, as fractions of L(t)/N, once the
    /// plan runs; None when the robots share the boundary at constant speed (the paper's mode,
    /// whose gaps breathe by design).
    pub gaps: Option<(f64, f64)>,
}

impl Limits {
    /// The limits for `sc`, with the flags' overrides; refuses negative or non-finite values.
    pub fn new(sc: &Scenario, flags: &LimitFlags) -> Result<Limits> {
        let pick = |name: &str, value: Option<f64>, default: f64| -> Result<f64> {
            match value {
                None => Ok(default),
                Some(v) if v.is_finite() && v >= 0.0 => Ok(v),
                Some(v) => bail!("--{name} {v}: expected a finite number ≥ 0"),
            }
        };
        let r = sc.robots.radius;
        Ok(Limits {
            max_tracking_error_m: pick(
                "max-tracking-error",
                flags.max_tracking_error,
                sc.safety.tracking_allowance + planner::live::GATHER_TOLERANCE,
            )?,
            min_obstacle_distance_m: pick("min-obstacle-distance", flags.min_obstacle_distance, r)?,
            min_robot_distance_m: pick("min-robot-distance", flags.min_robot_distance, 2.0 * r)?,
            max_unseen_s: pick("max-unseen", flags.max_unseen, DEFAULT_MAX_UNSEEN)?,
            gaps: (sc.robots.spacing == planner::scenario::Spacing::Even)
                .then(|| -> Result<(f64, f64)> {
                    let lo = pick("min-gap", flags.min_gap, DEFAULT_GAPS.0)?;
                    let hi = pick("max-gap", flags.max_gap, DEFAULT_GAPS.1)?;
                    if lo > 1.0 || hi < 1.0 {
                        bail!("--min-gap {lo} / --max-gap {hi}: expected min-gap ≤ 1 ≤ max-gap");
                    }
                    Ok((lo, hi))
                })
                .transpose()?,
        })
    }
}

/// One broken limit.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Violation {
    /// `tracking_error`, `obstacle_distance`, `outside_arena`, `robot_distance`,
    /// `no_fresh_pose`, `link`, `stop_and_go` or `process`.
    pub kind: String,
    /// The robots concerned (two for `robot_distance`).
    pub robots: Vec<u32>,
    /// The process concerned (`process`).
    pub process: Option<String>,
    /// The worst value (m, s or a count, as the limit).
    pub value: Option<f64>,
    /// The limit it broke.
    pub limit: Option<f64>,
    /// When the worst value happened, or the violation began (s since supervision began).
    pub t_s: Option<f64>,
    /// For how long the limit was broken (s), where that is measured.
    pub duration_s: Option<f64>,
    /// The violation in words.
    pub message: String,
}

/// What was measured against the limits, violated or not.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Measured {
    /// Largest tracking error of any robot (m).
    pub max_tracking_error_m: f64,
    /// Closest approach of a robot's centre to an obstacle or wall (m).
    pub min_obstacle_distance_m: f64,
    /// Closest approach of two robots' centres (m; null with one robot).
    pub min_robot_distance_m: f64,
    /// Longest time any robot went without a fresh pose (s).
    pub longest_unseen_s: f64,
    /// Stops the driver made for stale commands or poses before shutdown, all robots.
    pub stale_stops: u64,
    /// Link errors and reconnects, all robots.
    pub link_errors: u64,
    /// Reconnects, all robots.
    pub reconnects: u64,
    /// Smallest and largest neighbour gap once the spacing limit applied (fractions of L/N).
    pub gaps: Option<(f64, f64)>,
    /// The longest wait of a boundary point between two robots over its ideal L̄/(N v).
    pub revisit_ratio: f64,
}

/// The verdict of a run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Verdict {
    /// No limit broken.
    pub passed: bool,
    /// The limits checked.
    pub limits: Limits,
    /// Whose poses the distance checks used: `truth` (the simulated arena's) or `camera`.
    pub poses: String,
    /// The measured figures.
    pub measured: Measured,
    /// Every broken limit.
    pub violations: Vec<Violation>,
    /// Robots lost during the run, the escort going on without them (docs/pipeline.md,
    /// "A robot lost"): recorded, not failed.
    pub degradations: Vec<crate::degradation::Degradation>,
}

/// The bridge's latest counters, from the last `camera_bridge: status …` line of its log.
pub fn bridge_counters(dir: &Path) -> Option<Counters> {
    let text = std::fs::read_to_string(dir.join("camera_bridge.log")).ok()?;
    text.lines()
        .rev()
        .find_map(|l| l.split_once("camera_bridge: status ").map(|(_, s)| s))
        .and_then(Counters::parse_status)
}

fn drops(c: Option<Counters>) -> String {
    let Some(c) = c else { return String::new() };
    let parts: Vec<String> = [(c.too_old, "too old"), (c.future, "in the future")]
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} frames with capture stamps {what}"))
        .collect();
    if parts.is_empty() {
        String::new()
    } else {
        format!(" (camera_bridge dropped {})", parts.join(" and "))
    }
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
    /// The driver's command timeout (ms), once the camera's rate is to be checked against it.
    cmd_timeout_ms: Option<u64>,
    rate_checked: bool,
    /// A lost robot was already failing this long before the planner declared it lost (s):
    /// the loss timeout and half a second.
    loss_lead_s: f64,
    /// The planner stopped every robot while the run went on (monotonic ns, why).
    escort_stopped: Option<(u64, String)>,
}

impl Watch {
    /// Starts watching the run of `settings`, writing to `dir`, now: times in the verdict count
    /// from here.
    pub fn new(robots: usize, dir: &Path, limits: Limits, settings: &RunSettings) -> Watch {
        let replay = settings.replay.is_some();
        // The fleet file the driver runs with (lab run writes one for the simulation): the
        // camera's measured rate is checked against its command timeout.
        let fleet = (!replay).then(|| {
            settings
                .fleet
                .clone()
                .unwrap_or_else(|| dir.join("fleet.toml"))
        });
        let cmd_timeout_ms = fleet
            .and_then(|f| robot_driver::fleet::Fleet::load(&f).ok())
            .map(|f| f.driver.cmd_timeout_ms);
        Watch {
            robots: robots as u32,
            dir: dir.to_path_buf(),
            replay,
            limits,
            start_ns: now_ns(),
            stop_ns: None,
            died: Vec::new(),
            stamps_checked: false,
            cmd_timeout_ms,
            rate_checked: false,
            loss_lead_s: settings.loss_timeout + 0.5,
            escort_stopped: None,
        }
    }

    /// The planner stopped every robot (a loss it could not re-space, `--on-robot-loss stop`).
    pub fn escort_stopped(&mut self, why: String) {
        self.escort_stopped.get_or_insert((now_ns(), why));
    }

    fn secs(&self, ns: u64) -> f64 {
        (ns as f64 - self.start_ns as f64) * 1e-9
    }

    /// Warns once, at the first frame, when the detector sends no capture stamps, and once 30
    /// frames have come, when the camera is too slow for the driver's command timeout (a real
    /// camera's rate is known only once it runs).
    pub fn observe(&mut self, rec: &Recording) {
        if !self.rate_checked
            && rec.frames.len() >= 30
            && let Some(timeout) = self.cmd_timeout_ms
        {
            self.rate_checked = true;
            let period_ms = frame_period(rec) * 1e3;
            // Below two periods a single late frame stops every robot; lab run's own fleets
            // get three.
            if (timeout as f64) < 2.0 * period_ms {
                eprintln!(
                    "lab: warning: the camera sends a frame every {period_ms:.0} ms but the driver's \
                     cmd_timeout_ms is {timeout}: robots stop whenever a frame is late (stop and go); \
                     set [driver] cmd_timeout_ms = {} in the fleet file",
                    // Up to the next 10 ms, not counting the measurement's last millisecond.
                    ((crate::timing::CMD_TIMEOUT_FRAMES * period_ms - 1.0) / 10.0).ceil() * 10.0
                );
            }
        }
        if self.stamps_checked {
            return;
        }
        if let Some(f) = rec.frames.first() {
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
        match rec.frames.last() {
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
                    let link = rec.links.iter().rev().find(|l| l.robot_id == id);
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
                        let seen = rec.frames.iter().rev().find(|f| f.visible(id).is_some());
                        why.push(match seen {
                            Some(f) => format!(
                                "robot {id} not seen for {:.1} s{driver}",
                                age(f.capture_ns)
                            ),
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

    /// Checks every limit over the run; fills in `m.verdict` and `m.camera_bridge`. Call after
    /// every process was stopped.
    pub fn judge(&self, m: &mut Metrics, sc: &Scenario, rec: &Recording, launcher: &Launcher) {
        let stop_ns = self.stop_ns.unwrap_or_else(now_ns);
        let lim = self.limits;
        let bridge = if self.replay {
            None
        } else {
            bridge_counters(&self.dir)
        };
        m.camera_bridge = bridge;
        let mut v: Vec<Violation> = Vec::new();
        let violation = |kind: &str, robots: Vec<u32>, message: String| Violation {
            kind: kind.into(),
            robots,
            process: None,
            value: None,
            limit: None,
            t_s: None,
            duration_s: None,
            message,
        };

        // The running plan: lost robots are judged until their loss began to show.
        let running = rec
            .plan
            .as_ref()
            .filter(|(h, _)| h.start_ns > 0)
            .and_then(|(h, segs)| {
                region::wire::from_wire(h.model, h.area, segs)
                    .ok()
                    .map(|b| (*h, std::sync::Arc::new(b)))
            });
        let lead = self.loss_lead_s;
        let failing = |id: u32| -> u64 {
            running
                .as_ref()
                .and_then(|(h, b)| crate::degradation::failing_from(h, b, id, lead))
                .unwrap_or(u64::MAX)
        };

        // A lost robot's own tracking is not judged from when its loss began to show until,
        // back, it has driven onto its place.
        let on_place = |id: u32| {
            running.as_ref().and_then(|(h, b)| {
                crate::degradation::on_place(h, b, m, id, lim.max_tracking_error_m)
            })
        };
        let absent = |id: u32, ns: u64| -> bool {
            let back = on_place(id).flatten().unwrap_or(u64::MAX);
            ns >= failing(id) && ns < back
        };
        for id in 0..self.robots {
            if on_place(id) == Some(None) {
                v.push(violation(
                    "rejoin",
                    vec![id],
                    format!(
                        "robot {id} rejoined but never came within {:.1} cm of its place",
                        lim.max_tracking_error_m * 100.0
                    ),
                ));
            }
        }

        // While a loss is handled (from when it shows until the re-spacing settled) the robots
        // may brake before the lost one's body: recorded with the loss, not judged.
        let excused = running
            .as_ref()
            .map(|(h, b)| crate::degradation::excused(rec, h, b, lead, SPACING_SETTLE_S))
            .unwrap_or_default();
        let is_excused = |ns: u64| excused.iter().any(|&(a, b)| ns >= a && ns <= b);

        // Tracking error, from the camera (what the trackers saw).
        for r in &m.robots {
            let above: Vec<&(u64, f64)> = r
                .tracking_errors
                .iter()
                .filter(|e| e.1 > lim.max_tracking_error_m && !absent(r.robot, e.0))
                .filter(|e| !is_excused(e.0))
                .collect();
            let (Some(first), Some(worst)) = (
                above.first(),
                above.iter().max_by(|a, b| a.1.total_cmp(&b.1)),
            ) else {
                continue;
            };
            // Time above the limit: samples above it, each standing for its frame period.
            let period = frame_period(rec);
            let mut x = violation(
                "tracking_error",
                vec![r.robot],
                format!(
                    "robot {}: tracking error {:.1} cm > {:.1} cm at {:.1} s (above the limit from {:.1} s, for about {:.1} s)",
                    r.robot,
                    worst.1 * 100.0,
                    lim.max_tracking_error_m * 100.0,
                    self.secs(worst.0),
                    self.secs(first.0),
                    above.len() as f64 * period
                ),
            );
            x.value = Some(worst.1);
            x.limit = Some(lim.max_tracking_error_m);
            x.t_s = Some(self.secs(worst.0));
            x.duration_s = Some(above.len() as f64 * period);
            v.push(x);
        }

        // Spacing: every neighbour gap within its limits once the plan has settled.
        let mut judged_gaps = None;
        if let (Some((lo, hi)), Some((start, _))) = (lim.gaps, running.as_ref()) {
            let settle = (SPACING_SETTLE_S * 1e9) as u64;
            // A loss, from when it began to show until the re-spacing settled, is recorded as
            // a degradation, not judged.
            let judged: Vec<&(u64, f64, f64)> = m
                .guard
                .gap_range
                .iter()
                .filter(|g| g.0 >= start.start_ns + settle)
                .filter(|g| !is_excused(g.0))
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
                    let mut x = violation(
                        "spacing",
                        Vec::new(),
                        format!(
                            "{what} neighbour gap {value:.2} × L/N at {:.1} s, outside [{lo:.2}, {hi:.2}] ({above} of {} samples outside)",
                            self.secs(t),
                            judged.len()
                        ),
                    );
                    x.value = Some(value);
                    x.limit = Some(limit);
                    x.t_s = Some(self.secs(t));
                    v.push(x);
                }
            }
        }

        // Distances: the arena's true poses, else the camera's.
        let (source, samples) = match truth(&self.dir) {
            Some(t) => ("truth", t),
            None => (
                "camera",
                rec.frames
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
        let map = Map::new(sc);
        let a = sc.arena;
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
            if d < lim.min_obstacle_distance_m {
                let what = if map.point_distance_wall(samples_at(&samples, id, t)) <= d + 1e-9 {
                    "a wall"
                } else {
                    "an obstacle"
                };
                let mut x = violation(
                    "obstacle_distance",
                    vec![id],
                    format!(
                        "robot {id}: centre {:.1} cm from {what} at {:.1} s (limit {:.1} cm)",
                        d * 100.0,
                        self.secs(t),
                        lim.min_obstacle_distance_m * 100.0
                    ),
                );
                x.value = Some(d);
                x.limit = Some(lim.min_obstacle_distance_m);
                x.t_s = Some(self.secs(t));
                v.push(x);
            }
            if let Some((w, first)) = outside {
                let mut x = violation(
                    "outside_arena",
                    vec![id],
                    format!(
                        "robot {id}: left the arena at {:.1} s, up to {:.1} cm beyond its edge",
                        self.secs(first),
                        w * 100.0
                    ),
                );
                x.value = Some(w);
                x.limit = Some(0.0);
                x.t_s = Some(self.secs(first));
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
            if d < lim.min_robot_distance_m {
                let mut x = violation(
                    "robot_distance",
                    vec![i, j],
                    format!(
                        "robots {i} and {j}: centres {:.1} cm apart at {:.1} s (limit {:.1} cm)",
                        d * 100.0,
                        self.secs(t),
                        lim.min_robot_distance_m * 100.0
                    ),
                );
                x.value = Some(d);
                x.limit = Some(lim.min_robot_distance_m);
                x.t_s = Some(self.secs(t));
                v.push(x);
            }
        }

        // Fresh poses: visible, at most MAX_POSE_AGE old when the bridge published them.
        let mut longest_unseen = 0.0f64;
        let first_frame = rec.frames.first().map(|f| f.capture_ns.max(self.start_ns));
        for id in 0..self.robots {
            // A lost robot's stretch unseen is part of its loss.
            let stop_ns = stop_ns.min(failing(id));
            let fresh: Vec<u64> = rec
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
            let from = first_frame.unwrap_or(self.start_ns);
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
            if gap.0 > lim.max_unseen_s {
                let stale = rec
                    .frames
                    .iter()
                    .filter(|f| f.visible(id).is_some())
                    .map(|f| f.publish_ns.saturating_sub(f.capture_ns))
                    .max();
                let reason = if rec.frames.is_empty() {
                    format!("no pose frame reached the lab{}", drops(bridge))
                } else if fresh.is_empty() && stale.is_some() {
                    format!(
                        "its poses were up to {:.0} ms old, beyond the trackers' {:.0} ms",
                        stale.unwrap_or(0) as f64 * 1e-6,
                        MAX_POSE_AGE * 1e3
                    )
                } else if fresh.is_empty() {
                    "never seen by the camera".to_string()
                } else {
                    format!("not visible or poses too old{}", drops(bridge))
                };
                let mut x = violation(
                    "no_fresh_pose",
                    vec![id],
                    format!(
                        "robot {id}: no fresh pose for {:.1} s from {:.1} s (limit {:.1} s): {reason}; its tracker and the driver held it",
                        gap.0,
                        self.secs(gap.1),
                        lim.max_unseen_s
                    ),
                );
                x.value = Some(gap.0);
                x.limit = Some(lim.max_unseen_s);
                x.t_s = Some(self.secs(gap.1));
                x.duration_s = Some(gap.0);
                v.push(x);
            }
        }

        // Links and stop-and-go, from the driver's statuses before shutdown.
        let (mut stale_total, mut errors_total, mut reconnects_total) = (0, 0, 0);
        if !self.replay {
            for id in 0..self.robots {
                // A lost robot's link is judged until its loss began to show (a dead link's
                // statuses carry its last good write, from about then).
                let until = stop_ns.min(failing(id));
                let links: Vec<_> = rec
                    .links
                    .iter()
                    .filter(|l| l.robot_id == id && l.wire_write_ns <= until)
                    .collect();
                let Some(last) = links.last() else {
                    v.push(violation(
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
                    let mut x = violation(
                        "link",
                        vec![id],
                        format!(
                            "robot {id}: link failed (first around {:.1} s): {} errors, {} reconnects",
                            self.secs(bad.wire_write_ns.max(self.start_ns)),
                            last.errors,
                            last.reconnects
                        ),
                    );
                    x.value = Some(last.errors as f64);
                    x.limit = Some(0.0);
                    x.t_s = Some(self.secs(bad.wire_write_ns.max(self.start_ns)));
                    v.push(x);
                }
                if last.refused > 0 {
                    // A tracker that sends modes the driver does not know, or commands for
                    // another robot, is broken even though the driver kept the robot stopped.
                    let mut x = violation(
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
                    let mut x = violation(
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

        // Processes: none may die during the run, be killed at shutdown or exit with an error.
        for (name, status) in &self.died {
            if self.replay && name == "camera_bridge" && status.success() {
                continue;
            }
            let mut x = violation(
                "process",
                Vec::new(),
                format!("{name} exited during the run ({status})"),
            );
            x.process = Some(name.clone());
            v.push(x);
        }
        for p in &launcher.processes {
            if self.died.iter().any(|(n, _)| *n == p.name) {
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
            let mut x = violation("process", Vec::new(), message);
            x.process = Some(p.name.clone());
            v.push(x);
        }

        if let Some((ns, why)) = &self.escort_stopped {
            let mut x = violation(
                "escort_stopped",
                Vec::new(),
                format!(
                    "the planner stopped every robot at {:.1} s: {why}",
                    self.secs(*ns)
                ),
            );
            x.t_s = Some(self.secs(*ns));
            x.process = Some("planner".into());
            v.push(x);
        }
        let degradations = running
            .as_ref()
            .map(|(h, b)| {
                crate::degradation::degradations(rec, h, b, m, lead, lim.max_tracking_error_m)
            })
            .unwrap_or_default();

        m.verdict = Some(Verdict {
            passed: v.is_empty(),
            limits: lim,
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
        });
    }
}

/// The position of robot `id` at stamp `t` among `samples`.
fn samples_at(samples: &[Sample], id: u32, t: u64) -> Vector2<f64> {
    samples
        .iter()
        .find(|s| s.0 == t && s.1 == id)
        .map(|s| s.2)
        .unwrap_or_default()
}

/// The median interval between frames (s); 1/30 s without enough frames.
fn frame_period(rec: &Recording) -> f64 {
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

/// How the run ends, with the verdict: (the ending, extended when the verdict failed; success).
pub fn conclude(m: &Metrics, ending: String, ok: bool) -> (String, bool) {
    match &m.verdict {
        Some(v) if !v.passed => (
            format!(
                "{ending}; verdict FAILED: {}",
                v.violations
                    .iter()
                    .map(|x| match (&x.process, &x.robots[..]) {
                        (Some(p), _) => format!("{} ({p})", x.kind),
                        (None, []) => x.kind.clone(),
                        (None, r) => format!("{} (robot {r:?})", x.kind),
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            false,
        ),
        _ => (ending, ok),
    }
}

/// The verdict on stderr: one line, and one per violation.
pub fn print(m: &Metrics) {
    let Some(v) = &m.verdict else { return };
    let l = v.limits;
    if v.passed {
        eprintln!(
            "lab: verdict: passed (tracking error ≤ {:.1} cm, {:.1} cm from obstacles and walls, \
             robots {:.1} cm apart, inside the arena, a fresh pose at least every {:.1} s, links \
             alive, no stop-and-go, every process ended cleanly{})",
            l.max_tracking_error_m * 100.0,
            l.min_obstacle_distance_m * 100.0,
            l.min_robot_distance_m * 100.0,
            l.max_unseen_s,
            spacing_words(&l)
        );
    } else {
        eprintln!("lab: verdict: FAILED, {} violation(s):", v.violations.len());
        for x in &v.violations {
            eprintln!("lab:   [{}] {}", x.kind, x.message);
        }
    }
    if let Some(d) = m.camera_bridge.as_ref().and_then(Counters::distrusted) {
        eprintln!("lab: camera bridge: {d}");
    }
    for d in &v.degradations {
        eprintln!("lab: degraded: {}", degradation_words(d));
    }
}

/// A loss in words: who, when, why, the re-spacing and how soon the gaps were even again.
fn degradation_words(d: &crate::degradation::Degradation) -> String {
    let (lo, hi) = crate::degradation::EVEN_AGAIN;
    let respaced = match (d.respace_t0_s, d.respace_duration_s) {
        (Some(t0), Some(dur)) => format!(
            "the {} left re-spaced from {t0:.1} s over {dur:.1} s{}",
            d.robots_left,
            d.max_speed_asked_mps
                .map(|v| format!(", none asked to go faster than {v:.3} m/s"))
                .unwrap_or_default()
        ),
        _ => format!("{} left, not re-spaced", d.robots_left),
    };
    let braked = format!(
        "the others' tracking error up to {:.1} cm meanwhile",
        d.max_tracking_error_m * 100.0
    );
    let even = match d.even_again_after_s {
        Some(s) => format!(
            "gaps within [{lo}, {hi}] × L/{} {s:.1} s after the loss",
            d.robots_left
        ),
        None => format!(
            "gaps never within [{lo}, {hi}] × L/{} for 2 s after it",
            d.robots_left
        ),
    };
    let back = match (d.rejoined_t_s, d.even_after_rejoin_s) {
        (None, _) => String::new(),
        (Some(t), Some(e)) => format!(
            "; back, it rejoined at {t:.1} s{}, gaps within [0.9, 1.1] × L/N {e:.1} s later",
            d.on_place_after_s
                .map_or(String::new(), |p| format!(" (on its place {p:.1} s later)"))
        ),
        (Some(t), None) => format!(
            "; back, it rejoined at {t:.1} s, but the gaps were not within [0.9, 1.1] × L/N for 2 s after"
        ),
    };
    format!(
        "robot {} lost ({}) at plan time {:.1} s; {respaced}; {even}; {braked}{back}",
        d.robot, d.cause, d.lost_t_s
    )
}

/// The spacing limit in words (none at constant speed).
fn spacing_words(l: &Limits) -> String {
    match l.gaps {
        Some((lo, hi)) => format!(
            ", neighbour gaps in [{lo:.2}, {hi:.2}] × L/N from {SPACING_SETTLE_S} s into the plan"
        ),
        None => String::new(),
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The verdict's section of `report.html`.
pub fn html(m: &Metrics) -> String {
    let Some(v) = &m.verdict else {
        return String::new();
    };
    let l = v.limits;
    let mut s = format!(
        "<h2>Verdict: {}</h2><p>Limits: tracking error ≤ {:.1} cm; robot centre ≥ {:.1} cm from obstacles and walls and inside the arena; robots ≥ {:.1} cm apart ({} poses); a fresh pose at least every {:.1} s; links alive; no stop-and-go; every process ended cleanly.</p>",
        if v.passed { "passed" } else { "FAILED" },
        l.max_tracking_error_m * 100.0,
        l.min_obstacle_distance_m * 100.0,
        l.min_robot_distance_m * 100.0,
        v.poses,
        l.max_unseen_s
    );
    if l.gaps.is_some() {
        s = s.replace(
            "every process ended cleanly.",
            &format!("every process ended cleanly{}.", esc(&spacing_words(&l))),
        );
    }
    if !v.violations.is_empty() {
        s.push_str("<table><tr><th>kind</th><th>time (s)</th><th>violation</th></tr>");
        for x in &v.violations {
            let _ = write!(
                s,
                "<tr><td>{}</td><td>{}</td><td style=\"text-align:left\">{}</td></tr>",
                x.kind,
                x.t_s.map(|t| format!("{t:.1}")).unwrap_or_default(),
                esc(&x.message)
            );
        }
        s.push_str("</table>");
    }
    if !v.degradations.is_empty() {
        s.push_str("<h3>Robots lost</h3><ul>");
        for d in &v.degradations {
            let _ = write!(s, "<li>{}</li>", esc(&degradation_words(d)));
        }
        s.push_str("</ul>");
    }
    if let Some(b) = &m.camera_bridge {
        let _ = write!(
            s,
            "<p>Camera bridge: {} frames published; dropped {} with capture stamps too old, {} in the future, {} malformed, {} out of order, {} from sources not allowed, {} unauthenticated; {} poses held as jumps; {} detector restarts; {} stamped by the detector, {} with the receive time.</p>",
            b.frames,
            b.too_old,
            b.future,
            b.malformed,
            b.stale_frames,
            b.foreign,
            b.unauthenticated,
            b.jumps,
            b.restarts,
            b.detector_stamps,
            b.receive_stamps
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::{PoseFrame, RobotPose};

    fn scenario() -> Scenario {
        Scenario::parse(crate::run::DEFAULT_SCENARIO, Path::new("epuck_lab.toml")).unwrap()
    }

    #[test]
    fn limits_come_from_the_scenario_and_the_flags_override_them() {
        let sc = scenario();
        let l = Limits::new(&sc, &LimitFlags::default()).unwrap();
        let r = sc.robots.radius;
        assert!((l.max_tracking_error_m - (sc.safety.tracking_allowance + 0.03)).abs() < 1e-12);
        assert_eq!(
            (
                l.min_obstacle_distance_m,
                l.min_robot_distance_m,
                l.max_unseen_s
            ),
            (r, 2.0 * r, DEFAULT_MAX_UNSEEN)
        );
        let flags = LimitFlags {
            max_tracking_error: Some(0.1),
            max_unseen: Some(0.0),
            ..Default::default()
        };
        let l = Limits::new(&sc, &flags).unwrap();
        assert_eq!((l.max_tracking_error_m, l.max_unseen_s), (0.1, 0.0));
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let flags = LimitFlags {
                min_robot_distance: Some(bad),
                ..Default::default()
            };
            let e = Limits::new(&sc, &flags).unwrap_err().to_string();
            assert!(e.starts_with("--min-robot-distance"), "{e}");
        }
    }

    #[test]
    fn a_late_robot_and_a_silent_camera_are_explained() {
        let dir = std::env::temp_dir().join(format!("lab-verdict-note-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let sc = scenario();
        let limits = Limits::new(&sc, &LimitFlags::default()).unwrap();
        let settings = RunSettings::default();
        let mut w = Watch::new(2, &dir, limits, &settings);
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
        rec.frames.push(f);
        rec.links.push(bus::LinkStatus {
            robot_id: 0,
            state: LinkState::StaleStop.code(),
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
