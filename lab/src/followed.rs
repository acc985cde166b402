//! What each robot was to follow over a run: the trackers take each plan header as it comes, and
//! a re-spacing window's offsets hold from its header on (published
//! [`RESPACE_LEAD`](planner::respace::RESPACE_LEAD) before the window opens), so a time is judged
//! against the header in force then ([`Recording::header_at`]), and a lost robot against nothing
//! while lost.

use crate::record::Recording;
use bus::PlanHeader;
use region::Boundary;
use std::sync::Arc;
use tracker::Desired;

/// The trajectories of every header that opened a window, with the plan's latest header.
pub struct Followed {
    /// The latest header: clock, losses.
    pub header: PlanHeader,
    /// (plan time from which they hold, trajectories by robot).
    windows: Vec<(f64, Vec<(u32, Desired)>)>,
}

impl Followed {
    /// The trajectories of `rec`'s running plan `header` on `boundary`.
    pub fn new(rec: &Recording, header: &PlanHeader, boundary: &Arc<Boundary>) -> Followed {
        let phase = tracker::desired::fleet_phase(boundary, header, rec.guard_of(header.plan_id));
        let mut starts = vec![f64::NEG_INFINITY];
        starts.extend(
            rec.headers
                .iter()
                .filter(|h| h.respace_duration > 0.0)
                .map(|h| h.respace_t0 - planner::respace::RESPACE_LEAD),
        );
        starts.dedup();
        let windows = starts
            .into_iter()
            .map(|t| {
                let h = rec.header_at(t).unwrap_or(header);
                let fleet = h
                    .assigned()
                    .iter()
                    .filter_map(|a| {
                        Desired::new(boundary, h, a, phase.as_ref())
                            .ok()
                            .map(|d| (a.robot_id, d))
                    })
                    .collect();
                (t, fleet)
            })
            .collect();
        Followed {
            header: *header,
            windows,
        }
    }

    /// Robot `id`'s trajectory at plan time `t`; None when it has none or was lost by then.
    pub fn at(&self, id: u32, t: f64) -> Option<&Desired> {
        let a = self.header.assigned().iter().find(|a| a.robot_id == id)?;
        if !a.escorts_at(t) {
            return None;
        }
        let (_, fleet) = self.windows.iter().rev().find(|w| w.0 <= t)?;
        fleet.iter().find(|(r, _)| *r == id).map(|(_, d)| d)
    }
}
