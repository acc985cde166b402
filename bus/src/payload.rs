//! Payload types. All are `#[repr(C)]` plain data with an explicit type name, so processes only
//! connect when name, size and alignment agree. Fixed arrays with a count replace `Vec`.
//! Enumerated fields stay `u32` on the wire (any bit pattern is a valid payload) and are read
//! through accessors that validate them ([`crate::codes`]). A type whose layout changed carries
//! its version in its name (`/2`): a process built before the change is refused by the service
//! instead of misreading the new layout.

use crate::codes::{Invalid, LinkState, Mode, PlanState, ShapeKind, SpacingKind, StampSource};
use iceoryx2::prelude::*;

/// Most robots a frame or plan can carry.
pub const MAX_ROBOTS: usize = 32;

/// One robot's pose in arena metres.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("perimeter::RobotPose")]
#[repr(C)]
pub struct RobotPose {
    /// Robot id.
    pub id: u32,
    /// 1 if the camera saw the robot in this frame.
    pub visible: u32,
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad).
    pub theta: f64,
    /// Detector quality in [0, 1].
    pub quality: f64,
}

/// One camera frame's poses.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("perimeter::PoseFrame")]
#[repr(C)]
pub struct PoseFrame {
    /// Camera frame number.
    pub sequence: u64,
    /// When the image was captured (monotonic ns).
    pub capture_ns: u64,
    /// When the bridge published the frame.
    pub publish_ns: u64,
    /// Valid entries in `robots`.
    pub count: u32,
    /// Where `capture_ns` comes from: a [`StampSource`] code.
    pub stamp_source: u32,
    /// Poses.
    pub robots: [RobotPose; MAX_ROBOTS],
}

impl PoseFrame {
    /// The valid entries.
    pub fn poses(&self) -> &[RobotPose] {
        &self.robots[..(self.count as usize).min(MAX_ROBOTS)]
    }

    /// The pose of robot `id`, if present and visible.
    pub fn visible(&self, id: u32) -> Option<&RobotPose> {
        self.poses().iter().find(|p| p.id == id && p.visible != 0)
    }

    /// Where `capture_ns` comes from, validated.
    pub fn stamp_source(&self) -> Result<StampSource, Invalid> {
        StampSource::try_from(self.stamp_source)
    }
}

/// Which robot starts where on the initial boundary, and, in even spacing, which share of the
/// boundary it keeps.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("perimeter::Assignment/4")]
#[repr(C)]
pub struct Assignment {
    /// Robot id.
    pub robot_id: u32,
    /// 0 while the robot escorts; else the [`LossCause`](crate::LossCause) code of why it
    /// was lost (it is stopped and out of the escort from `lost_t` on).
    pub retired: u32,
    /// Start parameter s0 on γ(t0, ·).
    pub s0: f64,
    /// Even spacing: the robot's place as a fraction of the perimeter ahead of the fleet's
    /// common phase, before the header's re-spacing window (i/N at the start).
    pub offset_from: f64,
    /// Even spacing: its place after the re-spacing window (= `offset_from` when there is none).
    pub offset_to: f64,
    /// Plan time at which the robot was last declared lost (0: never).
    pub lost_t: f64,
    /// Plan time at which it last rejoined the escort after a loss (0: never; meaningful
    /// when later than `lost_t`).
    pub rejoined_t: f64,
}

/// The plan's header (user header of the plan service; the payload is `[PlanSegment]`).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("perimeter::PlanHeader/3")]
#[repr(C)]
pub struct PlanHeader {
    /// Increases with every new plan.
    pub plan_id: u64,
    /// Monotonic ns at which plan time t0 happens; 0 while armed.
    pub start_ns: u64,
    /// A [`PlanState`] code.
    pub state: u32,
    /// A [`ShapeKind`] code.
    pub model: u32,
    /// Area constant of the model (m²).
    pub area: f64,
    /// Robot speed v (m/s).
    pub speed: f64,
    /// Gain k of eq. 7.
    pub k: f64,
    /// Offset d of eq. 12 (m).
    pub d: f64,
    /// The robots' top speed (m/s): the plan keeps every robot below (1 − ε) of it.
    pub top_speed: f64,
    /// Distance between the robots' wheels (m).
    pub wheel_base: f64,
    /// A [`SpacingKind`] code: how the robots share the boundary.
    pub spacing: u32,
    /// Padding.
    pub _pad: u32,
    /// Even spacing: plan time at which the robots start moving from `offset_from` to
    /// `offset_to` (after a robot was lost). A header with a new window is only published
    /// after the previous window has ended, so `offset_from` is where the last one left off.
    pub respace_t0: f64,
    /// Even spacing: how long that takes (s); 0 when nothing is re-spaced.
    pub respace_duration: f64,
    /// Valid entries in `assignments`.
    pub robot_count: u32,
    /// Segments in the payload.
    pub segment_count: u32,
    /// Robot → start parameter.
    pub assignments: [Assignment; MAX_ROBOTS],
}

/// A plan's guard profile (user header of the guard service; the payload is `[f32]`, `rows`
/// rows of `cells` control values in [0, 1], docs/math.md "Open spacing"). Published with every
/// open-spacing plan, before it, under the same `plan_id`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("perimeter::GuardHeader/1")]
#[repr(C)]
pub struct GuardHeader {
    /// The plan it belongs to (`PlanHeader::plan_id`).
    pub plan_id: u64,
    /// k ≥ 1: robots run k × v through protected boundary.
    pub speedup: f64,
    /// Plan time of the first row (s).
    pub t0: f64,
    /// Time between rows (s).
    pub dt: f64,
    /// Control values per row.
    pub cells: u32,
    /// Values in the payload (rows × cells).
    pub value_count: u32,
}

/// One quadratic piece of τ.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("perimeter::PlanSegment")]
#[repr(C)]
pub struct PlanSegment {
    /// Start time (s, plan clock).
    pub t0: f64,
    /// Duration (s).
    pub duration: f64,
    /// q at t0.
    pub q: [f64; 4],
    /// q̇ at t0.
    pub qd: [f64; 4],
    /// Constant q̈.
    pub u: [f64; 4],
}

impl PlanHeader {
    /// The plan's state, validated.
    pub fn state(&self) -> Result<PlanState, Invalid> {
        PlanState::try_from(self.state)
    }

    /// The shape model, validated.
    pub fn model(&self) -> Result<ShapeKind, Invalid> {
        ShapeKind::try_from(self.model)
    }

    /// How the robots share the boundary, validated.
    pub fn spacing(&self) -> Result<SpacingKind, Invalid> {
        SpacingKind::try_from(self.spacing)
    }

    /// The valid assignments (retired robots included).
    pub fn assigned(&self) -> &[Assignment] {
        &self.assignments[..(self.robot_count as usize).min(MAX_ROBOTS)]
    }

    /// Robot `id`'s assignment if it still escorts (assigned and not retired).
    pub fn escorting(&self, id: u32) -> Option<&Assignment> {
        self.assigned()
            .iter()
            .find(|a| a.robot_id == id && a.retired == 0)
    }
}

impl Assignment {
    /// Why the robot left the escort ([`LossCause::Escorting`](crate::LossCause) while it
    /// escorts), validated.
    pub fn cause(&self) -> Result<crate::LossCause, Invalid> {
        crate::LossCause::try_from(self.retired)
    }

    /// Whether it escorts at plan time `t`: a lost robot escorted until it was lost, one that
    /// rejoined from then on (only its latest loss and rejoin are kept).
    pub fn escorts_at(&self, t: f64) -> bool {
        let lost = self.lost_t > 0.0 || self.retired != 0;
        !lost || t < self.lost_t || (self.retired == 0 && t >= self.rejoined_t)
    }

    /// Whether it was lost at some time (it may escort again since).
    pub fn was_lost(&self) -> bool {
        self.retired != 0 || self.lost_t > 0.0
    }

    /// Whether it was lost at some time and escorts again.
    pub fn rejoined(&self) -> bool {
        self.retired == 0 && self.rejoined_t > 0.0
    }
}

/// The latency stamps a camera frame collects on its way to the wire, up to the tracker's
/// publish. A [`WheelCommand`] carries them, and the driver's [`LinkStatus`] passes the written
/// command's on whole (adding its own two).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("perimeter::Stamps")]
#[repr(C)]
pub struct Stamps {
    /// Capture stamp of the pose the command answers (0: it answers no pose).
    pub capture_ns: u64,
    /// When the bridge published that pose.
    pub bridge_publish_ns: u64,
    /// When the tracker received it.
    pub tracker_receive_ns: u64,
    /// When the tracker published the command.
    pub tracker_publish_ns: u64,
    /// Sequence of the pose frame the command answers (meaningful when `capture_ns` is not 0).
    /// A command sent again for the same frame (no new pose came) repeats it, so latency tools
    /// count each frame once.
    pub frame_sequence: u64,
}

/// A wheel command, with the stamps of every hop so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("perimeter::WheelCommand/2")]
#[repr(C)]
pub struct WheelCommand {
    /// Increases with every command of this tracker.
    pub sequence: u64,
    /// Robot id.
    pub robot_id: u32,
    /// A [`Mode`] code.
    pub mode: u32,
    /// Linear speed (m/s).
    pub v: f64,
    /// Angular speed (rad/s).
    pub omega: f64,
    /// Left wheel (steps/s, the type the e-puck protocols carry).
    pub left: i16,
    /// Right wheel (steps/s).
    pub right: i16,
    /// Padding.
    pub _pad: u32,
    /// The stamps of the pose this command answers and of the tracker.
    pub stamps: Stamps,
}

impl WheelCommand {
    /// The mode, validated.
    pub fn mode(&self) -> Result<Mode, Invalid> {
        Mode::try_from(self.mode)
    }
}

/// The driver's view of one robot link.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("perimeter::LinkStatus/3")]
#[repr(C)]
pub struct LinkStatus {
    /// Robot id.
    pub robot_id: u32,
    /// A [`LinkState`] code.
    pub state: u32,
    /// Sequence of the last command written.
    pub sequence: u64,
    /// Its stamps, as the tracker sent them.
    pub stamps: Stamps,
    /// When the driver received it.
    pub driver_receive_ns: u64,
    /// When its bytes were written to the link.
    pub wire_write_ns: u64,
    /// Left wheel speed written (steps/s).
    pub left: i16,
    /// Right wheel speed written (steps/s).
    pub right: i16,
    /// 1 if the odometry below is valid.
    pub has_odometry: u32,
    /// Commands refused: an unknown mode (the robot stops) or another robot's id (ignored).
    pub refused: u64,
    /// Packets written.
    pub sent: u64,
    /// Bytes written.
    pub bytes: u64,
    /// Commands clamped to the robot's speed limit.
    pub clamped: u64,
    /// Link errors (failed writes, bad replies).
    pub errors: u64,
    /// Reconnections.
    pub reconnects: u64,
    /// Stops sent because commands or poses went stale.
    pub stale_stops: u64,
    /// Unwrapped left step counter.
    pub left_steps: i64,
    /// Unwrapped right step counter.
    pub right_steps: i64,
    /// Last battery reading, raw as the firmware reports it (0: none yet).
    pub battery_raw: u32,
    /// 1 once the battery has read below the fleet file's `battery_min_raw` several times in
    /// a row (the robot should leave the escort); it stays set.
    pub battery_low: u32,
}

impl LinkStatus {
    /// The link state, validated.
    pub fn state(&self) -> Result<LinkState, Invalid> {
        LinkState::try_from(self.state)
    }
}

/// The latched emergency stop.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("perimeter::EStop")]
#[repr(C)]
pub struct EStop {
    /// 1 while latched.
    pub latched: u32,
    /// Padding.
    pub _pad: u32,
    /// When it was set or cleared.
    pub stamp_ns: u64,
}

/// An operator's request that a robot leave the escort (`lab retire`) or, retired, come back
/// (`lab retire --rejoin`); the planner decides what follows (docs/pipeline.md, "A robot lost").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("perimeter::RetireRequest/2")]
#[repr(C)]
pub struct RetireRequest {
    /// Robot id.
    pub robot_id: u32,
    /// 0: retire it; 1: it may rejoin.
    pub rejoin: u32,
    /// When it was asked (monotonic ns).
    pub stamp_ns: u64,
}
