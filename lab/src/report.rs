//! The end-of-run report: `metrics.json` and a self-contained `report.html` with inline SVG,
//! computed only from what was recorded during the run.

use crate::metrics::{Metrics, RobotMetrics};
use crate::record::Recording;
use crate::verdict::Verdict;
use anyhow::{Context, Result};
use bus::PlanHeader;
use nalgebra::Vector2;
use planner::map::{Map, Outline};
use planner::scenario::Scenario;
use serde::Serialize;
use std::fmt::Write;
use std::path::Path;

/// Margins of the arena picture for its axes (px).
const AXIS_LEFT: f64 = 48.0;
const AXIS_BOTTOM: f64 = 60.0;

fn arena_svg(scenario: &Scenario, rec: &Recording, m: &Metrics) -> String {
    let a = scenario.arena;
    let (w, h) = (a.max[0] - a.min[0], a.max[1] - a.min[1]);
    let px = 700.0 / w.max(h);
    let x = |p: Vector2<f64>| AXIS_LEFT + (p.x - a.min[0]) * px;
    let y = |p: Vector2<f64>| 8.0 + (a.max[1] - p.y) * px;
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{:.0}" height="{:.0}" font-family="sans-serif" font-size="11">"#,
        AXIS_LEFT + w * px + 16.0,
        8.0 + h * px + AXIS_BOTTOM
    );
    let _ = write!(
        s,
        r##"<rect x="{AXIS_LEFT}" y="8" width="{:.1}" height="{:.1}" fill="#fbfbf7" stroke="#222" stroke-width="3"/>"##,
        w * px,
        h * px
    );
    // Axes in centimetres, arena coordinates.
    let step = crate::chart::tick_step(w.max(h) * 100.0, 8.0);
    let mut cm = (a.min[0] * 100.0 / step).ceil() * step;
    while cm <= a.max[0] * 100.0 + 1e-6 {
        let xx = x(Vector2::new(cm / 100.0, 0.0));
        let _ = write!(
            s,
            r#"<text x="{xx:.1}" y="{:.1}" text-anchor="middle">{cm}</text>"#,
            8.0 + h * px + 16.0
        );
        cm += step;
    }
    let mut cm = (a.min[1] * 100.0 / step).ceil() * step;
    while cm <= a.max[1] * 100.0 + 1e-6 {
        let yy = y(Vector2::new(0.0, cm / 100.0));
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{cm}</text>"#,
            AXIS_LEFT - 6.0,
            yy + 4.0
        );
        cm += step;
    }
    let _ = write!(
        s,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">x (cm)</text><text transform="translate(12,{:.1}) rotate(-90)" text-anchor="middle">y (cm)</text>"#,
        AXIS_LEFT + w * px / 2.0,
        8.0 + h * px + 32.0,
        8.0 + h * px / 2.0
    );
    for o in Map::new(scenario).outlines() {
        match o {
            Outline::Polygon(pts) => {
                let d: Vec<String> = pts
                    .iter()
                    .map(|p| format!("{:.1},{:.1}", x(*p), y(*p)))
                    .collect();
                let _ = write!(s, r##"<polygon points="{}" fill="#555"/>"##, d.join(" "));
            }
            Outline::Circle(c, r) => {
                let _ = write!(
                    s,
                    r##"<circle cx="{:.1}" cy="{:.1}" r="{:.1}" fill="#555"/>"##,
                    x(*c),
                    y(*c),
                    r * px
                );
            }
        }
    }
    if let Some((hd, segs)) = &rec.plan
        && let Ok(b) = region::wire::from_wire(hd.model, hd.area, segs)
    {
        for i in 0..8 {
            let t = b.t_start() + (b.t_end() - b.t_start()) * i as f64 / 7.0;
            let q = b.config(t);
            let d: Vec<String> = b
                .model()
                .polygon(&q, 120)
                .iter()
                .map(|p| format!("{:.1},{:.1}", x(*p), y(*p)))
                .collect();
            let _ = write!(
                s,
                r##"<polygon points="{}" fill="none" stroke="#88a" stroke-width="1.2"/>"##,
                d.join(" ")
            );
        }
    }
    let n = scenario.robots.count as u32;
    for r in &m.robots {
        let id = r.robot;
        let d: Vec<String> = r
            .track
            .iter()
            .step_by(3)
            .map(|&(_, px, py)| {
                let p = Vector2::new(px, py);
                format!("{:.1},{:.1}", x(p), y(p))
            })
            .collect();
        let _ = write!(
            s,
            r##"<polyline points="{}" fill="none" stroke="{}" stroke-width="1.5"/>"##,
            d.join(" "),
            view::palette::hex(id)
        );
        // Where the robot ended, with its id.
        if let Some(&(_, px, py)) = r.track.iter().last() {
            let c = Vector2::new(px, py);
            let _ = write!(
                s,
                r##"<circle cx="{:.1}" cy="{:.1}" r="{:.1}" fill="{}"/><text x="{:.1}" y="{:.1}" font-weight="bold">{id}</text>"##,
                x(c),
                y(c),
                (scenario.robots.radius * px).max(3.0),
                view::palette::hex(id),
                x(c) + scenario.robots.radius * px + 2.0,
                y(c) - scenario.robots.radius * px
            );
        }
    }
    s.push_str(&crate::chart::legend(0..n, AXIS_LEFT, 8.0 + h * px + 50.0));
    let _ = write!(
        s,
        r##"<line x1="{0:.1}" x2="{1:.1}" y1="{2:.1}" y2="{2:.1}" stroke="#88a" stroke-width="1.5"/><text x="{3:.1}" y="{4:.1}">the region at 8 times of the plan</text>"##,
        AXIS_LEFT + 80.0 * n as f64,
        AXIS_LEFT + 80.0 * n as f64 + 24.0,
        8.0 + h * px + 46.0,
        AXIS_LEFT + 80.0 * n as f64 + 28.0,
        8.0 + h * px + 50.0
    );
    s.push_str("</svg>");
    s
}

/// The plan with the planner's search tree (like the paper's Fig. 3–5), when the planner
/// wrote its tree into the run directory.
fn plan_svg(dir: &Path, scenario: &Scenario, rec: &Recording) -> String {
    let Some((h, segs)) = &rec.plan else {
        return "<p>No plan was published.</p>".into();
    };
    let Ok(b) = region::wire::from_wire(h.model, h.area, segs) else {
        return "<p>The plan does not decode.</p>".into();
    };
    let tree = std::fs::read_to_string(dir.join("tree.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|j| planner::plot::tree_edges(&j));
    let note = match &tree {
        Some(t) => format!(
            "<p>Grey-green: the planner's search tree ({} edges between the region's centroids); the region from start (blue) to goal (red), dark where a wall or an obstacle guards its boundary; dashed orange: the centroid's path; red circle: the goal.</p>",
            t.len()
        ),
        None => "<p>The planner wrote no search tree (tree.json); the region from start (blue) to goal (red), dark where a wall or an obstacle guards its boundary; dashed orange: the centroid's path; red circle: the goal.</p>".into(),
    };
    let map = Map::new(scenario);
    note + &planner::plot::svg(scenario, &map, &b, 12, tree.as_ref())
}

/// Plan time (s) of a capture stamp, from the start of the plan clock.
fn seconds(h: &PlanHeader, ns: u64) -> f64 {
    (ns as f64 - h.start_ns as f64) * 1e-9
}

/// The time series: tracking error, speed and neighbour gaps per robot.
fn series_svg(rec: &Recording, m: &Metrics, verdict: Option<&Verdict>) -> String {
    let Some((h, _)) = rec.plan.as_ref().filter(|(h, _)| h.start_ns > 0) else {
        return "<p>The plan clock never started: no time series.</p>".into();
    };
    let per_robot = |f: &dyn Fn(&RobotMetrics) -> Vec<(f64, f64)>| -> Vec<(u32, Vec<(f64, f64)>)> {
        m.robots.iter().map(|r| (r.robot, f(r))).collect()
    };
    let errors = crate::chart::Chart {
        title: "Tracking error: controlled point to S_i(t)",
        x_label: "plan time (s)",
        y_label: "error (cm)",
        series: per_robot(&|r| {
            r.tracking_errors
                .iter()
                .map(|&(ns, e)| (seconds(h, ns), e * 100.0))
                .collect()
        }),
        reference: verdict.map(|v| (v.limits.max_tracking_error_m * 100.0, "verdict limit")),
        names: &[],
    };
    let speeds = crate::chart::Chart {
        title: "Speed over 0.2 s windows (before 0: gathering)",
        x_label: "plan time (s)",
        y_label: "speed (cm/s)",
        series: per_robot(&|r| {
            r.speeds
                .iter()
                .map(|&(ns, v)| (seconds(h, ns), v * 100.0))
                .collect()
        }),
        // Evenly spaced robots vary their speed; what bounds it is their top speed.
        reference: Some(if m.spacing == "even" {
            (h.top_speed * 100.0, "top speed")
        } else {
            (h.speed * 100.0, "planned speed")
        }),
        names: &[],
    };
    let gaps = crate::chart::Chart {
        title: if m.spacing == "even" {
            "Gap to the next robot along the boundary (even spacing: the gaps stay at 1)"
        } else {
            "Gap to the next robot along the boundary (constant-speed mode: bunching shows as a spread)"
        },
        x_label: "plan time (s)",
        y_label: "gap (× L(t)/N)",
        series: per_robot(&|r| r.gaps.iter().map(|&(ns, g)| (seconds(h, ns), g)).collect()),
        reference: Some((1.0, "even spacing")),
        names: &[],
    };
    let g = &m.guard;
    let guarding = crate::chart::Chart {
        title: "Guarding: largest and smallest gap (× L/N), longest wait of a boundary point (× L̄/(N v))",
        x_label: "plan time (s)",
        y_label: "× ideal",
        series: vec![
            (
                0,
                g.gap_range
                    .iter()
                    .map(|&(ns, _, large)| (seconds(h, ns), large))
                    .collect(),
            ),
            (
                1,
                g.gap_range
                    .iter()
                    .map(|&(ns, small, _)| (seconds(h, ns), small))
                    .collect(),
            ),
            (
                2,
                g.revisits
                    .iter()
                    .map(|&(ns, _, ratio)| (seconds(h, ns), ratio))
                    .collect(),
            ),
        ],
        reference: Some((1.0, "ideal")),
        names: &["largest gap", "smallest gap", "longest wait"],
    };
    [errors.svg(), speeds.svg(), gaps.svg(), guarding.svg()].join("<br>")
}

fn latency_svg(lat: &latency::Analysis) -> String {
    latency::svg::histograms(lat.histograms())
}

/// `metrics.json`: the figures and, last, the verdict on them.
#[derive(Serialize)]
struct MetricsFile<'a> {
    #[serde(flatten)]
    metrics: &'a Metrics,
    verdict: Option<&'a Verdict>,
}

/// Writes `metrics.json` and `report.html` into `dir`.
pub fn write(
    dir: &Path,
    scenario: &Scenario,
    rec: &Recording,
    m: &Metrics,
    lat: &latency::Analysis,
    verdict: Option<&Verdict>,
) -> Result<()> {
    let file = MetricsFile {
        metrics: m,
        verdict,
    };
    std::fs::write(
        dir.join("metrics.json"),
        serde_json::to_string_pretty(&file)? + "\n",
    )
    .context("write metrics.json")?;
    let mut rows = String::new();
    for r in &m.robots {
        let _ = write!(
            rows,
            "<tr><td style=\"color:{}\">&#9632; {}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{}</td><td>{}</td><td>{}</td><td>{:?}</td></tr>",
            view::palette::hex(r.robot),
            r.robot,
            r.mean_tracking_error_m * 100.0,
            r.max_tracking_error_m * 100.0,
            r.mean_speed * 100.0,
            r.max_speed * 100.0,
            r.min_obstacle_distance_m * 100.0,
            r.commands,
            r.packets_sent,
            r.stale_stops,
            r.last_wheels
        );
    }
    let mut latency_rows = String::new();
    for h in &m.latency.hops {
        let _ = write!(
            latency_rows,
            "<tr><td style=\"text-align:left\">{}</td><td>{}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{}</td><td>{}</td></tr>",
            h.hop,
            h.count,
            h.p50_us,
            h.p90_us,
            h.p99_us,
            h.p999_us,
            h.max_us,
            h.mean_us,
            h.std_us,
            h.dropped,
            h.superseded
        );
    }
    let html = format!(
        r#"<!doctype html><html><head><meta charset="utf-8"><title>Perimeter run: {name}</title>
<style>body{{font-family:sans-serif;margin:2em;color:#222}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:4px 8px;text-align:right}}</style></head><body>
<h1>Perimeter run: {name}</h1>
{verdict}
<p>Ended: {ending}. Phase reached: {phase}. Plan {dur:.1} s long, gathering took {gather:.1} s, {covered:.1} s of plan time covered.</p>
<h2>Arena, plan and tracks</h2>{arena}
<h2>Figures</h2>
<p>Tracking error: mean {mean:.2} cm, max {max:.2} cm. Gaps between neighbours along the boundary: largest {lg:.2}, smallest {sg:.2} × L/N ({spacing} spacing).
Revisit time: the longest any point of the boundary waited between two robots was {revisit:.2} s, {ratio:.2} × its ideal share L̄/(N v) (over the escort L̄/(N v) = {ideal:.2} s).
Open boundary (where no wall or obstacle guards it): {open:.2} m of it on average; its longest wait {open_revisit:.2} s, where robots spread over it alone would give L̄_open/(N v) = {open_ideal:.2} s.
Closest approach to an obstacle or wall: {obs:.1} cm (body radius {radius:.1} cm).</p>
<h2>Over time: tracking error, speed, spacing</h2>{series}
<h2>The plan and the planner's search tree</h2>{plan}
<h2>Latency per hop, camera capture to the robot link</h2>
<p>Logarithmic latency axis, 10 bins per decade; bar heights relative to each hop's tallest bin; dashed: median and 99th percentile.</p>{histograms}
<table><tr><th>hop (µs)</th><th>count</th><th>p50</th><th>p90</th><th>p99</th><th>p99.9</th><th>max</th><th>mean</th><th>std</th><th>dropped</th><th>superseded</th></tr>{latency_rows}</table>
<p>Camera: {camera}. Frames received {frames}, dropped {dropped}; commands published {cmds}, not written to a link {unwritten}.</p>
<table><tr><th>robot</th><th>mean err (cm)</th><th>max err (cm)</th><th>mean speed (cm/s)</th><th>max speed (cm/s)</th><th>min obstacle (cm)</th><th>commands</th><th>packets</th><th>stale stops</th><th>last wheels</th></tr>{rows}</table>
</body></html>
"#,
        name = m.scenario,
        verdict = crate::verdict::html(m, verdict),
        ending = m.ending,
        phase = m.phase,
        dur = m.plan_duration_s,
        gather = m.gather_time_s,
        covered = m.plan_time_covered_s,
        arena = arena_svg(scenario, rec, m),
        series = series_svg(rec, m, verdict),
        plan = plan_svg(dir, scenario, rec),
        histograms = latency_svg(lat),
        mean = m.mean_tracking_error_m * 100.0,
        max = m.max_tracking_error_m * 100.0,
        lg = m.largest_gap,
        sg = m.smallest_gap,
        spacing = m.spacing,
        revisit = m.guard.revisit_time_s,
        ratio = m.guard.revisit_ratio,
        ideal = m.guard.ideal_revisit_s,
        open = m.guard.open_mean_length_m,
        open_revisit = m.guard.open_revisit_time_s,
        open_ideal = m.guard.open_ideal_revisit_s,
        obs = m.min_obstacle_distance_m * 100.0,
        radius = m.body_radius_m * 100.0,
        camera = m.camera,
        frames = m.frames_received,
        dropped = m.frames_dropped,
        cmds = m.commands_published,
        unwritten = m.commands_not_written,
    );
    std::fs::write(dir.join("report.html"), html).context("write report.html")?;
    Ok(())
}
