//! Where a robot should be: its trajectory S_i(t) under the plan header's way of sharing the
//! boundary. The tracker follows it, and the lab's report and live view measure against the
//! same one, so all three agree on what "on track" means.

use crate::even::{EvenTrajectory, Offset, Phase};
use crate::trajectory::{Sample, Trajectory, TrajectoryError};
use bus::{Assignment, Invalid, PlanHeader, SpacingKind};
use region::Boundary;
use region::guard::GuardProfile;
use std::sync::Arc;

/// A robot's desired trajectory.
#[derive(Debug, Clone)]
pub enum Desired {
    /// Constant speed v (eq. 5), precomputed.
    ConstantSpeed(Trajectory),
    /// Its share of the perimeter on the fleet's common phase.
    Even(EvenTrajectory),
}

/// Why a header gives a robot no trajectory.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesiredError {
    /// The header's spacing code is unknown to this build.
    #[error("{0}")]
    Spacing(Invalid),
    /// Eq. (5) cannot be integrated at the header's speed.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// Open spacing without the plan's guard profile.
    #[error("open spacing needs the plan's guard profile, which has not come")]
    NoGuard,
}

impl Desired {
    /// The trajectory of the robot with assignment `a` under `header` on `boundary`. In even
    /// spacing `phase` is the fleet's (computed once per plan and shared, see [`fleet_phase`]);
    /// open spacing needs it (it carries the guard profile).
    pub fn new(
        boundary: &Arc<Boundary>,
        header: &PlanHeader,
        a: &Assignment,
        phase: Option<&Arc<Phase>>,
    ) -> Result<Desired, DesiredError> {
        match header.spacing().map_err(DesiredError::Spacing)? {
            SpacingKind::ConstantSpeed => Ok(Desired::ConstantSpeed(Trajectory::constant_speed(
                boundary.clone(),
                header.speed,
                a.s0,
            )?)),
            SpacingKind::Even => {
                let phase = match phase {
                    Some(p) => p.clone(),
                    None => Arc::new(Phase::new(boundary.clone(), header.speed)),
                };
                Ok(Desired::Even(EvenTrajectory::new(phase, offset(header, a))))
            }
            SpacingKind::Open => {
                let phase = phase.ok_or(DesiredError::NoGuard)?;
                Ok(Desired::Even(EvenTrajectory::new(
                    phase.clone(),
                    offset(header, a),
                )))
            }
        }
    }

    /// S_i(t) and Ṡ_i(t).
    pub fn sample(&self, t: f64) -> Sample {
        match self {
            Desired::ConstantSpeed(c) => c.sample(t),
            Desired::Even(e) => e.sample(t),
        }
    }

    /// The boundary it runs on.
    pub fn boundary(&self) -> &Arc<Boundary> {
        match self {
            Desired::ConstantSpeed(c) => c.boundary(),
            Desired::Even(e) => e.boundary(),
        }
    }

    /// Start parameter s_i(t0).
    pub fn s0(&self) -> f64 {
        match self {
            Desired::ConstantSpeed(c) => c.s0(),
            Desired::Even(e) => e.s0(),
        }
    }

    /// Time of one lap on the final shape.
    pub fn lap_period(&self) -> f64 {
        match self {
            Desired::ConstantSpeed(c) => c.lap_period(),
            Desired::Even(e) => e.lap_period(),
        }
    }

    /// Takes a newer header of the same plan: in even spacing its re-spacing window for this
    /// robot (the header's other fields do not change a trajectory).
    pub fn update(&mut self, header: &PlanHeader, a: &Assignment) {
        if let Desired::Even(e) = self {
            e.offset = offset(header, a);
        }
    }
}

/// Every assigned robot's trajectory under `header` (robots whose trajectory cannot be
/// computed are left out), the even-spacing phase computed once for all; `guard` is the plan's
/// guard profile (open spacing).
pub fn fleet(
    boundary: &Arc<Boundary>,
    header: &PlanHeader,
    guard: Option<&Arc<GuardProfile>>,
) -> Vec<(u32, Desired)> {
    let phase = fleet_phase(boundary, header, guard);
    header
        .assigned()
        .iter()
        .filter_map(|a| {
            Desired::new(boundary, header, a, phase.as_ref())
                .ok()
                .map(|d| (a.robot_id, d))
        })
        .collect()
}

/// The fleet's common phase for an even-spacing header, or for an open-spacing one given its
/// guard profile (None for constant speed, or open spacing without the profile).
pub fn fleet_phase(
    boundary: &Arc<Boundary>,
    header: &PlanHeader,
    guard: Option<&Arc<GuardProfile>>,
) -> Option<Arc<Phase>> {
    match header.spacing() {
        Ok(SpacingKind::Even) => Some(Arc::new(Phase::new(boundary.clone(), header.speed))),
        Ok(SpacingKind::Open) => guard.map(|g| {
            Arc::new(Phase::guarded(
                boundary.clone(),
                header.speed,
                Some(g.clone()),
            ))
        }),
        _ => None,
    }
}

/// The assignment's share of the perimeter under the header's re-spacing window.
fn offset(header: &PlanHeader, a: &Assignment) -> Offset {
    Offset {
        from: a.offset_from,
        to: a.offset_to,
        t0: header.respace_t0,
        duration: header.respace_duration,
    }
}
