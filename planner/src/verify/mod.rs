//! `planner verify`: re-checks a plan against its scenario with separate, simpler code than the
//! planner's checker — brute-force geometry on a finer polygon, γ_t by finite differences of
//! points, dense time sampling — so a bug in one is unlikely to hide in the other.
//!
//! The time step is derived from the plan itself: with V the largest boundary speed found on a
//! first pass (plus 25 %), samples are Δt = margin / (4V) apart, so no boundary point moves more
//! than a quarter of the margin between two samples.
//!
//! In even spacing the robots' own speeds are checked too ([`robot_speed`]): at the same
//! samples (every 8th first, the others where the fastest robot could be), by finite differences
//! of robots' positions taken on dense polygons.

pub(crate) mod robot_speed;

use crate::map::Outline;
use crate::outline;
use crate::polygon::{self, winding_number};
use crate::scenario::{ObstacleShape, Scenario, Spacing};
use nalgebra::Vector2;
use region::boundary::Segment;
use region::guard::GuardProfile;
use region::shapes::{Config, MAX_DOF};

/// Points of the verification polygon.
const FINE: usize = 512;

/// What verification found.
#[derive(Debug, Clone, PartialEq)]
pub struct VerifyReport {
    /// Smallest boundary clearance from obstacles and walls over all samples (m).
    pub min_clearance: f64,
    /// When (s) and where (boundary point) it happens.
    pub min_clearance_at: (f64, Vector2<f64>),
    /// What it is measured against.
    pub min_clearance_against: String,
    /// Largest boundary speed |γ_t| sampled (m/s).
    pub max_boundary_speed: f64,
    /// When it happens (s).
    pub max_boundary_speed_at: f64,
    /// Even spacing: the largest speed a robot anywhere on the boundary needs (m/s); 0 for
    /// constant speed.
    pub max_robot_speed: f64,
    /// When it happens (s).
    pub max_robot_speed_at: f64,
    /// Smallest radius of curvature of the boundary over all samples (m): the tightest turn
    /// a robot following it makes.
    pub min_turn_radius: f64,
    /// When it happens (s).
    pub min_turn_radius_at: f64,
    /// Largest relative deviation of the polygon's area from the model's constant area.
    pub area_error: f64,
    /// Time samples checked.
    pub samples: usize,
    /// Their spacing (s).
    pub dt: f64,
    /// Every failed check, as a sentence.
    pub failures: Vec<String>,
}

impl VerifyReport {
    /// True when every check passed.
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

fn point_segment(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    let ab = b - a;
    let t = if ab.norm_squared() > 0.0 {
        ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).norm()
}

fn segments_intersect(a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>, d: Vector2<f64>) -> bool {
    let o = |p: Vector2<f64>, q: Vector2<f64>, r: Vector2<f64>| (q - p).perp(&(r - p));
    o(a, b, c) * o(a, b, d) <= 0.0 && o(c, d, a) * o(c, d, b) <= 0.0
}

fn segment_segment(a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>, d: Vector2<f64>) -> f64 {
    if segments_intersect(a, b, c, d) {
        return 0.0;
    }
    point_segment(a, c, d)
        .min(point_segment(b, c, d))
        .min(point_segment(c, a, b))
        .min(point_segment(d, a, b))
}

/// Clearance of the region `poly` from one obstacle outline; `Err(())` if it encloses it.
fn obstacle_clearance(poly: &[Vector2<f64>], outline: &Outline) -> Result<(f64, Vector2<f64>), ()> {
    let n = poly.len();
    let mut best = (f64::INFINITY, poly[0]);
    match outline {
        Outline::Circle(c, r) => {
            if winding_number(poly, *c) != 0 {
                return Err(());
            }
            for i in 0..n {
                let d = point_segment(*c, poly[i], poly[(i + 1) % n]) - r;
                if d < best.0 {
                    best = (d.max(0.0), poly[i]);
                }
            }
        }
        Outline::Polygon(obs) => {
            if obs.iter().any(|&p| winding_number(poly, p) != 0) {
                return Err(());
            }
            if poly.iter().any(|&p| winding_number(obs, p) != 0) {
                return Ok((0.0, poly[0]));
            }
            let m = obs.len();
            // Every vertex's distance to the obstacle bounds the chords' from above; a chord
            // is at least its nearer end's distance less half its length away, so only the
            // chords that bound lets come under the nearest vertex are measured pair by pair.
            let to_obstacle = |p: Vector2<f64>| {
                (0..m)
                    .map(|k| point_segment(p, obs[k], obs[(k + 1) % m]))
                    .fold(f64::INFINITY, f64::min)
            };
            let vertex: Vec<f64> = poly.iter().map(|&p| to_obstacle(p)).collect();
            let nearest = vertex.iter().copied().fold(f64::INFINITY, f64::min);
            for i in 0..n {
                let (a, b) = (poly[i], poly[(i + 1) % n]);
                if vertex[i].min(vertex[(i + 1) % n]) - 0.5 * (b - a).norm() > nearest {
                    continue;
                }
                for k in 0..m {
                    let d = segment_segment(a, b, obs[k], obs[(k + 1) % m]);
                    if d < best.0 {
                        best = (d, poly[i]);
                    }
                }
            }
        }
    }
    Ok(best)
}

fn bounding_box(points: &[Vector2<f64>]) -> (Vector2<f64>, Vector2<f64>) {
    points.iter().fold(
        (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(p), hi.sup(p)),
    )
}

fn outlines(scenario: &Scenario) -> Vec<(String, Outline)> {
    // Built here from the scenario directly, not from the planner's map.
    scenario
        .obstacles
        .iter()
        .map(|(name, o)| {
            let outline = match o {
                ObstacleShape::Circle { center, radius, .. } => {
                    Outline::Circle(Vector2::new(center[0], center[1]), *radius)
                }
                ObstacleShape::Rectangle {
                    center,
                    size,
                    angle_deg,
                    ..
                } => {
                    let (s, c) = angle_deg.to_radians().sin_cos();
                    let pts = [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)]
                        .iter()
                        .map(|&(u, v)| {
                            let (x, y) = (u * size[0], v * size[1]);
                            Vector2::new(center[0] + c * x - s * y, center[1] + s * x + c * y)
                        })
                        .collect();
                    Outline::Polygon(pts)
                }
                ObstacleShape::Polygon { points, .. } => {
                    Outline::Polygon(points.iter().map(|&[x, y]| Vector2::new(x, y)).collect())
                }
            };
            (name.clone(), outline)
        })
        .collect()
}

/// q and q̇ of a raw segment chain at time t (own evaluation, not `Boundary`'s).
fn state(segments: &[Segment], t: f64) -> (Config, Config) {
    let seg = segments
        .iter()
        .rev()
        .find(|s| s.t0 <= t)
        .unwrap_or(&segments[0]);
    let dt = (t - seg.t0).clamp(0.0, seg.duration);
    let mut q = [0.0; MAX_DOF];
    let mut qd = [0.0; MAX_DOF];
    for j in 0..MAX_DOF {
        q[j] = seg.q[j] + seg.qd[j] * dt + 0.5 * seg.u[j] * dt * dt;
        qd[j] = seg.qd[j] + seg.u[j] * dt;
    }
    (q, qd)
}

/// Checks a plan's segments against the scenario.
pub fn verify(scenario: &Scenario, segments: &[Segment]) -> VerifyReport {
    verify_guarded(scenario, segments, None)
}

/// [`verify`] with the plan's guard profile, by which the robots share the boundary in open
/// spacing (without one, open spacing is checked as even spacing; in the other spacings it is
/// not used).
pub fn verify_guarded(
    scenario: &Scenario,
    segments: &[Segment],
    guard: Option<&GuardProfile>,
) -> VerifyReport {
    let model = scenario.shape.model;
    let dof = model.dof();
    let names = model.parameter_names();
    let mut failures = Vec::new();
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()));

    // Continuity, start, limits.
    for i in 1..segments.len() {
        let (p, s) = (&segments[i - 1], &segments[i]);
        let t = p.duration;
        for j in 0..dof {
            let (q_end, qd_end) = (
                p.q[j] + p.qd[j] * t + 0.5 * p.u[j] * t * t,
                p.qd[j] + p.u[j] * t,
            );
            if !close(q_end, s.q[j]) || !close(qd_end, s.qd[j]) || !close(p.t0 + t, s.t0) {
                failures.push(format!(
                    "not C¹ at knot {i} ({} at t = {:.3} s)",
                    names[j], s.t0
                ));
                break;
            }
        }
    }
    let first = &segments[0];
    if (0..dof).any(|j| !close(first.q[j], scenario.start[j]) || first.qd[j] != 0.0) {
        failures
            .push("the plan does not start at rest at the scenario's start configuration".into());
    }
    for (i, s) in segments.iter().enumerate() {
        for j in 0..dof {
            let qd_end = s.qd[j] + s.u[j] * s.duration;
            if s.u[j].abs() > scenario.u_max[j] * (1.0 + 1e-9) + 1e-12 {
                failures.push(format!(
                    "segment {i}: |u_{}| = {} exceeds u_max = {}",
                    names[j],
                    s.u[j].abs(),
                    scenario.u_max[j]
                ));
            }
            if s.qd[j].abs().max(qd_end.abs()) > scenario.v_max[j] * (1.0 + 1e-9) + 1e-12 {
                failures.push(format!(
                    "segment {i}: |q̇_{}| exceeds v_max = {}",
                    names[j], scenario.v_max[j]
                ));
            }
        }
    }

    // Goal.
    let t_end = segments.last().map(|s| s.t0 + s.duration).unwrap_or(0.0);
    let (q_end, qd_end) = state(segments, t_end);
    if let Some(centre) = scenario.goal.centroid {
        let miss = (model.centroid(&q_end) - Vector2::new(centre[0], centre[1])).norm();
        if miss > scenario.goal.tolerance * (1.0 + 1e-9) {
            failures.push(format!(
                "the plan ends {miss:.3} m from the goal centre (tolerance {} m)",
                scenario.goal.tolerance
            ));
        }
    }
    for (j, g) in scenario.goal.coordinates.iter().enumerate().take(dof) {
        if let Some((v, tol)) = g
            && (q_end[j] - v).abs() > tol * (1.0 + 1e-9) + 1e-12
        {
            failures.push(format!(
                "final {} = {:.4} is outside goal {v} ± {tol}",
                names[j], q_end[j]
            ));
        }
    }
    if qd_end[..dof].iter().any(|v| v.abs() > 1e-9) {
        failures.push("the plan does not end at rest".into());
    }

    // Boundary speed by central differences of points, γ_t ≈ (Φ(s, τ(t+h)) − Φ(s, τ(t−h)))/2h,
    // clamped inside each segment so the difference never straddles a knot.
    // The largest over the 64 points Φ(k/64, ·), traced as model.point computes them.
    let speed_ring = outline::ring(&model, 64);
    let (mut before, mut after) = (Vec::with_capacity(64), Vec::with_capacity(64));
    let mut fastest_point = |seg: &Segment, t: f64| {
        let h = (1e-6f64).min(seg.duration / 4.0);
        let (ta, tb) = ((t - h).max(seg.t0), (t + h).min(seg.t0 + seg.duration));
        outline::trace(
            &model,
            &seg.state_after(ta - seg.t0).0,
            &speed_ring,
            &mut before,
        );
        outline::trace(
            &model,
            &seg.state_after(tb - seg.t0).0,
            &speed_ring,
            &mut after,
        );
        before
            .iter()
            .zip(&after)
            .map(|(a, b)| ((b - a) / (tb - ta)).norm())
            .fold(0.0, f64::max)
    };
    let mut v_est: f64 = 0.0;
    for seg in segments {
        for i in 0..=4 {
            v_est = v_est.max(fastest_point(seg, seg.t0 + seg.duration * i as f64 / 4.0));
        }
    }
    let margin = scenario.margin();
    let dt = if v_est > 0.0 {
        margin / (4.0 * 1.25 * v_est)
    } else {
        f64::INFINITY
    };

    let obstacles = outlines(scenario);
    let boxes: Vec<(Vector2<f64>, Vector2<f64>)> = obstacles
        .iter()
        .map(|(_, o)| match o {
            Outline::Circle(c, r) => (c - Vector2::repeat(*r), c + Vector2::repeat(*r)),
            Outline::Polygon(p) => bounding_box(p),
        })
        .collect();
    // Each obstacle's bounding disc (centre, radius).
    let discs: Vec<(Vector2<f64>, f64)> = obstacles
        .iter()
        .map(|(_, o)| match o {
            Outline::Circle(c, r) => (*c, *r),
            Outline::Polygon(p) => {
                let c = p.iter().sum::<Vector2<f64>>() / p.len() as f64;
                (c, p.iter().map(|v| (v - c).norm()).fold(0.0, f64::max))
            }
        })
        .collect();
    let arena = scenario.arena;
    let chord = model.curvature_bound(&scenario.shape.lower, &scenario.shape.upper)
        / (8.0 * (FINE * FINE) as f64);
    let mut report = VerifyReport {
        min_clearance: f64::INFINITY,
        min_clearance_at: (0.0, Vector2::zeros()),
        min_clearance_against: String::new(),
        max_boundary_speed: 0.0,
        max_boundary_speed_at: 0.0,
        max_robot_speed: 0.0,
        max_robot_speed_at: 0.0,
        min_turn_radius: f64::INFINITY,
        min_turn_radius_at: 0.0,
        area_error: 0.0,
        samples: 0,
        dt,
        failures: Vec::new(),
    };
    let even = scenario.robots.spacing.shares().then(|| {
        let guard = guard.filter(|_| scenario.robots.spacing == Spacing::Open);
        robot_speed::RobotSpeeds::guarded(&model, guard.cloned())
    });
    let mut enclosure_reported = false;
    let ring = outline::ring(&model, FINE);
    let mut poly: Vec<Vector2<f64>> = Vec::with_capacity(FINE);
    for seg in segments {
        let n = ((seg.duration / dt).ceil() as usize).max(1);
        for i in 0..=n {
            let t = seg.t0 + seg.duration * i as f64 / n as f64;
            let (q, _) = seg.state_after(t - seg.t0);
            report.samples += 1;
            if (0..dof).any(|j| {
                q[j] < scenario.shape.lower[j] - 1e-9 || q[j] > scenario.shape.upper[j] + 1e-9
            }) {
                failures.push(format!(
                    "at t = {t:.3} s the configuration leaves the scenario's parameter bounds"
                ));
            }
            // The same points as model.point(k / FINE, q) (tested bit for bit), without the
            // trigonometry per point.
            outline::trace(&model, &q, &ring, &mut poly);
            if let Some(area) = model.area_constant() {
                report.area_error = report
                    .area_error
                    .max((polygon::area(&poly) - area).abs() / area);
            }
            let (lo, hi) = bounding_box(&poly);
            // The nearest point to a wall is one of the box's extremes: the polygon's wall
            // clearance is the box's, and the point is looked for only when it is a new least.
            let wall_of = |p: &Vector2<f64>| {
                (p.x - arena.min[0])
                    .min(arena.max[0] - p.x)
                    .min(p.y - arena.min[1])
                    .min(arena.max[1] - p.y)
            };
            let wall = (lo.x - arena.min[0])
                .min(arena.max[0] - hi.x)
                .min(lo.y - arena.min[1])
                .min(arena.max[1] - hi.y);
            if wall < report.min_clearance
                && let Some(&p) = poly.iter().find(|p| wall_of(p) == wall)
            {
                (
                    report.min_clearance,
                    report.min_clearance_at,
                    report.min_clearance_against,
                ) = (wall, (t, p), "the arena wall".into());
            }
            // One square root: the longest chord's is the longest of theirs.
            let closing = poly[0] - poly[poly.len() - 1];
            let half_chord = 0.5
                * poly
                    .windows(2)
                    .map(|w| (w[1] - w[0]).norm_squared())
                    .fold(closing.norm_squared(), f64::max)
                    .sqrt();
            for (((name, outline), (olo, ohi)), &(centre, radius)) in
                obstacles.iter().zip(&boxes).zip(&discs)
            {
                // Box-to-box distance is a lower bound of the true one: an obstacle whose box is
                // farther than the smallest clearance found so far cannot lower it (nor lie
                // inside the region).
                let gap = (olo - hi).sup(&(lo - ohi)).sup(&Vector2::zeros()).norm();
                if gap >= report.min_clearance {
                    continue;
                }
                // A tighter bound where the region is large: every point of the polygon is
                // within half a chord of a vertex, so no point comes nearer the obstacle's disc
                // than the nearest vertex less that. With the disc's centre outside the region
                // and the bound positive, the disc lies outside it, and so does the obstacle.
                let near = poly
                    .iter()
                    .map(|p| (p - centre).norm_squared())
                    .fold(f64::INFINITY, f64::min)
                    .sqrt()
                    - radius
                    - half_chord;
                if near >= report.min_clearance.max(0.0)
                    && near > 0.0
                    && winding_number(&poly, centre) == 0
                {
                    continue;
                }
                match obstacle_clearance(&poly, outline) {
                    Ok((d, p)) if d < report.min_clearance => {
                        (
                            report.min_clearance,
                            report.min_clearance_at,
                            report.min_clearance_against,
                        ) = (d, (t, p), format!("obstacle '{name}'"));
                    }
                    Ok(_) => {}
                    Err(()) if !enclosure_reported => {
                        enclosure_reported = true;
                        failures.push(format!(
                            "at t = {t:.3} s obstacle '{name}' lies inside the region"
                        ));
                    }
                    Err(()) => {}
                }
            }
            // Radius of curvature |Φ_s|³ / |Φ_s × Φ_ss| at every fourth polygon point (it varies
            // slowly along the curve; the egg's pole, where it vanishes, is at s = 0 and ½),
            // from the ring's sines: the same evaluation as at s = k / FINE, bit for bit.
            for k in (0..FINE).step_by(4) {
                let e = model.eval_trig(ring[k], &q);
                let cross = e.ds.perp(&e.dss).abs();
                let r = if cross > 0.0 {
                    e.ds.norm().powi(3) / cross
                } else if e.ds.norm() > 0.0 {
                    f64::INFINITY
                } else {
                    0.0
                };
                if r < report.min_turn_radius {
                    (report.min_turn_radius, report.min_turn_radius_at) = (r, t);
                }
            }
            let v = fastest_point(seg, t);
            if v > report.max_boundary_speed {
                (report.max_boundary_speed, report.max_boundary_speed_at) = (v, t);
            }
        }
    }
    if let Some(speeds) = &even {
        // At the same samples (most of them only where the fastest robot could be).
        (report.max_robot_speed, report.max_robot_speed_at) =
            speeds.fastest(segments, scenario.robots.speed, dt);
    }
    if report.min_clearance < margin - chord - 1e-9 {
        let (t, p) = report.min_clearance_at;
        failures.push(format!(
            "clearance {:.4} m from {} at t = {t:.3} s near ({:.3}, {:.3}) is below the margin {margin:.4} m",
            report.min_clearance, report.min_clearance_against, p.x, p.y
        ));
    }
    let robots = &scenario.robots;
    let top = (1.0 - scenario.safety.speed_margin) * robots.top_speed;
    if even.is_none() && report.max_boundary_speed > scenario.speed_limit() * (1.0 + 1e-6) {
        failures.push(format!(
            "boundary speed {:.4} m/s at t = {:.3} s exceeds (1 − ε)·v = {:.4} m/s",
            report.max_boundary_speed,
            report.max_boundary_speed_at,
            scenario.speed_limit()
        ));
    }
    // Finite differences over a millisecond: 1e-4 relative covers their error.
    if even.is_some() && report.max_robot_speed > top * (1.0 + 1e-4) {
        failures.push(format!(
            "{} spacing at {} m/s needs a robot to move at {:.4} m/s at t = {:.3} s, above (1 − ε) × top speed = {top:.4} m/s",
            robots.spacing.name(),
            robots.speed,
            report.max_robot_speed,
            report.max_robot_speed_at
        ));
    }
    let turn = scenario.min_turn_radius();
    if report.min_turn_radius < turn * (1.0 - 1e-6) {
        failures.push(format!(
            "the boundary turns with radius {:.4} m at t = {:.3} s, below min_turn_radius = {turn} m",
            report.min_turn_radius, report.min_turn_radius_at
        ));
    }
    if report.area_error > 1e-3 {
        failures.push(format!(
            "area deviates by {:.2e} (relative) from the model's constant",
            report.area_error
        ));
    }
    failures.dedup();
    report.failures = failures;
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use region::shapes::ShapeModel;

    /// The pruned clearance from a polygon obstacle against every pair of chord and edge, on
    /// random ellipses near random triangles and quadrilaterals: the same distance, at the
    /// same point.
    #[test]
    fn obstacle_clearance_equals_every_pair() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let model = ShapeModel::RotatedEllipse { area: 0.05 };
        let mut near = 0;
        for _ in 0..200 {
            let q = [
                rng.random_range(0.1..0.25),
                rng.random_range(0.3..0.7),
                rng.random_range(0.3..0.7),
                rng.random_range(-3.0..3.0),
            ];
            // Coarse polygons too, whose long chords pass nearer than their ends.
            let poly = model.polygon(&q, [10, 24, 96][rng.random_range(0..3)]);
            let centre = Vector2::new(rng.random_range(0.0..1.0), rng.random_range(0.0..1.0));
            let corners = rng.random_range(3..5);
            let obs: Vec<Vector2<f64>> = (0..corners)
                .map(|k| {
                    let angle = std::f64::consts::TAU * (k as f64 + rng.random_range(0.0..0.8))
                        / corners as f64;
                    centre + Vector2::new(angle.cos(), angle.sin()) * rng.random_range(0.02..0.2)
                })
                .collect();
            let Ok(pruned) = obstacle_clearance(&poly, &Outline::Polygon(obs.clone())) else {
                continue;
            };
            if pruned.0 == 0.0 {
                continue;
            }
            let (n, m) = (poly.len(), obs.len());
            let mut every = (f64::INFINITY, poly[0]);
            for i in 0..n {
                for k in 0..m {
                    let d = segment_segment(poly[i], poly[(i + 1) % n], obs[k], obs[(k + 1) % m]);
                    if d < every.0 {
                        every = (d, poly[i]);
                    }
                }
            }
            assert_eq!(pruned, every);
            near += usize::from(every.0 < 0.05);
        }
        assert!(near >= 10, "only {near} obstacles came within 5 cm");
    }
}
