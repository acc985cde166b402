//! Service names and their quality of service. Every name lives under the namespace, and each
//! publish-subscribe service has an event service of the same name.

/// The highest camera number ([`Topic::CameraPoses`]): a lab merges a handful of cameras.
pub const MAX_CAMERA: u32 = 15;

/// A channel of the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// `PoseFrame`s from the camera bridge (with several cameras, from `camera_bridge merge`).
    Poses,
    /// `PoseFrame`s of camera N, when several cameras' frames are merged into `Poses`.
    CameraPoses(u32),
    /// The plan (header + segments), history 1.
    Plan,
    /// The plan's guard profile (open spacing: header + control values), history 1.
    Guard,
    /// `WheelCommand`s of one robot.
    Command(u32),
    /// `LinkStatus` of every robot, from the driver.
    Link,
    /// The latched `EStop`, history 1.
    EStop,
    /// Camera images (`bus::image`), for `camera_bridge capture --shm`.
    Images,
    /// `RetireRequest`s from the operator (`lab retire`), to the planner.
    Retire,
}

/// Queue settings of a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples kept for late subscribers.
    pub history: usize,
    /// Queue depth per subscriber (oldest dropped when full: latest value wins).
    pub buffer: usize,
    /// Subscribers.
    pub max_subscribers: usize,
    /// Publishers (room for a restarted one whose dead port is not yet cleaned).
    pub max_publishers: usize,
}

impl Topic {
    /// The service name under `namespace`.
    pub fn name(&self, namespace: &str) -> String {
        match self {
            Topic::Poses => format!("{namespace}/poses"),
            Topic::CameraPoses(n) => format!("{namespace}/cameras/{n}/poses"),
            Topic::Plan => format!("{namespace}/plan"),
            Topic::Guard => format!("{namespace}/guard"),
            Topic::Command(id) => format!("{namespace}/robots/{id}/command"),
            Topic::Link => format!("{namespace}/link"),
            Topic::EStop => format!("{namespace}/estop"),
            Topic::Images => format!("{namespace}/images"),
            Topic::Retire => format!("{namespace}/retire"),
        }
    }

    /// Its QoS.
    pub fn qos(&self) -> Qos {
        match self {
            // Consumers drain to the latest frame; the depth lets a recorder keep every one.
            Topic::Poses => Qos {
                history: 1,
                buffer: 8,
                max_subscribers: 40,
                max_publishers: 2,
            },
            // Subscribers: the merge, a bridge to another host, a recorder, a live view.
            Topic::CameraPoses(_) => Qos {
                history: 1,
                buffer: 8,
                max_subscribers: 8,
                max_publishers: 2,
            },
            Topic::Plan | Topic::Guard => Qos {
                history: 1,
                buffer: 2,
                max_subscribers: 40,
                max_publishers: 2,
            },
            // The driver takes the latest; the depth lets a recorder keep every command.
            // Subscribers: the driver, the recorder, the live view, a bridge to another host.
            Topic::Command(_) => Qos {
                history: 0,
                buffer: 16,
                max_subscribers: 6,
                max_publishers: 2,
            },
            // Publishers: this host's driver and a bridge carrying other hosts' drivers' status.
            Topic::Link => Qos {
                history: 0,
                buffer: 64,
                max_subscribers: 8,
                max_publishers: 4,
            },
            Topic::EStop => Qos {
                history: 1,
                buffer: 2,
                max_subscribers: 8,
                max_publishers: 4,
            },
            // Megabytes a sample: the detector takes the newest, no history, few subscribers.
            Topic::Images => Qos {
                history: 0,
                buffer: 2,
                max_subscribers: 2,
                max_publishers: 1,
            },
            // Rare requests: kept until the planner reads them, from several operators.
            Topic::Retire => Qos {
                history: 0,
                buffer: 16,
                max_subscribers: 4,
                max_publishers: 8,
            },
        }
    }
}
