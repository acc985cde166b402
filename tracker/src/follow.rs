//! One robot's control loop, free of I/O: from the plan, the robot's pose and the clock to a
//! wheel command. Gather to the start point before the plan clock starts, then eq. 7 + eq. 12
//! on the trajectory; hold when the pose is missing or stale; stop when told.

use crate::control::{self, DiffDrive, Pose};
use crate::desired::Desired;
use bus::{Mode, PlanHeader, PlanState, PoseFrame, RobotPose, Stamps, WheelCommand};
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
    /// What the robot is asked to do.
    pub mode: Mode,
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
    fn still(mode: Mode) -> Output {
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
    plan: Option<(PlanHeader, Desired)>,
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

    /// Installs a plan (its trajectory precomputed by the caller). The robots are driven as the
    /// header describes them (top speed, wheel base); a header without them (zero) means the
    /// drive given at construction.
    pub fn set_plan(&mut self, header: PlanHeader, trajectory: Desired) {
        if header.top_speed > 0.0 && header.wheel_base > 0.0 {
            self.drive = DiffDrive::with_top_speed(header.top_speed, header.wheel_base);
        }
        self.plan = Some((header, trajectory));
    }

    /// Drops the plan: the robot holds until the next one is installed.
    pub fn clear_plan(&mut self) {
        self.plan = None;
    }

    /// Takes a newer header of the current plan (state, start stamp, a re-spacing window);
    /// false when it is another plan, whose trajectory the caller must compute.
    pub fn update_header(&mut self, header: PlanHeader) -> bool {
        let robot = self.robot;
        match &mut self.plan {
            Some((h, desired)) if h.plan_id == header.plan_id => {
                if let Some(a) = header.assigned().iter().find(|a| a.robot_id == robot) {
                    desired.update(&header, a);
                }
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
        (h.state() == Ok(PlanState::Running) && h.start_ns > 0)
            .then(|| traj.boundary().t_start() + (now_ns as f64 - h.start_ns as f64) * 1e-9)
    }

    /// The command for a pose seen `pose_age` seconds ago (None: not visible), at `now_ns`.
    pub fn command(&self, pose: Option<&RobotPose>, pose_age: f64, now_ns: u64) -> Output {
        let Some((header, traj)) = &self.plan else {
            return Output::still(Mode::Hold);
        };
        // A state this build does not know is no plan to follow: stop. A robot the plan no
        // longer assigns (retired, lost) stays stopped while the others go on.
        if matches!(header.state(), Ok(PlanState::Stop) | Err(_))
            || header.escorting(self.robot).is_none()
        {
            return Output::still(Mode::Stop);
        }
        let Some(p) = pose.filter(|_| pose_age <= MAX_POSE_AGE) else {
            return Output::still(Mode::Hold);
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
                    Mode::Track,
                )
            }
            None => {
                let target = traj.sample(traj.boundary().t_start()).position;
                let error = target - point;
                if error.norm() < GATHER_TOLERANCE {
                    return Output::still(Mode::Hold);
                }
                let w: Vector2<f64> = error * header.k;
                (
                    if w.norm() > GATHER_SPEED {
                        w * (GATHER_SPEED / w.norm())
                    } else {
                        w
                    },
                    Mode::Gather,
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

    /// The wheel command answering the latest pose frame (`None`: none came yet), received at
    /// `received_ns`; `clock` gives the pose's age and the publish stamp. Number `sequence` of
    /// this tracker's commands.
    ///
    /// S_i is evaluated at the pose's capture time, so a command is a function of the frame
    /// alone and a replay reproduces it exactly; the camera latency this leaves in the loop
    /// (~10 ms) is ~1 mm at 0.1 m/s.
    pub fn answer(
        &self,
        sequence: u64,
        frame: Option<&PoseFrame>,
        received_ns: u64,
        clock: impl Fn() -> u64,
    ) -> WheelCommand {
        let now = clock();
        let pose = frame.and_then(|f| f.visible(self.robot));
        let age = frame
            .map(|f| (now as f64 - f.capture_ns as f64) * 1e-9)
            .unwrap_or(f64::INFINITY);
        let at = frame.map(|f| f.capture_ns).unwrap_or(now);
        let out = self.command(pose, age, at);
        WheelCommand {
            sequence,
            robot_id: self.robot,
            mode: out.mode.code(),
            v: out.v,
            omega: out.omega,
            left: out.left,
            right: out.right,
            _pad: 0,
            stamps: Stamps {
                capture_ns: frame.map(|f| f.capture_ns).unwrap_or(0),
                bridge_publish_ns: frame.map(|f| f.publish_ns).unwrap_or(0),
                tracker_receive_ns: received_ns,
                tracker_publish_ns: clock(),
                frame_sequence: frame.map(|f| f.sequence).unwrap_or(0),
            },
        }
    }

    /// The tracker's last word when it leaves, for whatever reason: a stop at `now_ns`, stamped
    /// as fresh so the driver executes it rather than timing it out.
    pub fn farewell(&self, sequence: u64, now_ns: u64) -> WheelCommand {
        WheelCommand {
            sequence,
            robot_id: self.robot,
            mode: Mode::Stop.code(),
            stamps: Stamps {
                capture_ns: now_ns,
                tracker_publish_ns: now_ns,
                ..Stamps::default()
            },
            ..WheelCommand::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::EPUCK;

    #[test]
    fn a_frames_answer_carries_its_stamps_and_holds_without_a_plan() {
        let f = Follower::new(2, EPUCK);
        let mut frame = PoseFrame {
            sequence: 41,
            capture_ns: 1_000,
            publish_ns: 1_500,
            count: 1,
            ..PoseFrame::default()
        };
        frame.robots[0] = RobotPose {
            id: 2,
            visible: 1,
            ..RobotPose::default()
        };
        let clock = std::cell::Cell::new(2_000u64);
        let c = f.answer(7, Some(&frame), 1_800, || {
            clock.set(clock.get() + 100);
            clock.get()
        });
        assert_eq!((c.sequence, c.robot_id, c.mode()), (7, 2, Ok(Mode::Hold)));
        assert_eq!((c.left, c.right), (0, 0));
        assert_eq!(
            c.stamps,
            Stamps {
                capture_ns: 1_000,
                bridge_publish_ns: 1_500,
                tracker_receive_ns: 1_800,
                tracker_publish_ns: 2_200,
                frame_sequence: 41,
            }
        );
        // No frame yet: no pose stamps.
        let c = f.answer(8, None, 3_000, || 3_100);
        assert_eq!((c.stamps.capture_ns, c.stamps.frame_sequence), (0, 0));
        let last = f.farewell(9, 5_000);
        assert_eq!(last.mode(), Ok(Mode::Stop));
        assert_eq!(
            (last.stamps.capture_ns, last.stamps.tracker_publish_ns),
            (5_000, 5_000)
        );
    }

    #[test]
    fn an_unknown_plan_state_stops_the_robot() {
        let mut f = Follower::new(0, EPUCK);
        let boundary = crate::fixtures::translating_circle(0.2, 0.01, 5.0);
        let trajectory =
            crate::trajectory::Trajectory::constant_speed(boundary, 0.05, 0.0).unwrap();
        let mut header = PlanHeader {
            plan_id: 1,
            state: 9,
            robot_count: 1,
            ..PlanHeader::default()
        };
        f.set_plan(header, Desired::ConstantSpeed(trajectory.clone()));
        let pose = RobotPose {
            visible: 1,
            ..RobotPose::default()
        };
        assert_eq!(f.command(Some(&pose), 0.0, 0).mode, Mode::Stop);
        // A running plan that no longer assigns this robot stops it too.
        header.state = PlanState::Armed.code();
        assert!(f.update_header(header));
        assert_eq!(f.command(Some(&pose), 0.0, 0).mode, Mode::Gather);
        header.robot_count = 0;
        assert!(f.update_header(header));
        assert_eq!(f.command(Some(&pose), 0.0, 0).mode, Mode::Stop);
    }
}
