//! The room: arena walls and obstacles, and the clearance of a boundary polygon from them.
//!
//! Obstacles are solid parry shapes in one `Compound` (non-convex polygons are split into
//! triangles by ear clipping), so a boundary that overlaps an obstacle, or lies inside one, has
//! distance 0. An obstacle lying wholly inside the region does not touch the boundary at all,
//! which is why the paper's check misses it: each obstacle keeps one interior point, tested for
//! containment in the region's polygon separately.

use crate::bound_grid::BoundGrid;
use crate::polygon;
use crate::scenario::{Arena, ObstacleShape, Scenario};
use nalgebra::Vector2;
use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::query::{self, PointQuery};
use parry2d_f64::shape::{Compound, ConvexPolygon, Segment, SharedShape};
use region::shapes::ShapeModel;

/// What limits a clearance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Blocker {
    /// Obstacle index (into `Map::names`).
    Obstacle(usize),
    /// The arena boundary.
    Wall,
}

/// Clearance of a region from the room.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    /// Distance from the boundary polygon to the nearest obstacle or wall; 0 when overlapping.
    pub distance: f64,
    /// What is nearest.
    pub nearest: Blocker,
    /// An obstacle lying inside the region, if any.
    pub contains: Option<usize>,
}

/// The room, ready for queries.
pub struct Map {
    arena: Arena,
    compound: Option<Compound>,
    part_owner: Vec<usize>,
    names: Vec<String>,
    interior_points: Vec<Vector2<f64>>,
    outlines: Vec<Outline>,
    /// Obstacle-distance bounds for non-convex regions (built only for those models).
    bounds: Option<BoundGrid>,
    /// Per-edge lower bounds, reused between queries.
    edge_bounds: Vec<(f64, usize)>,
}

/// An obstacle's exact outline (for verification and pictures).
#[derive(Debug, Clone, PartialEq)]
pub enum Outline {
    /// Polygon vertices, counter-clockwise.
    Polygon(Vec<Vector2<f64>>),
    /// Centre and radius.
    Circle(Vector2<f64>, f64),
}

fn v(p: Vector2<f64>) -> Vector {
    Vector::new(p.x, p.y)
}

impl Map {
    /// Builds the room of a scenario.
    pub fn new(scenario: &Scenario) -> Map {
        let mut parts: Vec<(Pose, SharedShape)> = Vec::new();
        let mut part_owner = Vec::new();
        let mut names = Vec::new();
        let mut interior_points = Vec::new();
        let mut outlines = Vec::new();
        for (i, (name, o)) in scenario.obstacles.iter().enumerate() {
            names.push(name.clone());
            match o {
                ObstacleShape::Rectangle {
                    center,
                    size,
                    angle_deg,
                    ..
                } => {
                    let c = Vector2::new(center[0], center[1]);
                    let angle = angle_deg.to_radians();
                    parts.push((
                        Pose::new(v(c), angle),
                        SharedShape::cuboid(size[0] / 2.0, size[1] / 2.0),
                    ));
                    part_owner.push(i);
                    interior_points.push(c);
                    let (s, co) = angle.sin_cos();
                    let corners =
                        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(sx, sy)| {
                            let (x, y) = (sx * size[0] / 2.0, sy * size[1] / 2.0);
                            c + Vector2::new(co * x - s * y, s * x + co * y)
                        });
                    outlines.push(Outline::Polygon(corners.to_vec()));
                }
                ObstacleShape::Circle { center, radius, .. } => {
                    let c = Vector2::new(center[0], center[1]);
                    parts.push((Pose::new(v(c), 0.0), SharedShape::ball(*radius)));
                    part_owner.push(i);
                    interior_points.push(c);
                    outlines.push(Outline::Circle(c, *radius));
                }
                ObstacleShape::Polygon { points, .. } => {
                    let mut pts: Vec<Vector2<f64>> =
                        points.iter().map(|&[x, y]| Vector2::new(x, y)).collect();
                    if polygon::area(&pts) < 0.0 {
                        pts.reverse();
                    }
                    let triangles = polygon::ear_clip(&pts);
                    for tri in &triangles {
                        if let Some(shape) =
                            ConvexPolygon::from_convex_polyline(tri.iter().map(|&p| v(p)).collect())
                        {
                            parts.push((Pose::IDENTITY, SharedShape::new(shape)));
                            part_owner.push(i);
                        }
                    }
                    interior_points
                        .push((triangles[0][0] + triangles[0][1] + triangles[0][2]) / 3.0);
                    outlines.push(Outline::Polygon(pts));
                }
            }
        }
        let compound = (!parts.is_empty()).then(|| Compound::new(parts));
        let non_convex = matches!(scenario.shape.model, ShapeModel::CrookedEgg { .. });
        let bounds = compound.as_ref().filter(|_| non_convex).map(|_| {
            let a = scenario.arena;
            BoundGrid::new(
                Vector2::new(a.min[0], a.min[1]),
                Vector2::new(a.max[0], a.max[1]),
            )
        });
        Map {
            arena: scenario.arena,
            compound,
            part_owner,
            names,
            interior_points,
            outlines,
            bounds,
            edge_bounds: Vec::with_capacity(scenario.planner.polygon_points),
        }
    }

    /// Obstacle names.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Obstacle outlines.
    pub fn outlines(&self) -> &[Outline] {
        &self.outlines
    }

    /// The arena.
    pub fn arena(&self) -> Arena {
        self.arena
    }

    /// Name of a blocker for messages.
    pub fn describe(&self, b: Blocker) -> String {
        match b {
            Blocker::Obstacle(i) => format!("obstacle '{}'", self.names[i]),
            Blocker::Wall => "the arena wall".to_string(),
        }
    }

    fn wall_distance(&self, p: Vector2<f64>) -> f64 {
        let a = self.arena;
        (p.x - a.min[0])
            .min(a.max[0] - p.x)
            .min(p.y - a.min[1])
            .min(a.max[1] - p.y)
    }

    /// Clearance of the closed boundary polygon `polygon` (counter-clockwise, as many points as
    /// the scenario's `polygon_points`); `convex` when the region is convex (ellipses).
    pub fn clearance(&mut self, polygon: &[Vector2<f64>], convex: bool) -> Clearance {
        let mut best = Clearance {
            distance: f64::INFINITY,
            nearest: Blocker::Wall,
            contains: None,
        };
        for &p in polygon {
            best.distance = best.distance.min(self.wall_distance(p).max(0.0));
        }
        let Some(compound) = &self.compound else {
            return best;
        };
        // A convex region is queried as a solid: one GJK per nearby obstacle part, and an
        // obstacle inside the region has distance 0 like one that overlaps it.
        if convex
            && let Some(solid) =
                ConvexPolygon::from_convex_polyline(polygon.iter().map(|&p| v(p)).collect())
        {
            if let Ok(d) = query::distance(&Pose::IDENTITY, &solid, &Pose::IDENTITY, compound)
                && d.distance < best.distance
            {
                best.distance = d.distance;
                best.nearest = Blocker::Obstacle(self.part_owner[d.subshape2 as usize]);
                if d.distance == 0.0 {
                    best.contains = self
                        .interior_points
                        .iter()
                        .position(|&p| polygon::winding_number(polygon, p) != 0);
                }
            }
            return best;
        }
        // Branch and bound over the edges: exact distances only for edges whose lower bound
        // (from the grid) is below the best exact distance so far, nearest first.
        // (A degenerate "convex" polygon lands here without a grid: every edge is exact.)
        let n = polygon.len();
        self.edge_bounds.clear();
        self.edge_bounds.extend((0..n).map(|i| {
            let (a, b) = (polygon[i], polygon[(i + 1) % n]);
            let lb = self.bounds.as_mut().map_or(f64::NEG_INFINITY, |g| {
                g.lower_bound((a + b) / 2.0, (b - a).norm() / 2.0, |p| {
                    compound.distance_to_point(&Pose::IDENTITY, v(p), true)
                })
            });
            (lb, i)
        }));
        self.edge_bounds
            .sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
        for &(lb, i) in &self.edge_bounds {
            // Nothing beats a bound above the best, or an overlap.
            if lb >= best.distance || best.distance == 0.0 {
                break;
            }
            let edge = Segment::new(v(polygon[i]), v(polygon[(i + 1) % n]));
            if let Ok(d) = query::distance(&Pose::IDENTITY, &edge, &Pose::IDENTITY, compound)
                && d.distance < best.distance
            {
                best.distance = d.distance;
                best.nearest = Blocker::Obstacle(self.part_owner[d.subshape2 as usize]);
            }
        }
        let (lo, hi) = polygon.iter().fold(
            (
                Vector2::repeat(f64::INFINITY),
                Vector2::repeat(f64::NEG_INFINITY),
            ),
            |(lo, hi), p| (lo.inf(p), hi.sup(p)),
        );
        best.contains = self.interior_points.iter().position(|&p| {
            p.x >= lo.x
                && p.x <= hi.x
                && p.y >= lo.y
                && p.y <= hi.y
                && polygon::winding_number(polygon, p) != 0
        });
        best
    }

    /// Distance from p to the nearest obstacle or wall, and which it is.
    pub fn nearest(&self, p: Vector2<f64>) -> (f64, Blocker) {
        let wall = self.point_distance_wall(p);
        let mut best = (wall, Blocker::Wall);
        for i in 0..self.names().len() {
            let d = self.obstacle_distance(i, p);
            if d < best.0 {
                best = (d, Blocker::Obstacle(i));
            }
        }
        best
    }

    /// Distance from a point to the arena wall (0 outside).
    pub fn point_distance_wall(&self, p: Vector2<f64>) -> f64 {
        self.wall_distance(p).max(0.0)
    }

    /// Distance from a point to obstacle `i` (0 inside it).
    pub fn obstacle_distance(&self, i: usize, p: Vector2<f64>) -> f64 {
        let Some(c) = &self.compound else {
            return f64::INFINITY;
        };
        c.shapes()
            .iter()
            .zip(&self.part_owner)
            .filter(|(_, owner)| **owner == i)
            .map(|((pose, shape), _)| shape.distance_to_point(pose, v(p), true))
            .fold(f64::INFINITY, f64::min)
    }

    /// Distance from a point to the nearest obstacle or wall (0 inside an obstacle or outside the
    /// arena).
    pub fn point_distance(&self, p: Vector2<f64>) -> f64 {
        let wall = self.wall_distance(p).max(0.0);
        match &self.compound {
            Some(c) => wall.min(c.distance_to_point(&Pose::IDENTITY, v(p), true)),
            None => wall,
        }
    }
}
