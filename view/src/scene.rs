//! What the recorder hears, turned into the view channels: the scene (arena, obstacles, the
//! region at its current plan time, the robots as oriented shapes with their ids, each robot's
//! desired point S_i(t)), the robots' poses, per-robot figures and per-hop latency. The same
//! producer feeds the recording (`run.mcap`) and the live server, so both show the same thing.

use crate::palette;
use crate::schemas;
use bus::{GuardHeader, LinkStatus, PlanHeader, PlanSegment, PlanState, PoseFrame, WheelCommand};
use latency::{Analysis, Chain};
use nalgebra::Vector2;
use planner::map::{Map, Outline};
use planner::polygon::ear_clip;
use planner::protect::Protection;
use planner::scenario::Scenario;
use region::Boundary;
use region::arclength::ArcLength;
use region::guard::GuardProfile;
use serde_json::{Value, json};
use std::collections::VecDeque;
use std::sync::Arc;
use tracker::Desired;
use tracker::placement::{arc_position, offset_point, plan_time};

/// The scene and the figures are published at most this often (capture time): the 3D panel
/// and the page redraw at that rate, and a recording stays small.
const SCENE_EVERY_NS: u64 = 100_000_000;
/// In a recording the static arena entity is repeated this often, so that the file opened or
/// seeked anywhere shows it within a second.
const ARENA_EVERY_NS: u64 = 1_000_000_000;
/// Window of the measured speed: over single frames the camera noise dominates.
const SPEED_WINDOW_NS: u64 = 200_000_000;
/// Points of the drawn region's outline.
const REGION_POINTS: usize = 48;
/// Height of the drawn robots (m): e-pucks are about this tall.
const ROBOT_HEIGHT: f64 = 0.05;

/// The scene channel.
pub const SCENE: usize = 0;
/// The robots' poses channel.
pub const POSES: usize = 1;
/// The per-hop latency channel.
pub const LATENCY: usize = 2;
/// The first per-robot figures channel (robot k's is `FIGURES + k`).
pub const FIGURES: usize = 3;

/// A channel: topic, schema name and JSON schema.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// Topic.
    pub topic: String,
    /// Schema name (Foxglove's well-known names for the scene and the poses).
    pub schema_name: String,
    /// JSON schema.
    pub schema: Value,
}

/// The view channels for `robots` robots, indexed by [`SCENE`], [`POSES`], [`LATENCY`] and
/// [`FIGURES`].
pub fn channels(robots: u32) -> Vec<Channel> {
    let c = |topic: String, schema: Value| Channel {
        topic,
        schema_name: schema["title"].as_str().unwrap_or_default().to_string(),
        schema,
    };
    let mut v = vec![
        c("/scene".into(), schemas::scene_update()),
        c("/robots/poses".into(), schemas::poses_in_frame()),
        c("/latency".into(), schemas::hop_latency()),
    ];
    v.extend((0..robots).map(|k| c(format!("/robots/{k}/figures"), schemas::robot_figures())));
    v
}

/// The plan as the view draws it.
struct Plan {
    header: PlanHeader,
    boundary: Arc<Boundary>,
    /// (robot id, its trajectory) while the plan clock runs.
    trajectories: Vec<(u32, Desired)>,
}

/// The producer: feed it every message in order, it emits (channel, log time, JSON bytes).
pub struct View {
    robots: u32,
    radius: f64,
    arena: serde_json::Value,
    /// The room, and what of the region's boundary its walls and obstacles guard.
    map: Map,
    protection: Protection,
    plan: Option<Plan>,
    /// The newest guard profile with its plan id.
    guard: Option<(u64, Arc<GuardProfile>)>,
    /// Guard profiles that did not decode (left out, as the trackers leave them).
    refused_guards: u64,
    latency: Analysis,
    tracks: Vec<VecDeque<(u64, Vector2<f64>)>>,
    last_scene: Option<u64>,
    last_arena: Option<u64>,
    arena_every_ns: u64,
}

fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn colour(rgb: [u8; 3], a: f64) -> Value {
    let c = |x: u8| f64::from(x) / 255.0;
    json!({"r": c(rgb[0]), "g": c(rgb[1]), "b": c(rgb[2]), "a": a})
}

/// `x` to `decimals` places: the scene needs no more than a tenth of a millimetre (the camera's
/// noise is millimetres), and short numbers keep the recording small.
fn round(x: f64, decimals: i32) -> f64 {
    let k = 10f64.powi(decimals);
    (x * k).round() / k
}

fn point(p: Vector2<f64>, z: f64) -> Value {
    json!({"x": round(p.x, 4), "y": round(p.y, 4), "z": round(z, 4)})
}

/// A pose at `p` turned by `theta` about the vertical.
fn pose(p: Vector2<f64>, z: f64, theta: f64) -> Value {
    json!({"position": point(p, z),
           "orientation": {"x": 0.0, "y": 0.0, "z": round((theta / 2.0).sin(), 5),
                           "w": round((theta / 2.0).cos(), 5)}})
}

fn level() -> Value {
    pose(Vector2::zeros(), 0.0, 0.0)
}

/// How long a robot or a desired point stays drawn without an update: a robot the camera lost
/// disappears instead of standing where it was last seen.
const SEEN_FOR_NS: u64 = 500_000_000;

/// Entity `id` at `ns`, kept `lifetime_ns` (0: until replaced).
fn entity(id: &str, ns: u64, lifetime_ns: u64, parts: Value) -> Value {
    let mut e = json!({"timestamp": stamp(ns), "frame_id": "world", "id": id,
        "lifetime": stamp(lifetime_ns), "frame_locked": false, "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [],
        "triangles": [], "texts": [], "models": []});
    if let (Some(e), Some(parts)) = (e.as_object_mut(), parts.as_object()) {
        for (k, v) in parts {
            e.insert(k.clone(), v.clone());
        }
    }
    e
}

fn line_loop(points: &[Vector2<f64>], thickness: f64, c: Value) -> Value {
    line(1, points, thickness, c)
}

/// A Foxglove `LinePrimitive` of `kind` (0 strip, 1 loop).
fn line(kind: u8, points: &[Vector2<f64>], thickness: f64, c: Value) -> Value {
    let pts: Vec<Value> = points.iter().map(|p| point(*p, 0.0)).collect();
    json!({"type": kind, "pose": level(), "thickness": thickness, "scale_invariant": false,
           "points": pts, "color": c, "colors": [], "indices": []})
}

/// The arena's walls and obstacles, in the world frame (metres).
fn arena_entity(scenario: &Scenario) -> Value {
    let corners = scenario.arena.corners();
    let grey = json!({"r": 0.33, "g": 0.33, "b": 0.33, "a": 1.0});
    let mut lines = vec![line_loop(
        &corners,
        0.01,
        json!({"r": 0.1, "g": 0.1, "b": 0.1, "a": 1.0}),
    )];
    let mut triangles = Vec::new();
    let mut cylinders = Vec::new();
    for o in Map::new(scenario).outlines() {
        match o {
            Outline::Polygon(pts) => {
                lines.push(line_loop(pts, 0.005, grey.clone()));
                let pts: Vec<Value> = ear_clip(pts)
                    .iter()
                    .flatten()
                    .map(|p| point(*p, 0.0))
                    .collect();
                triangles.push(json!({"pose": level(), "points": pts, "color": grey,
                                      "colors": [], "indices": []}));
            }
            Outline::Circle(c, r) => cylinders.push(json!({
                "pose": pose(*c, ROBOT_HEIGHT / 2.0, 0.0),
                "size": {"x": 2.0 * r, "y": 2.0 * r, "z": ROBOT_HEIGHT},
                "bottom_scale": 1.0, "top_scale": 1.0, "color": grey})),
        }
    }
    json!({"lines": lines, "triangles": triangles, "cylinders": cylinders})
}

impl View {
    /// A view of `scenario`'s room for robots `0..robots`.
    pub fn new(scenario: &Scenario, robots: u32) -> View {
        View {
            robots,
            radius: scenario.robots.radius,
            arena: arena_entity(scenario),
            map: Map::new(scenario),
            protection: Protection::of(scenario),
            plan: None,
            guard: None,
            refused_guards: 0,
            latency: Analysis::default(),
            tracks: vec![VecDeque::new(); robots as usize],
            last_scene: None,
            last_arena: None,
            arena_every_ns: ARENA_EVERY_NS,
        }
    }

    /// The arena with every scene update, for live viewers: one that has just connected draws
    /// the whole picture from its first message.
    pub fn arena_in_every_scene(mut self) -> View {
        self.arena_every_ns = 0;
        self
    }

    /// The plan's guard profile (open spacing): the trackers need it to follow the plan, and so
    /// do the targets drawn. A profile the trackers would refuse is left out, counted (the
    /// region's entity says how many, in its metadata) and said.
    pub fn guard(&mut self, h: &GuardHeader, values: &[f32]) {
        match region::wire::guard_from_wire(h, values) {
            Ok(p) => {
                self.guard = Some((h.plan_id, Arc::new(p)));
                // A plan that came first is followed from now on.
                if let Some(p) = self.plan.take() {
                    let segments = region::wire::to_wire(&p.boundary);
                    self.plan(&p.header, &segments);
                }
            }
            Err(why) => {
                self.refused_guards += 1;
                if self.refused_guards == 1 || self.refused_guards.is_multiple_of(100) {
                    eprintln!(
                        "view: the guard profile of plan {} is left out, as the trackers refuse it: {why} ({} so far)",
                        h.plan_id, self.refused_guards
                    );
                }
            }
        }
    }

    /// Guard profiles left out because they did not decode.
    pub fn refused_guards(&self) -> u64 {
        self.refused_guards
    }

    /// The current plan (published again on every state change).
    pub fn plan(&mut self, h: &PlanHeader, segments: &[PlanSegment]) {
        if self.plan.as_ref().is_some_and(|p| p.header == *h) {
            return;
        }
        let Ok(b) = region::wire::from_wire(h.model, h.area, segments) else {
            self.plan = None;
            return;
        };
        let boundary = Arc::new(b);
        let running = h.start_ns > 0 && h.state() != Ok(PlanState::Armed);
        // What the trackers follow: the header's spacing, the same computation.
        // A robot lost is no longer followed: no target, no tracking error, not in the gaps.
        let trajectories = if running {
            let guard = self
                .guard
                .as_ref()
                .filter(|(id, _)| *id == h.plan_id)
                .map(|(_, p)| p);
            let mut fleet = tracker::desired::fleet(&boundary, h, guard);
            fleet.retain(|(id, _)| h.escorting(*id).is_some());
            fleet
        } else {
            Vec::new()
        };
        self.plan = Some(Plan {
            header: *h,
            boundary,
            trajectories,
        });
    }

    /// A wheel command (for the latency chain).
    pub fn command(&mut self, c: &WheelCommand) {
        self.latency.command(c);
    }

    /// A link status: completes a frame's way to a robot, emitted on [`LATENCY`].
    pub fn link(&mut self, l: &LinkStatus, out: &mut impl FnMut(usize, u64, Vec<u8>)) {
        if let Some(chain) = self.latency.link(l) {
            out(LATENCY, chain.stamps[0], hop_json(&chain));
        }
    }

    /// A pose frame: the poses on [`POSES`], and at most every 100 ms of capture time the scene
    /// on [`SCENE`] and each robot's figures.
    pub fn frame(&mut self, f: &PoseFrame, out: &mut impl FnMut(usize, u64, Vec<u8>)) {
        self.latency.frame(f);
        let ns = f.capture_ns;
        let visible: Vec<_> = f.poses().iter().filter(|p| p.visible != 0).collect();
        let poses: Vec<Value> = visible
            .iter()
            .map(|p| pose(Vector2::new(p.x, p.y), 0.0, p.theta))
            .collect();
        out(
            POSES,
            ns,
            bytes(&json!({"timestamp": stamp(ns), "frame_id": "world", "poses": poses})),
        );
        for p in &visible {
            if let Some(track) = self.tracks.get_mut(p.id as usize) {
                track.push_back((ns, Vector2::new(p.x, p.y)));
                while track.len() > 2 && track[1].0 + SPEED_WINDOW_NS <= ns {
                    track.pop_front();
                }
            }
        }
        if self.last_scene.is_some_and(|t| ns < t + SCENE_EVERY_NS) {
            return;
        }
        self.last_scene = Some(ns);
        let with_arena = self
            .last_arena
            .is_none_or(|t| ns >= t + self.arena_every_ns);
        if with_arena {
            self.last_arena = Some(ns);
        }
        let scene = self.scene(f, with_arena);
        out(SCENE, ns, bytes(&scene));
        for (k, v) in self.figures(f) {
            out(FIGURES + k as usize, ns, bytes(&v));
        }
    }

    /// Plan time at capture stamp `ns`, once the plan clock runs.
    fn plan_time(&self, ns: u64) -> Option<(&Plan, f64)> {
        let p = self.plan.as_ref()?;
        let running = p.header.start_ns > 0 && p.header.state() != Ok(PlanState::Armed);
        (running && ns >= p.header.start_ns).then(|| (p, plan_time(&p.header, &p.boundary, ns)))
    }

    fn scene(&self, f: &PoseFrame, with_arena: bool) -> Value {
        let ns = f.capture_ns;
        let mut entities = Vec::new();
        if with_arena {
            entities.push(entity("arena", ns, 0, self.arena.clone()));
        }
        if let Some(p) = &self.plan {
            let b = &p.boundary;
            let t = self
                .plan_time(ns)
                .map(|(_, t)| t)
                .unwrap_or(b.t_start())
                .clamp(b.t_start(), b.t_end());
            let outline = b.model().polygon(&b.config(t), REGION_POINTS);
            let blue = json!({"r": 0.2, "g": 0.3, "b": 0.8, "a": 1.0});
            let mut lines = vec![line_loop(&outline, 0.006, blue)];
            // The stretches a wall or an obstacle guards: thick, dark, after the outline.
            let arc = ArcLength::new(b, t);
            let dark = json!({"r": 0.15, "g": 0.15, "b": 0.2, "a": 0.8});
            for (a, e) in self.protection.at(&self.map, b, t).arcs {
                let n = ((e - a) * REGION_POINTS as f64).ceil().max(2.0) as usize;
                let pts: Vec<Vector2<f64>> = (0..=n)
                    .map(|j| {
                        let lam = a + (e - a) * j as f64 / n as f64;
                        b.eval(t, arc.inverse(lam * arc.length())).p
                    })
                    .collect();
                lines.push(line(0, &pts, 0.016, dark.clone()));
            }
            let mut parts = json!({"lines": lines});
            if self.refused_guards > 0 {
                parts["metadata"] = json!([{"key": "refused guard profiles",
                    "value": self.refused_guards.to_string()}]);
            }
            entities.push(entity("region", ns, 0, parts));
        }
        let r = self.radius;
        for p in f.poses().iter().filter(|p| p.visible != 0) {
            let c = Vector2::new(p.x, p.y);
            let rgb = palette::rgb(p.id);
            entities.push(entity(
                &format!("robot/{}", p.id),
                ns,
                SEEN_FOR_NS,
                json!({
                    "cylinders": [{"pose": pose(c, ROBOT_HEIGHT / 2.0, p.theta),
                        "size": {"x": 2.0 * r, "y": 2.0 * r, "z": ROBOT_HEIGHT},
                        "bottom_scale": 1.0, "top_scale": 1.0, "color": colour(rgb, 1.0)}],
                    "arrows": [{"pose": pose(c, ROBOT_HEIGHT + 0.005, p.theta),
                        "shaft_length": 0.7 * r, "shaft_diameter": 0.2 * r,
                        "head_length": 0.5 * r, "head_diameter": 0.5 * r,
                        "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}}],
                    "texts": [{"pose": pose(c + Vector2::new(0.0, 1.6 * r), ROBOT_HEIGHT, 0.0),
                        "billboard": true, "font_size": 14.0, "scale_invariant": true,
                        "color": colour(rgb, 1.0), "text": p.id.to_string()}],
                }),
            ));
        }
        if let Some((plan, t)) = self.plan_time(ns) {
            for (id, traj) in &plan.trajectories {
                let s = traj.sample(t).position;
                entities.push(entity(
                    &format!("target/{id}"),
                    ns,
                    SEEN_FOR_NS,
                    json!({
                    "spheres": [{"pose": pose(s, 0.01, 0.0),
                        "size": {"x": 0.6 * r, "y": 0.6 * r, "z": 0.6 * r},
                        "color": colour(palette::rgb(*id), 0.6)}]}),
                ));
            }
        }
        json!({"deletions": [], "entities": entities})
    }

    /// Each robot's speed and, while the plan runs, its tracking error and its gaps.
    fn figures(&self, f: &PoseFrame) -> Vec<(u32, Value)> {
        let ns = f.capture_ns;
        let running = self.plan_time(ns);
        // Positions along the boundary of every robot's controlled point (all must be seen).
        let gaps = running.and_then(|(p, t)| {
            let d = p.header.d;
            let pts: Option<Vec<(u32, Vector2<f64>)>> = p
                .trajectories
                .iter()
                .map(|(id, _)| f.visible(*id).map(|q| (*id, offset_point(q, d))))
                .collect();
            let pts = pts.filter(|v| v.len() >= 2)?;
            let arc = ArcLength::new(&p.boundary, t);
            let even = arc.length() / pts.len() as f64;
            let mut along: Vec<(f64, u32)> = pts
                .iter()
                .map(|(id, q)| (arc_position(&p.boundary, &arc, t, *q), *id))
                .collect();
            along.sort_by(|a, b| a.0.total_cmp(&b.0));
            let m = along.len();
            let len = arc.length();
            Some(
                (0..m)
                    .map(|i| {
                        let ahead = (along[(i + 1) % m].0 - along[i].0).rem_euclid(len);
                        let behind = (along[i].0 - along[(i + m - 1) % m].0).rem_euclid(len);
                        (along[i].1, ahead / even, behind / even)
                    })
                    .collect::<Vec<_>>(),
            )
        });
        (0..self.robots)
            .filter_map(|id| {
                let q = f.visible(id)?;
                let track = &self.tracks[id as usize];
                let speed = match (track.front(), track.back()) {
                    (Some(a), Some(b)) if b.0 > a.0 => {
                        (b.1 - a.1).norm() / ((b.0 - a.0) as f64 * 1e-9)
                    }
                    _ => 0.0,
                };
                let mut v = json!({"robot": id, "speed_m_s": speed});
                if let Some((p, t)) = running {
                    v["plan_time_s"] = json!(t - p.boundary.t_start());
                    if let Some((_, traj)) = p.trajectories.iter().find(|(r, _)| *r == id) {
                        v["tracking_error_m"] =
                            json!((traj.sample(t).position - offset_point(q, p.header.d)).norm());
                    }
                    if let Some((_, ahead, behind)) =
                        gaps.iter().flatten().find(|(r, _, _)| *r == id)
                    {
                        v["gap_ahead"] = json!(ahead);
                        v["gap_behind"] = json!(behind);
                    }
                }
                Some((id, v))
            })
            .collect()
    }
}

fn bytes(v: &Value) -> Vec<u8> {
    serde_json::to_vec(v).unwrap_or_default()
}

fn hop_json(c: &Chain) -> Vec<u8> {
    let us = |a: usize, b: usize| c.stamps[b].saturating_sub(c.stamps[a]) as f64 * 1e-3;
    bytes(&json!({"robot": c.robot, "frame": c.frame,
        "capture_to_bridge_us": us(0, 1), "bridge_to_tracker_us": us(1, 2), "tracker_us": us(2, 3),
        "tracker_to_driver_us": us(3, 4), "driver_to_wire_us": us(4, 5), "end_to_end_us": us(0, 5)}))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::validate::check;
    use bus::{Assignment, RobotPose};
    use region::Segment;
    use region::ShapeModel;

    fn lab() -> Scenario {
        Scenario::parse(
            planner::scenario::EPUCK_LAB,
            std::path::Path::new("lab.toml"),
        )
        .unwrap()
    }

    /// A 4 s plan translating an ellipse to the right, started at 1 s, 4 robots spread on it.
    fn plan() -> (PlanHeader, Vec<PlanSegment>) {
        let model = ShapeModel::RotatedEllipse { area: 0.06 };
        let seg = Segment {
            t0: 0.0,
            duration: 4.0,
            q: [0.2, 0.0, 0.3, 0.6],
            qd: [0.0, 0.0, 0.02, 0.0],
            u: [0.0; 4],
        };
        let b = Boundary::new(model, vec![seg]).unwrap();
        let (code, area) = region::wire::model_code(b.model());
        let mut h = PlanHeader {
            plan_id: 1,
            start_ns: 1_000_000_000,
            state: PlanState::Running.code(),
            model: code,
            area,
            speed: 0.08,
            d: 0.02,
            robot_count: 4,
            ..Default::default()
        };
        for k in 0..4 {
            h.assignments[k] = Assignment {
                robot_id: k as u32,
                s0: k as f64 / 4.0,
                ..Default::default()
            };
        }
        (h, region::wire::to_wire(&b))
    }

    /// Frame `k` (33 ms apart) with the robots where their trajectories want them: the
    /// controlled point (2 cm ahead, heading +x) on S_i(t).
    fn frame(k: u64, trajectories: &[(u32, Desired)]) -> PoseFrame {
        let capture_ns = 1_000_000_000 + k * 33_000_000;
        let t = k as f64 * 0.033;
        let mut f = PoseFrame {
            sequence: k,
            capture_ns,
            count: 4,
            ..Default::default()
        };
        for i in 0..4 {
            let p = trajectories[i].1.sample(t).position - Vector2::new(0.02, 0.0);
            f.robots[i] = RobotPose {
                id: i as u32,
                visible: 1,
                x: p.x,
                y: p.y,
                theta: 0.0,
                ..Default::default()
            };
        }
        f
    }

    #[test]
    fn every_view_message_satisfies_its_schema_and_shows_the_robots() {
        let sc = lab();
        let channels = channels(4);
        let mut view = View::new(&sc, 4);
        let (h, segs) = plan();
        view.plan(&h, &segs);
        let b = Arc::new(region::wire::from_wire(h.model, h.area, &segs).unwrap());
        let trajectories = tracker::desired::fleet(&b, &h, None);
        let mut out: Vec<(usize, u64, Value)> = Vec::new();
        for k in 0..40 {
            view.frame(&frame(k, &trajectories), &mut |c, ns, d| {
                out.push((c, ns, serde_json::from_slice(&d).unwrap()))
            });
        }
        for (c, _, v) in &out {
            check(&channels[*c].schema, v)
                .unwrap_or_else(|e| panic!("{}: {e}\n{v}", channels[*c].topic));
        }
        let on = |c: usize| out.iter().filter(move |m| m.0 == c).map(|m| &m.2);
        assert_eq!(on(POSES).count(), 40);
        assert!(on(POSES).all(|v| v["poses"].as_array().unwrap().len() == 4));
        // 40 frames 33 ms apart: a scene every 100 ms of capture time, the arena with the first.
        let scenes: Vec<&Value> = on(SCENE).collect();
        assert_eq!(scenes.len(), 10);
        let ids = |v: &Value| -> Vec<String> {
            v["entities"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| e["id"].as_str().unwrap().to_string())
                .collect()
        };
        assert_eq!(
            ids(scenes[0]),
            [
                "arena", "region", "robot/0", "robot/1", "robot/2", "robot/3", "target/0",
                "target/1", "target/2", "target/3"
            ]
        );
        assert!(!ids(scenes[1]).contains(&"arena".to_string()));
        // The arena: its walls, 3 rectangles (lines and filled triangles) and the round bin.
        let arena = &scenes[0]["entities"][0];
        assert_eq!(arena["lines"].as_array().unwrap().len(), 4);
        assert_eq!(arena["triangles"].as_array().unwrap().len(), 3);
        assert_eq!(arena["cylinders"][0]["size"]["x"], 0.16);
        // Robot 2 is drawn where it is, in its colour, with its id.
        let last = frame(36, &trajectories);
        let robot2 = scenes[9]["entities"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["id"] == "robot/2")
            .unwrap();
        let c = &robot2["cylinders"][0];
        assert!((c["pose"]["position"]["x"].as_f64().unwrap() - last.robots[2].x).abs() < 1e-4);
        assert_eq!(
            c["color"]["g"].as_f64().unwrap(),
            f64::from(palette::rgb(2)[1]) / 255.0
        );
        assert_eq!(robot2["texts"][0]["text"], "2");
        // On their trajectories: no tracking error, the gaps (a quarter lap apart) even, the
        // speed the plan's 8 cm/s.
        let figures: Vec<&Value> = on(FIGURES + 1).collect();
        assert_eq!(figures.len(), 10);
        let f = figures[9];
        assert!(f["tracking_error_m"].as_f64().unwrap() < 1e-6, "{f}");
        assert!((f["gap_ahead"].as_f64().unwrap() - 1.0).abs() < 0.1, "{f}");
        assert!((f["gap_behind"].as_f64().unwrap() - 1.0).abs() < 0.1, "{f}");
        assert!(
            (f["speed_m_s"].as_f64().unwrap() - 0.08).abs() < 0.01,
            "{f}"
        );
    }

    /// A guard profile the trackers would refuse is left out of what is drawn, and the region's
    /// entity says how many were, in metadata that still satisfies the scene's schema.
    #[test]
    fn a_refused_guard_profile_is_counted_on_the_region() {
        let sc = lab();
        let channels = channels(4);
        let mut view = View::new(&sc, 4);
        let (h, segs) = plan();
        view.plan(&h, &segs);
        let b = Arc::new(region::wire::from_wire(h.model, h.area, &segs).unwrap());
        let trajectories = tracker::desired::fleet(&b, &h, None);
        let bad = GuardHeader {
            plan_id: h.plan_id,
            speedup: 2.0,
            t0: 0.0,
            dt: 1.0,
            cells: 4,
            value_count: 4,
        };
        let metadata = |view: &mut View, k: u64| -> Value {
            let mut scene = None;
            view.frame(&frame(k, &trajectories), &mut |c, _, d| {
                if c == SCENE {
                    scene = Some(serde_json::from_slice::<Value>(&d).unwrap());
                }
            });
            let scene = scene.expect("a scene");
            check(&channels[SCENE].schema, &scene).unwrap();
            scene["entities"]
                .as_array()
                .unwrap()
                .iter()
                .find(|e| e["id"] == "region")
                .unwrap()["metadata"]
                .clone()
        };
        assert_eq!(metadata(&mut view, 0), json!([]));
        view.guard(&bad, &[0.0, 2.0, 0.0, 0.0]);
        view.guard(&bad, &[0.0, f32::NAN, 0.0, 0.0]);
        assert_eq!(view.refused_guards(), 2);
        assert!(view.guard.is_none(), "a refused profile is not used");
        assert_eq!(
            metadata(&mut view, 10),
            json!([{"key": "refused guard profiles", "value": "2"}])
        );
        // A good one is used and the count stays.
        view.guard(&bad, &[0.0, 0.5, 0.0, 0.0]);
        assert!(view.guard.is_some());
        assert_eq!(view.refused_guards(), 2);
    }
}
