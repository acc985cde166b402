//! Whether the robots fit on the boundary: N bodies of radius r side by side take N · 2r of
//! boundary, so a region whose boundary is ever shorter cannot hold them (they would overlap
//! even evenly spaced). Checked on the scenario before anything starts (the shortest boundary
//! any admissible shape can have), which covers every plan, whose shapes verification keeps
//! within the bounds; `plan` reports the shortest boundary a plan has.

use crate::polygon;
use crate::scenario::Scenario;
use region::boundary::Segment;
use region::shapes::ShapeModel;
use std::f64::consts::PI;

/// Points of the polygon whose perimeter is measured (a polygon is never longer than its curve).
const POINTS: usize = 512;

/// Boundary length the scenario's robots take side by side (m).
pub fn needed(scenario: &Scenario) -> f64 {
    scenario.robots.count as f64 * 2.0 * scenario.robots.radius
}

/// A lower bound on the boundary length of every admissible shape (m): the circle of the same
/// area for constant-area models (the isoperimetric inequality), the smallest admissible
/// ellipse's perimeter (Ramanujan's lower estimate is below the true one) for free ellipses.
pub fn shortest_admissible(scenario: &Scenario) -> f64 {
    let model = scenario.shape.model;
    match model {
        ShapeModel::Ellipse => {
            let (a, b) = (scenario.shape.lower[0], scenario.shape.lower[1]);
            // The perimeter grows with both axes. Ramanujan's second approximation
            // π (a + b)(1 + 3h/(10 + √(4 − 3h))), h = ((a − b)/(a + b))², is below the true
            // perimeter by less than 1e-4 relative for any aspect; a further 1e-3 keeps it a
            // lower bound.
            let h = ((a - b) / (a + b)).powi(2);
            PI * (a + b) * (1.0 + 3.0 * h / (10.0 + (4.0 - 3.0 * h).sqrt())) * (1.0 - 1e-3)
        }
        _ => {
            let area = model.area_constant().unwrap_or(0.0);
            2.0 * (PI * area).sqrt()
        }
    }
}

/// The shortest boundary over a plan's segments (polygon perimeter at each segment's start, end
/// and 16 points between) and when (m, s).
pub fn shortest_on_plan(model: &ShapeModel, segments: &[Segment]) -> (f64, f64) {
    let mut best = (f64::INFINITY, 0.0);
    for s in segments {
        for i in 0..=16 {
            let dt = s.duration * i as f64 / 16.0;
            let (q, _) = s.state_after(dt);
            let l = polygon::perimeter(&model.polygon(&q, POINTS));
            if l < best.0 {
                best = (l, s.t0 + dt);
            }
        }
    }
    best
}

/// Why the robots do not fit, as a sentence with the numbers, or None.
pub fn check_scenario(scenario: &Scenario) -> Option<String> {
    let (need, have) = (needed(scenario), shortest_admissible(scenario));
    (need > have).then(|| {
        format!(
            "{} robots of radius {} m need {need:.3} m of boundary side by side, but the region's boundary can be as short as {have:.3} m",
            scenario.robots.count, scenario.robots.radius
        )
    })
}

/// A warning when evenly spaced robots would leave less than one body's length between
/// neighbours on the shortest admissible boundary: with tracking errors or the bunching of
/// constant-speed patrols they will touch.
pub fn crowding(scenario: &Scenario) -> Option<String> {
    let have = shortest_admissible(scenario);
    let (n, r) = (scenario.robots.count as f64, scenario.robots.radius);
    (n * 4.0 * r > have && check_scenario(scenario).is_none()).then(|| {
        format!(
            "{} robots of radius {r} m leave {:.3} m between neighbours on the shortest boundary ({have:.3} m), less than a body (≥ {:.3} m wanted): expect robots to touch",
            scenario.robots.count,
            have / n - 2.0 * r,
            2.0 * r
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isoperimetric_and_ramanujan_bounds_hold_against_polygons() {
        // A disc's perimeter 2πr from its area πr², and ellipses measured as fine polygons.
        let area: f64 = 0.06;
        let r = (area / PI).sqrt();
        assert!((2.0 * (PI * area).sqrt() - 2.0 * PI * r).abs() < 1e-12);
        for (a, b) in [(0.3, 0.3), (0.5, 0.1), (1.0, 0.01), (0.2, 0.19)] {
            let q = [a, b, 0.0, 0.0];
            let fine = polygon::perimeter(&ShapeModel::Ellipse.polygon(&q, 20_000));
            let h: f64 = ((a - b) / (a + b)).powi(2);
            let ramanujan = PI * (a + b) * (1.0 + 3.0 * h / (10.0 + (4.0 - 3.0 * h).sqrt()));
            assert!(
                ramanujan * (1.0 - 1e-3) < fine,
                "{a} {b}: {ramanujan} vs {fine}"
            );
            assert!((ramanujan - fine).abs() / fine < 1e-3, "{a} {b}");
        }
    }
}
