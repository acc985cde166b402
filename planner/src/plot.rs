//! Pictures of a plan as SVG: arena, obstacles, the region drawn at regular times from start
//! (blue) to goal (red) with the stretches a wall or an obstacle guards (`protect`) thick and
//! dark, the centroid path, optionally the search tree (like the paper's Fig. 1, 3–5).

use crate::map::{Map, Outline};
use crate::protect::Protection;
use crate::scenario::Scenario;
use nalgebra::Vector2;
use region::arclength::ArcLength;
use region::boundary::Boundary;
use std::fmt::Write;

/// Tree edges as (parent centroid, child centroid).
pub type TreeEdges = Vec<(Vector2<f64>, Vector2<f64>)>;

/// A search tree as JSON, `{"vertices": [{"x", "y", "parent"}]}` (the region's centroid at
/// each vertex; `parent` an index or null), as `planner plan --tree` and `planner run --tree`
/// write it.
pub fn tree_json(model: &region::ShapeModel, tree: &[crate::rrt::Vertex]) -> serde_json::Value {
    let vertices: Vec<serde_json::Value> = tree
        .iter()
        .map(|v| {
            let c = model.centroid(&v.state.q);
            serde_json::json!({ "x": c.x, "y": c.y, "parent": v.parent })
        })
        .collect();
    serde_json::json!({ "vertices": vertices })
}

/// The edges of a tree written by [`tree_json`]; None if `json` is not such a tree.
pub fn tree_edges(json: &serde_json::Value) -> Option<TreeEdges> {
    let vertices = json["vertices"].as_array()?;
    let point = |v: &serde_json::Value| {
        Vector2::new(
            v["x"].as_f64().unwrap_or(f64::NAN),
            v["y"].as_f64().unwrap_or(f64::NAN),
        )
    };
    Some(
        vertices
            .iter()
            .filter_map(|v| {
                v["parent"]
                    .as_u64()
                    .and_then(|p| vertices.get(p as usize))
                    .map(|parent| (point(parent), point(v)))
            })
            .collect(),
    )
}

/// Renders the plan; `frames` outlines are drawn evenly in time.
pub fn svg(
    scenario: &Scenario,
    map: &Map,
    boundary: &Boundary,
    frames: usize,
    tree: Option<&TreeEdges>,
) -> String {
    let outlines = map.outlines();
    let a = scenario.arena;
    let (w, h) = (a.max[0] - a.min[0], a.max[1] - a.min[1]);
    let px = 900.0 / w.max(h);
    // SVG's y axis points down; flip so the picture reads like the arena.
    let x = |p: Vector2<f64>| (p.x - a.min[0]) * px;
    let y = |p: Vector2<f64>| (a.max[1] - p.y) * px;
    let path = |pts: &[Vector2<f64>], close: bool| {
        let mut d = String::new();
        for (i, p) in pts.iter().enumerate() {
            let _ = write!(
                d,
                "{}{:.2},{:.2} ",
                if i == 0 { "M" } else { "L" },
                x(*p),
                y(*p)
            );
        }
        if close {
            d.push('Z');
        }
        d
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{:.0}" height="{:.0}" viewBox="0 0 {:.0} {:.0}">"#,
        w * px,
        h * px,
        w * px,
        h * px
    );
    let _ = writeln!(
        s,
        r##"<rect x="0" y="0" width="{:.1}" height="{:.1}" fill="#fbfbf7" stroke="#222" stroke-width="3"/>"##,
        w * px,
        h * px
    );
    for o in outlines {
        match o {
            Outline::Polygon(pts) => {
                let _ = writeln!(
                    s,
                    r##"<path d="{}" fill="#555" stroke="#222"/>"##,
                    path(pts, true)
                );
            }
            Outline::Circle(c, r) => {
                let _ = writeln!(
                    s,
                    r##"<circle cx="{:.2}" cy="{:.2}" r="{:.2}" fill="#555" stroke="#222"/>"##,
                    x(*c),
                    y(*c),
                    r * px
                );
            }
        }
    }
    if let Some(edges) = tree {
        let mut d = String::new();
        for (p, q) in edges {
            let _ = write!(d, "M{:.1},{:.1} L{:.1},{:.1} ", x(*p), y(*p), x(*q), y(*q));
        }
        let _ = writeln!(
            s,
            r##"<path d="{d}" stroke="#9a9" stroke-width="0.6" fill="none"/>"##
        );
    }
    let model = boundary.model();
    let protection = Protection::of(scenario);
    let (t0, t1) = (boundary.t_start(), boundary.t_end());
    let centres: Vec<Vector2<f64>> = (0..=400)
        .map(|i| model.centroid(&boundary.config(t0 + (t1 - t0) * i as f64 / 400.0)))
        .collect();
    let frames = frames.max(2);
    for i in 0..frames {
        let f = i as f64 / (frames - 1) as f64;
        let q = boundary.config(t0 + (t1 - t0) * f);
        let pts = model.polygon(&q, 160);
        let (r, b) = ((40.0 + 200.0 * f) as u8, (240.0 - 200.0 * f) as u8);
        let _ = writeln!(
            s,
            r##"<path d="{}" fill="none" stroke="#{r:02x}50{b:02x}" stroke-width="1.6"/>"##,
            path(&pts, true)
        );
        // The stretches a wall or an obstacle guards, thick and dark over the outline.
        let t = t0 + (t1 - t0) * f;
        let arc = ArcLength::new(boundary, t);
        for (a, e) in protection.at(map, boundary, t).arcs {
            let n = ((e - a) * 160.0).ceil().max(2.0) as usize;
            let pts: Vec<Vector2<f64>> = (0..=n)
                .map(|j| {
                    let lam = a + (e - a) * j as f64 / n as f64;
                    boundary.eval(t, arc.inverse(lam * arc.length())).p
                })
                .collect();
            let _ = writeln!(
                s,
                r##"<path d="{}" fill="none" stroke="#333" stroke-width="4" stroke-opacity="0.6" stroke-linecap="round"/>"##,
                path(&pts, false)
            );
        }
    }
    let _ = writeln!(
        s,
        r##"<path d="{}" fill="none" stroke="#c80" stroke-width="2" stroke-dasharray="6 4"/>"##,
        path(&centres, false)
    );
    let [gx, gy] = scenario.goal.point(&scenario.shape.model);
    let g = Vector2::new(gx, gy);
    let _ = writeln!(
        s,
        r##"<circle cx="{:.2}" cy="{:.2}" r="{:.2}" fill="none" stroke="#d22" stroke-width="2"/>"##,
        x(g),
        y(g),
        (scenario.goal.tolerance.max(goal_radius(scenario)) * px).max(3.0)
    );
    let _ = writeln!(
        s,
        r##"<text x="8" y="20" font-family="sans-serif" font-size="14" fill="#222">{} — {} segments, t_f = {:.1} s</text>"##,
        scenario.name,
        boundary.segments().len(),
        t1 - t0
    );
    s.push_str("</svg>\n");
    s
}

/// Radius drawn around a goal point given by q's centre coordinates: their larger tolerance.
fn goal_radius(scenario: &Scenario) -> f64 {
    let (ci, cj) = scenario.shape.model.centre_indices();
    [ci, cj]
        .iter()
        .filter_map(|&j| scenario.goal.coordinates[j].map(|c| c.1))
        .fold(0.0, f64::max)
}
