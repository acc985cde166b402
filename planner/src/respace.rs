//! Re-spacing after a robot is lost: the M robots left move from their shares of the perimeter
//! to M equal ones, without ever speeding up and without driving into a stopped robot's body.
//!
//! Robot j (in order along the boundary) moves from offset o_j to n_j = c + j/M over a window
//! of length T, on the trackers' quintic smoothstep (docs/math.md, "Re-spacing"). Choosing the
//! common shift c ≤ min_j (o_j − j/M) makes every Δ_j = n_j − o_j ≤ 0: robots only slow down,
//! so their circulation speed L(Λ̇ + ȯ) stays in [0, v] and the plan's even-spacing speed bound
//! (checked for any circulation speed up to v) still holds. The smoothstep's peak rate is
//! 15/8 · |Δ|/T, so T = 15/8 · L_max · max|Δ| / v keeps L|ȯ| ≤ v.
//!
//! A lost robot stays where it stopped, usually on or near the boundary, and the region moves on:
//! its boundary may sweep over the body later, carrying the live robots into it. Shifting c by up
//! to one share changes when each robot passes; the shift kept is the first (the smallest moves)
//! whose closest pass of a live robot's controlled point to any body, from the end of the window
//! over the rest of the plan and one lap of the final shape (after which the pattern repeats),
//! keeps the clearance asked. During the window the robot behind a fresh body is usually too
//! close to steer clear by spacing alone; the trackers' brake (`tracker::follow::BRAKE_RANGE`)
//! keeps it off the body until the window has moved its place away. When no shift keeps the
//! re-spaced fleet clear, it cannot go on safely and the caller stops every robot instead.

use bus::PlanHeader;
use nalgebra::Vector2;
use region::Boundary;
use region::arclength::{ArcLength, perimeter};
use std::sync::Arc;
use tracker::even::{Offset, Phase};

/// Between the header's publication and the window's opening (s): every tracker has it before
/// anyone moves.
pub const RESPACE_LEAD: f64 = 0.5;
/// Time step of the clearance check (s).
const CHECK_DT: f64 = 0.05;
/// Shifts tried within one share.
const SHIFTS: usize = 16;
/// Boundary points of the coarse "is any body near the boundary at all" test.
const OUTLINE_POINTS: usize = 128;

/// A stopped robot's body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Robot id.
    pub robot: u32,
    /// Its centre (m).
    pub at: Vector2<f64>,
}

/// A re-spacing the fleet can drive.
#[derive(Debug, Clone, PartialEq)]
pub struct Respacing {
    /// Plan time the window opens (s).
    pub t0: f64,
    /// Its length (s).
    pub duration: f64,
    /// (robot, offset before, offset after), the robots left in order along the boundary.
    pub offsets: Vec<(u32, f64, f64)>,
    /// Closest pass of a live robot's controlled point to a body once the window is over (m;
    /// infinite when no body comes within the clearance asked of the boundary).
    pub clearance: f64,
    /// The largest |Δ| (fraction of the perimeter).
    pub largest_move: f64,
}

/// Why the fleet cannot re-space.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RespaceError {
    /// Fewer than two robots would be left.
    #[error("{0} robot(s) left: an escort needs at least 2")]
    TooFew(usize),
    /// Every shift brings a live robot too close to a body.
    #[error(
        "robot {robot}'s body at ({x:.3}, {y:.3}) m lies on the others' path: whatever the spacing, a robot passes {closest:.3} m from it at t = {t:.1} s (needs {needed:.3} m)"
    )]
    Blocked {
        /// The body's robot.
        robot: u32,
        /// Its centre.
        x: f64,
        /// Its centre.
        y: f64,
        /// The best shift's closest pass (m).
        closest: f64,
        /// When (plan time, s).
        t: f64,
        /// Clearance asked for (m).
        needed: f64,
    },
}

/// Plan time a window decided at plan time `t_now` opens.
pub fn window_start(boundary: &Boundary, t_now: f64) -> f64 {
    t_now.max(boundary.t_start()) + RESPACE_LEAD
}

/// The re-spacing of `header`'s escorting robots (its windows all over), with robot `joining`
/// at its offset when one rejoins, opening at [`window_start`] of plan time `t_now`, that keeps
/// every live controlled point at least `needed` from every body.
pub fn respace(
    boundary: &Arc<Boundary>,
    phase: &Phase,
    header: &PlanHeader,
    t_now: f64,
    bodies: &[Body],
    needed: f64,
    joining: Option<(u32, f64)>,
) -> Result<Respacing, RespaceError> {
    let mut left: Vec<(u32, f64)> = header
        .assigned()
        .iter()
        .filter(|a| a.retired == 0)
        .map(|a| (a.robot_id, a.offset_to))
        .chain(joining)
        .collect();
    let m = left.len();
    if m < 2 {
        return Err(RespaceError::TooFew(m));
    }
    // In order along the boundary, unwrapped into [o_0, o_0 + 1).
    left.sort_by(|a, b| frac(a.1).total_cmp(&frac(b.1)));
    let first = left[0].1;
    for x in &mut left {
        x.1 = first + frac(x.1 - first);
    }
    let share = 1.0 / m as f64;
    let c_max = left
        .iter()
        .enumerate()
        .map(|(j, x)| x.1 - j as f64 * share)
        .fold(f64::INFINITY, f64::min);
    let t0 = window_start(boundary, t_now);
    let v = header.speed;
    let l_final = perimeter(boundary, boundary.t_end());
    let t_last = boundary.t_end().max(t0) + l_final / v;
    let l_max = longest_perimeter(boundary, t0, t_last);

    let candidates: Vec<Respacing> = (0..SHIFTS)
        .map(|k| {
            let c = c_max - k as f64 * share / SHIFTS as f64;
            let offsets: Vec<(u32, f64, f64)> = left
                .iter()
                .enumerate()
                .map(|(j, &(id, o))| (id, o, c + j as f64 * share))
                .collect();
            let largest_move = offsets
                .iter()
                .map(|x| (x.2 - x.1).abs())
                .fold(0.0, f64::max);
            Respacing {
                t0,
                duration: 15.0 / 8.0 * l_max * largest_move / v,
                offsets,
                clearance: f64::INFINITY,
                largest_move,
            }
        })
        .collect();
    if bodies.is_empty() {
        return Ok(candidates.into_iter().next().expect("SHIFTS > 0"));
    }
    // Samples CHECK_DT apart can miss the closest pass by half a step's travel.
    let slack = 0.5 * CHECK_DT * header.top_speed.max(v);
    // Closest passes, all shifts at once, step by step over the horizon.
    let mut closest: Vec<(f64, f64, u32)> = vec![(f64::INFINITY, t0, 0); SHIFTS];
    let horizon = t_last + candidates.iter().map(|c| c.duration).fold(0.0, f64::max);
    let steps = ((horizon - t0) / CHECK_DT).ceil() as usize;
    for i in 0..=steps {
        let t = t0 + i as f64 * CHECK_DT;
        let near: Vec<&Body> = bodies
            .iter()
            .filter(|b| outline_distance(boundary, t, b.at) < needed + slack)
            .collect();
        if near.is_empty() {
            continue;
        }
        let arc = ArcLength::new(boundary, t);
        let (lam, _) = phase.at(t);
        let length = arc.length();
        for (k, cand) in candidates.iter().enumerate() {
            if t < cand.t0 + cand.duration {
                continue;
            }
            for &(_, from, to) in &cand.offsets {
                let offset = Offset {
                    from,
                    to,
                    t0: cand.t0,
                    duration: cand.duration,
                };
                let (o, _) = offset.at(t);
                let p = boundary.point(t, arc.inverse((lam + o) * length));
                for b in &near {
                    let d = (p - b.at).norm();
                    if d < closest[k].0 {
                        closest[k] = (d, t, b.robot);
                    }
                }
            }
        }
    }
    let best = (0..SHIFTS)
        .max_by(|&a, &b| closest[a].0.total_cmp(&closest[b].0).then(b.cmp(&a)))
        .expect("SHIFTS > 0");
    let (d, t, robot) = closest[best];
    if d < needed + slack {
        let at = bodies
            .iter()
            .find(|b| b.robot == robot)
            .map(|b| b.at)
            .unwrap_or_default();
        return Err(RespaceError::Blocked {
            robot,
            x: at.x,
            y: at.y,
            closest: d,
            t,
            needed: needed + slack,
        });
    }
    // The first shift that is clear enough: the smallest moves, the shortest window.
    let k = (0..SHIFTS)
        .find(|&k| closest[k].0 >= needed + slack)
        .unwrap_or(best);
    let mut chosen = candidates[k].clone();
    chosen.clearance = closest[k].0;
    Ok(chosen)
}

/// x modulo 1, in [0, 1).
fn frac(x: f64) -> f64 {
    x - x.floor()
}

/// The largest perimeter over [a, b], sampled every second and at both ends (the perimeter is
/// smooth: between samples it exceeds them by a negligible amount, covered by the margin 1 %).
fn longest_perimeter(boundary: &Boundary, a: f64, b: f64) -> f64 {
    let t_end = boundary.t_end();
    let b = b.min(t_end).max(a);
    let n = ((b - a).ceil() as usize).max(1);
    let largest = (0..=n)
        .map(|i| perimeter(boundary, (a + (b - a) * i as f64 / n as f64).min(t_end)))
        .fold(0.0, f64::max);
    1.01 * largest
}

/// Distance from `p` to the boundary γ(t, ·), as a polygon of [`OUTLINE_POINTS`] points (a
/// chord's sagitta off, far below any clearance).
fn outline_distance(boundary: &Boundary, t: f64, p: Vector2<f64>) -> f64 {
    let points: Vec<Vector2<f64>> = (0..OUTLINE_POINTS)
        .map(|k| boundary.point(t, k as f64 / OUTLINE_POINTS as f64))
        .collect();
    (0..OUTLINE_POINTS)
        .map(|k| segment_distance(p, points[k], points[(k + 1) % OUTLINE_POINTS]))
        .fold(f64::INFINITY, f64::min)
}

fn segment_distance(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    let ab = b - a;
    let x = if ab.norm_squared() > 0.0 {
        ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * x - p).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::{Assignment, SpacingKind};
    use region::{Segment, ShapeModel};
    use tracker::even::EvenTrajectory;

    /// A circle of radius r drifting along +x at c for `duration` s.
    fn drifting_circle(r: f64, c: f64, duration: f64) -> Arc<Boundary> {
        Arc::new(
            Boundary::new(
                ShapeModel::Ellipse,
                vec![Segment {
                    t0: 0.0,
                    duration,
                    q: [r, r, 0.0, 0.0],
                    qd: [0.0, 0.0, c, 0.0],
                    u: [0.0; 4],
                }],
            )
            .unwrap(),
        )
    }

    /// Four robots at i/4, robot `lost` retired.
    fn header(n: usize, lost: u32) -> PlanHeader {
        let mut h = PlanHeader {
            speed: 0.06,
            top_speed: 0.13,
            spacing: SpacingKind::Even.code(),
            robot_count: n as u32,
            ..Default::default()
        };
        for i in 0..n {
            let o = i as f64 / n as f64;
            h.assignments[i] = Assignment {
                robot_id: i as u32,
                retired: u32::from(i as u32 == lost),
                offset_from: o,
                offset_to: o,
                ..Default::default()
            };
        }
        h
    }

    /// The robots left end on equal shares in their order, each only slowing down, and their
    /// speed along the boundary (finite differences of the trackers' own trajectories) stays
    /// within [0, v] relative to the boundary's motion: on a circle drifting rigidly, within
    /// c + v of the drift and never backwards.
    #[test]
    fn the_robots_left_slow_down_into_equal_shares() {
        let (r, c) = (0.2, 0.03);
        let b = drifting_circle(r, c, 30.0);
        let phase = Arc::new(Phase::new(b.clone(), 0.06));
        let h = header(4, 1);
        let x = respace(&b, &phase, &h, 5.0, &[], 0.1, None).unwrap();
        assert_eq!(x.t0, 5.5);
        let ids: Vec<u32> = x.offsets.iter().map(|o| o.0).collect();
        assert_eq!(ids, vec![0, 2, 3]);
        for w in x.offsets.windows(2) {
            assert!((w[1].2 - w[0].2 - 1.0 / 3.0).abs() < 1e-12);
        }
        for &(_, from, to) in &x.offsets {
            assert!(to <= from + 1e-12, "{from} -> {to}");
        }
        // Robot 2 gives up 1/6 of the perimeter, robot 3 1/12: the larger sets the window.
        let l = 2.0 * std::f64::consts::PI * r;
        assert!((x.duration - 15.0 / 8.0 * 1.01 * l * x.largest_move / 0.06).abs() < 1e-6);
        let h_dt = 1e-4;
        for &(_, from, to) in &x.offsets {
            let traj = EvenTrajectory::new(
                phase.clone(),
                Offset {
                    from,
                    to,
                    t0: x.t0,
                    duration: x.duration,
                },
            );
            let mut t = x.t0 - 0.5;
            while t < x.t0 + x.duration + 0.5 {
                let v = (traj.sample(t + h_dt).position - traj.sample(t - h_dt).position)
                    / (2.0 * h_dt);
                // Relative to the drift, the robot's velocity is tangential circulation.
                let rel = v - Vector2::new(c, 0.0);
                assert!(rel.norm() <= 0.06 + 1e-6, "t = {t}: {}", rel.norm());
                let p = traj.sample(t).position - Vector2::new(c * t, 0.0);
                // Counter-clockwise (the phase's direction) or still: never backwards.
                assert!(p.perp(&rel) >= -1e-9, "t = {t}");
                t += 0.05;
            }
        }
    }

    /// One robot left: no re-spacing.
    #[test]
    fn two_robots_losing_one_cannot_escort() {
        let b = drifting_circle(0.2, 0.0, 10.0);
        let phase = Phase::new(b.clone(), 0.06);
        assert_eq!(
            respace(&b, &phase, &header(2, 0), 1.0, &[], 0.1, None),
            Err(RespaceError::TooFew(1))
        );
    }

    /// A still circle with a body on its boundary: every robot passes over it whatever the
    /// shift, so the fleet is refused; a body left well outside is no obstacle, and a body
    /// that only grazes the path is avoided by choosing the shift, checked against the
    /// trajectories themselves.
    #[test]
    fn bodies_on_the_path_refuse_and_bodies_beside_it_do_not() {
        let b = drifting_circle(0.2, 0.0, 10.0);
        let phase = Phase::new(b.clone(), 0.06);
        let h = header(4, 1);
        let on = Body {
            robot: 1,
            at: Vector2::new(0.0, 0.2),
        };
        let e = respace(&b, &phase, &h, 2.0, &[on], 0.1, None).unwrap_err();
        assert!(matches!(e, RespaceError::Blocked { robot: 1, .. }), "{e}");
        let far = Body {
            robot: 1,
            at: Vector2::new(0.0, 0.5),
        };
        let x = respace(&b, &phase, &h, 2.0, &[far], 0.1, None).unwrap();
        assert!(x.clearance.is_infinite(), "{}", x.clearance);
    }

    /// A circle drifting past a body beside its path: the boundary sweeps over it for a few
    /// seconds only, and a shift keeps every robot clear; the robots' own trajectories agree.
    #[test]
    fn a_shift_lets_the_fleet_pass_a_body() {
        let (r, c) = (0.2, 0.05);
        let b = drifting_circle(r, c, 20.0);
        let phase = Arc::new(Phase::new(b.clone(), 0.06));
        let h = header(4, 1);
        // Far ahead along +x at the height of the top of the circle: the top arc passes it.
        let body = Body {
            robot: 1,
            at: Vector2::new(0.6, 0.2),
        };
        let x = respace(&b, &phase, &h, 1.0, &[body], 0.05, None).unwrap();
        assert!(x.clearance >= 0.05, "{}", x.clearance);
        let mut closest = f64::INFINITY;
        for &(_, from, to) in &x.offsets {
            let traj = EvenTrajectory::new(
                phase.clone(),
                Offset {
                    from,
                    to,
                    t0: x.t0,
                    duration: x.duration,
                },
            );
            let mut t = x.t0 + x.duration;
            while t < 40.0 {
                closest = closest.min((traj.sample(t).position - body.at).norm());
                t += 0.01;
            }
        }
        assert!(
            (closest - x.clearance).abs() < 0.01,
            "{closest} vs {}",
            x.clearance
        );
    }
}
