//! The enumerations the payloads carry. A shared-memory payload must stay plain data that any bit
//! pattern can inhabit (another process writes it), so the payloads keep a `u32` on the wire and
//! these enums are read back through accessors that validate the value: an unknown code is an
//! [`Invalid`] error for the receiver to count and treat as a stop, never undefined behaviour.

/// A code on the wire that names no variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("invalid {field} code {value}")]
pub struct Invalid {
    /// Which field (`mode`, `link_state`, …).
    pub field: &'static str,
    /// The value received.
    pub value: u32,
}

/// Defines a `#[repr(u32)]` enum with its wire conversions.
macro_rules! wire_enum {
    ($(#[$meta:meta])* $name:ident, $field:literal { $($(#[$vmeta:meta])* $variant:ident = $code:literal,)+ }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u32)]
        pub enum $name {
            $($(#[$vmeta])* $variant = $code,)+
        }

        impl $name {
            /// Every variant, in code order.
            pub const ALL: &[$name] = &[$($name::$variant,)+];

            /// The code on the wire.
            pub const fn code(self) -> u32 {
                self as u32
            }
        }

        impl From<$name> for u32 {
            fn from(v: $name) -> u32 {
                v as u32
            }
        }

        impl TryFrom<u32> for $name {
            type Error = Invalid;

            fn try_from(value: u32) -> Result<$name, Invalid> {
                match value {
                    $($code => Ok($name::$variant),)+
                    _ => Err(Invalid { field: $field, value }),
                }
            }
        }
    };
}

wire_enum! {
    /// What a tracker asks of its robot (`WheelCommand::mode`).
    Mode, "mode" {
        /// Follow the trajectory.
        Track = 0,
        /// Drive to the start point.
        Gather = 1,
        /// Stand still (robot not seen, pose stale, waiting).
        Hold = 2,
        /// Stop (plan stopped or shutting down).
        Stop = 3,
    }
}

wire_enum! {
    /// The driver's view of one robot link (`LinkStatus::state`).
    LinkState, "link_state" {
        /// Not connected.
        Disconnected = 0,
        /// Connected, following commands.
        Active = 1,
        /// Connected, stopped because commands or poses went stale.
        StaleStop = 2,
        /// Connected, stopped by the e-stop.
        Estopped = 3,
        /// Connected, stopped because the last command was invalid (an unknown mode).
        Refused = 4,
    }
}

wire_enum! {
    /// Plan life cycle (`PlanHeader::state`).
    PlanState, "plan_state" {
        /// Published, robots gathering; `start_ns` is 0.
        Armed = 0,
        /// The plan clock runs from `start_ns`.
        Running = 1,
        /// Stop every robot.
        Stop = 2,
    }
}

wire_enum! {
    /// Shape models on the wire (`PlanHeader::model`).
    ShapeKind, "shape_model" {
        /// q = [a, b, cx, cy].
        Ellipse = 0,
        /// q = [a, cx, cy].
        ConstantAreaEllipse = 1,
        /// q = [a, cx, cy, φ].
        RotatedEllipse = 2,
        /// q = [q0, cx, cy].
        CrookedEgg = 3,
    }
}

wire_enum! {
    /// How the robots share the boundary (`PlanHeader::spacing`): what the plan was made for.
    SpacingKind, "spacing" {
        /// Every robot at constant speed v (the paper's eq. 5).
        ConstantSpeed = 0,
        /// Equal arc length at all times, circulating at v relative to the boundary's
        /// arc-length-preserving motion.
        Even = 1,
        /// Even spacing in the weighted length of the plan's guard profile (`Topic::Guard`):
        /// equal arc length on open boundary, k × v through boundary a wall guards.
        Open = 2,
    }
}

wire_enum! {
    /// Why a robot left the escort (`Assignment::retired`; 0 while it escorts).
    LossCause, "loss_cause" {
        /// It escorts.
        Escorting = 0,
        /// Its link was down longer than the planner's loss timeout.
        Link = 1,
        /// The camera did not see it for longer than the loss timeout.
        Camera = 2,
        /// The driver reported its battery below the fleet file's threshold.
        Battery = 3,
        /// An operator retired it (`lab retire`).
        Operator = 4,
    }
}

impl LossCause {
    /// A word for logs and reports.
    pub fn word(self) -> &'static str {
        match self {
            LossCause::Escorting => "escorting",
            LossCause::Link => "link",
            LossCause::Camera => "camera",
            LossCause::Battery => "battery",
            LossCause::Operator => "operator",
        }
    }
}

wire_enum! {
    /// Origin of a frame's capture stamp (`PoseFrame::stamp_source`).
    StampSource, "stamp_source" {
        /// The detector's own stamp (same monotonic clock).
        Detector = 0,
        /// The bridge's receive time (the detector sent none, or one from another clock).
        Receive = 1,
        /// The camera's own frame stamp, seen by the bridge's in-process detector: the V4L2
        /// driver's buffer timestamp (CLOCK_MONOTONIC), or the rendered camera's exposure time.
        Camera = 2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_unknown_ones_are_refused() {
        for &m in Mode::ALL {
            assert_eq!(Mode::try_from(m.code()), Ok(m));
        }
        assert_eq!(Mode::Stop.code(), 3);
        assert_eq!(LinkState::Estopped.code(), 3);
        assert_eq!(PlanState::try_from(1), Ok(PlanState::Running));
        assert_eq!(
            Mode::try_from(4),
            Err(Invalid {
                field: "mode",
                value: 4
            })
        );
        assert_eq!(
            ShapeKind::try_from(u32::MAX).unwrap_err().to_string(),
            "invalid shape_model code 4294967295"
        );
    }
}
