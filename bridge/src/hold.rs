//! After a stall, the robots a bridge stopped stay stopped until the plan has said something
//! new about them. When the link comes back, the trackers on the other side are still sending
//! the commands of the plan they had (they never knew the link was gone), a second or more
//! behind the boundary: forwarding them again would send the robots chasing a stale plan.
//! So a held robot's commands are not forwarded, and its link status is not sent back: to the
//! planner its link stays down, so it is lost (after the planner's loss timeout), confirmed
//! stopped by the camera, and the fleet re-spaces without it. That new plan header — the robot
//! retired at a new `lost_t` — releases it; from then on its commands (its tracker's stops)
//! and its link status cross again, and the planner lets it rejoin as after any loss.
//!
//! A robot is released by a plan header that differs from the one in force at the stall in
//! what it says of that robot: a new plan, a new plan state (the stop of everyone), or a new loss or
//! rejoin time in its assignment. Without any plan before the stall, the first plan releases
//! it. A bridge that imports no plan keeps its robots held until it stops.

use bus::PlanHeader;
use std::collections::BTreeMap;

/// What a plan header says of one robot, for telling whether it changed.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Mark {
    plan_id: u64,
    state: u32,
    /// The robot's `lost_t` and `rejoined_t` (None: it is not in the plan).
    times: Option<(u64, u64)>,
}

impl Mark {
    fn of(h: &PlanHeader, robot: u32) -> Mark {
        Mark {
            plan_id: h.plan_id,
            state: h.state,
            times: h
                .assigned()
                .iter()
                .find(|a| a.robot_id == robot)
                .map(|a| (a.lost_t.to_bits(), a.rejoined_t.to_bits())),
        }
    }
}

/// The robots held after stalls.
#[derive(Debug, Default)]
pub struct Holds {
    /// The newest plan header imported.
    plan: Option<PlanHeader>,
    /// Held robots and what the plan said of each when it was held (None: no plan yet).
    held: BTreeMap<u32, Option<Mark>>,
}

impl Holds {
    /// A stall stopped `robots`: hold them (a robot already held keeps its first mark).
    pub fn stall(&mut self, robots: &[u32]) {
        for &r in robots {
            let mark = self.plan.as_ref().map(|h| Mark::of(h, r));
            self.held.entry(r).or_insert(mark);
        }
    }

    /// An imported plan header; returns the robots it releases.
    pub fn plan(&mut self, h: &PlanHeader) -> Vec<u32> {
        self.plan = Some(*h);
        let released: Vec<u32> = self
            .held
            .iter()
            .filter(|&(&r, mark)| mark.is_none_or(|m| m != Mark::of(h, r)))
            .map(|(&r, _)| r)
            .collect();
        for r in &released {
            self.held.remove(r);
        }
        released
    }

    /// Whether robot `r` is held.
    pub fn holds(&self, r: u32) -> bool {
        self.held.contains_key(&r)
    }

    /// The held robots, in order.
    pub fn held(&self) -> Vec<u32> {
        self.held.keys().copied().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::{Assignment, PlanState};

    fn header(plan_id: u64, lost: &[(u32, f64)]) -> PlanHeader {
        let mut h = PlanHeader {
            plan_id,
            state: PlanState::Running.code(),
            robot_count: 4,
            start_ns: 123,
            ..PlanHeader::default()
        };
        for r in 0..4u32 {
            h.assignments[r as usize] = Assignment {
                robot_id: r,
                s0: 0.25 * r as f64,
                ..Assignment::default()
            };
        }
        for &(r, t) in lost {
            h.assignments[r as usize].retired = 1;
            h.assignments[r as usize].lost_t = t;
        }
        h
    }

    #[test]
    fn a_held_robot_is_released_when_the_plan_retires_it_and_not_before() {
        let mut holds = Holds::default();
        holds.plan(&header(7, &[]));
        holds.stall(&[2, 3]);
        assert_eq!(holds.held(), [2, 3]);
        // The same plan asked again after the link came back (its start on another clock
        // estimate, its other robots re-spaced): nothing new about robots 2 and 3.
        let mut again = header(7, &[]);
        again.start_ns = 456;
        again.respace_t0 = 12.0;
        again.assignments[0].offset_to = 0.5;
        assert!(holds.plan(&again).is_empty());
        assert!(holds.holds(2) && holds.holds(3) && !holds.holds(0));
        // Robot 1 lost elsewhere says nothing about them either.
        assert!(holds.plan(&header(7, &[(1, 9.0)])).is_empty());
        // The planner loses robot 2: it alone is released.
        assert_eq!(holds.plan(&header(7, &[(1, 9.0), (2, 14.5)])), [2]);
        assert_eq!(holds.held(), [3]);
        // A stall while held keeps the first mark: robot 3 waits for news since the first.
        holds.stall(&[3]);
        assert_eq!(
            holds.plan(&header(7, &[(1, 9.0), (2, 14.5), (3, 15.0)])),
            [3]
        );
        assert!(holds.held().is_empty());
    }

    #[test]
    fn a_new_plan_or_state_releases_every_held_robot() {
        let mut holds = Holds::default();
        holds.plan(&header(7, &[]));
        holds.stall(&[0, 1]);
        let mut stopped = header(7, &[]);
        stopped.state = PlanState::Stop.code();
        assert_eq!(holds.plan(&stopped), [0, 1]);
        holds.stall(&[0, 1]);
        assert_eq!(holds.plan(&header(8, &[])), [0, 1]);
    }

    #[test]
    fn without_a_plan_before_the_stall_the_first_plan_releases() {
        let mut holds = Holds::default();
        holds.stall(&[5]);
        assert!(holds.holds(5));
        assert_eq!(holds.plan(&header(1, &[])), [5]);
    }
}
