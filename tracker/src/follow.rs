//! One robot's control loop, free of I/O: from the plan, the robot's pose and the clock to a
//! wheel command. Gather to the start point before the plan clock starts, then eq. 7 + eq. 12
//! on the trajectory; hold when the pose is missing or stale; stop when told.

use crate::control::{self, DiffDrive, Pose};
use crate::trajectory::Trajectory;
use bus::{PlanHeader, RobotPose, mode, plan_state};
use nalgebra::Vector2;

/// Poses older than this make the robot hold (s).
pub const MAX_POSE_AGE: f64 = 0.3;
/// Gathering: the offset point counts as arrived within this distance (m).
pub const GATHER_TOLERANCE: f64 = 0.01;
/// Gathering speed cap (m/s).
const GATHER_SPEED: f64 = 0.08;

/// What to send.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// `mode::*`.
    pub mode: u32,
    /// Linear speed (m/s).
    pub v: f64,
    /// Angular speed (rad/s).
    pub omega: f64,
    /// Wheel speeds (steps/s).
    pub left: i16,
    /// Wheel speeds (steps/s).
    pub right: i16,
}

impl Output {
    fn still(mode: u32) -> Output {
        Output {
            mode,
            v: 0.0,
            omega: 0.0,
            left: 0,
            right: 0,
        }
    }
}

/// The tracker's state.
pub struct Follower {
    /// Robot id.
    pub robot: u32,
    drive: DiffDrive,
    plan: Option<(PlanHeader, Trajectory)>,
}

impl Follower {
    /// A follower for robot `robot` on `drive`.
    pub fn new(robot: u32, drive: DiffDrive) -> Follower {
        Follower {
            robot,
            drive,
            plan: None,
        }
    }

    /// Installs a plan (its trajectory precomputed by the caller).
    pub fn set_plan(&mut self, header: PlanHeader, trajectory: Trajectory) {
        self.plan = Some((header, trajectory));
    }

    /// Updates only the header (state and start stamp) of the current plan.
    pub fn update_header(&mut self, header: PlanHeader) -> bool {
        match &mut self.plan {
            Some((h, _)) if h.plan_id == header.plan_id => {
                *h = header;
                true
            }
            _ => false,
        }
    }

    /// The current plan header.
    pub fn header(&self) -> Option<&PlanHeader> {
        self.plan.as_ref().map(|(h, _)| h)
    }

    /// Plan time at monotonic `now_ns`, once started.
    pub fn plan_time(&self, now_ns: u64) -> Option<f64> {
        let (h, traj) = self.plan.as_ref()?;
        (h.state == plan_state::RUNNING && h.start_ns > 0)
            .then(|| traj.boundary().t_start() + (now_ns as f64 - h.start_ns as f64) * 1e-9)
    }

    /// The command for a pose seen `pose_age` seconds ago (None: not visible), at `now_ns`.
    pub fn command(&self, pose: Option<&RobotPose>, pose_age: f64, now_ns: u64) -> Output {
        let Some((header, traj)) = &self.plan else {
            return Output::still(mode::HOLD);
        };
        if header.state == plan_state::STOP {
            return Output::still(mode::STOP);
        }
        let Some(p) = pose.filter(|_| pose_age <= MAX_POSE_AGE) else {
            return Output::still(mode::HOLD);
        };
        let pose = Pose {
            x: p.x,
            y: p.y,
            theta: p.theta,
        };
        let point = pose.offset_point(header.d);
        let t = self
            .plan_time(now_ns)
            .filter(|&t| t >= traj.boundary().t_start());
        let (w, out_mode) = match t {
            Some(t) => {
                let smp = traj.sample(t);
                (
                    control::tracking_input(smp.position, smp.velocity, point, header.k),
                    mode::TRACK,
                )
            }
            None => {
                let target = traj.sample(traj.boundary().t_start()).position;
                let error = target - point;
                if error.norm() < GATHER_TOLERANCE {
                    return Output::still(mode::HOLD);
                }
                let w: Vector2<f64> = error * header.k;
                (
                    if w.norm() > GATHER_SPEED {
                        w * (GATHER_SPEED / w.norm())
                    } else {
                        w
                    },
                    mode::GATHER,
                )
            }
        };
        let (v, omega) = control::unicycle_command(w, pose.theta, header.d);
        let wheels = self.drive.wheel_speeds(v, omega);
        Output {
            mode: out_mode,
            v,
            omega,
            left: wheels.left,
            right: wheels.right,
        }
    }
}
