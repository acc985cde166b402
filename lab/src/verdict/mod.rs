//! `lab run`'s verdict: the safety limits checked over the whole run against what really
//! happened — the arena's true poses when simulated (`truth.csv`), else the camera's — and the
//! explanation of a stall in the once-per-second progress line.
//!
//! A run passes only when nothing broke a limit; `lab run` then exits 0. Otherwise it exits 1
//! naming every violation, and `metrics.json` (`verdict`) and `report.html` list them with their
//! numbers and times (seconds since `lab run` began supervising the pipeline).

mod checks;
mod tally;
mod watch;

pub use tally::Tally;
pub use watch::{RunFacts, Watch};

use crate::degradation::SPACING_SETTLE_S;
use crate::metrics::Metrics;
use anyhow::{Result, bail};
use camera_bridge::bridge::Counters;
use planner::scenario::Scenario;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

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
            gaps: sc
                .robots
                .spacing
                .shares()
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

/// Network stalls the run's bridges said (`perimeter_bridge: network stall: …` in
/// DIR/perimeter_bridge.log and, for rehearsed hosts, DIR/<host>/perimeter_bridge.log); None
/// when no bridge ran.
pub fn network_stalls(dir: &Path) -> Option<u64> {
    let mut logs = vec![dir.join("perimeter_bridge.log")];
    if let Ok(entries) = std::fs::read_dir(dir) {
        logs.extend(
            entries
                .filter_map(Result::ok)
                .map(|e| e.path().join("perimeter_bridge.log")),
        );
    }
    let texts: Vec<String> = logs
        .iter()
        .filter_map(|l| std::fs::read_to_string(l).ok())
        .collect();
    (!texts.is_empty()).then(|| {
        texts
            .iter()
            .flat_map(|t| t.lines())
            .filter(|l| l.starts_with("perimeter_bridge: network stall:"))
            .count() as u64
    })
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

impl Violation {
    /// A violation of `kind` for `robots`, in words; the figures are filled in by the check.
    fn new(kind: &str, robots: Vec<u32>, message: String) -> Violation {
        Violation {
            kind: kind.into(),
            robots,
            process: None,
            value: None,
            limit: None,
            t_s: None,
            duration_s: None,
            message,
        }
    }
}

/// How the run ends, with the verdict: (the ending, extended when the verdict failed; success).
pub fn conclude(verdict: Option<&Verdict>, ending: String, ok: bool) -> (String, bool) {
    match verdict {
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
pub fn print(m: &Metrics, verdict: Option<&Verdict>) {
    let Some(v) = verdict else { return };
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
    if let Some(n) = m.network_stalls {
        eprintln!("lab: across hosts: {n} network stalls");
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
pub fn html(m: &Metrics, verdict: Option<&Verdict>) -> String {
    let Some(v) = verdict else {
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

    pub(super) fn scenario() -> Scenario {
        Scenario::parse(planner::scenario::EPUCK_LAB, Path::new("epuck_lab.toml")).unwrap()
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
}
