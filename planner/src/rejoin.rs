//! Where a lost robot that is back rejoins the escort: at a largest gap, from where it stands.
//!
//! A robot back from a loss (seen again, link up, battery not low, an operator's word) stands
//! where it stopped. The fleet circulates past it: the boundary point nearest its controlled
//! point, as a share of the perimeter ahead of the fleet's phase, drifts back through every gap
//! once a lap. It rejoins when that point lies in the middle third of a largest gap (every gap
//! at most 5 % longer), within `reach` of its controlled point, with a straight drive to it clear
//! of walls and obstacles and no robot within the clearance of its body; the fleet then
//! re-spaces to N shares with it in that gap ([`crate::respace`], the joining robot slowing
//! down like the others), and its tracker drives it onto its place. Once a window has settled
//! every gap is as large as the others, so "a largest gap" is the gap it stands by.
//!
//! Until then it waits, stopped: a robot left behind by the region (farther than `reach`) waits
//! until the boundary comes back to it, which for a region that has moved on may be never.

use crate::map::Map;
use bus::{PlanHeader, RobotPose};
use nalgebra::Vector2;
use region::Boundary;
use region::arclength::ArcLength;
use tracker::even::Phase;

/// Gaps within this factor of the largest count as largest.
const LARGEST: f64 = 1.05;
/// The joining robot's place must be at least this fraction of its gap from either end.
const MIDDLE: f64 = 1.0 / 3.0;
/// Step of the straight drive's clearance check (m).
const PATH_STEP: f64 = 0.005;

/// Why a robot that is back does not rejoin yet.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Wait {
    /// Its controlled point is farther than `reach` from the boundary.
    #[error("it stands {distance:.3} m from the boundary (it rejoins within {reach} m)")]
    Far {
        /// Distance to the boundary (m).
        distance: f64,
        /// The reach asked (m).
        reach: f64,
    },
    /// A wall or an obstacle lies on its straight drive to the boundary.
    #[error(
        "a wall or an obstacle lies between it and the boundary ({clearance:.3} m from its body's centre on the way)"
    )]
    Obstructed {
        /// Least distance of the drive's centre to a wall or obstacle (m).
        clearance: f64,
    },
    /// Its place on the boundary is not in the middle of a largest gap (yet: the gaps come by).
    #[error("the boundary beside it is not in the middle of a largest gap")]
    NotInGap,
    /// A robot escorting is too close to it.
    #[error("robot {robot} is {distance:.3} m from it")]
    Crowded {
        /// The robot.
        robot: u32,
        /// Its controlled point's distance to the joining robot's centre (m).
        distance: f64,
    },
}

/// What rejoining asks of the room and the robots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rules {
    /// Farthest a robot's controlled point may be from the boundary to rejoin (m).
    pub reach: f64,
    /// The robots' body radius (m): the drive keeps its centre this far from walls.
    pub radius: f64,
    /// Controlled point of an escorting robot to the joining robot's centre (m).
    pub clearance: f64,
    /// The controlled point's offset ahead of the centre (m).
    pub d: f64,
}

/// The offset (perimeter fraction ahead of the fleet's phase at plan time `t0`) at which the
/// robot at `pose` joins `header`'s escorting robots (their windows over), or why not yet.
pub fn slot(
    boundary: &Boundary,
    phase: &Phase,
    header: &PlanHeader,
    map: &Map,
    t0: f64,
    pose: &RobotPose,
    rules: Rules,
) -> Result<f64, Wait> {
    let centre = Vector2::new(pose.x, pose.y);
    let point = centre + rules.d * Vector2::new(pose.theta.cos(), pose.theta.sin());
    let (s, distance) = region::nearest::nearest(boundary, t0, point);
    if distance > rules.reach {
        return Err(Wait::Far {
            distance,
            reach: rules.reach,
        });
    }
    let target = boundary.point(t0, s);
    let steps = ((target - centre).norm() / PATH_STEP).ceil().max(1.0) as usize;
    let clearance = (0..=steps)
        .map(|k| map.point_distance(centre + (target - centre) * (k as f64 / steps as f64)))
        .fold(f64::INFINITY, f64::min);
    if clearance < rules.radius {
        return Err(Wait::Obstructed { clearance });
    }
    let arc = ArcLength::new(boundary, t0);
    let length = arc.length();
    let (lam, _) = phase.at(t0);
    let offset = frac(arc.sigma(s) / length - lam);
    let mut others: Vec<(u32, f64)> = header
        .assigned()
        .iter()
        .filter(|a| a.retired == 0)
        .map(|a| (a.robot_id, frac(a.offset_to)))
        .collect();
    if others.is_empty() {
        return Ok(offset);
    }
    others.sort_by(|a, b| a.1.total_cmp(&b.1));
    let gaps: Vec<f64> = (0..others.len())
        .map(|i| frac(others[(i + 1) % others.len()].1 - others[i].1))
        .map(|g| if g == 0.0 { 1.0 } else { g })
        .collect();
    let largest = gaps.iter().copied().fold(0.0, f64::max);
    // The gap it stands in: the last robot at or behind its offset starts it.
    let i = others
        .iter()
        .rposition(|o| o.1 <= offset)
        .unwrap_or(others.len() - 1);
    let (gap, behind) = (gaps[i], frac(offset - others[i].1));
    if gap * LARGEST < largest || behind < MIDDLE * gap || gap - behind < MIDDLE * gap {
        return Err(Wait::NotInGap);
    }
    for &(robot, o) in &others {
        let p = boundary.point(t0, arc.inverse(frac(lam + o) * length));
        let distance = (p - centre).norm();
        if distance < rules.clearance {
            return Err(Wait::Crowded { robot, distance });
        }
    }
    Ok(offset)
}

/// x modulo 1, in [0, 1).
fn frac(x: f64) -> f64 {
    x - x.floor()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use bus::{Assignment, SpacingKind};
    use region::ShapeModel;
    use std::path::Path;
    use std::sync::Arc;

    /// A room 3 × 2 m with a post at (2.0, 1.0), radius-0.05 m square.
    fn map() -> Map {
        let s = Scenario::parse(
            r#"
[arena]
max = [3.0, 2.0]
[[obstacle]]
name = "post"
type = "rectangle"
center = [2.0, 1.0]
size = [0.1, 0.1]
[shape]
model = "ellipse"
bounds = { a = [0.1, 0.5], b = [0.1, 0.5] }
[start]
q = [0.3, 0.3, 1.0, 1.0]
[goal]
center = [1.0, 1.0]
tolerance = 0.05
[dynamics]
u_max = [0.1, 0.1, 0.1, 0.1]
v_max = [0.1, 0.1, 0.1, 0.1]
[robots]
count = 4
speed = 0.06
"#,
            Path::new("rejoin.toml"),
        )
        .unwrap();
        Map::new(&s)
    }

    /// A still circle of radius 0.3 m about (1, 1); three robots at thirds of the perimeter.
    fn setup() -> (Arc<Boundary>, Phase, PlanHeader) {
        let b = Arc::new(Boundary::still(ShapeModel::Ellipse, [0.3, 0.3, 1.0, 1.0], 10.0).unwrap());
        let phase = Phase::new(b.clone(), 0.06);
        let mut h = PlanHeader {
            speed: 0.06,
            spacing: SpacingKind::Even.code(),
            robot_count: 4,
            ..Default::default()
        };
        for i in 0..4 {
            h.assignments[i] = Assignment {
                robot_id: i as u32,
                retired: u32::from(i == 3),
                offset_from: i as f64 / 3.0,
                offset_to: i as f64 / 3.0,
                ..Default::default()
            };
        }
        (b, phase, h)
    }

    const RULES: Rules = Rules {
        reach: 0.15,
        radius: 0.035,
        clearance: 0.1,
        d: 0.0,
    };

    /// Robot 3 standing at angle a (rad, from +x) at distance r from the circle's centre,
    /// facing it.
    fn at(a: f64, r: f64) -> RobotPose {
        RobotPose {
            id: 3,
            visible: 1,
            x: 1.0 + r * a.cos(),
            y: 1.0 + r * a.sin(),
            theta: a + std::f64::consts::PI,
            quality: 1.0,
        }
    }

    /// Where the boundary point beside it lies decides: the middle of a gap is taken, at the
    /// offset of that point; next to a robot or too far out, it waits.
    #[test]
    fn a_robot_back_joins_the_middle_of_a_gap_within_reach_and_nowhere_else() {
        let (b, phase, h) = setup();
        let map = map();
        // The angle about the centre of the fleet's place at offset o, at t = 1 s.
        let angle = |o: f64| {
            let arc = ArcLength::new(&b, 1.0);
            let (lam, _) = phase.at(1.0);
            let q = b.point(1.0, arc.inverse(frac(lam + o) * arc.length()));
            (q.y - 1.0).atan2(q.x - 1.0)
        };
        // Half a share ahead of robot 0, 0.1 m outside the circle.
        let o = slot(&b, &phase, &h, &map, 1.0, &at(angle(1.0 / 6.0), 0.4), RULES).unwrap();
        assert!((o - 1.0 / 6.0).abs() < 1e-6, "{o}");
        // And inside it.
        let o = slot(&b, &phase, &h, &map, 1.0, &at(angle(0.5), 0.2), RULES).unwrap();
        assert!((o - 0.5).abs() < 1e-6, "{o}");
        // Beside robot 1 (a tenth of a share from it).
        let e = slot(&b, &phase, &h, &map, 1.0, &at(angle(0.3), 0.4), RULES);
        assert_eq!(e, Err(Wait::NotInGap));
        // Too far out.
        let e = slot(&b, &phase, &h, &map, 1.0, &at(angle(1.0 / 6.0), 0.5), RULES);
        assert!(matches!(e, Err(Wait::Far { .. })), "{e:?}");
    }

    /// A post between a robot and the boundary blocks its drive.
    #[test]
    fn an_obstacle_on_the_way_blocks_the_drive() {
        let (_, _, h) = setup();
        let map = map();
        // A circle about (2.2, 1.0) of radius 0.1: a robot at (1.85, 1.0) facing +x is 0.25 m
        // from it with the post in between.
        let b = Arc::new(Boundary::still(ShapeModel::Ellipse, [0.1, 0.1, 2.2, 1.0], 10.0).unwrap());
        let phase = Phase::new(b.clone(), 0.06);
        let pose = RobotPose {
            id: 3,
            visible: 1,
            x: 1.85,
            y: 1.0,
            quality: 1.0,
            ..Default::default()
        };
        let rules = Rules {
            reach: 0.5,
            ..RULES
        };
        let e = slot(&b, &phase, &h, &map, 1.0, &pose, rules);
        assert!(matches!(e, Err(Wait::Obstructed { .. })), "{e:?}");
    }
}
