//! One robot's control loop, free of I/O: from the plan, the robot's pose and the clock to a
//! wheel command. Gather to the start point before the plan clock starts, then eq. 7 + eq. 12
//! on the trajectory; hold when the pose is missing or stale; stop when told. And a reflex: a
//! robot lost from the escort stands where it stopped, often on the boundary the others follow,
//! and the one behind may reach it before the fleet has re-spaced; within [`BRAKE_RANGE`] of
//! such a body a robot's controlled point loses the part of its velocity that points at the
//! body, so it slides round it instead of into it, and within [`STOP_RANGE`] it does not drive
//! towards it at all (it still turns).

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
/// Centre distance to a lost robot's body within which a robot brakes (m): two e-puck radii
/// and 2.5 cm, the distance covered in the ~0.2 s from a frame to the wheels at top speed, twice.
pub const BRAKE_RANGE: f64 = 0.095;
/// Closer than this (two radii and 1 cm) a robot only turns, whatever its controlled point asks.
pub const STOP_RANGE: f64 = 0.08;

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
    /// Where the camera last saw each other robot (id, centre): a lost one's body.
    last_seen: Vec<(u32, Vector2<f64>)>,
}

impl Follower {
    /// A follower for robot `robot` on `drive`.
    pub fn new(robot: u32, drive: DiffDrive) -> Follower {
        Follower {
            robot,
            drive,
            plan: None,
            last_seen: Vec::new(),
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
        let centre = Vector2::new(pose.x, pose.y);
        let bodies: Vec<Vector2<f64>> = self
            .last_seen
            .iter()
            .filter(|&&(id, b)| {
                (b - centre).norm() < BRAKE_RANGE
                    && header
                        .assigned()
                        .iter()
                        .any(|a| a.robot_id == id && a.retired != 0)
            })
            .map(|b| b.1)
            .collect();
        let mut w = w;
        if out_mode == Mode::Track {
            for b in &bodies {
                let n = (b - centre).normalize();
                let towards = w.dot(&n);
                if towards > 0.0 {
                    w -= n * towards;
                }
            }
        }
        let (mut v, omega) = control::unicycle_command(w, pose.theta, header.d);
        let heading = Vector2::new(pose.theta.cos(), pose.theta.sin());
        if out_mode == Mode::Track
            && bodies.iter().any(|b| {
                let to = b - centre;
                to.norm() < STOP_RANGE && v * heading.dot(&to) > 0.0
            })
        {
            v = 0.0;
        }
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
        &mut self,
        sequence: u64,
        frame: Option<&PoseFrame>,
        received_ns: u64,
        clock: impl Fn() -> u64,
    ) -> WheelCommand {
        let now = clock();
        if let Some(f) = frame {
            for p in f
                .poses()
                .iter()
                .filter(|p| p.visible != 0 && p.id != self.robot)
            {
                let at = Vector2::new(p.x, p.y);
                match self.last_seen.iter_mut().find(|b| b.0 == p.id) {
                    Some(b) => b.1 = at,
                    None => self.last_seen.push((p.id, at)),
                }
            }
        }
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
        let mut f = Follower::new(2, EPUCK);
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

    /// A robot tracking towards a lost robot's body slides round it (its controlled point never
    /// moves towards the body) and, closer still, does not drive towards it at all; a robot
    /// still escorting is no reason to brake.
    #[test]
    fn a_robot_brakes_before_a_lost_robots_body_and_only_for_it() {
        // Robot 0 on a still circle of radius 0.2, heading along it (counter-clockwise) at s = 0.
        let boundary = crate::fixtures::translating_circle(0.2, 0.0, 50.0);
        let trajectory =
            crate::trajectory::Trajectory::constant_speed(boundary, 0.05, 0.0).unwrap();
        let d = 0.02;
        let mut header = PlanHeader {
            plan_id: 1,
            state: PlanState::Running.code(),
            start_ns: 1,
            k: 2.0,
            d,
            robot_count: 2,
            ..PlanHeader::default()
        };
        header.assignments[0].robot_id = 0;
        header.assignments[1].robot_id = 1;
        let mut f = Follower::new(0, EPUCK);
        f.set_plan(header, Desired::ConstantSpeed(trajectory));
        let theta = std::f64::consts::FRAC_PI_2;
        let frame = |other: (f64, f64)| {
            let mut fr = PoseFrame {
                sequence: 1,
                capture_ns: 1_000_000_000,
                count: 2,
                ..PoseFrame::default()
            };
            fr.robots[0] = RobotPose {
                id: 0,
                visible: 1,
                x: 0.2,
                y: 0.0,
                theta,
                quality: 1.0,
            };
            fr.robots[1] = RobotPose {
                id: 1,
                visible: 1,
                x: other.0,
                y: other.1,
                theta: 0.0,
                quality: 1.0,
            };
            fr
        };
        let answer = |f: &mut Follower, fr: &PoseFrame| f.answer(1, Some(fr), 0, || 1_000_000_000);
        // The controlled point's velocity towards robot 1 (centre to centre direction).
        let towards = |c: &WheelCommand, other: (f64, f64)| {
            let h = Vector2::new(theta.cos(), theta.sin());
            let velocity = h * c.v + Vector2::new(-h.y, h.x) * (c.omega * d);
            let n = (Vector2::new(other.0, other.1) - Vector2::new(0.2, 0.0)).normalize();
            velocity.dot(&n)
        };
        let (near, close) = ((0.17, 0.08), (0.2, 0.07));
        // Robot 1 escorts: no brake, robot 0 heads on along the circle.
        assert!(towards(&answer(&mut f, &frame(near)), near) > 0.0);
        // Lost: robot 0 slides round it, and stops short of it when closer still.
        header.assignments[1].retired = bus::LossCause::Link.code();
        assert!(f.update_header(header));
        let slide = answer(&mut f, &frame(near));
        assert!(towards(&slide, near) <= 1e-9, "{slide:?}");
        assert!(slide.v != 0.0 || slide.omega != 0.0);
        assert!(answer(&mut f, &frame(close)).v.abs() < 1e-12);
        // Unseen now, remembered where it stopped.
        let mut unseen = frame(close);
        unseen.robots[1].visible = 0;
        assert!(answer(&mut f, &unseen).v.abs() < 1e-12);
        // Behind robot 0, or out of range: it drives on.
        assert!(answer(&mut f, &frame((0.2, -0.07))).v > 0.0);
        assert!(answer(&mut f, &frame((0.2, 0.2))).v > 0.0);
    }
}
